// `bounce render`: a scene (or the built-in default) rendered by the wavefront renderer to an
// OpenEXR image, with an optional sRGB PNG preview.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "bounce/core/error.hpp"
#include "bounce/core/limits.hpp"
#include "bounce/io/atomic_file.hpp"
#include "bounce/io/image_out.hpp"
#include "bounce/render/render.hpp"
#include "bounce/render/render_scene.hpp"
#include "commands.hpp"
#include "first_run.hpp"

namespace bounce::cli {

namespace {

struct RenderArgs {
    std::string scene, output, png, device;
    double exposure = 0;
    int width = 0, height = 0, spp = 1, max_depth = 4;
    std::uint64_t seed = 0;
    bool float32 = false, aov = false;
    ResourceLimits limits;
};

double mrays(std::size_t rays, double seconds) {
    return seconds > 0 ? double(rays) / seconds / 1e6 : 0;
}

// Host memory a render holds at its peak, from the renderer's buffers (src/bounce/render/render.cpp):
// per pixel the image, which the kernels accumulate into (12 bytes), and the AOVs (20, twice:
// device buffers and image), and the EXR writer's planes (4 or 9 channels of 2 or 4 bytes, and the alpha plane);
// per path of a wavefront its rays, hits and paths (two of each: 64 + 32 + 32), its surface point
// (48) and a live flag (4). The shadow rays are traced where they are made, in render_shade: no
// buffers a light.
std::uint64_t render_bytes(std::uint64_t pixels, bool aov, bool float32) {
    const std::uint64_t chunk = std::min<std::uint64_t>(pixels, RenderOptions{}.chunk_pixels);
    const std::uint64_t channels = aov ? 9 : 4;
    const std::uint64_t per_pixel = 12 + (aov ? 40 : 0) + channels * (float32 ? 4 : 2) + 4;
    return pixels * per_pixel + chunk * 180;
}

// "37% (5 of 16 sample passes done, 12.5 M rays traced)": how far a render got.
std::string how_far(double fraction, int spp, std::size_t rays) {
    std::ostringstream s;
    s << std::fixed << std::setprecision(0) << 100 * fraction << "% ("
      << int(std::floor(fraction * spp + 1e-9)) << " of " << spp << " sample passes done, "
      << std::setprecision(1) << double(rays) / 1e6 << " M rays traced)";
    return s.str();
}

int run(const RenderArgs& a) {
    // Everything the user gave is checked before any rendering starts.
    if (a.output.empty()) bad_input("render: an output file is required (-o FILE.exr)");
    // Both outputs checked now, written to temporaries and renamed together at the end.
    OutputSet outputs({{"-o", a.output}, {"--png", a.png}});
    const ResourceLimits& lim = a.limits;
    if (a.max_depth > lim.max_depth)
        bad_input("render: --max-depth " + std::to_string(a.max_depth) + " is over the limit of " +
                  std::to_string(lim.max_depth) + " mirror bounces" +
                  raise_hint("--max-depth-limit N, at most 1000"));
    const RenderScene scene =
        a.scene.empty() ? default_render_scene() : load_render_scene(a.scene, lim);
    const int W = a.width > 0 ? a.width : scene.camera.width;
    const int H = a.height > 0 ? a.height : scene.camera.height;
    ResourceLimits render_lim = lim;  // the renderer stops short of the readers' ceiling
    render_lim.max_pixels = std::min(lim.max_pixels, kMaxRenderPixels);
    check_pixels("render: the image", std::uint64_t(W), std::uint64_t(H), render_lim,
                 lim.max_pixels > kMaxRenderPixels
                     ? std::string(" (the renderer's own ceiling)")
                     : raise_hint("--max-pixels N, at most " + std::to_string(kMaxRenderPixels) +
                                  ", the renderer's own ceiling"));
    check_buffer(
        "render: a " + std::to_string(W) + " x " + std::to_string(H) +
            " image with its wavefront buffers",
        render_bytes(std::uint64_t(W) * std::uint64_t(H), a.aov, a.float32),
        lim);
    const std::string not_written = output_note(a.output);
    const auto runtime = Runtime::open(a.device);
    RenderOptions opt;
    opt.width = a.width;
    opt.height = a.height;
    opt.spp = a.spp;
    opt.max_depth = a.max_depth;
    opt.seed = a.seed;
    opt.aov = a.aov;

    // The kernels built, and each launched once by a render of one pixel, before the timed render.
    KernelBuildStep build(*runtime, "intersect.cl, render.cl");
    Renderer renderer(runtime, scene);
    RenderOptions first = opt;
    first.width = first.height = first.spp = 1;
    renderer.render(first);
    build.done(renderer.bvh_build_seconds());
    check_interrupt("render", "before it started" + not_written);
    const bool show = progress_wanted();
    const auto t0 = std::chrono::steady_clock::now();
    // Installed always: it is where an interrupt stops the renderer, between two stages (the
    // renderer's queue is idle there and its buffers are its own, so the exception unwinds
    // cleanly).
    opt.progress = [&](double fraction, std::size_t rays) {
        check_interrupt("render", "at " + how_far(fraction, a.spp, rays) + not_written);
        if (!show) return;
        const double s =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        const double left = fraction > 0 ? s * (1 - fraction) / fraction : 0;
        std::fprintf(stderr, "render %3.0f%%  %7.1f Mrays/s  %6.1f s left %s", 100 * fraction,
                     mrays(rays, s), left, progress_end());
        std::fflush(stderr);
    };
    RenderStats st;
    const RenderImage image = renderer.render(opt, &st);
    progress_clear();
    check_interrupt("render", "after rendering, before writing" + not_written);

    write_render_exr(a.output, image, a.float32 ? ExrPixel::float32 : ExrPixel::half, a.aov);
    if (!a.png.empty()) write_render_png(a.png, image, a.exposure);
    outputs.commit();

    // Mrays/s of each kind of ray in its intersect queries, and overall against the whole render.
    // The shadow rays are traced inside the shading kernel, so they have no time of their own:
    // their rate is against the shading's time, which also holds the shading itself.
    std::cout << std::fixed << std::setprecision(3) << "render "
              << (a.scene.empty() ? "(default scene)" : a.scene) << " " << image.width << "x"
              << image.height << ", " << a.spp << " spp, max depth " << a.max_depth << ": "
              << st.seconds << " s, " << std::setprecision(1) << mrays(st.rays(), st.seconds)
              << " Mrays/s overall; camera " << st.camera_rays << " rays at "
              << mrays(st.camera_rays, st.camera_intersect) << " Mrays/s, shadow " << st.shadow_rays
              << " traced in shading at " << mrays(st.shadow_rays, st.shade + st.shadow_intersect)
              << ", mirror "
              << st.mirror_rays << " at " << mrays(st.mirror_rays, st.mirror_intersect)
              << " (intersect " << std::setprecision(3) << st.intersect() << " s of " << st.seconds
              << ") -> " << a.output << (a.png.empty() ? "" : ", " + a.png) << "\n";
    return 0;
}

}  // namespace

Command add_render(CLI::App& app) {
    auto* cmd =
        app.add_subcommand("render", "Render a scene with mirrors and highlights to OpenEXR");
    auto a = std::make_shared<RenderArgs>();
    cmd->add_option("scene", a->scene,
                    "Scene file (JSON, docs/SCENES.md); default: the built-in scene");
    cmd->add_option("-o,--output", a->output, "Output image: OpenEXR RGBA")->required();
    cmd->add_option("--png", a->png, "Also write an 8-bit sRGB PNG preview");
    cmd->add_option("--exposure", a->exposure, "Exposure of the PNG preview in stops (EV)")
        ->check(finite_number())
        ->check(CLI::Range(-64.0, 64.0))
        ->capture_default_str();
    cmd->add_option("--width", a->width, "Image width (default: the scene camera's)")
        ->check(CLI::Range(1, 16384));
    cmd->add_option("--height", a->height, "Image height (default: the scene camera's)")
        ->check(CLI::Range(1, 16384));
    cmd->add_option("--spp", a->spp, "Samples per pixel (stratified)")
        ->check(CLI::Range(1, 65536))
        ->capture_default_str();
    cmd->add_option("--max-depth", a->max_depth, "Most mirror bounces (0: no reflections)")
        ->check(CLI::Range(0, 1000))
        ->capture_default_str();
    cmd->add_option("--seed", a->seed, "Seed of the sample jitter")
        ->check(non_negative())
        ->capture_default_str();
    cmd->add_flag("--float", a->float32, "32-bit float channels (default: half)");
    cmd->add_flag("--aov", a->aov, "Also write the layers Z (depth), N (normal) and bounces");
    cmd->add_option("--device", a->device,
                    "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    add_limit_options(*cmd, a->limits);
    return {cmd, [a] { return run(*a); }};
}

}  // namespace bounce::cli
