// `bounce bench intersect`: camera rays (in 4x4-pixel tiles), their mirror reflections, diffuse
// rays from the camera hits, random rays through the scene's box and shadow rays toward a point
// light (intersect_rays.hpp), traced by bounce::Intersector on the bench scenes of
// bounce/geometry/scene_gen.hpp and on real meshes (OBJ files), beside Embree 3 tracing the same
// rays in the same run with 16-wide packets and with single rays; the BVH build times and bounce's
// BVH size; and every ray whose hit (or occlusion) disagrees with Embree's, classified.
// docs/BENCHMARKS.md ("Batch intersect") describes every figure.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <ostream>
#include <span>
#include <string>
#include <vector>

#include "bounce/core/aligned.hpp"
#include "bounce/core/runtime.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/geometry/scene_gen.hpp"
#include "intersect_rays.hpp"
#include "report.hpp"
#include "timing.hpp"

namespace bounce::bench {

// ---------------------------------------------------------------------------------------------------
// Rays.

// One ray per pixel of a width x height image through the pinhole `camera` (pixel centres, unit
// directions computed in double and rounded once, tmin 0, tmax +inf), in 4x4-pixel tile order:
// tiles row by row, and within a tile its 16 pixels row by row, so that 16 consecutive rays are one
// tile (a coherent packet). Tiles cut by the image's right or bottom border hold fewer pixels; the
// rays stay in the same order. Ray i's pixel is camera_ray_pixel(i, width, height).
// Page-aligned, as a caller who wants Intersector to run on its memory in place allocates
// (bounce/core/aligned.hpp; unaligned rays are copied through device buffers).
aligned_vector<Ray> camera_rays(const gen::Camera& camera, int width, int height);
struct Pixel {
    int x = 0, y = 0;
};
Pixel camera_ray_pixel(std::size_t i, int width, int height);

// The rays of `spawned` that are not empty (the primaries that hit something), in order, with the
// prim each one left from (its primary hit's) and the index of its primary ray.
struct Secondary {
    aligned_vector<Ray> rays;
    std::vector<std::int32_t> from_prim;
    std::vector<std::uint32_t> primary;
};
Secondary compact_secondary(std::span<const Ray> spawned, std::span<const Hit> primary_hits);

// ---------------------------------------------------------------------------------------------------
// Agreement with the peer, ray by ray.

// Two hits agree when both miss, or both hit the same prim with t within the tolerance below.
// t tolerance: |t_a - t_b| <= kAgreeRelT * max(t_a, t_b, |org|_inf / |dir|). Each float32 test's t
// is off by a few gamma(n) (n < 10: about 1e-6) of that scale for a ray that is not grazing; 1e-4
// leaves a hundredfold margin and stays far below the distance between distinct surfaces along a
// ray in the bench scenes.
inline constexpr double kAgreeRelT = 1e-4;
// The rounding band of the classification: a float32 test can round a ray to either side of a
// sphere's silhouette or a triangle's edge when the ray is within kGrazeUlps units of 2^-24 of the
// scale of the computation (docs/BENCHMARKS.md derives both bands):
//   sphere:   cos^2 of the angle between the ray and the surface at closest approach,
//             |1 - d_perp^2 / r^2| <= kGrazeUlps 2^-24 max(1, |org - centre| / r)
//             (both tests compute d_perp from org - centre less its projection on the ray, whose
//             components are rounded to 2^-24 of |org - centre|);
//   triangle: in the plane perpendicular to the ray, where the watertight test decides, the ray
//             passes within kGrazeUlps 2^-24 max(|org|, |vertices|, |vertices - org|) (inf norms)
//             of one of the projected edges (the edge functions are differences of products of
//             the vertices' coordinates relative to the origin); a ray that grazes the triangle's
//             plane sees a thin sliver and is near an edge by this measure.
inline constexpr double kGrazeUlps = 64;

enum class HitClass : std::uint8_t {
    agree,       // both miss, or the same prim at the same t
    tie,         // different prims at the same t (within kAgreeRelT): a shared edge or vertex
                 // of a mesh, or two shapes that touch; not a disagreement
    silhouette,  // hit against miss, or different prims at different t, where the nearer hit's
                 // prim is grazed within the rounding band (silhouette, edge, or parallel)
    self_hit,    // a secondary ray whose nearer hit is the prim it left from (the spawn offset did
                 // not cover that tracer's own rounding)
    t_differs,   // the same prim at different t (front against back of a sphere, say)
    other,       // none of these: an unexplained disagreement
};
inline constexpr int kHitClasses = 6;
const char* hit_class_name(HitClass c);

// Classifies bounce's hit `a` against the peer's hit `b` for `ray` (from_prim: the prim a
// secondary ray left from, or -1 for a primary ray), from the scene's shapes in double.
HitClass classify_hit(const Scene& scene, const Ray& ray, const Hit& a, const Hit& b,
                      std::int32_t from_prim);
// Whether `ray` passes within the rounding band of prim's silhouette or edge (see kGrazeUlps).
bool grazes(const Scene& scene, std::int32_t prim, const Ray& ray);

struct Agreement {
    std::size_t rays = 0;
    std::size_t count[kHitClasses] = {};                                 // by HitClass
    std::size_t bounce_hit_peer_missed = 0, peer_hit_bounce_missed = 0;  // hit against miss
    std::size_t self_hit_bounce = 0, self_hit_peer = 0;                  // who re-hit its prim
    // The first disagreements classed `other`, for the log and the JSON: ray index and both hits.
    struct Example {
        std::size_t ray = 0;
        Ray r{};
        Hit bounce{}, peer{};
    };
    std::vector<Example> examples;

