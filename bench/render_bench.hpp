// `bounce bench render`: seconds a frame and Mrays/s of bounce::Renderer on the scenes of scenes/
// at 1920x1080, the time of each stage of its wavefront (RenderStats), and, as the peer measured
// in the same run, the same batches of rays traced alone through bounce::Intersector: the ratio of
// the two is what the pipeline around the intersections costs (the goal: 1.5 at most).
// docs/BENCHMARKS.md ("Render") describes every figure.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <ostream>
#include <string>
#include <vector>

#include "bounce/render/render.hpp"
#include "bounce/core/runtime.hpp"
#include "report.hpp"

namespace bounce::bench {

struct RenderBenchOptions {
    // Scene names (a name N is scene_dir/N.json) or paths of scene files; empty: every *.json of
    // scene_dir, sorted by name.
    std::vector<std::string> scenes;
    std::filesystem::path scene_dir;  // empty: the source tree's scenes/ (BOUNCE_SCENE_DIR)
    int width = 1920, height = 1080, spp = 1, max_depth = 4;
    std::uint64_t seed = 0;
    // Timed frames after one warm-up frame; with target_s > 0, as many as fill target_s (by the
    // warm-up frame's time), within [3, 100].
    int repeats = 5;
    double target_s = 0;
    // Repeats of each batch in the intersect-only peer (the median of each batch is summed).
    int trace_repeats = 3;
};
// The source tree's scenes/, where scene names are looked up by default.
std::filesystem::path default_scene_dir();
// Throws Error(Exit::bad_input) naming the option: sizes outside [1, 16384] or above 2^26 pixels,
// spp outside [1, 65536], a depth outside [0, 1000], repeats outside [1, 1000], a negative time.
void check_options(const RenderBenchOptions& opt);
// The scene files the options name, in order; throws Error(Exit::bad_input) for a name that is
// no file.
std::vector<std::filesystem::path> render_bench_scenes(const RenderBenchOptions& opt);

struct RenderSceneResult {
    std::string name;
    std::filesystem::path file;
    int width = 0, height = 0, spp = 0, max_depth = 0;
    double setup_s = 0;                   // the Renderer's constructor (BVH, programs, upload)
    double bvh_build_s = 0;               // of which the host BVH build
    double warmup_s = 0;                  // the first frame (buffers allocated and first touched)
    std::vector<double> frames_s;         // every timed frame, in order
    double frame_s = 0, frame_min_s = 0;  // their median and minimum
    RenderStats stats;  // of the median frame (the lower middle one of an even count)
    // The peer: every batch of the frame's rays, traced again alone (page-aligned copies, the
    // Intersector calls of a frame rendered with on_trace, same order: closest hits of the camera
    // and mirror rays, occlusion flags of the shadow rays) by an Intersector of the same scene.
    std::size_t trace_batches = 0, trace_slots = 0;  // batches and rays in them (empty included)
    double trace_s = 0;                              // the sum of each batch's median
    double trace_kernel_s = 0;                       // the same, kernels' profiling time

    std::size_t rays() const { return stats.rays(); }
    double mrays() const { return frame_s > 0 ? double(rays()) / frame_s * 1e-6 : 0; }
    // The same rays over the intersect-only time.
    double trace_mrays() const { return trace_s > 0 ? double(rays()) / trace_s * 1e-6 : 0; }
    // Seconds of a frame over the intersect-only seconds of its rays (target: <= 1.5).
    double ratio() const { return trace_s > 0 ? frame_s / trace_s : 0; }
};

struct RenderBenchSkip {
    std::string what;  // the scene
    std::string reason;
};

// Where and when it ran (RunInfo: device, build options, date, other load) and the figures.
struct RenderBenchReport : RunInfo {
    RenderBenchOptions options;
    std::vector<RenderSceneResult> scenes;
    std::vector<RenderBenchSkip> skips;
};

// Renders every scene (a scene that fails to load is an error; one whose device work fails is a
// skip with the reason), logging progress to `log`.
RenderBenchReport run_render_bench(Runtime& rt, const RenderBenchOptions& opt, std::ostream& log);

// The tables: a frame and its peer per scene, then the stages of each median frame.
void print_render_bench(std::ostream& out, const RenderBenchReport& report);
// Every figure with the device, the build options and the date (docs/BENCHMARKS.md lists keys).
nlohmann::ordered_json render_bench_json(const RenderBenchReport& report);
// Written atomically (bounce::AtomicFile); throws Error(Exit::io).
void write_render_bench_json(const std::filesystem::path& path, const RenderBenchReport& report);

}  // namespace bounce::bench
