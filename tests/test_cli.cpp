// The bounce program as a user runs it: exit codes, messages that name the file and what was
// expected, and no output file left behind by a failed run.

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>

#include "bounce/io/exr_io.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/io/npy.hpp"
#include "bounce/reference/reference.hpp"
#include "bounce/reflect/reflect.hpp"
#include "support.hpp"

namespace fs = std::filesystem;

using bounce::test::run;
using bounce::test::TempDir;

namespace {

std::vector<float> random_unit(std::size_t rays, std::mt19937_64& rng) {
    std::normal_distribution<double> g;
    std::vector<float> v(3 * rays);
    for (std::size_t i = 0; i < rays; ++i) {
        double x = g(rng), y = g(rng), z = g(rng), s = 1 / std::sqrt(x * x + y * y + z * z);
        v[3 * i] = float(x * s), v[3 * i + 1] = float(y * s), v[3 * i + 2] = float(z * s);
    }
    return v;
}

void write_bytes(const std::string& path, const std::string& bytes) {
    std::ofstream(path, std::ios::binary) << bytes;
}

}  // namespace

TEST_CASE("bounce devices lists the device under test", "[cli]") {
    auto r = run("devices");
    INFO(r.output);
    CHECK(r.code == 0);
    CHECK(r.output.find(bounce::test::runtime()->info().name) != std::string::npos);
    CHECK(r.output.find("fp64") != std::string::npos);
}

TEST_CASE("bounce reflect round-trips an .npy pair bit for bit", "[cli][npy]") {
    TempDir dir;
    const std::uint64_t seed = bounce::test::seed();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    const std::size_t rays = 100003;  // not a multiple of the work-group size
    auto d = random_unit(rays, rng), n = random_unit(rays, rng);
    bounce::write_npy_f32(dir / "d.npy", d, rays, 3);
    bounce::write_npy_f32(dir / "n.npy", n, rays, 3);
    auto r = run("reflect --dirs " + dir / "d.npy" + " --normals " + dir / "n.npy" + " -o " +
                 dir / "r.npy" + " --chunk 4096");
    INFO(r.output);
    REQUIRE(r.code == 0);
    CHECK(r.output.find("100003 rays") != std::string::npos);
    CHECK(r.output.find("non-finite rays: 0") != std::string::npos);
    auto out = bounce::open_npy_f32(dir / "r.npy", 3);
    REQUIRE(out.rows() == rays);
    auto got = out.floats();
    for (std::size_t i = 0; i < rays; ++i) {
        using V = bounce::ref::Vec3<float>;
        const V want = bounce::ref::reflect(V{d[3 * i], d[3 * i + 1], d[3 * i + 2]},
                                            V{n[3 * i], n[3 * i + 1], n[3 * i + 2]});
        const V have{got[3 * i], got[3 * i + 1], got[3 * i + 2]};
        if (std::memcmp(&want, &have, sizeof want) != 0) {
            FAIL_CHECK("ray " << i << ": D " << d[3 * i] << " " << d[3 * i + 1] << " "
                              << d[3 * i + 2] << " got " << have.x << " " << have.y << " " << have.z
                              << " want " << want.x << " " << want.y << " " << want.z);
            break;
        }
    }
}