    std::size_t of(HitClass c) const { return count[int(c)]; }
    // Rays whose hit disagrees: everything but agree and tie.
    std::size_t disagreements() const;
};
Agreement compare_hits(const Scene& scene, std::span<const Ray> rays, std::span<const Hit> bounce,
                       std::span<const Hit> peer, std::span<const std::int32_t> from_prim,
                       std::size_t max_examples = 8);

// Any-hit rays: the indices where the occlusion flags differ.
std::vector<std::size_t> differing_flags(std::span<const std::uint8_t> bounce,
                                         std::span<const std::uint8_t> peer);
// The agreement of occlusion flags: every ray outside `differ` agrees; ray differ[i] is classified
// from both tracers' closest hits on it within its interval (bounce[i], peer[i]) as compare_hits
// does, and where those closest hits agree or tie (the flags contradict them) it counts as other.
Agreement compare_occlusion(const Scene& scene, std::span<const Ray> rays,
                            std::span<const std::size_t> differ, std::span<const Hit> bounce,
                            std::span<const Hit> peer, std::span<const std::int32_t> from_prim,
                            std::size_t max_examples = 8);

// ---------------------------------------------------------------------------------------------------
// The bench.

struct IntersectBenchOptions {
    // Names of gen::bench_scene_names() and mesh_scene_names(). Empty: all of them in that order,
    // or none where `objs` is not empty.
    std::vector<std::string> scenes;
    std::vector<std::filesystem::path> objs;  // user meshes, after `scenes`, named by file name
    std::filesystem::path mesh_dir;           // of the named meshes; empty: default_mesh_dir()
    std::vector<RayKind> rays;                // empty: all_ray_kinds()
    int width = 1920, height = 1080;
    TimingOptions timing{0.5};
    bool embree = true;          // the Embree peer (when built with it)
    bool single_rays = true;     // Embree's rtcIntersect1 besides its packets
    std::uint64_t seed = 1;      // gen::bench_scene's seed
    std::uint64_t ray_seed = 1;  // of the diffuse and the random rays
    IntersectOptions intersect;  // bounce's chunk and leaf sizes
};
// Throws Error(Exit::bad_input) naming the option: an unknown scene, an --obj file that does not
// exist, a size outside [1, 16384] (or above 2^26 rays), a target time that is not positive.
void check_options(const IntersectBenchOptions& opt);
// The kinds a run traces (opt.rays, or all).
std::vector<RayKind> ray_kinds(const IntersectBenchOptions& opt);

// The rtcNewDevice configuration for Embree on the ISA that PoCL compiled the kernels for:
// "max_isa=avx2" where they are AVX2 (the OpenCL device's name says pthread-haswell, or
// POCL_LLVM_CPU_NAME=haswell is set, or the CPU has no AVX-512F) and the CPU has AVX2, else ""
// (Embree's best ISA). max_isa caps what Embree picks from the CPU's features; isa= would replace
// them, and on a CPU without AVX2 run AVX2 code.
std::string embree_config(const std::string& opencl_device);
// The ISA Embree runs with under `config`: the best of the CPU's (avx512, avx2, avx, sse4.2,
// sse2) that Embree 3 picks, or the one the config's isa= or max_isa= names where that is less.
std::string embree_isa(const std::string& config);

struct KindResult {
    std::string kind;        // ray_kind_name: camera, mirror, diffuse, random, shadow
    bool occlusion = false;  // shadow: any-hit flags (occluded), not closest hits
    std::uint64_t seed = 0;  // diffuse, random: the generator's seed
    bool seeded = false;
    std::size_t rays = 0;  // rays traced
    // mirror, diffuse: the camera rays that missed, left out; shadow: those and the hits whose
    // surface faces away from the light
    std::size_t compacted = 0;
    std::size_t bounce_hits = 0, peer_hits = 0;
    double bounce_kernel_s = 0;  // median of the kernels' profiling time of one intersect call
    double bounce_e2e_s = 0;     // median wall time of one Intersector::intersect call
    // Whether bounce's calls sorted the rays (IntersectOptions::order), and the median time of
    // that sort, gather and scatter, part of bounce_e2e_s.
    bool bounce_reordered = false;
    double bounce_order_s = 0;
    std::size_t bounce_repeats = 0;
    double embree16_s = 0, embree1_s = 0;  // median wall time of one pass over all rays; 0: not run
    std::size_t embree16_repeats = 0, embree1_repeats = 0;
    // The fastest repeat of each: on a shared machine a load only ever slows a run down, so the
    // best times are the other estimate of what each tracer does undisturbed.
    double bounce_e2e_min_s = 0, embree16_min_s = 0, embree1_min_s = 0;
    bool compared = false;  // agreement is against Embree's packets
    Agreement agreement;
    std::size_t embree1_differs = 0;  // rays whose rtcIntersect1 hit is not its rtcIntersect16 hit

