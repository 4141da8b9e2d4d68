// `bounce render`: a scene (or the built-in default) rendered by the wavefront renderer to an
// OpenEXR image, with an optional sRGB PNG preview.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "bounce/error.hpp"
#include "bounce/render.hpp"
#include "bounce/render_scene.hpp"
#include "commands.hpp"

namespace bounce::cli {

namespace {

struct RenderArgs {
    std::string scene, output, png, device;
    double exposure = 0;
    int width = 0, height = 0, spp = 1, max_depth = 4;
    std::uint64_t seed = 0;
    bool float32 = false, aov = false;
};

double mrays(std::size_t rays, double seconds) {
    return seconds > 0 ? double(rays) / seconds / 1e6 : 0;
}

int run(const RenderArgs& a) {
    // Everything the user gave is checked before any rendering starts.
    const RenderScene scene = a.scene.empty() ? default_render_scene() : load_render_scene(a.scene);
    if (a.output.empty()) bad_input("render: an output file is required (-o FILE.exr)");
    Renderer renderer(Runtime::open(a.device), scene);

    RenderOptions opt;
    opt.width = a.width;
    opt.height = a.height;
    opt.spp = a.spp;
    opt.max_depth = a.max_depth;
    opt.seed = a.seed;
    opt.aov = a.aov;
    const bool tty = isatty(STDERR_FILENO);
    const auto t0 = std::chrono::steady_clock::now();
    if (tty)
        opt.progress = [t0](double fraction, std::size_t rays) {
            const double s =
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            const double left = fraction > 0 ? s * (1 - fraction) / fraction : 0;
            std::fprintf(stderr, "\rrender %3.0f%%  %7.1f Mrays/s  %6.1f s left ", 100 * fraction,
                         mrays(rays, s), left);
            std::fflush(stderr);
        };
    RenderStats st;
    const RenderImage image = renderer.render(opt, &st);
    if (tty) std::fprintf(stderr, "\r%60s\r", "");

    write_render_exr(a.output, image, a.float32 ? ExrPixel::float32 : ExrPixel::half, a.aov);
    if (!a.png.empty()) write_render_png(a.png, image, a.exposure);

    // Mrays/s of each kind of ray in its intersect queries, and overall against the whole render.
    std::cout << std::fixed << std::setprecision(3) << "render "
              << (a.scene.empty() ? "(default scene)" : a.scene) << " " << image.width << "x"
              << image.height << ", " << a.spp << " spp, max depth " << a.max_depth << ": "
              << st.seconds << " s, " << std::setprecision(1) << mrays(st.rays(), st.seconds)
              << " Mrays/s overall; camera " << st.camera_rays << " rays at "
              << mrays(st.camera_rays, st.camera_intersect) << " Mrays/s, shadow " << st.shadow_rays
              << " at " << mrays(st.shadow_rays, st.shadow_intersect) << ", mirror "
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
    cmd->add_option("--seed", a->seed, "Seed of the sample jitter")->capture_default_str();
    cmd->add_flag("--float", a->float32, "32-bit float channels (default: half)");
    cmd->add_flag("--aov", a->aov, "Also write the layers Z (depth), N (normal) and bounces");
    cmd->add_option("--device", a->device,
                    "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    return {cmd, [a] { return run(*a); }};
}

}  // namespace bounce::cli
