// Ray vectors in OpenEXR: exact round trips (float, and half for values half represents),
// scanline and tiled, named and unnamed layers, several layers and parts in one file; refusals that
// name the file and what was expected; and the shared corpus of valid and fuzzer-damaged files,
// each of which must read correctly or fail with bounce::Error, never crash, hang or run away.
#include <Imath/half.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfMultiPartInputFile.h>
#include <OpenEXR/ImfMultiPartOutputFile.h>
#include <OpenEXR/ImfOutputFile.h>
#include <OpenEXR/ImfOutputPart.h>
#include <OpenEXR/ImfPartType.h>
#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <bit>
#include <chrono>
#include <cstring>
#include <fstream>
#include <iterator>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "bounce/core/error.hpp"
#include "bounce/io/exr_io.hpp"
#include "support.hpp"

namespace fs = std::filesystem;
using bounce::Error;
using bounce::Exit;

using bounce::test::require_bad_input;
using bounce::test::require_error;
using bounce::test::TempDir;

namespace {

std::string read_file(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), {}};
}

void write_file(const fs::path& path, const std::string& bytes) {
    std::ofstream(path, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
}

// Random finite floats of every exponent, with infinities, both zeros, subnormals and NaNs with
// payloads planted at the front: FLOAT channels store the 32 bits unchanged.
std::vector<float> random_floats(std::size_t n, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::vector<float> v(n);
    for (auto& f : v) f = std::bit_cast<float>(std::uint32_t(rng()));
    const std::uint32_t specials[] = {0x80000000u, 0x00000001u, 0x007fffffu, 0x7f800000u,
                                      0xff800000u, 0x7fc00001u, 0x00000000u, 0x3f800000u};
    for (std::size_t i = 0; i < std::size(specials) && i < n; ++i)
        v[i] = std::bit_cast<float>(specials[i]);
    return v;
}

// Floats that half represents exactly (random non-NaN half bit patterns: normals, subnormals,
// zeros, infinities), so that a half round trip must return them bit for bit.
std::vector<float> random_half_values(std::size_t n, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::vector<float> v(n);
    for (auto& f : v) {
        Imath::half h;
        do h.setBits(std::uint16_t(rng()));
        while (h.isNan());
        f = float(h);
    }
    const std::uint16_t specials[] = {0x8000, 0x0001, 0x03ff, 0x7bff, 0x7c00, 0xfc00, 0x0000};
    for (std::size_t i = 0; i < std::size(specials) && i < n; ++i) {
        Imath::half h;
        h.setBits(specials[i]);
        v[i] = float(h);
    }
    return v;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

// A scanline file written straight through OpenEXR, for the channel layouts bounce never writes.
void write_raw_exr(const fs::path& path, const Imath::Box2i& window,
                   const std::vector<std::pair<std::string, Imf::Channel>>& channels) {
    Imf::Header header(Imath::Box2i({0, 0}, {63, 63}), window);
    for (const auto& [name, ch] : channels) header.channels().insert(name, ch);
    const std::size_t w = std::size_t(window.max.x - window.min.x + 1);
    const std::size_t h = std::size_t(window.max.y - window.min.y + 1);
    std::vector<std::vector<std::uint32_t>> planes;  // UINT, HALF and FLOAT all fit 4 bytes
    Imf::FrameBuffer fb;
    for (const auto& [name, ch] : channels) {
        planes.emplace_back(w * h);
        std::vector<std::uint32_t>& p = planes.back();
        for (std::size_t i = 0; i < p.size(); ++i) {
            if (ch.type == Imf::FLOAT) p[i] = std::bit_cast<std::uint32_t>(float(i));
            if (ch.type == Imf::HALF) p[i] = Imath::half(float(i % 2048)).bits();
            if (ch.type == Imf::UINT) p[i] = std::uint32_t(i);
        }
        char* base =
            reinterpret_cast<char*>(p.data()) -
            (std::ptrdiff_t(window.min.x) + std::ptrdiff_t(window.min.y) * std::ptrdiff_t(w)) * 4;
        fb.insert(name, Imf::Slice(ch.type, base, 4, 4 * w, ch.xSampling, ch.ySampling));
    }
    Imf::OutputFile out(path.c_str(), header);
    out.setFrameBuffer(fb);
    out.writePixels(int(h));
}

// The data window of the first flat part with all of `names`, as OpenEXR's C++ API reads it.
std::optional<Imath::Box2i> window_with(const fs::path& path,
                                        const std::array<std::string, 3>& names) {
    Imf::MultiPartInputFile file(path.c_str());
    for (int p = 0; p < file.parts(); ++p) {
        const Imf::Header& h = file.header(p);
        bool all = true;
        for (const auto& n : names) all = all && h.channels().findChannel(n);
        if (all) return h.dataWindow();
    }
    return std::nullopt;
}

}  // namespace

TEST_CASE("exr: vectors round-trip exactly, scanline and tiled, named and unnamed", "[exr]") {
    const std::uint64_t seed = bounce::test::seed();
    INFO("seed " << seed);
    const int tile = GENERATE(0, 16);
    const std::string layer = GENERATE(std::string("D"), std::string(""));
    const auto pixel = GENERATE(bounce::ExrPixel::float32, bounce::ExrPixel::half);
    INFO("tile " << tile << ", layer '" << layer << "', "
                 << (pixel == bounce::ExrPixel::half ? "half" : "float"));
    TempDir dir;
    const int w = 37, h = 23;  // not multiples of the tile size or of ZIP's 16-line blocks
    const auto xyz = pixel == bounce::ExrPixel::half ? random_half_values(3 * w * h, seed)
                                                     : random_floats(3 * w * h, seed);
    bounce::write_exr_vectors(dir / "v.exr", layer, w, h, xyz, {pixel, tile});

    const auto back = bounce::read_exr_vectors(dir / "v.exr", layer);
    CHECK(back.width == w);
    CHECK(back.height == h);
    CHECK(same_bits(back.xyz, xyz));
    // What was written is what OpenEXR itself sees.
    CHECK(window_with(dir / "v.exr", bounce::exr_layer_channels(layer)) ==
          Imath::Box2i({0, 0}, {w - 1, h - 1}));
}

TEST_CASE("exr: half storage rounds to the nearest half", "[exr]") {
    TempDir dir;
    const std::vector<float> xyz = {1.0f / 3, 1e-7f, 65519.0f, 65520.0f, -2.0f, 0.1f};
    bounce::write_exr_vectors(dir / "h.exr", "D", 2, 1, xyz, {bounce::ExrPixel::half});
    const auto back = bounce::read_exr_vectors(dir / "h.exr", "D");
    for (std::size_t i = 0; i < xyz.size(); ++i) {
        INFO("value " << xyz[i]);
        CHECK(std::bit_cast<std::uint32_t>(back.xyz[i]) ==
              std::bit_cast<std::uint32_t>(float(Imath::half(xyz[i]))));
    }
}

TEST_CASE("exr: one file holds several layers, each read back alone", "[exr]") {
    const std::uint64_t seed = bounce::test::seed();
    INFO("seed " << seed);
    TempDir dir;
    const int w = 20, h = 10;
    const auto d = random_floats(3 * w * h, seed), n = random_floats(3 * w * h, seed + 1);
    const bounce::ExrLayer layers[] = {{"D", d}, {"N", n}};
    bounce::write_exr_layers(dir / "dn.exr", w, h, layers);
    CHECK(same_bits(bounce::read_exr_vectors(dir / "dn.exr", "D").xyz, d));
    CHECK(same_bits(bounce::read_exr_vectors(dir / "dn.exr", "N").xyz, n));
    require_error([&] { bounce::read_exr_vectors(dir / "dn.exr", ""); }, Exit::bad_input,
                  {"no unnamed layer (channels X, Y, Z expected; the file has D.X, D.Y, D.Z, N.X, "
                   "N.Y, N.Z)"});
}

TEST_CASE("exr: a wrong argument to the writer is bad input naming the file; nothing written",
          "[exr]") {
    TempDir dir;
    const std::string target = dir / "bad.exr";
    const std::vector<float> xyz(3 * 4 * 2);
    const bounce::ExrLayer d{"D", xyz};
    const bounce::ExrLayer twice[] = {d, d};
    const bounce::ExrLayer short_layer{"N", std::span(xyz).first(9)};
    require_bad_input([&] { bounce::write_exr_layers(target, 0, 2, std::span(&d, 1)); },
                      {target, "an image needs pixels and a layer, got 0 x 2 pixels and 1 layers"});
    require_bad_input([&] { bounce::write_exr_layers(target, 4, 2, {}); },
                      {target, "got 4 x 2 pixels and 0 layers"});
    require_bad_input([&] { bounce::write_exr_layers(target, 4, 2, std::span(&short_layer, 1)); },
                      {target, "layer 'N' has 9 floats; expected 24"});
    require_bad_input([&] { bounce::write_exr_layers(target, 4, 2, twice); },
                      {target, "layer 'D' given twice"});
    require_bad_input([&] { bounce::write_exr_vectors(target, "R", 5, 2, xyz); },
                      {target, "layer 'R' has 24 floats; expected 30"});
    CHECK(dir.entries().empty());
}

TEST_CASE("exr: a multipart file is read from the first part holding the layer", "[exr]") {
    TempDir dir;
    const fs::path path = dir / "multi.exr";
    const int w = 8, h = 4;
    std::vector<float> rgb(3 * w * h, 0.5f), d(3 * w * h);
    for (std::size_t i = 0; i < d.size(); ++i) d[i] = float(i);
    {
        std::vector<Imf::Header> headers(2, Imf::Header(w, h));
        const char* part_names[] = {"beauty", "rays"};
        const char* channels[][3] = {{"R", "G", "B"}, {"D.X", "D.Y", "D.Z"}};
        for (int p = 0; p < 2; ++p) {
            headers[p].setName(part_names[p]);
            headers[p].setType(Imf::SCANLINEIMAGE);
            for (const char* c : channels[p])
                headers[p].channels().insert(c, Imf::Channel(Imf::FLOAT));
        }
        Imf::MultiPartOutputFile out(path.c_str(), headers.data(), 2);
        for (int p = 0; p < 2; ++p) {
            Imf::OutputPart part(out, p);
            Imf::FrameBuffer fb;
            float* base = p == 0 ? rgb.data() : d.data();
            for (int c = 0; c < 3; ++c)
                fb.insert(channels[p][c],
                          Imf::Slice(Imf::FLOAT, reinterpret_cast<char*>(base + c), 12, 12 * w));
            part.setFrameBuffer(fb);
            part.writePixels(h);
        }
    }
    CHECK(bounce::read_exr_vectors(path, "D").xyz == d);
    CHECK(bounce::read_exr_channels(path, {"R", "G", "B"}).xyz == rgb);
}

TEST_CASE("exr: a data window away from the origin is read whole", "[exr]") {
    TempDir dir;
    const Imath::Box2i window({-5, 20}, {14, 29});  // 20 x 10
    write_raw_exr(dir / "win.exr", window,
                  {{"X", Imf::Channel(Imf::FLOAT)},
                   {"Y", Imf::Channel(Imf::FLOAT)},
                   {"Z", Imf::Channel(Imf::FLOAT)}});
    const auto v = bounce::read_exr_vectors(dir / "win.exr", "");
    REQUIRE(v.width == 20);
    REQUIRE(v.height == 10);
    for (std::size_t i = 0; i < 200; ++i) {
        INFO("pixel " << i);
        CHECK(v.xyz[3 * i] == float(i));
        CHECK(v.xyz[3 * i + 2] == float(i));
    }
}

TEST_CASE("exr: what cannot be read is refused, naming the file and what was expected", "[exr]") {
    TempDir dir;
    const fs::path path = dir / "normals.exr";
    const std::string name = path.string() + ": ";
    const Imath::Box2i window({0, 0}, {63, 63});

    SECTION("missing file") {
        require_error([&] { bounce::read_exr_vectors(path, "N"); }, Exit::bad_input,
                      {name, "cannot open (No such file or directory)"});
    }
    SECTION("missing layer: the message lists the channels the file has") {
        write_raw_exr(path, window,
                      {{"R", Imf::Channel(Imf::HALF)},
                       {"G", Imf::Channel(Imf::HALF)},
                       {"B", Imf::Channel(Imf::HALF)},
                       {"A", Imf::Channel(Imf::HALF)}});
        require_error([&] { bounce::read_exr_vectors(path, "N"); }, Exit::bad_input,
                      {name + "no layer 'N' (channels N.X, N.Y, N.Z expected; the file has A, B, "
                              "G, R)"});
        require_error(
            [&] {
                bounce::read_exr_channels(path, {"R", "G", "Q"});
            },
            Exit::bad_input, {name + "no part has channels R, G, Q (the file has A, B, G, R)"});
    }
    SECTION("UINT channels") {
        write_raw_exr(path, window,
                      {{"N.X", Imf::Channel(Imf::UINT)},
                       {"N.Y", Imf::Channel(Imf::UINT)},
                       {"N.Z", Imf::Channel(Imf::UINT)}});
        require_error([&] { bounce::read_exr_vectors(path, "N"); }, Exit::bad_input,
                      {name + "channel 'N.X' holds UINT samples; expected HALF or FLOAT"});
    }
    SECTION("subsampled channels") {
        write_raw_exr(path, window,
                      {{"N.X", Imf::Channel(Imf::HALF)},
                       {"N.Y", Imf::Channel(Imf::HALF, 2, 2)},
                       {"N.Z", Imf::Channel(Imf::HALF)}});
        require_error([&] { bounce::read_exr_vectors(path, "N"); }, Exit::bad_input,
                      {name + "channel 'N.Y' is subsampled (2 x 2); expected one sample a pixel"});
    }
    SECTION("the pixel limit is applied to the header, before reading") {
        const std::vector<float> xyz(3 * 64 * 64);
        bounce::write_exr_vectors(path, "N", 64, 64, xyz);
        CHECK(bounce::read_exr_vectors(path, "N", 4096).xyz.size() == xyz.size());
        require_error([&] { bounce::read_exr_vectors(path, "N", 4095); }, Exit::bad_input,
                      {name + "data window is 64 x 64 = 4096 pixels; expected at most 4095"});
    }
    SECTION("not an OpenEXR file") {
        write_file(path, "P6\n64 64\n255\n" + std::string(100, 'x'));
        require_error([&] { bounce::read_exr_vectors(path, "N"); }, Exit::bad_input,
                      {name + "damaged or unreadable OpenEXR file: "});
    }
}

TEST_CASE("exr: damaged copies of a valid file fail cleanly", "[exr]") {
    const std::uint64_t seed = bounce::test::seed();
    INFO("seed " << seed);
    TempDir dir;
    const int w = 256, h = 256;
    const auto xyz = random_floats(3 * w * h, seed);
    bounce::write_exr_vectors(dir / "good.exr", "D", w, h, xyz);
    const std::string good = read_file(dir / "good.exr");
    const fs::path path = dir / "bad.exr";

    SECTION("truncated anywhere") {
        for (const std::size_t keep :
             {std::size_t(7), std::size_t(300), good.size() / 2, good.size() - 1}) {
            INFO("kept " << keep << " of " << good.size() << " bytes");
            write_file(path, good.substr(0, keep));
            CHECK_THROWS_AS(bounce::read_exr_vectors(path, "D"), Error);
        }
    }
    SECTION("a header claiming far more rows than the file could hold is refused up front") {
        // Patch the data window's max.y to 2^28 - 1: still within the pixel limit at width 1 ...
        std::string bytes = good;
        const std::string key = std::string("dataWindow\0box2i\0", 17);
        const auto at = bytes.find(key);
        REQUIRE(at != std::string::npos);
        const std::int32_t box[4] = {0, 0, 0, (1 << 28) - 1};
        std::memcpy(&bytes[at + key.size() + 4], box, sizeof box);
        write_file(path, bytes);
        // ... but it declares 2^24 ZIP blocks, whose offset table alone dwarfs the file.
        const auto t0 = std::chrono::steady_clock::now();
        require_error([&] { bounce::read_exr_vectors(path, "D"); }, Exit::bad_input,
                      {"damaged or unreadable OpenEXR file: part 0 declares 16777216 chunks"});
        CHECK(std::chrono::steady_clock::now() - t0 < std::chrono::seconds(1));
    }
    SECTION("a header claiming more pixels than the file's data could decode to is refused") {
        // 16384 x 16384 float vectors are 3 GiB; ZIP cannot have packed them into under 1 MiB.
        std::string bytes = good;
        const std::string key = std::string("dataWindow\0box2i\0", 17);
        const auto at = bytes.find(key);
        REQUIRE(at != std::string::npos);
        const std::int32_t box[4] = {0, 0, 16383, 16383};
        std::memcpy(&bytes[at + key.size() + 4], box, sizeof box);
        write_file(path, bytes);
        const auto t0 = std::chrono::steady_clock::now();
        require_error([&] { bounce::read_exr_vectors(path, "D"); }, Exit::bad_input,
                      {"damaged or unreadable OpenEXR file: part 0 declares 16384 x 16384 pixels, "
                       "3221225472 bytes of samples, which a " +
                       std::to_string(bytes.size()) + "-byte ZIP file cannot hold"});
        CHECK(std::chrono::steady_clock::now() - t0 < std::chrono::seconds(1));
    }
    SECTION("random bytes overwritten in the pixel data: a full read or an Error") {
        std::mt19937_64 rng(seed);
        const std::size_t data_start = good.size() / 10;  // well past the ~300-byte header
        for (int trial = 0; trial < 20; ++trial) {
            std::string bytes = good;
            for (int k = 0; k < 8; ++k)
                bytes[data_start + rng() % (bytes.size() - data_start)] = char(rng());
            write_file(path, bytes);
            INFO("trial " << trial);
            try {
                const auto v = bounce::read_exr_vectors(path, "D");
                CHECK(v.xyz.size() == xyz.size());
            } catch (const Error& e) {
                CHECK(e.code() == Exit::bad_input);
            }
        }
    }
}

TEST_CASE("exr: a write the disk refuses is an io error and leaves nothing", "[exr]") {
    TempDir dir;
    const fs::path target = dir / "out.exr";
    const std::vector<float> xyz = random_floats(3 * 512 * 512, 1);  // incompressible, 3 MiB
    void (*old_handler)(int) = ::signal(SIGXFSZ, SIG_IGN);
    rlimit saved{};
    ::getrlimit(RLIMIT_FSIZE, &saved);
    rlimit small = saved;
    small.rlim_cur = 256 * 1024;
    ::setrlimit(RLIMIT_FSIZE, &small);
    std::string message;
    Exit code = Exit::ok;
    try {
        bounce::write_exr_vectors(target, "D", 512, 512, xyz);
    } catch (const Error& e) {
        message = e.what();
        code = e.code();
    }
    ::setrlimit(RLIMIT_FSIZE, &saved);
    ::signal(SIGXFSZ, old_handler);
    INFO(message);
    CHECK(code == Exit::io);
    CHECK_THAT(message, Catch::Contains(target.string()) && Catch::Contains("File too large"));
    CHECK(fs::is_empty(dir.path));
}

TEST_CASE("exr: every file of the shared corpus reads correctly or fails with bounce::Error",
          "[exr][corpus]") {
    const fs::path corpus = bounce::test::shared_dir() / "exr-corpus";
    if (bounce::test::shared_dir().empty() || !fs::is_directory(corpus)) {
        WARN("skipped: no exr-corpus in ../shared");
        return;
    }
    // A corrupt file must not hang the reader: each file is read in well under this.
    const auto time_limit = std::chrono::seconds(5);
    const std::array<std::string, 3> rgb = {"R", "G", "B"};

    std::size_t read = 0, refused = 0;
    for (const auto& entry : fs::directory_iterator(corpus / "valid")) {
        const fs::path& path = entry.path();
        INFO(path);
        const auto t0 = std::chrono::steady_clock::now();
        const auto window = window_with(path, rgb);
        try {
            const auto v = bounce::read_exr_channels(path, rgb);
            REQUIRE(window);
            CHECK(v.width == window->max.x - window->min.x + 1);
            CHECK(v.height == window->max.y - window->min.y + 1);
            CHECK(v.xyz.size() == 3 * std::size_t(v.width) * std::size_t(v.height));
            ++read;
        } catch (const Error& e) {
            // Files without R, G, B, or holding them as deep data, say so.
            INFO(e.what());
            CHECK(e.code() == Exit::bad_input);
            CHECK_THAT(e.what(), Catch::Contains("no part has channels R, G, B") ||
                                     Catch::Contains("as deep data"));
            ++refused;
        }
        CHECK(std::chrono::steady_clock::now() - t0 < time_limit);
    }
    CHECK(read >= 10);

    std::size_t rejected = 0, damaged = 0;
    for (const auto& entry : fs::directory_iterator(corpus / "damaged")) {
        const fs::path& path = entry.path();
        INFO(path);
        ++damaged;
        const auto t0 = std::chrono::steady_clock::now();
        // Whatever is asked of it: the unnamed layer, a named one, or R, G, B.
        require_error([&] { bounce::read_exr_vectors(path, ""); }, Exit::bad_input,
                      {path.string() + ": "});
        require_error([&] { bounce::read_exr_vectors(path, "D"); }, Exit::bad_input,
                      {path.string() + ": "});
        require_error([&] { bounce::read_exr_channels(path, rgb); }, Exit::bad_input,
                      {path.string() + ": damaged or unreadable OpenEXR file: "});
        ++rejected;
        CHECK(std::chrono::steady_clock::now() - t0 < time_limit);
    }
    CHECK(rejected == damaged);
    CHECK(damaged >= 90);
}