    static double mrays(std::size_t rays, double s) { return s > 0 ? double(rays) / s * 1e-6 : 0; }
    double bounce_kernel_mrays() const { return mrays(rays, bounce_kernel_s); }
    double bounce_e2e_mrays() const { return mrays(rays, bounce_e2e_s); }
    double embree16_mrays() const { return mrays(rays, embree16_s); }
    double embree1_mrays() const { return mrays(rays, embree1_s); }
    // bounce (end to end) over Embree's packets; 0 when Embree did not run.
    double ratio_e2e() const { return embree16_s > 0 ? embree16_s / bounce_e2e_s : 0; }
    // bounce (end to end) over the faster of Embree's packets and single rays (medians).
    double ratio_e2e_fastest() const {
        const double e = embree1_s > 0 ? std::min(embree16_s, embree1_s) : embree16_s;
        return e > 0 ? e / bounce_e2e_s : 0;
    }
    double ratio_kernel() const { return embree16_s > 0 ? embree16_s / bounce_kernel_s : 0; }
    // The same ratio from the best times.
    double ratio_e2e_best() const {
        return embree16_min_s > 0 ? embree16_min_s / bounce_e2e_min_s : 0;
    }
};

struct SceneResult {
    std::string name;
    std::string source;  // "generated", or the OBJ file
    std::size_t primitives = 0, spheres = 0, triangles = 0;
    int width = 0, height = 0;
    double bounce_build_s = 0;  // Intersector::build_seconds (host BVH build)
    double bounce_setup_s = 0;  // the whole Intersector constructor (BVH, program, upload)
    std::size_t bvh_nodes = 0;
    // What the traversal reads: the 4-wide nodes and the leaf blocks (Intersector::trace_args()'
    // buffers), in bytes, and per primitive (per triangle on a mesh scene).
    std::size_t bvh_bytes = 0;
    double bvh_bytes_per_prim = 0;
    double sah_cost = 0;  // Intersector::bvh_stats().sah_cost
    Box box;              // scene_box
    Float3 light{};       // light_position(box): the shadow rays' light
    std::string program_options;
    double embree_build_s = 0;  // rtcCommitScene; 0: Embree did not run
    std::vector<KindResult> kinds;
};

struct IntersectSkip {
    std::string what;  // a scene name, "embree", "embree-single"
    std::string reason;
};

// Where and when it ran (RunInfo: device, build options, peers' build, date, other load; its
// threads are the OpenMP threads of the Embree trace loops), and every figure.
struct IntersectBenchReport : RunInfo {
    std::string embree;                     // EmbreePeer::version(), or "" when it did not run
    std::string embree_config, embree_isa;  // embree_config(device), embree_isa(that)
    IntersectBenchOptions options;
    std::vector<SceneResult> scenes;
    std::vector<IntersectSkip> skips;
};

IntersectBenchReport run_intersect_bench(Runtime& rt, const IntersectBenchOptions& opt,
                                         std::ostream& log);
// The same on given scenes (tests: small hand-made scenes); opt.scenes is ignored.
IntersectBenchReport run_intersect_bench(Runtime& rt, const IntersectBenchOptions& opt,
                                         std::span<const gen::BenchScene> scenes,
                                         std::ostream& log);

// The aligned tables: speed and build times per scene and kind beside Embree, then the agreement.
void print_intersect_bench(std::ostream& out, const IntersectBenchReport& report);
// Every figure, with the device, the build options, the date and the peers (docs/BENCHMARKS.md
// lists the keys).
nlohmann::ordered_json intersect_bench_json(const IntersectBenchReport& report);
// Written atomically (bounce::AtomicFile); throws Error(Exit::io).
void write_intersect_bench_json(const std::filesystem::path& path,
                                const IntersectBenchReport& report);

}  // namespace bounce::bench