TEST_CASE("bounce reflect refuses bad .npy input and leaves no output", "[cli][npy][bad-input]") {
    TempDir dir;
    std::mt19937_64 rng(bounce::test::seed());
    auto d = random_unit(10, rng);
    bounce::write_npy_f32(dir / "d.npy", d, 10, 3);
    bounce::write_npy_f32(dir / "n9.npy", std::span<const float>(d).first(27), 9, 3);
    const auto d4 = random_unit(14, rng);  // 42 floats: room for a (10, 4) array
    bounce::write_npy_f32(dir / "n4.npy", std::span<const float>(d4).first(40), 10, 4);
    {
        std::ifstream in(dir / "d.npy", std::ios::binary);
        std::string bytes((std::istreambuf_iterator<char>(in)), {});
        write_bytes(dir / "truncated.npy", bytes.substr(0, bytes.size() - 5));
    }
    write_bytes(dir / "garbage.npy", "this is not a numpy file at all");
    write_bytes(dir / "keep.npy", "previous output");

    struct Case {
        std::string name, args, must_mention;
    };
    const std::vector<Case> cases{
        {"missing file", "--dirs " + dir / "nope.npy" + " --normals " + dir / "d.npy", "nope.npy"},
        {"mismatched lengths", "--dirs " + dir / "d.npy" + " --normals " + dir / "n9.npy",
         "n9.npy"},
        {"wrong shape", "--dirs " + dir / "d.npy" + " --normals " + dir / "n4.npy", "(n, 3)"},
        {"truncated", "--dirs " + dir / "truncated.npy" + " --normals " + dir / "d.npy",
         "truncated.npy"},
        {"not npy", "--dirs " + dir / "garbage.npy" + " --normals " + dir / "d.npy", "garbage.npy"},
        {"unknown type", "--dirs " + dir / "d.txt" + " --normals " + dir / "d.npy", "d.txt"},
    };
    for (const auto& c : cases) {
        for (const std::string out : {"r.npy", "keep.npy"}) {
            auto r = run("reflect " + c.args + " -o " + dir / out);
            INFO(c.name << " -> " << out << ": " << r.output);
            CHECK(r.code == 3);
            CHECK(r.output.find(c.must_mention) != std::string::npos);
            CHECK_FALSE(fs::exists(dir / "r.npy"));
        }
    }
    // The previous output survived every failed run, and no temporary file was left anywhere.
    std::ifstream keep(dir / "keep.npy");
    CHECK(std::string((std::istreambuf_iterator<char>(keep)), {}) == "previous output");
    CHECK(dir.entries() == std::vector<std::string>{"d.npy", "garbage.npy", "keep.npy", "n4.npy",
                                                    "n9.npy", "truncated.npy"});
}

TEST_CASE("bounce reflect round-trips an EXR pair bit for bit, both layers in one file",
          "[cli][exr]") {
    TempDir dir;
    const std::uint64_t seed = bounce::test::seed();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    const int w = 97, h = 31;
    const std::size_t rays = std::size_t(w) * h;
    auto d = random_unit(rays, rng), n = random_unit(rays, rng);
    const std::vector<bounce::ExrLayer> layers{{"D", d}, {"N", n}};
    bounce::write_exr_layers(dir / "gbuffer.exr", w, h, layers);
    auto r = run("reflect --dirs " + dir / "gbuffer.exr" + " --normals " + dir / "gbuffer.exr" +
                 " -o " + dir / "r.exr");
    INFO(r.output);
    REQUIRE(r.code == 0);
    auto out = bounce::read_exr_vectors(dir / "r.exr", "R");
    REQUIRE(out.width == w);
    REQUIRE(out.height == h);
    using V = bounce::ref::Vec3<float>;
    std::size_t mismatches = 0;
    for (std::size_t i = 0; i < rays; ++i) {
        const V want = bounce::ref::reflect(V{d[3 * i], d[3 * i + 1], d[3 * i + 2]},
                                            V{n[3 * i], n[3 * i + 1], n[3 * i + 2]});
        const V have{out.xyz[3 * i], out.xyz[3 * i + 1], out.xyz[3 * i + 2]};
        mismatches += std::memcmp(&want, &have, sizeof want) != 0;
    }
    CHECK(mismatches == 0);

    SECTION("a missing layer is named, with the channels the file has") {
        auto bad = run("reflect --dirs " + dir / "gbuffer.exr" + " --normals " +
                       dir / "gbuffer.exr" + " --normal-layer Nope -o " + dir / "r2.exr");
        INFO(bad.output);
        CHECK(bad.code == 3);
        CHECK(bad.output.find("Nope") != std::string::npos);
        CHECK(bad.output.find("D.X") != std::string::npos);
        CHECK_FALSE(fs::exists(dir / "r2.exr"));
    }
}

