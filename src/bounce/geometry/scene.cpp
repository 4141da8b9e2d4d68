// Scenes: the builders that number primitives, and the helpers they share with the JSON scene
// reader (scene_json.cpp) and the OBJ reader (scene_obj.cpp), declared in scene_checks.hpp. The
// format is documented key by key in docs/SCENES.md; the limits are listed there too.
#include "bounce/geometry/scene.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string_view>
#include <system_error>
#include <utility>

#include "bounce/core/error.hpp"
#include "bounce/core/limits.hpp"
#include "bounce/geometry/scene_checks.hpp"
#include "bounce/io/input_file.hpp"

namespace bounce {

namespace scene_checks {

using json = nlohmann::json;

// The shortest text that reads back as the same double ("-1", "1e+400" is impossible here).
std::string num(double x) {
    char buf[32];
    auto r = std::to_chars(buf, buf + sizeof buf, x);
    return std::string(buf, r.ptr);
}

// OBJ tokens are arbitrary bytes: invalid UTF-8 is shown as U+FFFD rather than thrown about.
std::string quote(std::string_view s) {
    return json(std::string(s)).dump(-1, ' ', false, json::error_handler_t::replace);
}

// A JSON value as it appeared, cut short for messages.
std::string show(const json& j) {
    std::string s = j.dump();
    if (s.size() > 48) s = s.substr(0, 45) + "...";
    return s;
}

const char* kind(const json& j) {
    static constexpr std::pair<json::value_t, const char*> kNames[] = {
        {json::value_t::null, "null"},        {json::value_t::boolean, "a boolean"},
        {json::value_t::string, "a string"},  {json::value_t::array, "an array"},
        {json::value_t::object, "an object"}, {json::value_t::binary, "binary"},
        {json::value_t::discarded, "nothing"}};
    for (const auto& [type, name] : kNames)
        if (j.type() == type) return name;
    return "a number";  // the three number types
}

// "shapes[3]" + ".radius" for a JSON path, "generated" + ": radius" otherwise: the prefix that
// Scene's builders put before the field they reject.
std::string field(const std::string& where, std::string_view name) {
    if (where.rfind("shapes[", 0) == 0) return where + "." + std::string(name);
    return where + ": " + std::string(name);
}

// ---- values checked once, for the builders and the reader alike ------------------------------

bool coordinate_ok(double x) { return std::isfinite(x) && std::fabs(x) <= kMaxCoordinate; }

std::string coordinate_rule() { return "a finite number with |x| <= " + num(kMaxCoordinate); }

void check_point(const Float3& p, const std::string& where, std::string_view name) {
    for (int k = 0; k < 3; ++k)
        if (!coordinate_ok(p[k]))
            bad_input(field(where, name) + "[" + std::to_string(k) + "] must be " +
                      coordinate_rule() + ", got " + num(p[k]));
}

void check_radius(double r, const std::string& where) {
    if (!(r > 0)) bad_input(field(where, "radius") + " must be > 0, got " + num(r));
    if (!(r >= kMinRadius && r <= kMaxCoordinate))
        bad_input(field(where, "radius") + " must be in [" + num(kMinRadius) + ", " +
                  num(kMaxCoordinate) + "], got " + num(r));
}

// n / |n| in double, scaled first so that neither tiny nor huge components under/overflow.
std::array<double, 3> normalized(std::array<double, 3> n) {
    for (double c : n)
        if (!std::isfinite(c)) return {0, 0, 0};
    double m = std::max({std::fabs(n[0]), std::fabs(n[1]), std::fabs(n[2])});
    if (!(m > 0)) return {0, 0, 0};
    for (auto& c : n) c /= m;
    double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (auto& c : n) c /= len;
    return n;
}

// Reads at most `cap` bytes of a regular file, without a leading UTF-8 byte order mark; more is an
// error. Never sizes an allocation by what
// the file system claims, and refuses a FIFO or a device (InputFile) rather than block or read on.
std::string read_capped(const std::filesystem::path& file, std::uintmax_t cap, const char* what) {
    std::error_code ec;
    auto st = std::filesystem::status(file, ec);
    if (ec || !std::filesystem::exists(st))
        bad_input(file.string() + ": cannot read " + what + ": " +
                  (ec ? ec.message() : std::string("no such file")));
    if (std::filesystem::is_directory(st))
        bad_input(file.string() + ": is a directory, expected " + what);
    const InputFile in(file, what);
    std::string text;
    char buf[1 << 16];
    for (;;) {
        const ssize_t n = ::read(in.fd(), buf, sizeof buf);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0)
            bad_input(file.string() + ": read error in " + what + " (" + std::strerror(errno) +
                      ")");
        if (n == 0) break;
        text.append(buf, std::size_t(n));
        if (text.size() > cap)
            bad_input(file.string() + ": larger than the limit of " + std::to_string(cap) +
                      " bytes for " + what +
                      raise_hint("--max-buffer-mb N: a scene file may hold 1/64 of it, an OBJ "
                                 "file 1/2"));
    }
    // A UTF-8 byte order mark, which some editors write, is not part of the text.
    if (text.starts_with("\xEF\xBB\xBF")) text.erase(0, 3);
    return text;
}

}  // namespace scene_checks

