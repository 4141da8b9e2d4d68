#include "render_bench.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <span>

#include "bounce/core/aligned.hpp"
#include "bounce/core/error.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/render/render_scene.hpp"
#include "timing.hpp"

#ifndef BOUNCE_SCENE_DIR
#error "bench/CMakeLists.txt defines BOUNCE_SCENE_DIR, the source tree's scenes/"
#endif

namespace bounce::bench {

namespace fs = std::filesystem;

std::filesystem::path default_scene_dir() { return BOUNCE_SCENE_DIR; }

void check_options(const RenderBenchOptions& opt) {
    if (opt.width < 1 || opt.width > 16384 || opt.height < 1 || opt.height > 16384)
        bad_input("--width, --height: must be in [1, 16384]");
    if (std::uint64_t(opt.width) * std::uint64_t(opt.height) > (std::uint64_t(1) << 26))
        bad_input("--width x --height: at most 2^26 pixels");
    if (opt.spp < 1 || opt.spp > 65536) bad_input("--spp: must be in [1, 65536]");
    if (opt.max_depth < 0 || opt.max_depth > 1000) bad_input("--max-depth: must be in [0, 1000]");
    if (opt.repeats < 1 || opt.repeats > 1000) bad_input("--repeats: must be in [1, 1000]");
    if (opt.trace_repeats < 1 || opt.trace_repeats > 1000)
        bad_input("--trace-repeats: must be in [1, 1000]");
    if (!(opt.target_s >= 0 && opt.target_s <= 3600))
        bad_input("--target-time: must be in [0, 3600] seconds");
}

std::vector<fs::path> render_bench_scenes(const RenderBenchOptions& opt) {
    const fs::path dir = opt.scene_dir.empty() ? default_scene_dir() : opt.scene_dir;
    std::vector<fs::path> files;
    if (opt.scenes.empty()) {
        std::error_code ec;
        for (const auto& e : fs::directory_iterator(dir, ec))
            if (e.path().extension() == ".json" && e.is_regular_file()) files.push_back(e.path());
        if (ec) bad_input("--scenes: cannot list " + dir.string() + ": " + ec.message());
        std::sort(files.begin(), files.end());
        if (files.empty()) bad_input("--scenes: " + dir.string() + " holds no *.json scene");
        return files;
    }
    for (const auto& s : opt.scenes) {
        // A bare name is a scene of the directory; anything else is a path.
        const fs::path p = s.find('/') == std::string::npos && fs::path(s).extension() != ".json"
                               ? dir / (s + ".json")
                               : fs::path(s);
        if (!fs::is_regular_file(p)) bad_input("--scenes: " + s + ": no scene file " + p.string());
        files.push_back(p);
    }
    return files;
}

namespace {

double median_of(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return sorted_median(v);
}

// Traces each batch of rays that a render hands its intersector again, alone: the batch copied to
// page-aligned memory (so that the Intersector uses it in place, as it does the renderer's
// buffers; the copy is not timed), `repeats` calls of the Intersector call the render made
// (intersect with Query::closest, or occluded), the median of each batch's wall and kernel times
// summed.
struct TracePeer {
    Intersector& ix;
    int repeats;
    aligned_vector<Ray> rays;
    aligned_vector<Hit> hits;
    aligned_vector<std::uint8_t> flags;
    std::size_t batches = 0, slots = 0;
    double seconds = 0, kernel_seconds = 0;