TEST_CASE("bounce reflect refuses every damaged EXR of the corpus and leaves no output",
          "[cli][exr][bad-input]") {
    const fs::path corpus = bounce::test::shared_dir() / "exr-corpus" / "damaged";
    if (bounce::test::shared_dir().empty() || !fs::is_directory(corpus)) {
        WARN("skipped: ../shared/exr-corpus/damaged is absent");
        return;
    }
    TempDir dir;
    // One process per file is slow; a sample of every fuzzer's files keeps the test short, while
    // test_exr reads the whole corpus in-process.
    std::size_t tried = 0;
    for (const auto& e : fs::directory_iterator(corpus)) {
        if (tried++ % 8) continue;
        // Named .exr so that the EXR reader, not the file-type check, has to refuse it.
        const std::string input = dir / (e.path().stem().string() + ".exr");
        fs::copy_file(e.path(), input);
        auto r = run("reflect --dirs " + input + " --normals " + input + " -o " + dir / "r.exr");
        INFO(e.path().filename().string() << ": " << r.output);
        CHECK(r.code == 3);
        CHECK(r.output.find(input) != std::string::npos);
        CHECK(r.output.find("OpenEXR") != std::string::npos);
        CHECK_FALSE(fs::exists(dir / "r.exr"));
        fs::remove(input);
    }
    CHECK(dir.entries().empty());
}

TEST_CASE("bounce without an OpenCL platform names the package to install", "[cli][device]") {
    // An empty vendor directory: the ICD loader finds no platform at all.
    TempDir dir;
    auto r = run("devices", "OCL_ICD_VENDORS=" + dir.path.string());
    INFO(r.output);
    CHECK(r.code == 2);
    CHECK(r.output.find("pocl-opencl-icd") != std::string::npos);
}

TEST_CASE("a kernel that fails to build reports file, options and the whole log", "[cli][device]") {
    TempDir dir;
    fs::copy_file(BOUNCE_SOURCE_DIR "/kernels/common.cl", dir / "common.cl");
    write_bytes(dir / "reflect.cl",
                "#include \"common.cl\"\n__kernel void broken( { this is not C }\n");
    auto r = run("reflect --rays 10", "BOUNCE_KERNEL_DIR=" + dir.path.string());
    INFO(r.output);
    CHECK(r.code == 4);
    CHECK(r.output.find(dir / "reflect.cl") != std::string::npos);
    CHECK(r.output.find("-cl-std=CL1.2") != std::string::npos);
    CHECK(r.output.find("build log") != std::string::npos);
    CHECK(r.output.find("error") != std::string::npos);
}

TEST_CASE("an unknown device selector lists the devices there are", "[cli][device]") {
    auto r = run("reflect --rays 10 --device no-such-device-anywhere");
    INFO(r.output);
    CHECK(r.code == 2);
    CHECK(r.output.find(bounce::test::runtime()->info().name) != std::string::npos);
}

