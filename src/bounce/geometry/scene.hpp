// The shapes of a scene: spheres, infinite planes and triangle meshes, as the JSON scene format
// describes them (docs/SCENES.md), and the primitive ids that intersection queries report.
//
// Primitive ids follow the order of the file: shape k's primitives take the ids after those of
// shapes 0..k-1; a sphere or a plane is one primitive, a mesh one primitive per triangle.
#pragma once

#include <algorithm>
#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "bounce/core/limits.hpp"

namespace bounce {

using Float3 = std::array<float, 3>;

enum class ShapeType : std::uint8_t { sphere, plane, mesh };

struct Sphere {
    Float3 center{};
    float radius = 0;  // > 0
    std::int32_t prim = -1;
};

struct Plane {
    Float3 point{};
    Float3 normal{};  // unit length (normalized in double when loaded)
    std::int32_t prim = -1;
};

// The point of a plane nearest the world origin, q' = ((q.n) / (n.n)) n in double, rounded to
// float: the intersection test measures from it (kernels/geometry/plane.cl), so that a point the
// user put far along the plane adds no rounding to rays near the origin (docs/ACCURACY.md §15.2).
inline Float3 plane_anchor(const Plane& p) {
    const double nx = p.normal[0], ny = p.normal[1], nz = p.normal[2];
    const double k = (double(p.point[0]) * nx + double(p.point[1]) * ny + double(p.point[2]) * nz) /
                     (nx * nx + ny * ny + nz * nz);
    return {float(k * nx), float(k * ny), float(k * nz)};
}
// The plane's offset q.n (its equation x.n = q.n) in long double, as the sum of two floats
// {hi, lo}, hi = q.n rounded: the intersection test's numerator q.n - o.n in double from it is
// exact to 2^-52 of |q.n| + sum|o_i n_i| wherever the user put q (docs/ACCURACY.md §15.2).
inline std::array<float, 2> plane_offset(const Plane& p) {
    const long double k = (long double)p.point[0] * p.normal[0] +
                          (long double)p.point[1] * p.normal[1] +
                          (long double)p.point[2] * p.normal[2];
    const float hi = float(k);
    return {hi, float(k - hi)};
}

// Triangles in world space (any transform already applied). Triangle i has the vertices
// indices[3i], indices[3i+1], indices[3i+2] and the primitive id first_prim + i.
struct TriangleMesh {
    std::vector<float> positions;        // x, y, z per vertex
    std::vector<std::uint32_t> indices;  // 3 per triangle, each < positions.size() / 3
    std::int32_t first_prim = -1;
    std::size_t triangle_count() const { return indices.size() / 3; }
};

// One entry of "shapes", in file order.
struct ShapeInfo {
    ShapeType type = ShapeType::sphere;
    std::int32_t first_prim = 0;
    std::int32_t prim_count = 0;
    std::size_t index = 0;  // into spheres, planes or meshes, by type
    std::string where;      // the JSON path ("shapes[3]") or "generated", for messages
    std::string name;       // "name" from the file, or ""
};

struct Scene {
    std::vector<ShapeInfo> shapes;
    std::vector<Sphere> spheres;
    std::vector<Plane> planes;
    std::vector<TriangleMesh> meshes;

    // Builders that keep the primitive ids in order; they check their arguments (finite values, r >
    // 0, a nonzero normal, indices in range) and throw Error(Exit::bad_input) naming `where`.
    void add_sphere(Float3 center, float radius, std::string where = "generated");
    void add_plane(Float3 point, Float3 normal, std::string where = "generated");
    void add_mesh(TriangleMesh mesh, std::string where = "generated");

    std::size_t primitive_count() const;
    std::size_t triangle_count() const;
    // The entry of `shapes` that primitive `prim` belongs to; throws std::out_of_range.
    const ShapeInfo& shape_of(std::int32_t prim) const;
};

// Limits against exhaustion, and the keys that another layer of the format (the renderer's) reads
// itself: they are accepted here and left to the caller.
struct SceneOptions {
    std::uintmax_t max_file_bytes = std::uintmax_t(64) << 20;  // the scene JSON
    std::size_t max_triangles = 50'000'000;                    // all meshes together
    std::uintmax_t max_obj_bytes = std::uintmax_t(2) << 30;    // each OBJ file's text
    std::uintmax_t max_mesh_bytes = std::uintmax_t(4) << 30;   // reading each OBJ file
    std::vector<std::string> extra_top_keys, extra_shape_keys;
};

// The scene readers' share of the command's limits (src/bounce/core/limits.hpp): the JSON and OBJ text
// held in memory under the buffer limit, and the triangle limit.
inline SceneOptions scene_options(const ResourceLimits& limits) {
    SceneOptions o;
    o.max_file_bytes = limits.max_json_bytes();
    o.max_obj_bytes = limits.max_obj_bytes();
    o.max_mesh_bytes = limits.max_buffer_bytes;
    o.max_triangles = std::size_t(std::min<std::uint64_t>(limits.max_triangles, SIZE_MAX));
    return o;
}

// Reads a scene file. Every error throws Error(Exit::bad_input) with the file's path and the JSON
// path of the bad value ("scene.json: shapes[3].radius must be > 0, got -1"), or for a mesh the OBJ
// file and its line. OBJ paths are relative to the scene file's directory.
Scene load_scene(const std::filesystem::path& file, const SceneOptions& options = {});
// The same from a parsed document; `file` names it in messages and anchors relative OBJ paths.
Scene parse_scene(const nlohmann::json& doc, const std::filesystem::path& file,
                  const SceneOptions& options = {});

// Reads and parses a scene file as load_scene does (size cap, duplicate keys refused, positions of
// syntax errors and overflowing numbers as file:line:col), without interpreting it: for layers of
// the format that read their own keys (the renderer's) before handing the document to parse_scene.
nlohmann::json read_scene_json(const std::filesystem::path& file, const SceneOptions& options = {});

// Reads a Wavefront OBJ file's triangles (polygons are fan-triangulated by tinyobjloader) into a
// mesh, with no transform. Errors name the file and, where the reader says, the line.
TriangleMesh load_obj(const std::filesystem::path& file);

}  // namespace bounce
