// `bounce bench reflect` at tiny sizes: the report has every case it should, its figures agree with
// each other, the JSON and the SVG are what docs/BENCHMARKS.md says; and the Pareto frontier and
// the memory checks on hand-made inputs. `bounce bench intersect`: its camera rays, the
// classification of disagreeing hits on hand-made cases, the Embree peer against exact hits, and
// a tiny run. Speed is measured, never asserted.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "bounce/accuracy/accuracy.hpp"
#include "bounce/core/error.hpp"
#include "bounce/reflect/reflect.hpp"
#include "bounce/geometry/scene_gen.hpp"
#include "embree_peer.hpp"
#include "intersect_bench.hpp"
#include "numpy_peer.hpp"
#include "plot.hpp"
#include "reflect_bench.hpp"
#include "render_bench.hpp"
#include "support.hpp"

namespace fs = std::filesystem;
using namespace bounce;
using namespace bounce::bench;
using Catch::Matchers::WithinRel;

using bounce::test::TempDir;

namespace {

constexpr std::size_t kHuge = 4'000'000'000;  // 48 GB a buffer: fits no device here

// One run shared by the test cases of this file (Catch2 re-enters a test case per section).
const ReflectBenchReport& tiny_report() {
    static const ReflectBenchReport report = [] {
        ReflectBenchOptions opt;
        opt.sizes = {10'000, 1'000, kHuge};  // unsorted on purpose
        opt.timing.target_s = 0.01;
        opt.timing.min_repeats = 3;
        opt.numpy = false;
        opt.accuracy_rays = 4096;
        opt.grazing_rays = 256;
        opt.seed = test::seed();
        std::ostringstream log;
        return run_reflect_bench(*test::runtime(), opt, log);
    }();
    return report;
}

bool skipped(const ReflectBenchReport& rep, const std::string& what) {
    return std::any_of(rep.skips.begin(), rep.skips.end(),
                       [&](const BenchSkip& s) { return s.what == what && s.rays == 0; });
}

std::size_t count(const std::string& text, const std::string& what) {
    std::size_t n = 0;
    for (auto p = text.find(what); p != std::string::npos; p = text.find(what, p + 1)) ++n;
    return n;
}

std::string read_all(const fs::path& p) {
    std::ifstream f(p, std::ios::binary);
    std::stringstream s;
    s << f.rdbuf();
    return s.str();
}

}  // namespace

TEST_CASE("pareto_frontier keeps exactly the undominated points", "[bench][pareto]") {
    const std::vector<ParetoPoint> pts{
        {1, 10},    // 0: on the frontier
        {2, 20},    // 1: on it
        {2, 15},    // 2: dominated by 1 (same error, slower)
        {3, 20},    // 3: dominated by 1 (more error, same speed)
        {1, 10},    // 4: equal to 0: neither dominates, both stay
        {0.5, 5},   // 5: the most accurate
        {4, 30},    // 6: the fastest
        {NAN, 99},  // 7: not measured: left out
        {5, 25},    // 8: dominated by 6
        {0.5, 4},   // 9: dominated by 5 (same error, slower)
    };
    CHECK(pareto_frontier(pts) == std::vector<std::size_t>{5, 0, 4, 1, 6});
    CHECK(pareto_frontier(std::vector<ParetoPoint>{}).empty());
    CHECK(pareto_frontier(std::vector<ParetoPoint>{{3, 3}}) == std::vector<std::size_t>{0});
    // A point both more accurate and faster than every other one is the whole frontier.
    CHECK(pareto_frontier(std::vector<ParetoPoint>{{2, 1}, {0.1, 9}, {1, 5}}) ==
          std::vector<std::size_t>{1});
}

