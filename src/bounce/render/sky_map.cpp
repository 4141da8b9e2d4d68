#include "bounce/render/sky_map.hpp"

#include <Imath/half.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfOutputFile.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <exception>
#include <numbers>

#include "bounce/core/error.hpp"

namespace bounce {

namespace {

using Dir = std::array<double, 3>;

double dot(const Dir& a, const Dir& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

Dir unit(Dir d) {
    const double n = std::sqrt(dot(d, d));
    return {d[0] / n, d[1] / n, d[2] / n};
}

double smoothstep(double e0, double e1, double x) {
    const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
    return t * t * (3 - 2 * t);
}

// The sky seen along unit direction d.
Dir sky(const Dir& d) {
    // Toward the sun: against the direction scenes/chrome.json's directional light travels in.
    static const Dir sun = unit({0.4, 0.6, 0.7});
    // Soft clouds: directions and angular sizes (cosine of the radius).
    static const std::array<Dir, 5> clouds = {unit({-0.8, 0.35, 0.5}), unit({0.2, 0.25, -1}),
                                              unit({-0.3, 0.55, -0.6}), unit({0.9, 0.2, -0.1}),
                                              unit({-0.1, 0.8, 0.4})};
    const double y = d[1];
    Dir c;
    if (y >= 0) {
        const double t = std::pow(y, 0.45);
        const Dir horizon{0.85, 0.82, 0.75}, zenith{0.12, 0.28, 0.75};
        for (int k = 0; k < 3; ++k) c[k] = horizon[k] + t * (zenith[k] - horizon[k]);
        for (const Dir& cl : clouds) {
            const double w = smoothstep(0.93, 0.99, dot(d, cl));
            for (int k = 0; k < 3; ++k) c[k] += w * (0.95 - c[k]);
        }
    } else {
        // A ground of 30-degree checkers on the plane below, fading into haze at the horizon.
        const double s = 1 / -y;
        const double u = d[0] * s, v = d[2] * s;
        const double a = std::sin(u * 2.5) * std::sin(v * 2.5);
        const double m = smoothstep(-0.15, 0.15, a);
        const Dir dark{0.12, 0.1, 0.08}, light{0.45, 0.42, 0.38}, haze{0.7, 0.68, 0.62};
        const double h = std::exp(y * 12);
        for (int k = 0; k < 3; ++k)
            c[k] = (1 - h) * (dark[k] + m * (light[k] - dark[k])) + h * haze[k];
    }
    // The sun: a disc of half a degree radius (times 4, so the map resolves it) and its glow.
    const double cs = dot(d, sun);
    const double disc = smoothstep(0.9994, 0.9997, cs);
    const double glow = std::exp((cs - 1) * 40) * 1.5;
    const Dir tint{1.0, 0.9, 0.7};
    for (int k = 0; k < 3; ++k) c[k] += tint[k] * (glow + 40 * disc);
    return c;
}

}  // namespace

std::vector<float> procedural_sky(int width, int height) {
    std::vector<float> rgb(std::size_t(3) * width * height);
    const double pi = std::numbers::pi;
    for (int row = 0; row < height; ++row) {
        const double lat = (0.5 - double(row) / (height - 1)) * pi;
        for (int col = 0; col < width; ++col) {
            const double lon = (0.5 - double(col) / (width - 1)) * 2 * pi;
            const Dir d{std::cos(lat) * std::sin(lon), std::sin(lat),
                        std::cos(lat) * std::cos(lon)};
            const Dir c = sky(d);
            for (int k = 0; k < 3; ++k)
                rgb[3 * (std::size_t(row) * width + col) + k] = float(std::max(c[k], 0.0));
        }
    }
    return rgb;
}

void write_procedural_sky(const std::filesystem::path& path) {
    const std::vector<float> sky = procedural_sky();
    const std::vector<half> rgb(sky.begin(), sky.end());  // OpenEXR writes half only from half
    const int w = kSkyMapWidth, h = kSkyMapHeight;
    try {
        Imf::Header header(w, h);
        header.compression() = Imf::ZIP_COMPRESSION;
        const char* names[3] = {"R", "G", "B"};
        Imf::FrameBuffer fb;
        for (int k = 0; k < 3; ++k) {
            header.channels().insert(names[k], Imf::Channel(Imf::HALF));
            fb.insert(names[k], Imf::Slice(Imf::HALF, (char*)(rgb.data() + k), 3 * sizeof(half),
                                           3 * sizeof(half) * std::size_t(w)));
        }
        Imf::OutputFile out(path.string().c_str(), header);
        out.setFrameBuffer(fb);
        out.writePixels(h);
    } catch (const std::exception& e) {
        throw Error(Exit::io, path.string() + ": cannot write the sky map: " + e.what());
    }
}

}  // namespace bounce