using namespace scene_checks;

namespace {

std::int32_t next_prim(const Scene& s, std::size_t count, const std::string& where) {
    std::size_t first = s.primitive_count();
    if (count > std::size_t(std::numeric_limits<std::int32_t>::max()) - first)
        bad_input(where + ": the scene would have more than 2^31 - 1 primitives");
    return std::int32_t(first);
}

}  // namespace

// ---- Scene -------------------------------------------------------------------------------------

void Scene::add_sphere(Float3 center, float radius, std::string where) {
    check_point(center, where, "center");
    check_radius(radius, where);
    std::int32_t id = next_prim(*this, 1, where);
    shapes.push_back(ShapeInfo{ShapeType::sphere, id, 1, spheres.size(), std::move(where), {}});
    spheres.push_back(Sphere{center, radius, id});
}

void Scene::add_plane(Float3 point, Float3 normal, std::string where) {
    check_point(point, where, "point");
    auto u = normalized({normal[0], normal[1], normal[2]});
    if (u[0] == 0 && u[1] == 0 && u[2] == 0)
        bad_input(field(where, "normal") + " must be a finite nonzero vector, got [" +
                  num(normal[0]) + ", " + num(normal[1]) + ", " + num(normal[2]) + "]");
    std::int32_t id = next_prim(*this, 1, where);
    shapes.push_back(ShapeInfo{ShapeType::plane, id, 1, planes.size(), std::move(where), {}});
    planes.push_back(Plane{point, {float(u[0]), float(u[1]), float(u[2])}, id});
}

void Scene::add_mesh(TriangleMesh mesh, std::string where) {
    if (mesh.positions.size() % 3 != 0)
        bad_input(where + ": mesh positions must be x, y, z triples, got " +
                  std::to_string(mesh.positions.size()) + " floats");
    if (mesh.indices.size() % 3 != 0)
        bad_input(where + ": mesh indices must be triples, got " +
                  std::to_string(mesh.indices.size()));
    if (mesh.indices.empty()) bad_input(where + ": a mesh needs at least one triangle");
    const std::size_t nv = mesh.positions.size() / 3;
    for (std::size_t i = 0; i < mesh.positions.size(); ++i)
        if (!coordinate_ok(mesh.positions[i]))
            bad_input(where + ": vertex " + std::to_string(i / 3) + " coordinate " +
                      std::to_string(i % 3) + " must be " + coordinate_rule() + ", got " +
                      num(mesh.positions[i]));
    for (std::size_t i = 0; i < mesh.indices.size(); ++i)
        if (mesh.indices[i] >= nv)
            bad_input(where + ": triangle " + std::to_string(i / 3) + " refers to vertex " +
                      std::to_string(mesh.indices[i]) + " of " + std::to_string(nv));
    const std::size_t n = mesh.triangle_count();
    std::int32_t id = next_prim(*this, n, where);
    mesh.first_prim = id;
    shapes.push_back(
        ShapeInfo{ShapeType::mesh, id, std::int32_t(n), meshes.size(), std::move(where), {}});
    meshes.push_back(std::move(mesh));
}

std::size_t Scene::primitive_count() const {
    if (shapes.empty()) return 0;
    return std::size_t(shapes.back().first_prim) + std::size_t(shapes.back().prim_count);
}

std::size_t Scene::triangle_count() const {
    std::size_t n = 0;
    for (const auto& m : meshes) n += m.triangle_count();
    return n;
}

const ShapeInfo& Scene::shape_of(std::int32_t prim) const {
    if (prim < 0 || std::size_t(prim) >= primitive_count())
        throw std::out_of_range("primitive id " + std::to_string(prim) + " is not in the scene (" +
                                std::to_string(primitive_count()) + " primitives)");
    // The last shape whose first id is <= prim: shapes are in id order.
    auto it = std::upper_bound(shapes.begin(), shapes.end(), prim,
                               [](std::int32_t p, const ShapeInfo& s) { return p < s.first_prim; });
    return *(it - 1);
}

}  // namespace bounce
