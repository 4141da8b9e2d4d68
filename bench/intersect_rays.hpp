// The ray kinds and the mesh scenes of `bounce bench intersect` (intersect_bench.hpp): which kinds
// a run traces, the generators of its diffuse, random and shadow rays (seeded, the same rays on
// every machine: SplitMix64 and the C library's sin, cos and sqrt), the bounds and the light they
// are placed by, and the bench scenes made from OBJ files with a camera that frames them.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "bounce/core/aligned.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/geometry/scene_gen.hpp"

namespace bounce::bench {

// camera: one ray per pixel in 4x4 tiles (camera_rays); mirror: their mirror reflections at the
// hits; diffuse: one cosine-distributed direction about the normal at each camera hit; random:
// origins uniform in the scene's box grown by 10%, directions uniform on the sphere; shadow:
// any-hit rays from each camera hit toward a point light.
enum class RayKind : std::uint8_t { camera, mirror, diffuse, random, shadow };
const char* ray_kind_name(RayKind k);
const std::vector<RayKind>& all_ray_kinds();  // in the order above
// "camera,mirror,shadow" (commas, any order, each once at most) into kinds, in all_ray_kinds()'
// order. Throws Error(Exit::bad_input) naming an unknown kind and listing the valid ones.
std::vector<RayKind> parse_ray_kinds(std::string_view list);

// An axis-aligned box in double.
struct Box {
    std::array<double, 3> lo{}, hi{};
    std::array<double, 3> centre() const;
    double extent() const;  // the longest side
};
// The bounds of the scene's spheres and triangles (planes are infinite and left out). Throws
// Error(Exit::bad_input) for a scene without either.
Box scene_box(const Scene& scene);
// The box scaled about its centre by 1 + fraction in every axis (0.1: 10% larger sides).
Box grown(const Box& box, double fraction);

// The direction at uniforms (u1, u2) in [0, 1)^2 of the cosine-weighted distribution about the
// unit normal n (Malley: a uniform point of the unit disc lifted onto the hemisphere), in double.
std::array<double, 3> cosine_direction(const float n[3], double u1, double u2);

// The rays of each kind. `mirror` are the compacted mirror rays of the camera hits (Secondary of
// intersect_bench.hpp's compact_secondary: rays, the prim each left, its camera ray) and `at` the
// surface points of all camera rays (Intersector::surface), at[mirror.primary[i]] the point
// mirror ray i leaves.

// Ray i: mirror ray i's origin (spawn_reflected's offset along the normal, on the side it faces,
// which is the side every direction here leaves by) and interval, its direction drawn with
// cosine_direction about that normal from SplitMix64{seed}, two uniforms a ray in order, rounded
// to float.
aligned_vector<Ray> diffuse_rays(std::span<const Ray> mirror,
                                 std::span<const std::uint32_t> primary,
                                 std::span<const SurfacePoint> at, std::uint64_t seed);
// `count` rays with origins uniform in `box` and directions uniform on the unit sphere (z and the
// azimuth uniform), three then two uniforms a ray from SplitMix64{seed}, tmin 0, tmax +inf.
aligned_vector<Ray> random_rays(const Box& box, std::size_t count, std::uint64_t seed);

// The point light of the shadow rays: 1.5 extents above the box's centre along +y (the up of every
// bench camera).
Float3 light_position(const Box& box);
// Of the mirror rays, those whose surface faces the light (the light strictly on the side the
// normal faces, as a renderer traces them): from the same origin toward `light`, unit direction
// rounded once, tmin 0, tmax the distance to the light less 1e-4 of it. `kept` gets the index
// into the mirror rays of each shadow ray.
struct ShadowRays {
    aligned_vector<Ray> rays;
    std::vector<std::uint32_t> kept;
};
ShadowRays shadow_rays(std::span<const Ray> mirror, std::span<const std::uint32_t> primary,
                       std::span<const SurfacePoint> at, Float3 light);

// --- Mesh scenes

// The named real meshes: "teapot", "bunny", "sponza" (teapot.obj, stanford-bunny.obj,
// sponza-dabrovic.obj).
const std::vector<std::string>& mesh_scene_names();
// The file of a mesh scene name in `dir`, or "" for a name that is not one.
std::filesystem::path mesh_scene_file(std::string_view name, const std::filesystem::path& dir);
// Where the real meshes are by default: $BOUNCE_MESH_DIR, else ../shared/meshes (relative to the
// current directory).
std::filesystem::path default_mesh_dir();
// A pinhole camera (vfov 45, up +y) looking at the box's centre from the direction (1, 0.6, 1.6)
// (normalized), as close as it can be with every corner of the box inside an image of the given
// aspect: the box fills the image.
gen::Camera framing_camera(const Box& box, double aspect);
// The OBJ file's triangles (load_obj: its errors name the file and line) as a one-mesh scene, with
// framing_camera.
gen::BenchScene mesh_bench_scene(const std::string& name, const std::filesystem::path& file,
                                 double aspect);

}  // namespace bounce::bench
