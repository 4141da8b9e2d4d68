// Host wrapper of kernels/render.cl: a wavefront renderer built from the batch kernels. Each
// sample pass traces every pixel's camera ray (render_camera), then repeats up to max_depth times:
// closest hits (bounce::Intersector), shading (render_shade: the surface points with
// kernels/geometry/surface.cl's surface16, the background for misses, one shadow ray per light
// traced there with the any-hit traversal of kernels/geometry/traverse.cl and the unoccluded
// lights' light added to the pixels, the mirror's throughput and its reflected ray), and
// render_finish: the live paths with their mirror rays compacted to the front. With
// RenderOptions::on_trace the shadow rays go as batches through Intersector::occluded instead, and
// render_finish adds their light (the same bits). The shading model: docs/SCENES.md.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <span>
#include <vector>

#include "bounce/core/aligned.hpp"
#include "bounce/io/exr_io.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/render/render_scene.hpp"
#include "bounce/core/runtime.hpp"

namespace bounce {

// The Intersector call that a batch of the wavefront goes to: the closest hits of the camera and
// mirror rays (Intersector::intersect, Query::closest), or the shadow rays' occlusion flags
// (Intersector::occluded: the any-hit query as one byte a ray).
enum class TraceCall { closest, occluded };

struct RenderOptions {
    int width = 0;  // 0: the scene camera's
    int height = 0;
    int spp = 1;        // samples per pixel, >= 1
    int max_depth = 4;  // mirror bounces, >= 0 (0: no reflections)
    std::uint64_t seed = 0;
    bool aov = false;  // also fill RenderImage's depth, normal and bounces (sample 0 of each pixel)
    // Pixels traced together in one wavefront: the device buffers hold this many paths (about
    // 200 bytes each with two lights). 2^21 holds a 1920 x 1080 frame.
    std::size_t chunk_pixels = std::size_t(1) << 21;
    // Called after each wavefront with the fraction of the estimated work done and the rays so far.
    std::function<void(double fraction, std::size_t rays)> progress;
    // Called with each batch of rays just before it goes to the intersector, and the call it goes
    // to (closest hits of the camera and mirror rays; occlusion flags of the shadow rays, empty
    // slots included), for a bench that traces the very same batches alone with the same calls
    // (bench/render_bench.cpp). Its time is no stage's: it counts in RenderStats::seconds only.
    // With it set the shadow rays are stored and traced as batches through Intersector::occluded
    // (without it render_shade traces them itself, 64 bytes a ray less to write and read back);
    // the image has the same bits either way.
    std::function<void(std::span<const Ray> rays, TraceCall call)> on_trace;
};

struct RenderImage {
    int width = 0, height = 0;
    // 3 floats a pixel, rows top to bottom: mean radiance. Page-aligned: the renderer's kernels
    // accumulate into it in place (Renderer::render into an image).
    aligned_vector<float> rgb;
    std::vector<float> depth;  // AOV: camera-space depth of the first hit (+inf where none)
    std::vector<float>
        normal;  // AOV: 3 floats, the first hit's unit normal facing the camera (0: none)
    std::vector<float> bounces;  // AOV: mirror reflections that sample 0 took
};

// Seconds of each stage, summed over every pass and wavefront (host wall clock around each step).
// On a CPU device every buffer is host memory used in place (CL_MEM_USE_HOST_PTR): no stage copies
// rays to or from the device, and what the intersector spends beyond its kernels (wrapping the
// batch in buffers, mapping the hits back) is intersect() less intersect_kernel.
struct RenderStats {
    double seconds = 0;           // the whole render
    double setup = 0;             // buffers reserved (grown on demand) and the image cleared
    double camera = 0;            // camera rays generated
    double camera_intersect = 0;  // closest hits of the camera rays
    double mirror_intersect = 0;  // closest hits of the mirror rays
    // Occlusion flags of the shadow rays (the any-hit query) as batches: 0 unless on_trace is
    // set (render_shade traces them, and its time holds theirs).
    double shadow_intersect = 0;
    double intersect_kernel = 0;  // of the three, the intersect kernels' profiling time
    // render_shade: surface points, background, shadow rays (traced, unless on_trace is set) and
    // their light, mirror rays.
    double shade = 0;
    double scan = 0;     // host: the live paths and shadow rays counted, the compaction's offsets
    double finish = 0;   // render_finish: the live paths compacted (with on_trace: the light added)
    double resolve = 0;  // the mean radiance (and the AOVs) copied out into the RenderImage
    // The Intersector calls' time; the shadow rays traced in render_shade are in `shade`.
    double intersect() const { return camera_intersect + mirror_intersect + shadow_intersect; }
    // The stages' sum: seconds less this is the loop's own bookkeeping (progress, carried energy).
    double stages() const { return setup + camera + intersect() + shade + scan + finish + resolve; }
    std::size_t camera_rays = 0, shadow_rays = 0, mirror_rays = 0;  // rays traced (non-empty)
    // Shadow ray slots, one a path and light, empty ones included: with on_trace every one goes
    // to the any-hit query; traced in shading, packets without a lit lane are skipped.
    std::size_t shadow_slots = 0;
    // The energy each bounce carries: the sum over the paths that trace a ray at depth k of their
    // throughput (mean of R, G, B); [0] is the number of camera rays. Summed by render_finish,
    // one partial sum a work-item, which the host adds in order.
    std::vector<double> carried;
    std::size_t rays() const { return camera_rays + shadow_rays + mirror_rays; }
};

class Renderer {
  public:
    // Builds the BVH and the programs for the scene and uploads it.
    Renderer(std::shared_ptr<Runtime> runtime, const RenderScene& scene);
    ~Renderer();
    Renderer(const Renderer&) = delete;
    Renderer& operator=(const Renderer&) = delete;

    // Throws Error(Exit::bad_input) for options out of range (before any work).
    RenderImage render(const RenderOptions& options, RenderStats* stats = nullptr);
    // The same render into `image`: its radiance is accumulated in image.rgb's own memory, which
    // is kept when it already has the frame's size (an application that renders frame after
    // frame into one image allocates and copies nothing a frame). Its previous content is
    // overwritten. On an error the image's content is unspecified.
    void render(const RenderOptions& options, RenderImage& image, RenderStats* stats = nullptr);

    double bvh_build_seconds() const;

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

}  // namespace bounce
