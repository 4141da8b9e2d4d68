// Generated scenes: closed meshes for the intersection tests (an icosphere, a cube, a torus of any
// size) and the named scenes of `bounce bench intersect`, each with a camera that frames it. Every
// generator is deterministic; the random ones take a seed and give the same spheres for the same
// seed on every machine (SplitMix64 and plain arithmetic, no std::*_distribution). The meshes use
// the C library's sin and cos, so another libm may move a vertex by an ulp.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "bounce/geometry/scene.hpp"

namespace bounce::gen {

// Where a mesh generator puts its shape: p_world = center + scale * p_unit, computed in double and
// rounded once to float. The tests run the same mesh at scales 1e-3, 1 and 1e4.
struct Placement {
    double scale = 1;
    std::array<double, 3> center{0, 0, 0};
};

// --- Closed meshes (every edge shared by exactly two triangles with opposite orientation; the
// triangles wind counter-clockwise seen from outside, so the geometric normal (p1-p0)x(p2-p0)
// points out). Vertices are shared: no duplicated positions, no cracks.

// An icosahedron subdivided `subdivisions` times (each step splits a triangle into four and pushes
// the new vertices onto the unit sphere): 20 * 4^subdivisions triangles, 10 * 4^s + 2 vertices.
// subdivisions in [0, 8] (at most 1,310,720 triangles).
TriangleMesh icosphere_mesh(int subdivisions, Placement at = {});
// The cube [-1, 1]^3: 8 vertices, 12 triangles.
TriangleMesh cube_mesh(Placement at = {});
// A torus in the xy plane around the z axis (major radius 1, minor radius `minor`, in (0, 1)) on
// a grid of `major_segments` x `minor_segments` quads, 2 triangles each, with a wrapped vertex
// grid. Both counts >= 3.
TriangleMesh torus_mesh(int major_segments, int minor_segments, double minor = 0.25,
                        Placement at = {});
// A closed mesh of at least `triangles` triangles: a torus of minor radius 1/4 on a grid of about
// square quads, n = max(3, ceil(sqrt(triangles / 8))) around the tube and ceil(triangles / 2n)
// along it, so fewer than triangles + 2n (under 1% more from 5000 up). triangles in [18, 2^31].
// closed_mesh(100'000): 447 x 112 quads, 100,128 triangles.
TriangleMesh closed_mesh(std::size_t triangles, Placement at = {});

// The same as one-shape scenes (add_mesh, "generated").
Scene icosphere(int subdivisions, Placement at = {});
Scene cube(Placement at = {});
Scene closed(std::size_t triangles = 100'000, Placement at = {});

// --- Bench scenes

// A pinhole camera: eye, the point it looks at, the up vector, the vertical field of view in
// degrees. Framed for a 1920x1080 image (aspect 16:9).
struct Camera {
    Float3 eye{};
    Float3 look_at{};
    Float3 up{0, 1, 0};
    float vfov_degrees = 45;
};

struct BenchScene {
    std::string name;
    Scene scene;
    Camera camera;
};

// The bench scenes, spheres only or triangles only (no infinite planes: Embree, the bench's peer,
// has none):
//   "spheres-10"    10 spheres in a ring
//   "spheres-1000"  1000 spheres of random radii in a box (seeded)
//   "heightfield"   a 512 x 512 vertex terrain, sum of sines: 522,242 triangles
//   "mesh-2m"       a closed torus-knot tube of 2,000,000 triangles
// Throws Error(Exit::bad_input) naming the valid names for an unknown one.
BenchScene bench_scene(std::string_view name, std::uint64_t seed = 1);
// The valid names, in the order above.
const std::vector<std::string>& bench_scene_names();

// The parts of the bench scenes, for tests that want other sizes.
Scene spheres(std::size_t count, std::uint64_t seed);  // count == 10: the fixed ring
// A (nx x nz) vertex grid over [-1, 1]^2 in x and z, y = a smooth sum of sines (|y| <= 0.25):
// 2 (nx-1)(nz-1) triangles. nx, nz >= 2.
TriangleMesh heightfield_mesh(int nx, int nz, Placement at = {});
// A tube of radius `tube` around a (p, q) torus knot, on `along` x `around` quads (closed: the
// tube wraps around itself and along the knot). along, around >= 3; p, q coprime.
TriangleMesh torus_knot_mesh(int along, int around, int p = 2, int q = 3, double tube = 0.15,
                             Placement at = {});

}  // namespace bounce::gen