TEST_CASE("bounce check passes on this device and fails a broken kernel with exit code 1",
          "[cli][check]") {
    auto ok = run("check --rays 20000");
    INFO(ok.output);
    CHECK(ok.code == 0);
    CHECK(ok.output.find("FAIL") == std::string::npos);
    for (const char* v : {"f32 ", "f32-normalize ", "f64 "})
        CHECK(ok.output.find(v) != std::string::npos);

    // The float kernels with the factor 2 of the formula off by 1%: their rows must fail.
    // The f32 reflection is reflect_f32_x16 in lib/reflect16.cl, which reflect.cl includes: the 16
    // lanes of the f32 and f32-normalize kernels.
    TempDir dir;
    fs::copy(BOUNCE_SOURCE_DIR "/kernels", dir.path, fs::copy_options::recursive);
    std::ifstream in(BOUNCE_SOURCE_DIR "/kernels/lib/reflect16.cl");
    std::string src((std::istreambuf_iterator<char>(in)), {});
    const auto at = src.find("2.0f * fma(dz, nz, fma(dy, ny, dx * nx))");
    REQUIRE(at != std::string::npos);
    src.replace(at, 4, "2.02f");
    write_bytes(dir / "lib/reflect16.cl", src);
    auto bad = run("check --rays 20000", "BOUNCE_KERNEL_DIR=" + dir.path.string());
    INFO(bad.output);
    CHECK(bad.code == 1);
    // Every row of the two f32 variants fails (f64 has its own formula).
    for (const char* v : {"f32 ", "f32-normalize "}) {
        std::size_t rows = 0, failed = 0;
        std::istringstream lines(bad.output);
        for (std::string line; std::getline(lines, line);)
            if (line.rfind(v, 0) == 0) ++rows, failed += line.find("FAIL") != std::string::npos;
        INFO(v);
        CHECK(rows > 0);
        CHECK(failed == rows);
    }
}

TEST_CASE("devices are chosen by index, by name substring, or by BOUNCE_DEVICE", "[cli][device]") {
    const std::string name = bounce::test::runtime()->info().name;
    // A substring of the device name, lower-cased: the match ignores case.
    std::string part = name.substr(0, std::min<std::size_t>(name.size(), 7));
    std::transform(part.begin(), part.end(), part.begin(),
                   [](unsigned char c) { return std::tolower(c); });
    for (const auto& [args, env] :
         std::vector<std::pair<std::string, std::string>>{{"--device 0", ""},
                                                          {"--device '" + part + "'", ""},
                                                          {"", "BOUNCE_DEVICE=0"},
                                                          {"", "BOUNCE_DEVICE='" + part + "'"}}) {
        auto r = run("reflect --rays 1000 " + args, env);
        INFO(args << " " << env << ": " << r.output);
        CHECK(r.code == 0);
        CHECK(r.output.find(name) != std::string::npos);
    }
    auto r = run("reflect --rays 10", "BOUNCE_DEVICE=99");
    INFO(r.output);
    CHECK(r.code == 2);
    CHECK(r.output.find("BOUNCE_DEVICE=99") != std::string::npos);
}

namespace {

// One sphere (prim 0) and one plane (prim 1), placed so that the rays below have exact answers:
// every operation of the sphere and plane tests on them is exact in float (t = 4 and t = 1).
const char* const kTwoShapeScene = R"({"shapes": [
  {"type": "sphere", "center": [0, 0, 5], "radius": 1},
  {"type": "plane", "point": [0, -1, 0], "normal": [0, 1, 0]}]})";

std::vector<bounce::Hit> read_hits(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), {});
    const auto h = bounce::parse_npy_header(std::as_bytes(std::span(bytes.data(), bytes.size())),
                                            path);
    REQUIRE(h.structured);
    REQUIRE(h.descr == "[('t', '<f4'), ('prim', '<i4'), ('u', '<f4'), ('v', '<f4')]");
    REQUIRE(h.shape.size() == 1);
    REQUIRE(bytes.size() == h.data_offset + h.shape[0] * sizeof(bounce::Hit));
    std::vector<bounce::Hit> hits(h.shape[0]);
    std::memcpy(hits.data(), bytes.data() + h.data_offset, hits.size() * sizeof(bounce::Hit));
    return hits;
}

}  // namespace

