// The writers of rendered images: OpenEXR (every channel as its own plane) and an 8-bit sRGB PNG
// preview, each through a temporary file renamed into place (write_atomically).
#include "bounce/io/image_out.hpp"

#include <Imath/half.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfOutputFile.h>
#include <png.h>

#include <cerrno>
#include <cmath>
#include <csetjmp>
#include <cstddef>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "bounce/core/error.hpp"
#include "bounce/io/atomic_file.hpp"
#include "bounce/render/render.hpp"

namespace bounce {

namespace {

// The image's pixels; Error(Exit::bad_input) naming the file and the writer `who` where it has none
// or rgb is not 3 floats a pixel.
std::size_t pixel_count(const std::filesystem::path& path, const RenderImage& image,
                        const char* who) {
    const int W = image.width, H = image.height;
    const std::size_t n = std::size_t(W) * std::size_t(H);
    if (W <= 0 || H <= 0 || image.rgb.size() != 3 * n)
        bad_input(path.string() + ": " + who + ": the image has no pixels or the wrong size (" +
                  std::to_string(W) + " x " + std::to_string(H) + ", " +
                  std::to_string(image.rgb.size()) + " floats of rgb)");
    return n;
}

}  // namespace

void write_render_exr(const std::filesystem::path& path, const RenderImage& image, ExrPixel pixel,
                      bool aov) {
    const int W = image.width, H = image.height;
    const std::size_t n = pixel_count(path, image, "write_render_exr");
    if (aov &&
        (image.depth.size() != n || image.normal.size() != 3 * n || image.bounces.size() != n))
        bad_input(path.string() + ": write_render_exr: AOVs asked for but not rendered");
    const bool as_half = pixel == ExrPixel::half;
    const Imf::PixelType type = as_half ? Imf::HALF : Imf::FLOAT;

    // Every channel as its own plane: (name, source, stride in floats, component).
    struct Plane {
        const char* name;
        const float* src;
        int stride;
    };
    const std::vector<float> ones(n, 1.0f);
    std::vector<Plane> planes = {{"R", image.rgb.data(), 3},
                                 {"G", image.rgb.data() + 1, 3},
                                 {"B", image.rgb.data() + 2, 3},
                                 {"A", ones.data(), 1}};
    if (aov) {
        planes.push_back({"Z", image.depth.data(), 1});
        planes.push_back({"N.X", image.normal.data(), 3});
        planes.push_back({"N.Y", image.normal.data() + 1, 3});
        planes.push_back({"N.Z", image.normal.data() + 2, 3});
        planes.push_back({"bounces", image.bounces.data(), 1});
    }
    std::vector<std::vector<Imath::half>> halves;
    std::vector<std::vector<float>> floats;
    Imf::Header header(W, H);
    header.compression() = Imf::ZIP_COMPRESSION;
    Imf::FrameBuffer fb;
    for (const Plane& p : planes) {
        header.channels().insert(p.name, Imf::Channel(type));
        if (as_half) {
            auto& h = halves.emplace_back(n);
            for (std::size_t i = 0; i < n; ++i)
                h[i] = Imath::half(p.src[std::size_t(p.stride) * i]);
            fb.insert(p.name,
                      Imf::Slice(type, reinterpret_cast<char*>(h.data()), sizeof(Imath::half),
                                 sizeof(Imath::half) * std::size_t(W)));
        } else {
            auto& f = floats.emplace_back(n);
            for (std::size_t i = 0; i < n; ++i) f[i] = p.src[std::size_t(p.stride) * i];
            fb.insert(p.name, Imf::Slice(type, reinterpret_cast<char*>(f.data()), sizeof(float),
                                         sizeof(float) * std::size_t(W)));
        }
    }
    write_atomically(path, [&](const std::filesystem::path& temp) {
        try {
            Imf::OutputFile out(temp.c_str(), header);
            out.setFrameBuffer(fb);
            out.writePixels(H);
        } catch (const std::exception& e) {
            throw Error(Exit::io, path.string() + ": cannot write OpenEXR file: " + e.what());
        }
    });
}

namespace {

// sRGB's transfer function (IEC 61966-2-1) of a linear value in [0, 1].
double srgb_encode(double c) {
    return c <= 0.0031308 ? 12.92 * c : 1.055 * std::pow(c, 1 / 2.4) - 0.055;
}

struct PngError {
    std::jmp_buf jump;
    char message[256] = "";
};

void png_fail(png_structp png, png_const_charp msg) {
    auto* e = static_cast<PngError*>(png_get_error_ptr(png));
    std::snprintf(e->message, sizeof e->message, "%s", msg);
    std::longjmp(e->jump, 1);
}
void png_warn(png_structp, png_const_charp) {}

}  // namespace

void write_render_png(const std::filesystem::path& path, const RenderImage& image,
                      double exposure_ev) {
    const int W = image.width, H = image.height;
    const std::size_t n = pixel_count(path, image, "write_render_png");
    const double gain = std::exp2(exposure_ev);
    std::vector<png_byte> bytes(3 * n);
    for (std::size_t i = 0; i < 3 * n; ++i) {
        double v = double(image.rgb[i]) * gain;
        v = v > 0 ? (v < 1 ? v : 1) : 0;  // NaN -> 0
        bytes[i] = png_byte(std::lround(255.0 * srgb_encode(v)));
    }
    std::vector<png_bytep> rows(H);
    for (int y = 0; y < H; ++y) rows[y] = bytes.data() + 3 * std::size_t(W) * y;
    write_atomically(path, [&](const std::filesystem::path& temp) {
        std::FILE* file = std::fopen(temp.c_str(), "wb");
        if (!file)
            throw Error(Exit::io, path.string() + ": cannot open " + temp.string() + ": " +
                                      std::strerror(errno));
        PngError err;
        png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &err, png_fail, png_warn);
        png_infop info = png ? png_create_info_struct(png) : nullptr;
        // No C++ object with a destructor lives between setjmp and the writes below.
        if (!png || !info || setjmp(err.jump)) {
            png_destroy_write_struct(&png, &info);
            std::fclose(file);
            throw Error(Exit::io, path.string() + ": cannot write PNG: " +
                                      std::string(err.message[0] ? err.message : "out of memory"));
        }
        png_init_io(png, file);
        png_set_IHDR(png, info, png_uint_32(W), png_uint_32(H), 8, PNG_COLOR_TYPE_RGB,
                     PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
        png_set_sRGB(png, info, PNG_sRGB_INTENT_PERCEPTUAL);
        png_write_info(png, info);
        png_write_image(png, rows.data());
        png_write_end(png, nullptr);
        png_destroy_write_struct(&png, &info);
        if (std::fclose(file) != 0)
            throw Error(Exit::io, path.string() + ": cannot write PNG: " + std::strerror(errno));
    });
}

}  // namespace bounce