    void trace(std::span<const Ray> batch, TraceCall call) {
        rays.assign(batch.begin(), batch.end());
        if (call == TraceCall::closest)
            hits.resize(batch.size());
        else
            flags.resize(batch.size());
        const std::size_t n = std::size_t(repeats);
        std::vector<double> wall(n), kernel(n);
        for (std::size_t r = 0; r < n; ++r) {
            IntersectStats st;
            wall[r] = wall_seconds([&] {
                st = call == TraceCall::closest ? ix.intersect(rays, hits, Query::closest)
                                                : ix.occluded(rays, flags);
            });
            kernel[r] = st.kernel_seconds;
        }
        ++batches;
        slots += batch.size();
        seconds += median_of(wall);
        kernel_seconds += median_of(kernel);
    }
};

void run_scene(RenderBenchReport& rep, Runtime& rt, const RenderScene& scene,
               RenderSceneResult& res, std::ostream& log) {
    const RenderBenchOptions& o = rep.options;
    RenderOptions ro;
    ro.width = o.width, ro.height = o.height, ro.spp = o.spp, ro.max_depth = o.max_depth;
    ro.seed = o.seed;
    res.width = o.width, res.height = o.height, res.spp = o.spp, res.max_depth = o.max_depth;

    std::unique_ptr<Renderer> renderer;
    res.setup_s =
        wall_seconds([&] { renderer = std::make_unique<Renderer>(rt.shared_from_this(), scene); });
    res.bvh_build_s = renderer->bvh_build_seconds();
    RenderStats st;
    // One image for every frame, as an application renders frame after frame into its image.
    RenderImage image;
    renderer->render(ro, image, &st);  // warm-up: kernel builds, buffers allocated and touched
    res.warmup_s = st.seconds;
    std::size_t frames = std::size_t(o.repeats);
    if (o.target_s > 0)
        frames =
            std::size_t(std::clamp(std::ceil(o.target_s / std::max(st.seconds, 1e-6)), 3.0, 100.0));
    // The peer: after each timed frame one more (the same seed gives the same rays), each batch
    // traced again alone, so that frames and peer see the same spells of a shared machine; the
    // median of the rounds. The traced frame's own time is not a figure: the peer's work sits
    // inside it. With on_trace set its shadow rays are batches for Intersector::occluded (a timed
    // frame traces them in render_shade): the same rays, whose alone time the peer takes.
    Intersector ix(rt.shared_from_this(), scene.shapes);
    TracePeer peer{ix, o.trace_repeats, {}, {}, {}};
    RenderOptions traced = ro;
    traced.on_trace = [&](std::span<const Ray> batch, TraceCall c) { peer.trace(batch, c); };
    std::vector<RenderStats> all(frames);
    std::vector<double> peer_s, peer_kernel_s;
    for (auto& s : all) {
        renderer->render(ro, image, &s);
        res.frames_s.push_back(s.seconds);
        peer.batches = peer.slots = 0;
        peer.seconds = peer.kernel_seconds = 0;
        RenderStats check;
        renderer->render(traced, image, &check);
        if (check.rays() != s.rays())
            throw Error(Exit::device_fault, res.name + ": the traced frame has " +
                                                std::to_string(check.rays()) +
                                                " rays, the timed one " + std::to_string(s.rays()));
        peer_s.push_back(peer.seconds);
        peer_kernel_s.push_back(peer.kernel_seconds);
    }
    std::vector<std::size_t> order(all.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::sort(order.begin(), order.end(),
              [&](std::size_t a, std::size_t b) { return all[a].seconds < all[b].seconds; });
    res.stats = all[order[(order.size() - 1) / 2]];
    res.frame_s = median_of(res.frames_s);
    res.frame_min_s = all[order.front()].seconds;
    log << res.name << ": " << frames << " frames, median " << res.frame_s << " s\n";
    res.trace_batches = peer.batches;
    res.trace_slots = peer.slots;
    res.trace_s = median_of(peer_s);
    res.trace_kernel_s = median_of(peer_kernel_s);
    log << res.name << ": intersect alone " << res.trace_s << " s (" << peer.batches
        << " batches)\n";
}

}  // namespace

RenderBenchReport run_render_bench(Runtime& rt, const RenderBenchOptions& opt, std::ostream& log) {
    check_options(opt);
    const auto files = render_bench_scenes(opt);
    const CpuSample cpu0 = cpu_sample();
    RenderBenchReport rep;
    static_cast<RunInfo&>(rep) = run_info(rt.info());
    rep.options = opt;
    for (const auto& file : files) {
        // A scene that does not load is the user's error: it stops the bench (Exit::bad_input).
        const RenderScene scene = load_render_scene(file);
        RenderSceneResult res;
        res.name = file.stem().string();
        res.file = file;
        try {
            run_scene(rep, rt, scene, res, log);
            rep.scenes.push_back(std::move(res));
        } catch (const Error& e) {
            if (e.code() == Exit::bad_input) throw;
            rep.skips.push_back({res.name, e.what()});
            log << "skip " << res.name << ": " << e.what() << "\n";
        } catch (const cl::Error& e) {
            rep.skips.push_back({res.name, opencl_failure(e)});
            log << "skip " << res.name << ": " << rep.skips.back().reason << "\n";
        }
    }
    rep.other_cpu_fraction = other_cpu_fraction(cpu0, cpu_sample());
    return rep;
}

// ---------------------------------------------------------------------------------------------------
// Output.

namespace {

// The stages of RenderStats in the order of the wavefront, with their JSON keys.
struct Stage {
    const char* key;
    const char* column;
    double RenderStats::*field;
};
constexpr Stage kStages[] = {
    {"setup", "setup", &RenderStats::setup},
    {"camera", "camera", &RenderStats::camera},
    {"camera_intersect", "isect-cam", &RenderStats::camera_intersect},
    {"mirror_intersect", "isect-mir", &RenderStats::mirror_intersect},
    {"shadow_intersect", "isect-shd", &RenderStats::shadow_intersect},
    {"shade", "shade", &RenderStats::shade},
    {"scan", "scan", &RenderStats::scan},
    {"finish", "finish", &RenderStats::finish},
    {"resolve", "resolve", &RenderStats::resolve},
};

}  // namespace

void print_render_bench(std::ostream& out, const RenderBenchReport& rep) {
    const auto& o = rep.options;
    char line[512];
    print_run_header(out, "render", rep);
    out << "date:          " << rep.date << "\n"
        << "image:         " << o.width << "x" << o.height << ", " << o.spp << " spp, max depth "
        << o.max_depth << ", seed " << o.seed << "\n"
        << "timing:        Renderer::render wall time of each frame after a warm-up frame (the "
           "Renderer, its buffers and the image kept, as an application renders frame after "
           "frame); median "
           "and best of the frames; the stages are those of the median frame\n"
        << "peer:          intersect alone: every batch of rays that a frame hands its "
           "Intersector (camera, mirror: closest hit; shadow: occlusion flags, the any-hit "
           "query, empty slots included), "
           "copied out and traced again by an Intersector of the same scene, median of "
        << o.trace_repeats
        << " calls a batch, summed, in a traced frame after each timed one (RenderOptions::"
           "on_trace: its shadow rays go to Intersector::occluded as batches, where a timed "
           "frame's render_shade traces them itself, the same rays); the median of those "
           "frames\n";
    print_other_load(out, rep,
                     "a descheduled thread holds up every kernel of the wavefront; compare the "
                     "ratios only, or run again on an idle machine");
    out << "\n";

    out << "Frames\n";
    std::snprintf(line, sizeof line, "%-10s %8s %8s %8s %6s %8s %8s  %9s %8s %8s\n", "scene",
                  "setup s", "frame s", "best s", "frames", "Mrays", "Mrays/s", "isect s",
                  "Mrays/s", "ratio");
    out << line;
    for (const auto& s : rep.scenes) {
        std::snprintf(line, sizeof line,
                      "%-10s %8.3f %8.3f %8.3f %6zu %8.2f %8.1f  %9.3f %8.1f %8.2f\n",
                      s.name.c_str(), s.setup_s, s.frame_s, s.frame_min_s, s.frames_s.size(),
                      double(s.rays()) * 1e-6, s.mrays(), s.trace_s, s.trace_mrays(), s.ratio());
        out << line;
    }
    out << "  Mrays: the rays a frame traces (camera, shadow rays that are not empty, mirror); "
           "isect s: those batches traced alone; ratio: frame s / isect s (the target is 1.5 at "
           "most); setup: the Renderer's constructor (BVH, programs, upload)\n\n";

    out << "Rays a frame\n";
    std::snprintf(line, sizeof line, "%-10s %10s %10s %10s %10s %8s\n", "scene", "camera", "shadow",
                  "(slots)", "mirror", "batches");
    out << line;
    for (const auto& s : rep.scenes) {
        std::snprintf(line, sizeof line, "%-10s %10zu %10zu %10zu %10zu %8zu\n", s.name.c_str(),
                      s.stats.camera_rays, s.stats.shadow_rays, s.stats.shadow_slots,
                      s.stats.mirror_rays, s.trace_batches);
        out << line;
    }
    out << "\n";

    out << "Stages of the median frame, seconds\n";
    std::string head = "scene     ", row;
    for (const Stage& st : kStages) {
        std::snprintf(line, sizeof line, " %9s", st.column);
        head += line;
    }
    std::snprintf(line, sizeof line, " %9s %9s %8s\n", "other", "frame", "kernel");
    out << head << line;
    for (const auto& s : rep.scenes) {
        std::snprintf(line, sizeof line, "%-10s", s.name.c_str());
        row = line;
        for (const Stage& st : kStages) {
            std::snprintf(line, sizeof line, " %9.4f", s.stats.*st.field);
            row += line;
        }
        std::snprintf(line, sizeof line, " %9.4f %9.4f %8.4f\n", s.stats.seconds - s.stats.stages(),
                      s.stats.seconds, s.stats.intersect_kernel);
        out << row << line;
    }
    out << "  isect-*: Intersector::intersect wall time (kernel: its kernels' share, the rest "
           "wraps the batch in buffers and maps the hits); transfers: none on a CPU device, every "
           "buffer is host memory used in place; isect-shd: 0, render_shade traces the shadow "
           "rays and its time holds theirs; other: the loop's own bookkeeping\n";
    for (const auto& s : rep.skips) out << "skipped " << s.what << ": " << s.reason << "\n";
}

nlohmann::ordered_json render_bench_json(const RenderBenchReport& rep) {
    using json = nlohmann::ordered_json;
    const auto& o = rep.options;
    json j = run_json("render", rep);
    j["date"] = rep.date;
    j["other_cpu_fraction"] = other_cpu_json(rep);
    j["options"] = {{"width", o.width},       {"height", o.height},
                    {"spp", o.spp},           {"max_depth", o.max_depth},
                    {"seed", o.seed},         {"repeats", o.repeats},
                    {"target_s", o.target_s}, {"trace_repeats", o.trace_repeats}};
    j["scenes"] = json::array();
    for (const auto& s : rep.scenes) {
        json x;
        x["name"] = s.name;
        x["file"] = s.file.string();
        x["width"] = s.width;
        x["height"] = s.height;
        x["spp"] = s.spp;
        x["max_depth"] = s.max_depth;
        x["setup_s"] = s.setup_s;
        x["bvh_build_s"] = s.bvh_build_s;
        x["warmup_s"] = s.warmup_s;
        x["frames_s"] = s.frames_s;
        x["frame_s"] = s.frame_s;
        x["frame_min_s"] = s.frame_min_s;
        x["rays"] = s.rays();
        x["camera_rays"] = s.stats.camera_rays;
        x["shadow_rays"] = s.stats.shadow_rays;
        x["shadow_slots"] = s.stats.shadow_slots;
        x["mirror_rays"] = s.stats.mirror_rays;
        x["mrays_per_s"] = s.mrays();
        json stages;
        for (const Stage& st : kStages) stages[st.key] = s.stats.*st.field;
        stages["intersect_kernel"] = s.stats.intersect_kernel;
        stages["other"] = s.stats.seconds - s.stats.stages();
        x["stages_s"] = stages;
        x["intersect_alone"] = {{"batches", s.trace_batches},
                                {"slots", s.trace_slots},
                                {"seconds", s.trace_s},
                                {"kernel_seconds", s.trace_kernel_s},
                                {"mrays_per_s", s.trace_mrays()}};
        x["ratio"] = s.ratio();
        j["scenes"].push_back(x);
    }
    j["skipped"] = json::array();
    for (const auto& s : rep.skips)
        j["skipped"].push_back({{"what", s.what}, {"reason", s.reason}});
    return j;
}

void write_render_bench_json(const fs::path& path, const RenderBenchReport& rep) {
    write_json_file(path, render_bench_json(rep));
}

}  // namespace bounce::bench