TEST_CASE("bounce intersect writes one hit record a ray for closest and any hit", "[cli][intersect]") {
    TempDir dir;
    write_bytes(dir / "scene.json", kTwoShapeScene);
    const float inf = std::numeric_limits<float>::infinity();
    // origin, direction: to the sphere, to the plane, away from both.
    const std::vector<float> r6{0, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 0, 1, 0};
    bounce::write_npy_f32(dir / "r6.npy", r6, 3, 6);
    // with tmin, tmax: the sphere beyond tmax (a miss), the plane inside [0.5, 2].
    const std::vector<float> r8{0, 0, 0, 0, 0, 1, 0, 3, 0, 0, 0, 0, -1, 0, 0.5f, 2};
    bounce::write_npy_f32(dir / "r8.npy", r8, 2, 8);

    auto r = run("intersect --scene " + dir / "scene.json" + " --rays " + dir / "r6.npy" + " -o " +
                 dir / "h6.npy");
    INFO(r.output);
    REQUIRE(r.code == 0);
    CHECK(r.output.find("3 rays") != std::string::npos);
    CHECK(r.output.find("hits: 2 of 3") != std::string::npos);
    auto h = read_hits(dir / "h6.npy");
    REQUIRE(h.size() == 3);
    CHECK(h[0].t == 4.0f);
    CHECK(h[0].prim == 0);
    CHECK(h[1].t == 1.0f);
    CHECK(h[1].prim == 1);
    CHECK(h[2].t == inf);
    CHECK(h[2].prim == -1);

    r = run("intersect --scene " + dir / "scene.json" + " --rays " + dir / "r8.npy" + " -o " +
            dir / "h8.npy --any-hit");
    INFO(r.output);
    REQUIRE(r.code == 0);
    h = read_hits(dir / "h8.npy");
    REQUIRE(h.size() == 2);
    CHECK(h[0].prim == -1);
    CHECK(h[0].t == inf);
    CHECK(h[1].prim == 1);
    CHECK(h[1].t == 1.0f);

    // NumPy reads the records by field name, when it is installed.
    if (std::system("python3 -c 'import numpy' 2>/dev/null") == 0) {
        const std::string py = "python3 -c \"import numpy as np; a = np.load('" + dir / "h6.npy" +
                               "'); print(a.dtype.names, a['t'][0], a['prim'].tolist())\"";
        FILE* p = popen(py.c_str(), "r");
        REQUIRE(p);
        char buf[256] = {};
        std::string got(buf, std::fread(buf, 1, sizeof buf - 1, p));
        pclose(p);
        CHECK(got == "('t', 'prim', 'u', 'v') 4.0 [0, 1, -1]\n");
    } else {
        WARN("python3-numpy is not installed: the NumPy read-back is skipped");
    }
}

TEST_CASE("bounce intersect refuses bad rays and scenes and leaves no output",
          "[cli][intersect][bad-input]") {
    TempDir dir;
    write_bytes(dir / "scene.json", kTwoShapeScene);
    write_bytes(dir / "bad.json", R"({"shapes": [{"type": "sphere", "center": [0, 0, 5], "radius": -1}]})");
    const std::vector<float> r6(12, 0.5f);
    bounce::write_npy_f32(dir / "r6.npy", r6, 2, 6);
    bounce::write_npy_f32(dir / "r3.npy", r6, 4, 3);
    write_bytes(dir / "keep.npy", "previous output");
    struct Case {
        std::string name, args, must_mention;
    };
    const std::vector<Case> cases{
        {"rays of shape (n, 3)", "--scene " + dir / "scene.json" + " --rays " + dir / "r3.npy",
         "(n, 6)"},
        {"missing rays", "--scene " + dir / "scene.json" + " --rays " + dir / "nope.npy",
         "nope.npy"},
        {"negative radius", "--scene " + dir / "bad.json" + " --rays " + dir / "r6.npy",
         "shapes[0].radius"},
        {"missing scene", "--scene " + dir / "none.json" + " --rays " + dir / "r6.npy",
         "none.json"},
    };
    for (const auto& c : cases) {
        for (const std::string out : {"h.npy", "keep.npy"}) {
            auto r = run("intersect " + c.args + " -o " + dir / out);
            INFO(c.name << " -> " << out << ": " << r.output);
            CHECK(r.code == 3);
            CHECK(r.output.find(c.must_mention) != std::string::npos);
        }
    }
    std::ifstream keep(dir / "keep.npy");
    CHECK(std::string((std::istreambuf_iterator<char>(keep)), {}) == "previous output");
    CHECK(dir.entries() ==
          std::vector<std::string>{"bad.json", "keep.npy", "r3.npy", "r6.npy", "scene.json"});
}

