// What the scene builders (scene.cpp), the JSON scene reader (scene_json.cpp) and the OBJ reader
// (scene_obj.cpp) share: the limits of docs/SCENES.md ("Limits"), the formatting of messages, and
// the checks of values made once for the builders and the readers alike. Not part of the scene API.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "bounce/geometry/scene.hpp"

namespace bounce::scene_checks {

// Every coordinate, radius and transformed vertex: squared distances between such points (< 1.2e31)
// stay seven orders of magnitude below FLT_MAX, so the intersection tests' products cannot
// overflow.
inline constexpr double kMaxCoordinate = 1e15;
// A radius's square must be a normal float (> 1.2e-38) with room to spare.
inline constexpr double kMinRadius = 1e-15;
// tinyobjloader's ear clipping takes time quadratic in a polygon's vertices (16,000 take 1.6 s
// here, a million would take hours); at 256 it costs about 2 us a triangle, like a triangle line.
inline constexpr std::size_t kMaxFaceVertices = 256;

// Against exhaustion by a hostile or mistaken file: SceneOptions' limits, and two fixed ones.
struct Limits {
    std::uintmax_t max_scene_bytes;  // the JSON file
    std::size_t max_triangles;       // all meshes of a scene together
    std::uintmax_t max_obj_bytes;    // each OBJ file's text
    std::uintmax_t max_mesh_bytes;   // reading each OBJ file (limits.hpp: obj_load_bytes)
    int max_depth = 64;              // JSON nesting; a scene needs 6 levels

    explicit Limits(const SceneOptions& o)
        : max_scene_bytes(o.max_file_bytes),
          max_triangles(o.max_triangles),
          max_obj_bytes(o.max_obj_bytes),
          max_mesh_bytes(o.max_mesh_bytes) {}
};

// The shortest text that reads back as the same double ("-1", "1e+400" is impossible here).
std::string num(double x);
// OBJ tokens are arbitrary bytes: invalid UTF-8 is shown as U+FFFD rather than thrown about.
std::string quote(std::string_view s);
// A JSON value as it appeared, cut short for messages.
std::string show(const nlohmann::json& j);
// What a JSON value is, for messages ("an array", "a number").
const char* kind(const nlohmann::json& j);
// "shapes[3]" + ".radius" for a JSON path, "generated" + ": radius" otherwise: the prefix that
// Scene's builders put before the field they reject.
std::string field(const std::string& where, std::string_view name);

bool coordinate_ok(double x);
std::string coordinate_rule();
void check_point(const Float3& p, const std::string& where, std::string_view name);
void check_radius(double r, const std::string& where);
// n / |n| in double, scaled first so that neither tiny nor huge components under/overflow.
std::array<double, 3> normalized(std::array<double, 3> n);

// Reads at most `cap` bytes of a file; more is an error. Works for pipes too, and never sizes an
// allocation by what the file system claims.
std::string read_capped(const std::filesystem::path& file, std::uintmax_t cap, const char* what);

// An OBJ file's mesh under `limits`, with at most `max_triangles` triangles (scene_obj.cpp).
TriangleMesh load_obj_limited(const std::filesystem::path& file, const Limits& limits,
                              std::size_t max_triangles);

}  // namespace bounce::scene_checks
