// `bounce bench reflect` at tiny sizes: the report has every case it should, its figures agree with
// each other, the JSON and the SVG are what docs/BENCHMARKS.md says; and the Pareto frontier and
// the memory checks on hand-made inputs. Speed is measured, never asserted.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "bounce/accuracy.hpp"
#include "bounce/reflect.hpp"
#include "numpy_peer.hpp"
#include "plot.hpp"
#include "reflect_bench.hpp"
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
        // Measured before and after the largest size's kernels; the roofline is the faster.
        const PeerResult* before = rep.peer("stream-triad", 10'000);
        const PeerResult* after = rep.peer("stream-triad-after", 10'000);
        REQUIRE(before != nullptr);
        REQUIRE(after != nullptr);
        CHECK(rep.peer("stream-triad-after", 1'000) == nullptr);
        CHECK(rep.roofline_rays == 10'000);
        CHECK(rep.roofline_bytes_per_s ==
              std::max(before->bytes / before->seconds, after->bytes / after->seconds));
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