namespace {

// The number printed right after `label` in `text`, or -1 when `label` is not there.
double number_after(const std::string& text, const std::string& label) {
    const std::size_t at = text.find(label);
    return at == std::string::npos ? -1 : std::strtod(text.c_str() + at + label.size(), nullptr);
}

}  // namespace

TEST_CASE("on a cold kernel cache reflect and render say they build kernels, apart from the work",
          "[cli][first-run]") {
    const auto rt = bounce::test::runtime();
    if (rt->kernel_cache_dir().empty()) {
        WARN("skipped: the device is not PoCL's, whose kernel cache bounce knows");
        return;
    }
    // Every build of this process is on the record, with its time and what the cache did.
    bounce::Reflector reflector(rt, "f32");
    bool recorded = false;
    for (const auto& b : rt->builds())
        if (b.family == "reflect")
            recorded = b.seconds > 0 && b.cache != bounce::KernelCache::unknown &&
                       b.options.find("-cl-std=CL1.2") != std::string::npos;
    CHECK(recorded);

    TempDir cache;  // an empty PoCL cache: a new machine
    const std::string env = "POCL_CACHE_DIR=" + cache.path.string();
    const std::string says = "building kernels (reflect.cl) ... ";
    auto cold = run("reflect --rays 1000", env);
    INFO(cold.output);
    REQUIRE(cold.code == 0);
    const double build = number_after(cold.output, says);
    CHECK(build > 0);
    CHECK(cold.output.find("PoCL caches them in " + cache.path.string() +
                           ": later runs skip this") != std::string::npos);
    const double work = number_after(cold.output, "  time ");
    CHECK(work >= 0);
    CHECK(work < build);
    auto warm = run("reflect --rays 1000", env);
    INFO(warm.output);
    CHECK(warm.code == 0);
    CHECK(warm.output.find("building kernels") == std::string::npos);

    // render.cl cold takes seconds: one tiny frame.
    TempDir out;
    const std::string frame = "render -o " + out / "f.exr" + " --width 8 --height 4";
    auto render_cold = run(frame, env);
    INFO(render_cold.output);
    REQUIRE(render_cold.code == 0);
    const double render_build =
        number_after(render_cold.output, "building kernels (intersect.cl, render.cl) ... ");
    const double frame_seconds = number_after(render_cold.output, "max depth 4: ");
    CHECK(render_build > 0);
    CHECK(frame_seconds >= 0);
    CHECK(frame_seconds < render_build);
    auto render_warm = run(frame, env);
    INFO(render_warm.output);
    CHECK(render_warm.code == 0);
    CHECK(render_warm.output.find("building kernels") == std::string::npos);
}

TEST_CASE("bounce bench intersect takes --order's three values and refuses others", "[cli][bench]") {
    TempDir dir;
    // A tiny run of one scene and kind, without Embree, for each order: the JSON records it.
    for (const std::string order : {"automatic", "as-given", "coherent"}) {
        INFO(order);
        auto r = run("bench intersect --scenes spheres-10 --rays random --width 16 --height 16 "
                     "--target-time 0.01 --no-embree --order " +
                     order + " --json " + dir / "b.json");
        INFO(r.output);
        REQUIRE(r.code == 0);
        std::ifstream in(dir / "b.json");
        std::string text((std::istreambuf_iterator<char>(in)), {});
        CHECK(text.find("\"order\": \"" + order + "\"") != std::string::npos);
    }
    auto bad = run("bench intersect --scenes spheres-10 --no-embree --order sideways");
    INFO(bad.output);
    CHECK(bad.code != 0);
    CHECK(bad.output.find("--order") != std::string::npos);
    CHECK(bad.output.find("sideways") != std::string::npos);
}