TEST_CASE("storage helpers: float32 variants move 36 bytes a ray", "[bench]") {
    const ReflectVariant& f32 = find_reflect_variant("f32");
    CHECK(bytes_per_ray(f32) == 3 * stored_vector_bytes(f32));
    CHECK(stored_vector_bytes(f32) == 12);
    CHECK(resident_buffer_bytes(f32, Layout::aos, 1000) == std::vector<std::size_t>(3, 12'000));
    CHECK(resident_buffer_bytes(f32, Layout::soa, 1000) == std::vector<std::size_t>(9, 4'000));
    const std::vector<float> xyz{1.5f, -2.0f, 0.25f, 3.0f, 4.0f, -5.0f};
    const auto stored = stored_vectors(f32, xyz);
    REQUIRE(stored.size() == xyz.size() * sizeof(float));
    CHECK(std::memcmp(stored.data(), xyz.data(), stored.size()) == 0);
}

TEST_CASE("report helpers shared by the benches: median, other load, header", "[bench]") {
    CHECK(sorted_median({}) == 0);
    CHECK(sorted_median({1.0, 2.0, 7.0}) == 2.0);
    CHECK(sorted_median({1.0, 2.0, 4.0, 7.0}) == 3.0);

    // Another process's load is only reported from two samples that were both read, in order.
    const CpuSample before = cpu_sample();
    REQUIRE(before.ok);  // /proc/stat and /proc/self/stat are there on Linux
    CpuSample after = before;
    after.wall += 1;
    after.machine_busy += 0.5;  // half a CPU-second, none of it this process's
    CHECK(other_cpu_fraction(before, after) > 0);
    after.self += 0.5;  // all of it this process's
    CHECK(other_cpu_fraction(before, after) == 0);
    CHECK(other_cpu_fraction(CpuSample{}, after) == -1);
    CHECK(other_cpu_fraction(after, before) == -1);

    RunInfo run;
    run.device = "dev";
    run.platform = "plat";
    run.driver = "1.0";
    run.build_options = "-opt";
    std::ostringstream out;
    print_run_header(out, "x", run);
    CHECK(out.str() ==
          "bounce bench x\ndevice:        dev (plat, driver 1.0)\n"
          "build options: -opt\n");
    out.str("");
    print_other_load(out, run, "ignored");  // -1: not read, nothing to say
    CHECK(out.str().empty());
    run.other_cpu_fraction = 0.5;
    print_other_load(out, run, "it slows everything");
    CHECK(out.str().find("50.0% of the CPUs' time") != std::string::npos);
    CHECK(out.str().find("on a 2-core machine it slows everything\n") != std::string::npos);
    CHECK(other_cpu_json(run) == 0.5);
    run.other_cpu_fraction = -1;
    CHECK(other_cpu_json(run).is_null());
}

TEST_CASE("measure_error agrees with the accuracy module; the mirror fallback is exact",
          "[bench][error]") {
    const std::vector<double> levels{1e-7};
    const ErrorInputs in = error_inputs(20'000, 500, levels, test::seed());
    REQUIRE(in.rays.size() == 20'500);
    std::vector<float> out(in.rays.d.size());
    cpp_reflect_batch(in.rays.d, in.rays.n, out);  // ref::reflect<float>: the f32 model's bits
    const ErrorStats e = measure_error(in, out, formula_reference());
    accuracy::Summary s;
    for (std::size_t i = 0; i < in.random; ++i) {
        const auto t = accuracy::truth(accuracy::Model::f32, in.rays.dir(i), in.rays.normal(i));
        s.add(i, t, accuracy::compare(t, {out[3 * i], out[3 * i + 1], out[3 * i + 2]}));
    }
    CHECK(e.rays == s.measured);
    CHECK(e.max_ulp == s.max_err_ulp);
    CHECK_THAT(e.mean_ulp, WithinRel(s.mean_err_ulp(), 1e-9));
    CHECK(e.max_angle_deg == s.max_angle_deg);
    REQUIRE(e.grazing.size() == 1);
    CHECK(e.grazing[0].rays == 500);

    // The exact mirror does not depend on |N|, and with an axis normal it is D with one sign
    // flipped, exactly.
    using accuracy::V3f;
    const V3f d{0.6f, -0.8f, 0.0f};
    const auto m1 = exact_mirror(d, {0, 1, 0}), m2 = exact_mirror(d, {0, 3, 0});
    CHECK(m1.x == 0.6f);
    CHECK(m1.y == 0.8f);
    CHECK(m1.z == 0.0f);
    CHECK(m1 == m2);
    CHECK(std::isnan(exact_mirror(d, {0, 0, 0}).x));
    // Reflected, the output is exact: zero error against the mirror.
    ErrorInputs one;
    one.rays.push(d, {0, 1, 0});
    one.random = 1;
    const std::vector<float> r{0.6f, 0.8f, 0.0f};
    CHECK(measure_error(one, r, ErrorReference{}).max_ulp == 0);
}

TEST_CASE("size_problem names the limit a size exceeds", "[bench]") {
    DeviceInfo info;
    info.name = "test device";
    info.max_alloc_bytes = std::uint64_t(1) << 30;
    info.global_mem_bytes = std::uint64_t(2) << 30;
    info.host_unified_memory = true;
    const ReflectVariant* f32 = &find_reflect_variant("f32");
    const std::vector<const ReflectVariant*> vs{f32};
    const std::vector<Layout> aos{Layout::aos}, soa{Layout::soa};
    const std::uint64_t lots = std::uint64_t(1) << 40;
    CHECK(size_problem(info, vs, aos, 1'000'000, lots).empty());
    // 1e8 rays: a 1.2 GB buffer in AoS, above the 1 GiB allocation limit.
    CHECK(size_problem(info, vs, aos, 100'000'000, lots).find("CL_DEVICE_MAX_MEM_ALLOC_SIZE") !=
          std::string::npos);
    // In SoA each plane is 0.4 GB, but the nine of them (3.6 GB) exceed the 2 GiB global memory.
    CHECK(size_problem(info, vs, soa, 100'000'000, lots).find("CL_DEVICE_GLOBAL_MEM_SIZE") !=
          std::string::npos);
    // Host memory: 16M rays need about 1.6 GB on the host (arrays, stored inputs, resident
    // buffers).
    CHECK(size_problem(info, vs, aos, std::size_t(1) << 24, std::uint64_t(1) << 30)
              .find("host memory") != std::string::npos);
    CHECK(size_problem(info, vs, aos, std::size_t(1) << 24, 0).empty());  // 0: not known
}

TEST_CASE("bench reflect at tiny sizes: every case, consistent figures", "[bench]") {
    const ReflectBenchReport& rep = tiny_report();
    auto rt = test::runtime();
    CHECK(rep.device == rt->info().name);
    CHECK_FALSE(rep.build_options.empty());
    CHECK(rep.date.size() == 20);  // 2026-12-13T16:00:00Z
    CHECK(rep.sizes_run == std::vector<std::size_t>{1'000, 10'000});

    SECTION("a size that fits no buffer is a skip with its reason, not an abort") {
        auto it = std::find_if(rep.skips.begin(), rep.skips.end(),
                               [](const BenchSkip& s) { return s.rays == kHuge; });
        REQUIRE(it != rep.skips.end());
        CHECK(it->what == "size");
        CHECK(it->reason.find("CL_DEVICE_MAX_MEM_ALLOC_SIZE") != std::string::npos);
        for (const auto& r : rep.results) CHECK(r.rays != kHuge);
    }

    SECTION("every variant and layout that was not skipped has a result at every size") {
        std::size_t cases = 0;
        for (const auto& v : reflect_variants()) {
            const std::string name(v.name);
            if (v.needs_fp64 && !rt->info().fp64) {
                CHECK(skipped(rep, name));
                continue;
            }
            for (Layout l : {Layout::aos, Layout::soa}) {
                const std::string layout(layout_name(l));
                if (skipped(rep, name + " " + layout)) continue;
                ++cases;
                for (std::size_t rays : rep.sizes_run) {
                    INFO(name << " " << layout << " at " << rays << " rays");
                    CHECK(rep.result(name, layout, rays) != nullptr);
                }
                CHECK(rep.error_of(name, layout) != nullptr);
            }
        }
        CHECK(cases >= 2);  // f32 in both layouts at least
        CHECK(rep.results.size() == cases * rep.sizes_run.size());
    }

    SECTION("GB/s and Mrays/s are the bytes and rays over the kernel time") {
        for (const auto& r : rep.results) {
            INFO(r.variant << " " << r.layout << " at " << r.rays << " rays");
            const ReflectVariant& v = find_reflect_variant(r.variant);
            CHECK(r.bytes_per_ray == bytes_per_ray(v));
            CHECK(r.bytes == double(bytes_per_ray(v)) * double(r.rays));
            REQUIRE(r.kernel_s > 0);
            REQUIRE(r.end_to_end_s > 0);
            CHECK_THAT(r.gb_per_s(), WithinRel(r.bytes / r.kernel_s * 1e-9, 1e-12));
            CHECK_THAT(r.kernel_mrays_per_s(),
                       WithinRel(double(r.rays) / r.kernel_s * 1e-6, 1e-12));
            CHECK(r.repeats >= 3);
            CHECK(r.e2e_repeats >= 3);
        }
    }

    SECTION("the peers ran at every size; the roofline is the triad at the largest") {
        for (std::size_t rays : rep.sizes_run)
            for (const char* name : {"stream-triad", "cpp-openmp-aos", "cpp-openmp-soa"}) {
                INFO(name << " at " << rays);
                const PeerResult* p = rep.peer(name, rays);
                REQUIRE(p != nullptr);
                CHECK(p->seconds > 0);
            }
        // The plain triad, and the streaming-store triad where built, at every size; the
        // roofline's kind measured again after the largest size's kernels; the roofline is the
        // fastest of the triads at that size.
        const bool nt = have_streaming_triad();
        const std::string kind = nt ? "stream-triad-nt" : "stream-triad";
        for (std::size_t rays : rep.sizes_run) CHECK((rep.peer(kind, rays) != nullptr));
        const PeerResult* plain = rep.peer("stream-triad", 10'000);
        const PeerResult* before = rep.peer(kind, 10'000);
        const PeerResult* after = rep.peer(kind + "-after", 10'000);
        REQUIRE(plain != nullptr);
        REQUIRE(before != nullptr);
        REQUIRE(after != nullptr);
        CHECK(rep.peer(kind + "-after", 1'000) == nullptr);
        CHECK(rep.roofline_rays == 10'000);
        CHECK(rep.roofline_bytes_per_s ==
              std::max({plain->bytes / plain->seconds, before->bytes / before->seconds,
                        after->bytes / after->seconds}));
        CHECK(rep.roofline_drift >= 0);
        CHECK(rep.roofline_drift < 1);
        CHECK(rep.other_cpu_fraction >= 0);  // /proc/stat is there on Linux
        CHECK(skipped(rep, "numpy"));        // not asked for
    }

    SECTION("errors: once per variant and layout, f32's within its bound, the C++ loop is f32's") {
        for (const auto& e : rep.errors) {
            INFO(e.variant << " " << e.layout << " against " << e.error.reference);
            CHECK(e.error.measured);
            CHECK(e.error.rays + e.error.non_finite == 4096);
            CHECK(e.error.mean_ulp <= e.error.max_ulp);
            CHECK(e.error.mean_angle_deg <= e.error.max_angle_deg);
            REQUIRE(e.error.grazing.size() == 2);
            CHECK(e.error.grazing[0].cos_theta == 1e-7);
            CHECK(e.error.grazing[1].cos_theta == 1e-8);
            for (const auto& g : e.error.grazing) CHECK(g.wrong_side <= g.rays);
            CHECK(e.error.reference ==
                  (accuracy::model_for(e.variant) ? "model " + e.variant : "exact mirror"));
        }
        const ErrorStats* f32 = rep.error_of("f32", "aos");
        REQUIRE(f32 != nullptr);
        CHECK(f32->max_ulp <= accuracy::kF32ComponentUlp);
        CHECK(f32->max_angle_deg <= accuracy::kF32AngleDeg);
        CHECK(f32->non_finite == 0);
        REQUIRE(rep.cpp_error.measured);
        // bounce::ref::reflect<float> in the C++ loop and the f32 kernel agree bit for bit.
        CHECK(rep.cpp_error.max_ulp == f32->max_ulp);
        CHECK(rep.cpp_error.mean_angle_deg == f32->mean_angle_deg);
    }

    SECTION("small batches: latency at 1e3 and 1e4 rays, crossovers within the sweep") {
        REQUIRE(rep.small_batches.size() == rep.results.size() / rep.sizes_run.size());
        for (const auto& s : rep.small_batches) {
            INFO(s.variant << " " << s.layout);
            REQUIRE(s.latency.size() == 2);
            CHECK(s.latency[0].rays == 1'000);
            CHECK(s.latency[1].rays == 10'000);
            const ReflectBenchResult* r = rep.result(s.variant, s.layout, 1'000);
            REQUIRE(r != nullptr);
            CHECK(s.latency[0].e2e_us == r->end_to_end_s * 1e6);
            CHECK(s.latency[0].kernel_us == r->kernel_s * 1e6);
            for (const auto& at : {s.kernel_overtakes_at, s.e2e_overtakes_at})
                if (at) CHECK((*at == 1'000 || *at == 10'000));
            if (s.kernel_behind_again_at) CHECK(*s.kernel_behind_again_at > *s.kernel_overtakes_at);
            if (s.e2e_behind_again_at) CHECK(*s.e2e_behind_again_at > *s.e2e_overtakes_at);
        }
    }

    SECTION("the table names the device, the build options and the date") {
        std::ostringstream out;
        print_reflect_bench(out, rep);
        const std::string t = out.str();
        CHECK(t.find(rep.device) != std::string::npos);
        CHECK(t.find(rep.build_options) != std::string::npos);
        CHECK(t.find(rep.date) != std::string::npos);
        CHECK(t.find("cpp-openmp-aos") != std::string::npos);
        CHECK(t.find("small batches") != std::string::npos);
    }
}

TEST_CASE("bench reflect --json: the documented keys, written atomically", "[bench][json]") {
    const ReflectBenchReport& rep = tiny_report();
    TempDir dir;
    const fs::path path = dir.path / "bench.json";
    write_reflect_bench_json(path, rep);
    // Nothing else is left in the directory: the temporary file was renamed into place.
    CHECK(std::distance(fs::directory_iterator(dir.path), fs::directory_iterator()) == 1);
    const auto j = nlohmann::json::parse(read_all(path));
    for (const char* key :
         {"device", "build_options", "date", "roofline_gb_per_s", "results", "peers", "errors",
          "small_batches", "skipped", "sizes_run", "roofline_drift", "other_cpu_fraction"})
        CHECK(j.contains(key));
    CHECK(j["device"] == rep.device);
    CHECK(j["date"] == rep.date);
    REQUIRE(j["results"].size() == rep.results.size());
    for (const auto& r : j["results"]) {
        for (const char* key :
             {"variant", "layout", "rays", "kernel_mrays_per_s", "gb_per_s", "max_ulp", "mean_ulp",
              "max_angle_deg", "mean_angle_deg", "wrong_side", "end_to_end_us", "bytes_per_ray"})
            CHECK(r.contains(key));
        // The figures agree with each other in the file too.
        const double bytes = r["bytes_per_ray"].get<double>() * r["rays"].get<double>();
        CHECK_THAT(r["gb_per_s"].get<double>(),
                   WithinRel(bytes / r["kernel_s"].get<double>() * 1e-9, 1e-9));
    }
    REQUIRE(j["peers"].size() == rep.peers.size());
    for (const auto& p : j["peers"])
        for (const char* key : {"name", "rays", "mrays_per_s", "gb_per_s"}) CHECK(p.contains(key));
    for (const auto& s : j["small_batches"]) {
        CHECK(s.contains("latency"));
        CHECK(s.contains("kernel_overtakes_cpp_at"));
        CHECK(s.contains("end_to_end_overtakes_cpp_at"));
    }
}

TEST_CASE("bench reflect --plot: an SVG with a point per variant and layout and the frontier",
          "[bench][plot]") {
    const ReflectBenchReport& rep = tiny_report();
    TempDir dir;
    const fs::path path = dir.path / "plot.svg";
    write_speed_error_svg(path, rep);
    const std::string svg = read_all(path);
    CHECK(svg.rfind("<svg", 0) == 0);
    CHECK(svg.ends_with("</svg>\n"));
    std::size_t points = 0;
    for (const auto& r : rep.results) points += r.rays == rep.plot_rays();
    CHECK(rep.plot_rays() == 10'000);
    CHECK(count(svg, "<circle class=\"variant\"") == points);
    CHECK(count(svg, "id=\"pareto-frontier\"") == 1);
    CHECK(count(svg, "class=\"peer\"") == 2);  // the C++ loop in both layouts, at its error
    CHECK(svg.find(rep.date) != std::string::npos);
    // Well-formed enough: the containers and texts are balanced, and no raw '&' escaped the text.
    CHECK(count(svg, "<g") == count(svg, "</g>"));
    CHECK(count(svg, "<text") == count(svg, "</text>"));
    CHECK(count(svg, "<title>") == count(svg, "</title>"));
    CHECK(count(svg, "&") ==
          count(svg, "&amp;") + count(svg, "&lt;") + count(svg, "&gt;") + count(svg, "&quot;"));
}

TEST_CASE("the NumPy peer runs where a Python has numpy, else is a skip with the reason",
          "[bench][numpy]") {
    // An interpreter that does not exist is tried first and reported; the others follow.
    ::setenv("BOUNCE_PYTHON", "/nonexistent/python3", 1);
    const auto in = error_inputs(64, 0, {}, test::seed());
    TimingOptions t{0.01, 3, 50};
    std::ostringstream log;
    const NumpyPeer np =
        run_numpy_peer(std::vector<std::size_t>{1000}, t, in.rays.d, in.rays.n, log);
    ::unsetenv("BOUNCE_PYTHON");
    REQUIRE_FALSE(np.tried.empty());
    CHECK(np.tried.front().find("/nonexistent/python3") == 0);
    if (!np.skip_reason.empty()) {
        WARN("no Python with numpy here: " << np.skip_reason);
        CHECK(np.skip_reason.find("numpy") != std::string::npos);
        return;
    }
    REQUIRE(np.results.size() == 1);
    CHECK(np.results[0].name == "numpy");
    CHECK(np.results[0].rays == 1000);
    CHECK(np.results[0].seconds > 0);
    CHECK((np.results[0].note == "expression" || np.results[0].note == "out="));
    REQUIRE(np.accuracy_out.size() == in.rays.d.size());
    const ErrorStats e = measure_error(in, np.accuracy_out, formula_reference());
    CHECK(e.rays == 64);
    CHECK(std::isfinite(e.max_ulp));
}

// ---------------------------------------------------------------------------------------------------
// bench intersect

namespace {

// A unit quad in z = 0 split along its diagonal (prims 1 and 2: triangle (0,0)-(1,0)-(1,1) holds
// y < x), between two spheres: A at (5, 0, 0), r = 1 (prim 0) and B at (-5, 0, 0), r = 2 (prim 3).
Scene quad_and_spheres() {
    Scene s;
    s.add_sphere({5, 0, 0}, 1);
    TriangleMesh m;
    m.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    m.indices = {0, 1, 2, 0, 2, 3};
    s.add_mesh(std::move(m));
    s.add_sphere({-5, 0, 0}, 2);
    return s;
}

constexpr float kInf = std::numeric_limits<float>::infinity();

Ray ray(float ox, float oy, float oz, float dx, float dy, float dz) {
    return {{ox, oy, oz}, 0.0f, {dx, dy, dz}, kInf};
}

const Hit kMiss{kInf, -1, 0, 0};

}  // namespace

TEST_CASE("bench intersect: camera rays come in 4x4 tiles, one per pixel, through the pixel",
          "[bench][intersect]") {
    const gen::Camera cam{{0, 1, 5}, {0, 0, 0}, {0, 1, 0}, 40};
    for (auto [w, h] : {std::pair{16, 8}, std::pair{10, 7}, std::pair{1, 1}, std::pair{5, 3}}) {
        INFO(w << "x" << h);
        const auto rays = camera_rays(cam, w, h);
        REQUIRE(rays.size() == std::size_t(w) * std::size_t(h));
        // camera_ray_pixel is a bijection onto the image, and 16 consecutive rays of a full tile
        // are its 4x4 pixels.
        std::vector<int> seen(rays.size(), 0);
        for (std::size_t i = 0; i < rays.size(); ++i) {
            const Pixel p = camera_ray_pixel(i, w, h);
            REQUIRE(p.x >= 0);
            REQUIRE(p.x < w);
            REQUIRE(p.y >= 0);
            REQUIRE(p.y < h);
            ++seen[std::size_t(p.y) * std::size_t(w) + std::size_t(p.x)];
        }
        CHECK(std::all_of(seen.begin(), seen.end(), [](int n) { return n == 1; }));
        if (w >= 4 && h >= 4)
            for (std::size_t i = 0; i < 16; ++i) {
                const Pixel p = camera_ray_pixel(i, w, h);
                CHECK(p.x == int(i % 4));
                CHECK(p.y == int(i / 4));
            }
        // Every ray leaves the eye with a unit direction; a ray further right in the image points
        // further along the camera's right (+x here), a ray further down further down.
        for (std::size_t i = 0; i < rays.size(); ++i) {
            const Ray& r = rays[i];
            CHECK(r.org[0] == cam.eye[0]);
            CHECK(r.org[2] == cam.eye[2]);
            CHECK(r.tmin == 0);
            CHECK(r.tmax == kInf);
            const double len = std::sqrt(double(r.dir[0]) * r.dir[0] + double(r.dir[1]) * r.dir[1] +
                                         double(r.dir[2]) * r.dir[2]);
            CHECK(std::fabs(len - 1) <= 4 * 0x1p-24);  // three roundings of a unit vector
        }
        for (std::size_t i = 0; i + 1 < rays.size(); ++i) {
            const Pixel p = camera_ray_pixel(i, w, h), q = camera_ray_pixel(i + 1, w, h);
            if (q.y == p.y && q.x == p.x + 1) CHECK(rays[i + 1].dir[0] > rays[i].dir[0]);
            if (q.x == p.x && q.y == p.y + 1) CHECK(rays[i + 1].dir[1] < rays[i].dir[1]);
        }
    }
    // The centre pixel of an odd image looks straight at look_at.
    const auto rays = camera_rays(cam, 9, 5);
    for (std::size_t i = 0; i < rays.size(); ++i) {
        const Pixel p = camera_ray_pixel(i, 9, 5);
        if (p.x != 4 || p.y != 2) continue;
        const double n = std::sqrt(26.0);  // |look_at - eye| = |(0, -1, -5)|
        CHECK_THAT(rays[i].dir[0], Catch::Matchers::WithinAbs(0, 1e-7));
        CHECK_THAT(rays[i].dir[1], WithinRel(-1 / n, 1e-6));
        CHECK_THAT(rays[i].dir[2], WithinRel(-5 / n, 1e-6));
    }
}

TEST_CASE("bench intersect: compact_secondary keeps the rays of hits, in order, with their prims",
          "[bench][intersect]") {
    const std::vector<Ray> spawned{ray(0, 0, 0, 1, 0, 0),
                                   {{0, 0, 0}, 0, {0, 0, 0}, -1},
                                   ray(1, 2, 3, 0, 1, 0),
                                   ray(4, 5, 6, 0, 0, 1)};
    const std::vector<Hit> hits{{1, 7, 0, 0}, kMiss, {2, 3, 0, 0}, {3, 0, 0, 0}};
    const Secondary s = compact_secondary(spawned, hits);
    REQUIRE(s.rays.size() == 3);
    CHECK(s.from_prim == std::vector<std::int32_t>{7, 3, 0});
    CHECK(s.primary == std::vector<std::uint32_t>{0, 2, 3});
    CHECK(s.rays[1].org[1] == 2);
    CHECK_THROWS_AS(compact_secondary(spawned, std::span(hits).first(3)), std::invalid_argument);
}

TEST_CASE("bench intersect: disagreeing hits are classified from the geometry",
          "[bench][intersect]") {
    const Scene s = quad_and_spheres();
    const Ray down_diag = ray(0.5f, 0.5f, 1, 0, 0, -1);   // exactly on the quad's shared edge
    const Ray down_in = ray(0.7f, 0.2f, 1, 0, 0, -1);     // 0.2 from the nearest edge of prim 1
    const Ray down_edge = ray(0.5f, 1e-9f, 1, 0, 0, -1);  // 1e-9 from prim 1's edge y = 0
    const Ray tangent = ray(5, 1, -10, 0, 0, 1);          // touches sphere A's silhouette
    const Ray centre = ray(5, 0.5f, -10, 0, 0, 1);        // well inside A's disc

    CHECK(classify_hit(s, down_in, kMiss, kMiss, -1) == HitClass::agree);
    CHECK(classify_hit(s, down_in, {1, 1, 0, 0}, {1, 1, 0.5f, 0}, -1) == HitClass::agree);
    // A shared edge: both prims at t = 1.
    CHECK(classify_hit(s, down_diag, {1, 1, 0, 0}, {1, 2, 0, 0}, -1) == HitClass::tie);
    // Hit against miss on the silhouette or an edge, either way round.
    CHECK(classify_hit(s, tangent, {10, 0, 0, 0}, kMiss, -1) == HitClass::silhouette);
    CHECK(classify_hit(s, tangent, kMiss, {10, 0, 0, 0}, -1) == HitClass::silhouette);
    CHECK(classify_hit(s, down_edge, {1, 1, 0, 0}, kMiss, -1) == HitClass::silhouette);
    CHECK(grazes(s, 1, down_edge));
    // A ray skimming the quad's plane (1e-7 rad) meets prim 1 at (0.6, 0.2), 0.2 from any edge in
    // the plane, but seen along the ray the triangle is a sliver 1e-7 thick: grazed.
    const Ray skim = ray(-1.4f, 0.2f, 2e-7f, 1, 0, -1e-7f);
    CHECK(grazes(s, 1, skim));
    CHECK(classify_hit(s, skim, kMiss, {2, 1, 0, 0}, -1) == HitClass::silhouette);
    // ... and far from it: unexplained.
    CHECK_FALSE(grazes(s, 0, centre));
    CHECK_FALSE(grazes(s, 1, down_in));
    CHECK(classify_hit(s, centre, {9.13f, 0, 0, 0}, kMiss, -1) == HitClass::other);
    CHECK(classify_hit(s, down_in, kMiss, {1, 1, 0, 0}, -1) == HitClass::other);
    // The nearer of two different prims decides: prim 1 is not grazed, so missing it is other.
    CHECK(classify_hit(s, down_in, {1, 1, 0, 0}, {50, 3, 0, 0}, -1) == HitClass::other);
    // A secondary ray re-hitting the prim it left.
    CHECK(classify_hit(s, down_in, {1e-6f, 1, 0, 0}, kMiss, 1) == HitClass::self_hit);
    CHECK(classify_hit(s, down_in, {1e-6f, 1, 0, 0}, kMiss, 2) == HitClass::other);
    // The same prim at another t (a sphere's far side, say).
    CHECK(classify_hit(s, centre, {9.13f, 0, 0, 0}, {10.87f, 0, 0, 0}, -1) == HitClass::t_differs);
    // t within kAgreeRelT of max(t, |org| / |dir|) is the same t.
    CHECK(classify_hit(s, down_in, {1, 1, 0, 0}, {1 + 0.5e-4f, 1, 0, 0}, -1) == HitClass::agree);
    CHECK(classify_hit(s, down_in, {1, 1, 0, 0}, {1 + 2e-4f, 1, 0, 0}, -1) == HitClass::t_differs);

    SECTION("compare_hits counts each class, who hit, who re-hit, and keeps the unexplained") {
        const std::vector<Ray> rays{down_in, down_diag, tangent, centre, down_in, down_in};
        const std::vector<Hit> a{{1, 1, 0, 0}, {1, 1, 0, 0}, {10, 0, 0, 0},
                                 kMiss,        kMiss,        {1e-6f, 1, 0, 0}};
        const std::vector<Hit> b{{1, 1, 0, 0}, {1, 2, 0, 0}, kMiss, {9.13f, 0, 0, 0}, kMiss, kMiss};
        const std::vector<std::int32_t> from{-1, -1, -1, -1, -1, 1};
        const Agreement g = compare_hits(s, rays, a, b, from);
        CHECK(g.rays == 6);
        CHECK(g.of(HitClass::agree) == 2);
        CHECK(g.of(HitClass::tie) == 1);
        CHECK(g.of(HitClass::silhouette) == 1);
        CHECK(g.of(HitClass::other) == 1);
        CHECK(g.of(HitClass::self_hit) == 1);
        CHECK(g.disagreements() == 3);
        CHECK(g.bounce_hit_peer_missed == 2);  // the tangent ray and the self-hit
        CHECK(g.peer_hit_bounce_missed == 1);
        CHECK(g.self_hit_bounce == 1);
        CHECK(g.self_hit_peer == 0);
        REQUIRE(g.examples.size() == 1);
        CHECK(g.examples[0].ray == 3);
        CHECK(g.examples[0].peer.prim == 0);
    }
}

TEST_CASE("bench intersect: options are checked, naming the option", "[bench][intersect]") {
    IntersectBenchOptions o;
    CHECK_NOTHROW(check_options(o));
    auto message = [](const IntersectBenchOptions& x) {
        try {
            check_options(x);
        } catch (const bounce::Error& e) {
            CHECK(e.code() == Exit::bad_input);
            return std::string(e.what());
        }
        return std::string();
    };
    o.scenes = {"spheres-10", "nope"};
    const std::string m = message(o);
    CHECK(m.find("--scenes") != std::string::npos);
    CHECK(m.find("'nope'") != std::string::npos);
    CHECK(m.find("mesh-2m") != std::string::npos);  // the valid names are listed
    o.scenes = gen::bench_scene_names();
    CHECK_NOTHROW(check_options(o));
    o.width = 0;
    CHECK(message(o).find("--width") != std::string::npos);
    o.width = 16384, o.height = 16384;
    CHECK(message(o).find("2^26") != std::string::npos);
    o.height = 4, o.timing.target_s = 0;
    CHECK(message(o).find("--target-time") != std::string::npos);
}

TEST_CASE("bench intersect: the Embree peer's hits are the exact hits, in bounce's prim ids",
          "[bench][intersect][embree]") {
    if (!kHaveEmbree) {
        WARN("bounce was built without Embree 3: no peer to test");
        return;
    }
    const Scene s = quad_and_spheres();
    // 37 rays: two full packets and a partial one. Each with its exact hit in double.
    std::vector<Ray> rays;
    std::vector<Hit> exact;
    // A ray along +z from z = -10 meets a sphere of radius r about (cx, 0, 0) at
    // t = 10 - sqrt(r^2 - (x - cx)^2 - y^2), from the ray's float origin in double.
    auto along_z = [&](float x, float y, double cx, double r, std::int32_t prim) {
        rays.push_back(ray(x, y, -10, 0, 0, 1));
        const double ex = double(x) - cx, ey = double(y);
        exact.push_back({float(10 - std::sqrt(r * r - ex * ex - ey * ey)), prim, 0, 0});
    };
    for (int k = 0; k < 10; ++k) {
        const float dx = -0.4f + 0.08f * float(k), dy = 0.3f - 0.05f * float(k);
        along_z(5 + dx, dy, 5, 1, 0);
        along_z(-5 + 2 * dx, 2 * dy, -5, 2, 3);
        const float x = 0.05f + 0.09f * float(k), y = k % 2 ? x + 0.04f : x - 0.04f;
        rays.push_back(ray(x, y, 1, 0, 0, -1));
        exact.push_back({1, y < x ? 1 : 2, 0, 0});
    }
    for (int k = 0; k < 7; ++k)
        rays.push_back(ray(20, 20 + float(k), 0, 0, 0, 1)), exact.push_back(kMiss);
    REQUIRE(rays.size() == 37);

    const EmbreePeer peer(s);
    CHECK(peer.build_seconds() > 0);
    CHECK(EmbreePeer::version().find("Embree 3.") == 0);
    std::vector<Hit> h16(rays.size()), h1(rays.size());
    peer.intersect16(rays, h16, Coherence::coherent);
    peer.intersect1(rays, h1, Coherence::incoherent);
    for (std::size_t i = 0; i < rays.size(); ++i) {
        INFO("ray " << i << " org (" << rays[i].org[0] << ", " << rays[i].org[1] << ", "
                    << rays[i].org[2] << "): expected prim " << exact[i].prim << " t " << exact[i].t
                    << ", packets " << h16[i].prim << " t " << h16[i].t << ", single " << h1[i].prim
                    << " t " << h1[i].t);
        for (const Hit& h : {h16[i], h1[i]}) {
            CHECK(h.prim == exact[i].prim);
            if (exact[i].prim < 0) {
                CHECK(h.t == kInf);
            } else {
                // The bench's own tolerance of "the same t" (intersect_bench.hpp).
                const double scale = std::max(
                    {double(exact[i].t), double(std::fabs(rays[i].org[0])),
                     double(std::fabs(rays[i].org[1])), double(std::fabs(rays[i].org[2]))});
                CHECK(std::fabs(double(h.t) - exact[i].t) <= kAgreeRelT * scale);
            }
        }
    }
}

TEST_CASE("bench intersect on tiny images: every figure, the table, the JSON keys",
          "[bench][intersect]") {
    IntersectBenchOptions opt;
    opt.width = 32;
    opt.height = 18;
    opt.timing = {0.01, 3, 20};
    std::vector<gen::BenchScene> scenes(1);
    scenes[0].name = "quad-and-spheres";
    scenes[0].scene = quad_and_spheres();
    scenes[0].camera = {{0, 0.5f, 12}, {0, 0.5f, 0}, {0, 1, 0}, 60};
    std::ostringstream log;
    const IntersectBenchReport rep = run_intersect_bench(*test::runtime(), opt, scenes, log);
    INFO(log.str());
    REQUIRE(rep.scenes.size() == 1);
    const SceneResult& s = rep.scenes[0];
    CHECK(s.primitives == 4);
    CHECK(s.spheres == 2);
    CHECK(s.triangles == 2);
    REQUIRE(s.kinds.size() == 5);
    const KindResult& p = s.kinds[0];
    const KindResult& r = s.kinds[1];
    CHECK(p.kind == "camera");
    CHECK(r.kind == "mirror");
    CHECK(s.kinds[2].kind == "diffuse");
    CHECK(s.kinds[3].kind == "random");
    CHECK(s.kinds[4].kind == "shadow");
    CHECK(p.rays == 32 * 18);
    CHECK(p.compacted == 0);
    // Every camera hit spawns one mirror ray and one diffuse ray; the misses are left out.
    CHECK(r.rays == p.bounce_hits);
    CHECK(r.rays + r.compacted == p.rays);
    CHECK(s.kinds[2].rays == r.rays);
    CHECK(s.kinds[3].rays == p.rays);
    CHECK(s.kinds[4].rays <= r.rays);
    CHECK(s.kinds[4].rays + s.kinds[4].compacted == p.rays);
    CHECK(s.kinds[4].occlusion);
    CHECK(s.kinds[2].seeded);
    CHECK(s.kinds[2].seed == opt.ray_seed);
    CHECK(p.bounce_hits > 0);
    CHECK(p.bounce_hits < p.rays);  // the camera sees sky too
    CHECK(s.bvh_bytes > 0);
    CHECK(s.bvh_bytes_per_prim == double(s.bvh_bytes) / 4);
    CHECK(s.sah_cost > 0);
    for (const auto& k : s.kinds) {
        INFO(k.kind);
        CHECK(k.bounce_e2e_s > 0);
        if (kHaveEmbree)
            CHECK(k.ratio_e2e_fastest() == std::min(k.embree16_s, k.embree1_s) / k.bounce_e2e_s);
    }
    for (const KindResult* k : {&p, &r, &s.kinds[2], &s.kinds[3], &s.kinds[4]}) {
        INFO(k->kind);
        CHECK(k->bounce_e2e_s > 0);
        CHECK(k->bounce_repeats >= 3);
        CHECK_THAT(k->bounce_e2e_mrays(),
                   WithinRel(double(k->rays) / k->bounce_e2e_s * 1e-6, 1e-12));
        if (!kHaveEmbree) continue;
        REQUIRE(k->compared);
        CHECK(k->embree16_s > 0);
        CHECK(k->embree1_s > 0);
        CHECK(k->ratio_e2e() == k->embree16_s / k->bounce_e2e_s);
        const Agreement& g = k->agreement;
        CHECK(g.rays == k->rays);
        std::size_t sum = 0;
        for (std::size_t c : g.count) sum += c;
        CHECK(sum == g.rays);
        // Four well-separated shapes seen from 12 units: nothing the classes do not explain, and
        // no ray of bounce's from a camera hit re-hits its own surface. (Embree's may: rays leaving
        // the quad start exactly on its plane, where the error bound and so the offset are 0, and
        // Embree's interval includes t = tmin = 0.)
        CHECK(g.of(HitClass::other) == 0);
        CHECK(g.self_hit_bounce == 0);
        CHECK(k->embree1_differs == 0);
    }
    if (kHaveEmbree) {
        CHECK(s.embree_build_s > 0);
        CHECK(rep.embree.find("Embree 3.") == 0);
    } else {
        CHECK(std::any_of(rep.skips.begin(), rep.skips.end(),
                          [](const IntersectSkip& x) { return x.what == "embree"; }));
    }

    SECTION("the table names the device, the build options, the date and the scene") {
        std::ostringstream out;
        print_intersect_bench(out, rep);
        const std::string t = out.str();
        for (const std::string& what : {rep.device, rep.build_options, rep.date, s.name})
            CHECK(t.find(what) != std::string::npos);
        CHECK(t.find("BVH builds") != std::string::npos);
        CHECK(t.find("Mrays/s") != std::string::npos);
        if (kHaveEmbree) CHECK(t.find("Agreement with Embree") != std::string::npos);
    }

    SECTION("--json: the documented keys, written atomically") {
        TempDir dir;
        const fs::path path = dir.path / "intersect.json";
        write_intersect_bench_json(path, rep);
        CHECK(dir.entries() == std::vector<std::string>{"intersect.json"});
        const auto j = nlohmann::json::parse(read_all(path));
        for (const char* key : {"bench", "device", "build_options", "peer_build", "embree", "date",
                                "options", "tolerances", "scenes", "skipped"})
            CHECK(j.contains(key));
        CHECK(j["bench"] == "intersect");
        CHECK(j["date"] == rep.date);
        for (const char* key : {"embree_isa", "embree_config"}) CHECK(j.contains(key));
        for (const char* key : {"rays", "ray_seed", "obj", "mesh_dir"})
            CHECK(j["options"].contains(key));
        CHECK(j["options"]["rays"] ==
              nlohmann::json{"camera", "mirror", "diffuse", "random", "shadow"});
        if (kHaveEmbree) CHECK(j["embree_isa"] == rep.embree_isa);
        REQUIRE(j["scenes"].size() == 1);
        const auto& js = j["scenes"][0];
        for (const char* key :
             {"name", "source", "primitives", "triangles", "bounce_build_s", "embree_build_s",
              "bvh_nodes", "bvh_bytes", "bvh_bytes_per_primitive", "sah_cost", "box", "light",
              "program_options", "kinds"})
            CHECK(js.contains(key));
        CHECK(js["bvh_bytes"] == s.bvh_bytes);
        REQUIRE(js["kinds"].size() == 5);
        CHECK(js["kinds"][2]["seed"] == opt.ray_seed);
        CHECK(js["kinds"][0]["seed"].is_null());
        CHECK(js["kinds"][4]["query"] == "occluded");
        CHECK(js["kinds"][1]["query"] == "closest");
        for (const auto& k : js["kinds"]) {
            for (const char* key :
                 {"kind", "query", "seed", "rays", "bounce_kernel_mrays_per_s",
                  "bounce_end_to_end_mrays_per_s", "peers", "vs_embree16_kernel",
                  "vs_embree16_end_to_end", "vs_embree_fastest_end_to_end", "agreement"})
                CHECK(k.contains(key));
            if (!kHaveEmbree) continue;
            REQUIRE(k["peers"].size() == 2);
            CHECK(k["peers"][0]["name"] == "embree-16");
            CHECK(k["peers"][1]["name"] == "embree-1");
            for (const char* cls : {"agree", "tie", "silhouette", "self-hit", "t-differs", "other"})
                CHECK(k["agreement"]["classes"].contains(cls));
            CHECK(k["agreement"]["compares"] ==
                  (k["kind"] == "shadow" ? "occlusion" : "closest_hits"));
        }
    }
}

TEST_CASE("bench intersect runs a named bench scene", "[bench][intersect]") {
    IntersectBenchOptions opt;
    opt.scenes = {"spheres-10"};
    opt.width = 16;
    opt.height = 9;
    opt.timing = {0.01, 3, 10};
    opt.single_rays = false;
    std::ostringstream log;
    const IntersectBenchReport rep = run_intersect_bench(*test::runtime(), opt, log);
    INFO(log.str());
    REQUIRE(rep.scenes.size() == 1);
    CHECK(rep.scenes[0].name == "spheres-10");
    CHECK(rep.scenes[0].spheres == 10);
    REQUIRE(rep.scenes[0].kinds.size() == 5);
    CHECK(rep.scenes[0].kinds[0].rays == 16 * 9);
    CHECK(rep.scenes[0].kinds[0].embree1_s == 0);  // not asked for
}

namespace {

double dot3(const float* a, const float* b) {
    return double(a[0]) * b[0] + double(a[1]) * b[1] + double(a[2]) * b[2];
}

// A ground quad y = 0 over [-4, 4]^2 (prims 0 and 1, facing +y) and a sphere of radius 1 above its
// centre (prim 2): the shadow rays' light, straight above, is hidden from the ground under it.
Scene ground_and_sphere() {
    Scene s;
    TriangleMesh m;
    m.positions = {-4, 0, -4, -4, 0, 4, 4, 0, 4, 4, 0, -4};
    m.indices = {0, 1, 2, 0, 2, 3};
    s.add_mesh(std::move(m));
    s.add_sphere({0, 1.5f, 0}, 1);
    return s;
}

void write_file(const fs::path& p, const std::string& text) {
    std::ofstream f(p, std::ios::binary);
    f << text;
}

// A tetrahedron: 4 vertices, 4 triangles.
const char* const kTetraObj =
    "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

}  // namespace

TEST_CASE("bench intersect: the ray generators' distributions, seeded", "[bench][intersect]") {
    const std::uint64_t seed = test::seed();
    INFO(test::seed_text());
    SECTION(
        "diffuse: unit directions, cosine-weighted about each normal, from the mirror origins") {
        // Normals in every octant and along the axes; mirror rays with arbitrary origins.
        constexpr std::size_t n = 40'000;
        std::vector<SurfacePoint> at(8);
        const float normals[8][3] = {{0, 0, 1},
                                     {0, -1, 0},
                                     {1, 0, 0},
                                     {0.6f, 0.8f, 0},
                                     {-0.48f, 0.6f, 0.64f},
                                     {0, 0, -1},
                                     {0.36f, -0.48f, -0.8f},
                                     {-1, 0, 0}};
        for (std::size_t k = 0; k < 8; ++k) {
            at[k].prim = std::int32_t(k);
            for (int a = 0; a < 3; ++a) at[k].n[a] = normals[k][a];
        }
        aligned_vector<Ray> mirror(n);
        std::vector<std::uint32_t> primary(n);
        for (std::size_t i = 0; i < n; ++i) {
            mirror[i] = ray(float(i), -2, 0.5f, 0, 0, 1);
            mirror[i].tmin = 0.25f;
            primary[i] = std::uint32_t(i % 8);
        }
        const auto rays = diffuse_rays(mirror, primary, at, seed);
        REQUIRE(rays.size() == n);
        double sum_cos[8] = {}, sum_cos2 = 0;
        for (std::size_t i = 0; i < n; ++i) {
            const Ray& r = rays[i];
            CHECK(std::fabs(std::sqrt(dot3(r.dir, r.dir)) - 1) <= 4 * 0x1p-24);
            const double c = dot3(r.dir, at[primary[i]].n);
            CHECK(c >= -1e-6);  // the hemisphere the normal faces
            sum_cos[i % 8] += c;
            sum_cos2 += c * c;
            CHECK(r.org[0] == mirror[i].org[0]);
            CHECK(r.org[1] == -2);
            CHECK(r.tmin == 0.25f);
            CHECK(r.tmax == kInf);
        }
        // E[cos] = 2/3 (standard deviation of cos: sqrt(1/18) = 0.236; 5000 rays a normal: 0.0033
        // a mean), E[cos^2] = 1/2.
        for (double s : sum_cos)
            CHECK_THAT(s / (n / 8.0), Catch::Matchers::WithinAbs(2.0 / 3, 0.015));
        CHECK_THAT(sum_cos2 / n, Catch::Matchers::WithinAbs(0.5, 0.01));
        // The same seed gives the same rays; another seed others.
        const auto again = diffuse_rays(mirror, primary, at, seed);
        CHECK(std::memcmp(again.data(), rays.data(), n * sizeof(Ray)) == 0);
        const auto other = diffuse_rays(mirror, primary, at, seed + 1);
        CHECK(std::memcmp(other.data(), rays.data(), n * sizeof(Ray)) != 0);
    }
    SECTION(
        "random: origins in the box grown by 10%, filling it; directions uniform on the sphere") {
        const Box box{{-1, 2, 10}, {3, 2.5, 11}};
        const Box g = grown(box, 0.1);
        CHECK(g.lo[0] == -1.2);
        CHECK(g.hi[1] == 2.525);
        CHECK_THAT(g.hi[2] - g.lo[2], WithinRel(1.1, 1e-12));
        constexpr std::size_t n = 100'000;
        const auto rays = random_rays(g, n, seed);
        REQUIRE(rays.size() == n);
        double mean[3] = {}, sq[3] = {}, lo[3] = {1e9, 1e9, 1e9}, hi[3] = {-1e9, -1e9, -1e9};
        std::size_t outside_box = 0;
        for (const Ray& r : rays) {
            CHECK(std::fabs(std::sqrt(dot3(r.dir, r.dir)) - 1) <= 4 * 0x1p-24);
            CHECK(r.tmin == 0);
            CHECK(r.tmax == kInf);
            bool out = false;
            for (int a = 0; a < 3; ++a) {
                CHECK(r.org[a] >= float(g.lo[a]));
                CHECK(r.org[a] <= float(g.hi[a]));
                out |= r.org[a] < box.lo[a] || r.org[a] > box.hi[a];
                lo[a] = std::min(lo[a], double(r.org[a])),
                hi[a] = std::max(hi[a], double(r.org[a]));
                mean[a] += r.dir[a], sq[a] += double(r.dir[a]) * r.dir[a];
            }
            outside_box += out;
        }
        // Uniform directions: each component has mean 0 and mean square 1/3.
        for (int a = 0; a < 3; ++a) {
            CHECK_THAT(mean[a] / n, Catch::Matchers::WithinAbs(0, 0.01));
            CHECK_THAT(sq[a] / n, Catch::Matchers::WithinAbs(1.0 / 3, 0.01));
            // The origins reach the grown box's faces.
            CHECK(lo[a] - g.lo[a] < 0.01 * (g.hi[a] - g.lo[a]));
            CHECK(g.hi[a] - hi[a] < 0.01 * (g.hi[a] - g.lo[a]));
        }
        // The share outside the original box: 1 - (1/1.1)^3 = 0.249.
        CHECK_THAT(double(outside_box) / n, Catch::Matchers::WithinAbs(1 - 1 / 1.331, 0.01));
        const auto again = random_rays(g, n, seed);
        CHECK(std::memcmp(again.data(), rays.data(), n * sizeof(Ray)) == 0);
        CHECK(std::memcmp(random_rays(g, n, seed + 1).data(), rays.data(), n * sizeof(Ray)) != 0);
    }
    SECTION("the box, the light, the shadow rays and the framing camera") {
        const Scene s = ground_and_sphere();
        const Box b = scene_box(s);
        CHECK(b.lo == std::array<double, 3>{-4, 0, -4});
        CHECK(b.hi == std::array<double, 3>{4, 2.5, 4});
        CHECK(b.extent() == 8);
        const Float3 light = light_position(b);
        CHECK(light == Float3{0, 1.25f + 12, 0});
        CHECK_THROWS_AS(scene_box(Scene{}), bounce::Error);
        // Two surface points facing +y, one facing -y (the light behind it: left out).
        std::vector<SurfacePoint> at(3);
        for (int k = 0; k < 3; ++k) {
            at[k].prim = k;
            at[k].p[0] = float(k), at[k].p[1] = 0, at[k].p[2] = 0;
            at[k].n[0] = 0, at[k].n[1] = k == 2 ? -1.0f : 1.0f, at[k].n[2] = 0;
        }
        const std::vector<Ray> mirror{ray(0, 1e-6f, 0, 0, 1, 0), ray(1, 1e-6f, 0, 0, 1, 0),
                                      ray(2, -1e-6f, 0, 0, -1, 0)};
        const std::vector<std::uint32_t> primary{0, 1, 2};
        const ShadowRays sh = shadow_rays(mirror, primary, at, light);
        REQUIRE(sh.rays.size() == 2);
        CHECK(sh.kept == std::vector<std::uint32_t>{0, 1});
        for (std::size_t i = 0; i < 2; ++i) {
            const Ray& r = sh.rays[i];
            CHECK(r.org[0] == mirror[i].org[0]);
            CHECK(r.org[1] == mirror[i].org[1]);
            CHECK(std::fabs(std::sqrt(dot3(r.dir, r.dir)) - 1) <= 4 * 0x1p-24);
            // org + tmax dir stops just short of the light.
            const double end_y = double(r.org[1]) + double(r.tmax) * r.dir[1];
            CHECK(end_y < double(light[1]));
            CHECK(end_y > double(light[1]) * (1 - 2e-4));
        }
        // The framing camera: every corner of the box in the image, one on its border.
        for (double aspect : {1.0, 16.0 / 9, 0.5}) {
            INFO("aspect " << aspect);
            const gen::Camera cam = framing_camera(b, aspect);
            const double tan_y = std::tan(double(cam.vfov_degrees) * M_PI / 360);
            double far = 0;
            for (int i = 0; i < 8; ++i) {
                const double c[3] = {i & 1 ? b.hi[0] : b.lo[0], i & 2 ? b.hi[1] : b.lo[1],
                                     i & 4 ? b.hi[2] : b.lo[2]};
                // The corner's ray through the camera: its pixel coordinates from camera_rays'
                // frame.
                double f[3], d[3];
                for (int a = 0; a < 3; ++a)
                    f[a] = cam.look_at[a] - cam.eye[a], d[a] = c[a] - cam.eye[a];
                const double fl = std::sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
                for (double& x : f) x /= fl;
                double rt[3] = {f[1] * 0 - f[2] * 1, f[2] * 0 - f[0] * 0, f[0] * 1 - f[1] * 0};
                const double rl = std::sqrt(rt[0] * rt[0] + rt[1] * rt[1] + rt[2] * rt[2]);
                for (double& x : rt) x /= rl;
                const double up[3] = {rt[1] * f[2] - rt[2] * f[1], rt[2] * f[0] - rt[0] * f[2],
                                      rt[0] * f[1] - rt[1] * f[0]};
                const double depth = d[0] * f[0] + d[1] * f[1] + d[2] * f[2];
                REQUIRE(depth > 0);
                const double x =
                    (d[0] * rt[0] + d[1] * rt[1] + d[2] * rt[2]) / (depth * tan_y * aspect);
                const double y = (d[0] * up[0] + d[1] * up[1] + d[2] * up[2]) / (depth * tan_y);
                CHECK(std::fabs(x) <= 1 + 1e-5);
                CHECK(std::fabs(y) <= 1 + 1e-5);
                far = std::max({far, std::fabs(x), std::fabs(y)});
            }
            CHECK(far > 1 - 1e-5);  // the box fills the image
        }
    }
}

TEST_CASE("bench intersect: --rays parses the kinds and names an unknown one",
          "[bench][intersect]") {
    CHECK(parse_ray_kinds("camera,mirror,diffuse,random,shadow") == all_ray_kinds());
    CHECK(all_ray_kinds().size() == 5);
    // Any order, each once: the run's order.
    CHECK(parse_ray_kinds("shadow,camera") ==
          std::vector<RayKind>{RayKind::camera, RayKind::shadow});
    CHECK(parse_ray_kinds("random") == std::vector<RayKind>{RayKind::random});
    for (const char* bad : {"camera,bogus", "", "camera,", "primary", "Camera"}) {
        INFO("--rays '" << bad << "'");
        const std::string unknown = std::string(bad).substr(
            std::string(bad).find(',') == std::string::npos ? 0 : std::string(bad).find(',') + 1);
        test::require_bad_input(
            [&] { parse_ray_kinds(bad); },
            {"--rays", "'" + unknown + "'", "camera, mirror, diffuse, random, shadow"});
    }
    IntersectBenchOptions o;
    CHECK(ray_kinds(o) == all_ray_kinds());
    o.rays = {RayKind::mirror};
    CHECK(ray_kinds(o) == std::vector<RayKind>{RayKind::mirror});
}

TEST_CASE("bench intersect: Embree's ISA follows the kernels'", "[bench][intersect]") {
    const bool avx2 = __builtin_cpu_supports("avx2");
    // A cap, never more than the CPU has: no AVX2 code on a CPU without it.
    CHECK(embree_config("pthread-haswell-AMD EPYC") == (avx2 ? "max_isa=avx2" : ""));
    const std::string best = embree_isa("");
    CHECK((best == "avx512" || best == "avx2" || best == "avx" || best == "sse4.2" ||
           best == "sse2"));
    CHECK(embree_isa("max_isa=avx2") == (avx2 ? "avx2" : best));
    CHECK(embree_isa("threads=2,isa=sse4.2") == "sse4.2");
    CHECK(embree_isa("max_isa=avx512") == best);  // the CPU's best when the cap is above it
    if (!__builtin_cpu_supports("avx512f"))
        CHECK(embree_config("pthread-znver3") == (avx2 ? "max_isa=avx2" : ""));
}

TEST_CASE("bench intersect: --obj and the named meshes, found, absent or bad",
          "[bench][intersect]") {
    TempDir dir;
    IntersectBenchOptions opt;
    opt.width = 16, opt.height = 16;
    opt.timing = {0.005, 3, 5};
    opt.rays = {RayKind::camera};
    opt.single_rays = false;
    SECTION("a missing --obj file is an error naming it, before anything runs") {
        opt.objs = {dir.path / "nope.obj"};
        test::require_bad_input([&] { check_options(opt); }, {"--obj", "nope.obj", "no such file"});
        std::ostringstream log;
        test::require_bad_input([&] { run_intersect_bench(*test::runtime(), opt, log); },
                                {"--obj", "nope.obj"});
        opt.objs = {dir.path};
        test::require_bad_input([&] { check_options(opt); }, {"--obj", "not a regular file"});
    }
    SECTION("a bad --obj file gives the OBJ reader's error with the file and line") {
        write_file(dir.path / "bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n");
        write_file(dir.path / "good.obj", kTetraObj);
        opt.objs = {dir.path / "good.obj", dir.path / "bad.obj"};
        CHECK_NOTHROW(check_options(opt));
        std::ostringstream log;
        test::require_bad_input([&] { run_intersect_bench(*test::runtime(), opt, log); },
                                {"bad.obj", ":4"});
        write_file(dir.path / "empty.obj", "v 0 0 0\n");
        opt.objs = {dir.path / "empty.obj"};
        test::require_bad_input([&] { run_intersect_bench(*test::runtime(), opt, log); },
                                {"empty.obj", "no faces"});
    }
    SECTION("a good --obj file runs alone, named by its file") {
        write_file(dir.path / "tetra.obj", kTetraObj);
        opt.objs = {dir.path / "tetra.obj"};
        std::ostringstream log;
        const IntersectBenchReport rep = run_intersect_bench(*test::runtime(), opt, log);
        INFO(log.str());
        REQUIRE(rep.scenes.size() == 1);
        CHECK(rep.scenes[0].name == "tetra.obj");
        CHECK(rep.scenes[0].source == (dir.path / "tetra.obj").string());
        CHECK(rep.scenes[0].triangles == 4);
        REQUIRE(rep.scenes[0].kinds.size() == 1);
        // The framing camera sees the mesh.
        CHECK(rep.scenes[0].kinds[0].bounce_hits > 0);
    }
    SECTION("a named mesh is read from --mesh-dir, and skipped with the reason where absent") {
        write_file(dir.path / "teapot.obj", kTetraObj);
        opt.mesh_dir = dir.path;
        opt.scenes = {"teapot", "bunny"};
        CHECK(mesh_scene_file("bunny", dir.path) == dir.path / "stanford-bunny.obj");
        CHECK(mesh_scene_file("mesh-2m", dir.path).empty());
        std::ostringstream log;
        const IntersectBenchReport rep = run_intersect_bench(*test::runtime(), opt, log);
        INFO(log.str());
        REQUIRE(rep.scenes.size() == 1);
        CHECK(rep.scenes[0].name == "teapot");
        CHECK(rep.scenes[0].triangles == 4);
        const auto skip = std::find_if(rep.skips.begin(), rep.skips.end(),
                                       [](const IntersectSkip& x) { return x.what == "bunny"; });
        REQUIRE(skip != rep.skips.end());
        CHECK_THAT(skip->reason, Catch::Contains("stanford-bunny.obj"));
        CHECK_THAT(log.str(), Catch::Contains("skip bunny"));
        // The mesh names are valid scene names; others still are not.
        opt.scenes = {"sponza", "teapots"};
        test::require_bad_input([&] { check_options(opt); }, {"'teapots'", "sponza", "--obj"});
    }
}

TEST_CASE("bench intersect: shadow rays are occluded exactly where the closest hit is within tmax",
          "[bench][intersect]") {
    const Scene s = ground_and_sphere();
    Intersector ix(test::runtime(), s);
    const gen::Camera cam{{0, 7, 9}, {0, 0.5f, 0}, {0, 1, 0}, 50};
    const auto camera = camera_rays(cam, 48, 32);
    aligned_vector<Hit> hits(camera.size());
    ix.intersect(camera, hits);
    aligned_vector<Ray> spawned(camera.size());
    ix.spawn_reflected(camera, hits, spawned);
    const Secondary mirror = compact_secondary(spawned, hits);
    std::vector<SurfacePoint> at(camera.size());
    ix.surface(camera, hits, at);
    const ShadowRays sh =
        shadow_rays(mirror.rays, mirror.primary, at, light_position(scene_box(s)));
    REQUIRE(sh.rays.size() > 100);
    std::vector<std::uint8_t> flags(sh.rays.size());
    ix.occluded(sh.rays, flags);
    aligned_vector<Hit> closest(sh.rays.size());
    ix.intersect(sh.rays, closest);
    std::size_t occluded = 0;
    for (std::size_t i = 0; i < flags.size(); ++i) {
        INFO("shadow ray " << i);
        CHECK(flags[i] == (closest[i].prim >= 0 ? 1 : 0));
        if (closest[i].prim >= 0) CHECK(closest[i].t <= sh.rays[i].tmax);
        occluded += flags[i];
    }
    // The sphere's shadow falls on the ground the camera sees; the rest of the ground is lit.
    CHECK(occluded > 0);
    CHECK(occluded < flags.size());
    if (kHaveEmbree) {
        const EmbreePeer peer(s, "isa=avx2");
        std::vector<std::uint8_t> f16(flags.size()), f1(flags.size());
        peer.occluded16(sh.rays, f16, Coherence::incoherent);
        peer.occluded1(sh.rays, f1, Coherence::incoherent);
        // The ground's points are exact, so their error bound and offset are 0: Embree, whose
        // interval includes t = tmin = 0, may find the ground itself there; the bench classes
        // that a self-hit. Nothing else differs.
        const std::vector<std::size_t> differ = differing_flags(flags, f16);
        std::vector<Hit> hb(differ.size()), hp(differ.size());
        aligned_vector<Ray> sub(differ.size());
        for (std::size_t k = 0; k < differ.size(); ++k) sub[k] = sh.rays[differ[k]];
        peer.intersect16(sub, hp, Coherence::incoherent);
        for (std::size_t k = 0; k < differ.size(); ++k) hb[k] = closest[differ[k]];
        std::vector<std::int32_t> from(sh.kept.size());
        for (std::size_t i = 0; i < from.size(); ++i) from[i] = mirror.from_prim[sh.kept[i]];
        const Agreement g = compare_occlusion(s, sh.rays, differ, hb, hp, from);
        INFO(differ.size() << " flags differ");
        CHECK(g.self_hit_peer == g.disagreements());
        CHECK(g.self_hit_bounce == 0);
        CHECK(differing_flags(f1, f16).empty());
    }

    SECTION("compare_occlusion classifies the rays whose flags differ from their closest hits") {
        std::vector<std::uint8_t> other = flags;
        // Flip one occluded ray (the peer missed: hit against miss, not grazing: other) and one
        // lit ray whose closest hits agree (the flags contradict them: other).
        const auto hit_i = std::size_t(std::find(flags.begin(), flags.end(), 1) - flags.begin());
        const auto lit_i = std::size_t(std::find(flags.begin(), flags.end(), 0) - flags.begin());
        other[hit_i] = 0, other[lit_i] = 1;
        const std::vector<std::size_t> differ = differing_flags(flags, other);
        REQUIRE(differ == std::vector<std::size_t>{std::min(hit_i, lit_i), std::max(hit_i, lit_i)});
        std::vector<Hit> a, b;
        for (std::size_t i : differ)
            a.push_back(closest[i]), b.push_back(i == hit_i ? kMiss : closest[i]);
        const Agreement g = compare_occlusion(s, sh.rays, differ, a, b, {});
        CHECK(g.rays == flags.size());
        CHECK(g.of(HitClass::agree) == flags.size() - 2);
        CHECK(g.disagreements() == 2);
        CHECK(g.of(HitClass::other) + g.of(HitClass::silhouette) == 2);
        CHECK(g.bounce_hit_peer_missed == 1);
    }
}

namespace {

// One `bench render` run on two scenes of scenes/ at a tiny size, shared by the sections.
const RenderBenchReport& tiny_render_report() {
    static const RenderBenchReport report = [] {
        RenderBenchOptions opt;
        opt.scenes = {"default", "hall"};
        opt.width = 32, opt.height = 18, opt.spp = 2, opt.max_depth = 3;
        opt.repeats = 3, opt.trace_repeats = 1;
        std::ostringstream log;
        return run_render_bench(*test::runtime(), opt, log);
    }();
    return report;
}

}  // namespace

TEST_CASE("bench render on tiny images: the figures add up, the table, the JSON keys",
          "[bench][render]") {
    const RenderBenchReport& rep = tiny_render_report();
    INFO((rep.skips.empty() ? "" : rep.skips[0].what + ": " + rep.skips[0].reason));
    REQUIRE(rep.skips.empty());
    REQUIRE(rep.scenes.size() == 2);
    CHECK(rep.scenes[0].name == "default");
    CHECK(rep.scenes[1].name == "hall");
    for (const RenderSceneResult& s : rep.scenes) {
        INFO(s.name);
        const RenderStats& st = s.stats;
        REQUIRE(s.frames_s.size() == 3);
        std::vector<double> sorted = s.frames_s;
        std::sort(sorted.begin(), sorted.end());
        // Three frames: the median is the middle one, and its stages are the ones reported.
        CHECK(s.frame_s == sorted[1]);
        CHECK(s.frame_min_s == sorted[0]);
        CHECK(st.seconds == s.frame_s);
        CHECK(st.camera_rays == 32 * 18 * 2);
        CHECK(st.mirror_rays > 0);  // both scenes have mirrors in view
        CHECK(st.shadow_rays > 0);
        CHECK(st.shadow_rays <= st.shadow_slots);
        CHECK(s.rays() == st.camera_rays + st.shadow_rays + st.mirror_rays);
        // Each stage is timed inside the render, so together they take no longer than it.
        CHECK(st.stages() <= st.seconds);
        CHECK(st.intersect() > 0);
        // The peer traced exactly the batches the frame handed its intersector: every camera and
        // mirror ray, and every shadow slot, empty ones included; two batches a depth reached.
        CHECK(s.trace_slots == st.camera_rays + st.mirror_rays + st.shadow_slots);
        CHECK(s.trace_batches % 2 == 0);
        CHECK(s.trace_batches >= 2);
        CHECK(s.trace_batches <= 2 * (3 + 1) * 2);  // depths 0..3, two samples
        CHECK(s.trace_s > 0);
        CHECK(s.ratio() == s.frame_s / s.trace_s);
        CHECK_THAT(s.mrays(), WithinRel(double(s.rays()) / s.frame_s * 1e-6, 1e-12));
    }

    SECTION("the table names the device, the date and every scene") {
        std::ostringstream out;
        print_render_bench(out, rep);
        const std::string t = out.str();
        for (const std::string& what :
             {rep.device, rep.build_options, rep.date, std::string("default"), std::string("hall")})
            CHECK(t.find(what) != std::string::npos);
        CHECK(t.find("Stages of the median frame") != std::string::npos);
        CHECK(t.find("ratio") != std::string::npos);
    }

    SECTION("--json: the documented keys, written atomically") {
        TempDir dir;
        const fs::path path = dir.path / "render.json";
        write_render_bench_json(path, rep);
        CHECK(dir.entries() == std::vector<std::string>{"render.json"});
        const auto j = nlohmann::json::parse(read_all(path));
        for (const char* key : {"bench", "device", "build_options", "date", "other_cpu_fraction",
                                "options", "scenes", "skipped"})
            CHECK(j.contains(key));
        CHECK(j["bench"] == "render");
        REQUIRE(j["scenes"].size() == 2);
        for (const auto& js : j["scenes"]) {
            for (const char* key :
                 {"name", "file", "width", "height", "spp", "max_depth", "setup_s", "frames_s",
                  "frame_s", "frame_min_s", "rays", "camera_rays", "shadow_rays", "mirror_rays",
                  "mrays_per_s", "stages_s", "intersect_alone", "ratio"})
                CHECK(js.contains(key));
            for (const char* key :
                 {"setup", "camera", "camera_intersect", "mirror_intersect", "shadow_intersect",
                  "shade", "scan", "finish", "resolve", "intersect_kernel", "other"})
                CHECK(js["stages_s"].contains(key));
            CHECK(js["intersect_alone"].contains("seconds"));
        }
    }
}

TEST_CASE("bench render: options and scene names are checked, naming the option",
          "[bench][render]") {
    RenderBenchOptions opt;
    opt.width = 0;
    CHECK_THROWS_WITH(check_options(opt), Catch::Contains("--width"));
    opt = {};
    opt.spp = 0;
    CHECK_THROWS_WITH(check_options(opt), Catch::Contains("--spp"));
    opt = {};
    opt.repeats = 0;
    CHECK_THROWS_WITH(check_options(opt), Catch::Contains("--repeats"));
    opt = {};
    opt.scenes = {"no-such-scene"};
    CHECK_THROWS_WITH(render_bench_scenes(opt), Catch::Contains("no-such-scene"));
    // The default: every scene of scenes/, sorted, each a file.
    const auto all = render_bench_scenes({});
    REQUIRE(all.size() >= 5);
    CHECK(std::is_sorted(all.begin(), all.end()));
    CHECK(std::find(all.begin(), all.end(), default_scene_dir() / "default.json") != all.end());
}
