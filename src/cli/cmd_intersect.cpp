// `bounce intersect`: closest-hit or any-hit queries of a ray buffer (.npy float32, (n, 6) origin and
// direction, or (n, 8) with tmin and tmax) against a JSON scene, written as a .npy of hit records.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <limits>
#include <optional>

#include "bounce/core/aligned.hpp"
#include "bounce/core/error.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/io/atomic_file.hpp"
#include "bounce/io/npy.hpp"
#include "bounce/geometry/scene.hpp"
#include "commands.hpp"
#include "first_run.hpp"

namespace bounce::cli {

namespace {

// The record of one hit, as bounce::Hit lays it out (checked below).
constexpr const char* kHitDescr = "[('t', '<f4'), ('prim', '<i4'), ('u', '<f4'), ('v', '<f4')]";
static_assert(offsetof(Hit, t) == 0 && offsetof(Hit, prim) == 4 && offsetof(Hit, u) == 8 &&
              offsetof(Hit, v) == 12 && sizeof(Hit) == 16);

struct IntersectArgs {
    std::string scene, rays, output, device;
    bool any_hit = false;
    std::size_t chunk = std::size_t(1) << 20;
    ResourceLimits limits;
};

// The column count of a ray file: 6 or 8, from its header, before the exact size check.
std::size_t ray_columns(const MappedNpy& npy) {
    const auto& shape = npy.header().shape;
    if (shape.size() == 2 && (shape[1] == 6 || shape[1] == 8)) return std::size_t(shape[1]);
    bad_input(npy.path().string() + ": holds an array of shape " + npy_shape_string(shape) +
              "; expected float32 rays of shape (n, 6) (origin, direction) or (n, 8) (origin, "
              "direction, tmin, tmax)");
}

int run(const IntersectArgs& a) {
    MappedNpy in(a.rays);
    const std::size_t cols = ray_columns(in);
    in.require_f32(cols);
    const std::size_t n = in.rows();

    Scene scene = load_scene(a.scene, scene_options(a.limits));
    if (!a.output.empty()) check_output_target(a.output);  // before the work, not once it is done
    IntersectOptions opt;
    opt.chunk_rays = a.chunk;
    const auto runtime = Runtime::open(a.device);
    // The kernel built, and launched once on one packet of rays, before the timed queries.
    KernelBuildStep build(*runtime, "intersect.cl");
    Intersector tracer(runtime, scene, opt);
    {
        aligned_vector<Ray> first(16, Ray{{0, 0, 0}, 0, {0, 0, 1}, 1});
        aligned_vector<Hit> first_hits(first.size());
        tracer.intersect(first, first_hits, a.any_hit ? Query::any : Query::closest);
    }
    build.done(tracer.build_seconds());

    std::optional<NpyWriter> out;
    if (!a.output.empty()) out.emplace(a.output, kHitDescr, n, sizeof(Hit));

    // Blocks of rays are converted to bounce::Ray and traced; hits go straight into the output's
    // mapping, so memory stays bounded by the block whatever the file size.
    const std::size_t block = std::max<std::size_t>(a.chunk, 1);
    aligned_vector<Ray> rays(std::min(block, n));
    aligned_vector<Hit> scratch(out ? 0 : std::min(block, n));
    const std::span<const float> f = in.floats();
    IntersectStats total;
    const bool show = progress_wanted();
    for (std::size_t first = 0; first < n; first += block) {
        if (interrupt_signal())
            check_interrupt("intersect", "after " + std::to_string(first) + " of " +
                                             std::to_string(n) + " rays" +
                                             output_note(out ? a.output : std::string()));
        if (show)
            std::fprintf(stderr, "intersect %3.0f%%  %zu of %zu rays %s",
                         100.0 * double(first) / double(n), first, n, progress_end());
        const std::size_t count = std::min(block, n - first);
        for (std::size_t i = 0; i < count; ++i) {
            const float* r = &f[(first + i) * cols];
            rays[i] = Ray{{r[0], r[1], r[2]},
                          cols == 8 ? r[6] : 0.0f,
                          {r[3], r[4], r[5]},
                          cols == 8 ? r[7] : std::numeric_limits<float>::infinity()};
        }
        std::span<Hit> hits =
            out ? std::span<Hit>(reinterpret_cast<Hit*>(out->bytes().data()) + first, count)
                : std::span<Hit>(scratch.data(), count);
        const IntersectStats s = tracer.intersect(std::span<const Ray>(rays.data(), count), hits,
                                                  a.any_hit ? Query::any : Query::closest);
        total.rays += s.rays;
        total.hits += s.hits;
        total.chunks += s.chunks;
        total.kernel_seconds += s.kernel_seconds;
        total.wall_seconds += s.wall_seconds;
        in.release(first, count);
        if (out) out->release(first, count);
    }
    progress_clear();
    // A file shortened within its last page reads zeros rather than faulting: compare sizes.
    in.require_unchanged();
    check_interrupt("intersect", "before writing" + output_note(out ? a.output : std::string()));
    if (out) out->commit();

    const auto mrays = [](std::size_t rays, double s) { return s > 0 ? double(rays) / s / 1e6 : 0; };
    std::cout << std::fixed << std::setprecision(3) << "intersect (" << (a.any_hit ? "any" : "closest")
              << " hit): " << n << " rays from " << a.rays << " against " << a.scene << " ("
              << scene.primitive_count() << " primitives: " << scene.spheres.size() << " spheres, "
              << scene.planes.size() << " planes, " << scene.triangle_count() << " triangles)"
              << (out ? " -> " + a.output : std::string()) << "\n"
              << "  program options: " << tracer.program_options() << "\n"
              << "  BVH: " << tracer.bvh_nodes() << " nodes, built in " << tracer.build_seconds()
              << " s\n"
              << "  hits: " << total.hits << " of " << total.rays << "\n"
              << std::setprecision(1) << "  kernel " << total.kernel_seconds * 1e3 << " ms, "
              << mrays(total.rays, total.kernel_seconds) << " Mrays/s; end to end "
              << total.wall_seconds * 1e3 << " ms, " << mrays(total.rays, total.wall_seconds)
              << " Mrays/s\n";
    return 0;
}

}  // namespace

Command add_intersect(CLI::App& app) {
    auto* cmd = app.add_subcommand(
        "intersect",
        "Trace a buffer of rays against a scene: the closest hit (or any hit) of each ray");
    auto a = std::make_shared<IntersectArgs>();
    cmd->add_option("--scene", a->scene, "Scene file (JSON, docs/SCENES.md)")->required();
    cmd->add_option("--rays", a->rays,
                    "Rays: .npy float32 (n, 6) origin, direction; or (n, 8) with tmin, tmax")
        ->required();
    cmd->add_option("-o,--output", a->output,
                    "Hits: .npy of records (t <f4, prim <i4, u <f4, v <f4); t = inf and prim = -1 "
                    "for a miss");
    cmd->add_flag("--any-hit", a->any_hit, "Any hit in [tmin, tmax] (shadow rays), not the closest");
    cmd->add_option("--device", a->device,
                    "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    // At least a packet: the kernel traces 16 consecutive rays together.
    cmd->add_option("--chunk", a->chunk, "Rays per device chunk (at least 16)")
        ->check(CLI::Range(std::size_t(16), std::size_t(1) << 26))
        ->capture_default_str();
    add_limit_options(*cmd, a->limits);
    return {cmd, [a] { return run(*a); }};
}

}  // namespace bounce::cli
