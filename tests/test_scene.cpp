// Scene files (JSON + OBJ) and the scene generators: good scenes load with the right primitive ids
// and transforms, every bad input gets Error(bad_input) naming the file and the JSON path or OBJ
// line, and the generated meshes are closed, outward-wound, counted and deterministic.
#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "bounce/core/error.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/geometry/scene_gen.hpp"
#include "support.hpp"

using bounce::Error;
using bounce::Exit;
using bounce::Float3;
using bounce::Scene;
using bounce::ShapeType;
using bounce::TriangleMesh;
using bounce::test::TempDir;
namespace gen = bounce::gen;

namespace {

void write(const std::string& path, const std::string& text) {
    std::ofstream out(path, std::ios::binary);
    out << text;
    REQUIRE(out);
}

// A unit right triangle and a unit quad (two triangles), 1-based OBJ indices.
const char* kTriangleObj = "# one triangle\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
const char* kQuadObj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";

// The message of the bad_input error that `f` throws; fails the test if it throws anything else.
template <typename F>
std::string bad_input_message(F&& f) {
    try {
        f();
    } catch (const Error& e) {
        CHECK(e.code() == Exit::bad_input);
        return e.what();
    }
    FAIL("no error was thrown");
    return {};
}

std::string load_message(const TempDir& dir, const std::string& json_text) {
    const std::string file = dir / "scene.json";
    write(file, json_text);
    return bad_input_message([&] { bounce::load_scene(file); });
}

// ---- mesh properties ----------------------------------------------------------------------------

// Every directed edge once and its reverse once: each edge shared by exactly two triangles that
// traverse it in opposite directions (closed, consistently oriented, no cracks or T-joints between
// vertices of the index set).
bool closed_and_oriented(const TriangleMesh& m, std::string& why) {
    std::vector<std::uint64_t> edges;
    edges.reserve(m.indices.size());
    for (std::size_t t = 0; t < m.indices.size(); t += 3)
        for (int k = 0; k < 3; ++k) {
            std::uint64_t a = m.indices[t + k], b = m.indices[t + (k + 1) % 3];
            if (a == b) {
                why = "triangle " + std::to_string(t / 3) + " repeats vertex " + std::to_string(a);
                return false;
            }
            edges.push_back(a << 32 | b);
        }
    std::sort(edges.begin(), edges.end());
    for (std::size_t i = 0; i < edges.size(); ++i) {
        std::uint64_t e = edges[i];
        std::uint64_t a = e >> 32, b = e & 0xffffffffu;
        if (i + 1 < edges.size() && edges[i + 1] == e) {
            why =
                "edge " + std::to_string(a) + "->" + std::to_string(b) + " used twice the same way";
            return false;
        }
        if (!std::binary_search(edges.begin(), edges.end(), b << 32 | a)) {
            why = "edge " + std::to_string(a) + "->" + std::to_string(b) + " has no opposite";
            return false;
        }
    }
    return true;
}

// No two vertices at the same position: shared vertices are shared by index, not duplicated.
std::size_t duplicate_positions(const TriangleMesh& m) {
    std::set<std::array<float, 3>> seen;
    for (std::size_t i = 0; i < m.positions.size(); i += 3)
        seen.insert({m.positions[i], m.positions[i + 1], m.positions[i + 2]});
    return m.positions.size() / 3 - seen.size();
}

std::array<double, 3> vertex(const TriangleMesh& m, std::uint32_t i) {
    return {m.positions[3 * i], m.positions[3 * i + 1], m.positions[3 * i + 2]};
}

// Signed volume (divergence theorem) about `c`: positive for a closed mesh wound counter-clockwise
// seen from outside.
double signed_volume(const TriangleMesh& m, std::array<double, 3> c = {0, 0, 0}) {
    double v = 0;
    for (std::size_t t = 0; t < m.indices.size(); t += 3) {
        auto p = vertex(m, m.indices[t]), q = vertex(m, m.indices[t + 1]),
             r = vertex(m, m.indices[t + 2]);
        for (int k = 0; k < 3; ++k) p[k] -= c[k], q[k] -= c[k], r[k] -= c[k];
        v += p[0] * (q[1] * r[2] - q[2] * r[1]) - p[1] * (q[0] * r[2] - q[2] * r[0]) +
             p[2] * (q[0] * r[1] - q[1] * r[0]);
    }
    return v / 6;
}

std::size_t zero_area_triangles(const TriangleMesh& m) {
    std::size_t n = 0;
    for (std::size_t t = 0; t < m.indices.size(); t += 3) {
        auto p = vertex(m, m.indices[t]), q = vertex(m, m.indices[t + 1]),
             r = vertex(m, m.indices[t + 2]);
        std::array<double, 3> e1{q[0] - p[0], q[1] - p[1], q[2] - p[2]},
            e2{r[0] - p[0], r[1] - p[1], r[2] - p[2]};
        double cx = e1[1] * e2[2] - e1[2] * e2[1], cy = e1[2] * e2[0] - e1[0] * e2[2],
               cz = e1[0] * e2[1] - e1[1] * e2[0];
        n += cx == 0 && cy == 0 && cz == 0;
    }
    return n;
}

bool same_bits(const TriangleMesh& a, const TriangleMesh& b) {
    return a.indices == b.indices && a.positions.size() == b.positions.size() &&
           std::memcmp(a.positions.data(), b.positions.data(), a.positions.size() * 4) == 0;
}

}  // namespace

// ---- good scenes
// ----------------------------------------------------------------------------------

TEST_CASE("a scene file loads its shapes in file order with consecutive primitive ids", "[scene]") {
    TempDir dir;
    write(dir / "tri.obj", kTriangleObj);
    write(dir / "quad.obj", kQuadObj);
    write(dir / "scene.json", R"({"shapes": [
        {"type": "sphere", "center": [1, 2, 3], "radius": 0.5, "name": "ball"},
        {"type": "mesh", "obj": "quad.obj"},
        {"type": "plane", "point": [0, -1, 0], "normal": [0, 2, 0]},
        {"type": "mesh", "obj": "tri.obj"},
        {"type": "sphere", "center": [-1e4, 0, 1e-3], "radius": 1e-3}
    ]})");
    Scene s = bounce::load_scene(dir / "scene.json");

    REQUIRE(s.shapes.size() == 5);
    REQUIRE(s.spheres.size() == 2);
    REQUIRE(s.planes.size() == 1);
    REQUIRE(s.meshes.size() == 2);
    CHECK(s.primitive_count() == 1 + 2 + 1 + 1 + 1);
    CHECK(s.triangle_count() == 3);

    // Ids: sphere 0, quad triangles 1-2, plane 3, triangle 4, sphere 5.
    CHECK(s.spheres[0].prim == 0);
    CHECK(s.meshes[0].first_prim == 1);
    CHECK(s.planes[0].prim == 3);
    CHECK(s.meshes[1].first_prim == 4);
    CHECK(s.spheres[1].prim == 5);
    const std::pair<int, std::size_t> owner[] = {{0, 0}, {1, 1}, {2, 1}, {3, 2}, {4, 3}, {5, 4}};
    for (auto [prim, shape] : owner) {
        INFO("prim " << prim);
        CHECK(&s.shape_of(prim) == &s.shapes[shape]);
    }
    CHECK_THROWS_AS(s.shape_of(6), std::out_of_range);
    CHECK_THROWS_AS(s.shape_of(-1), std::out_of_range);
    CHECK(s.shapes[1].type == ShapeType::mesh);
    CHECK(s.shapes[1].prim_count == 2);
    CHECK(s.shapes[2].where == "shapes[2]");

    CHECK(s.spheres[0].center == Float3{1, 2, 3});
    CHECK(s.spheres[0].radius == 0.5f);
    CHECK(s.spheres[1].center == Float3{-1e4f, 0, 1e-3f});
    CHECK(s.planes[0].normal == Float3{0, 1, 0});  // normalized
    CHECK(s.planes[0].point == Float3{0, -1, 0});
    // The quad is split into two triangles over its four shared vertices.
    CHECK(s.meshes[0].positions.size() == 12);
    CHECK(s.meshes[0].indices.size() == 6);
    CHECK(s.meshes[1].indices == std::vector<std::uint32_t>{0, 1, 2});
}

TEST_CASE("an empty shape list is a valid, empty scene", "[scene]") {
    TempDir dir;
    write(dir / "scene.json", R"({"shapes": []})");
    Scene s = bounce::load_scene(dir / "scene.json");
    CHECK(s.primitive_count() == 0);
    CHECK(s.shapes.empty());
}

TEST_CASE("OBJ paths are relative to the scene file's directory", "[scene]") {
    TempDir dir;
    std::filesystem::create_directories(dir.path / "scenes" / "meshes");
    write(dir / "scenes/meshes/tri.obj", kTriangleObj);
    write(dir / "scenes/a.json", R"({"shapes": [{"type": "mesh", "obj": "meshes/tri.obj"}]})");
    CHECK(bounce::load_scene(dir / "scenes/a.json").triangle_count() == 1);
    // An absolute path is taken as it is.
    write(dir / "b.json",
          R"({"shapes": [{"type": "mesh", "obj": ")" + (dir / "scenes/meshes/tri.obj") + R"("}]})");
    CHECK(bounce::load_scene(dir / "b.json").triangle_count() == 1);
}

TEST_CASE("mesh transforms are applied as scale, rotate, translate in double", "[scene]") {
    TempDir dir;
    write(dir / "p.obj", "v 1 2 3\nv 0.5 -0.25 4\nv -3 0 0.125\nf 1 2 3\n");
    const double p[3][3] = {{1, 2, 3}, {0.5, -0.25, 4}, {-3, 0, 0.125}};
    auto load = [&](const std::string& transform) {
        write(dir / "scene.json",
              R"({"shapes": [{"type": "mesh", "obj": "p.obj", "transform": )" + transform + "}]}");
        Scene s = bounce::load_scene(dir / "scene.json");
        REQUIRE(s.meshes.size() == 1);
        return s.meshes[0].positions;
    };

    SECTION("quarter turns are exact") {
        // scale 2, then 90 degrees about z ((x, y) -> (-y, x)), then translate (10, 0, -1).
        auto got = load(R"({"translate": [10, 0, -1], "rotate": {"axis": [0, 0, 5], "degrees": 90},
                            "scale": 2})");
        for (int i = 0; i < 3; ++i) {
            INFO("vertex " << i);
            CHECK(got[3 * i + 0] == float(-2 * p[i][1] + 10));
            CHECK(got[3 * i + 1] == float(2 * p[i][0]));
            CHECK(got[3 * i + 2] == float(2 * p[i][2] - 1));
        }
    }
    SECTION("a general rotation matches the quaternion form") {
        // The expected value takes another route (a unit quaternion's rotation, q v q*) in double;
        // both sides round the same double value once to float, up to a few double ulps of
        // difference, so they agree to 1 float ulp (kOneRounding).
        const int kOneRounding = 1;
        auto got = load(R"({"scale": [1, -2, 0.5], "rotate": {"axis": [1, 1, 1], "degrees": 30},
                            "translate": [0.25, 0.5, 0.75]})");
        const double half = 30 * M_PI / 360, s = std::sin(half) / std::sqrt(3.0);
        const double w = std::cos(half), x = s, y = s, z = s;
        for (int i = 0; i < 3; ++i) {
            double v[3] = {p[i][0] * 1, p[i][1] * -2, p[i][2] * 0.5};
            // t = 2 q.xyz x v; v' = v + w t + q.xyz x t
            double t[3] = {2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]),
                           2 * (x * v[1] - y * v[0])};
            double r[3] = {v[0] + w * t[0] + (y * t[2] - z * t[1]) + 0.25,
                           v[1] + w * t[1] + (z * t[0] - x * t[2]) + 0.5,
                           v[2] + w * t[2] + (x * t[1] - y * t[0]) + 0.75};
            for (int k = 0; k < 3; ++k) {
                INFO("vertex " << i << " axis " << k << " expected " << r[k]);
                CHECK_THAT(got[3 * i + k], Catch::Matchers::WithinULP(float(r[k]), kOneRounding));
            }
        }
    }
    SECTION("a row-major 4x4 matrix") {
        auto got = load("[0, 0, 2, 1,  3, 0, 0, 2,  0, -1, 0, 3,  0, 0, 0, 1]");
        for (int i = 0; i < 3; ++i) {
            INFO("vertex " << i);
            CHECK(got[3 * i + 0] == float(2 * p[i][2] + 1));
            CHECK(got[3 * i + 1] == float(3 * p[i][0] + 2));
            CHECK(got[3 * i + 2] == float(-p[i][1] + 3));
        }
    }
    SECTION("each instance of one OBJ gets its own transform") {
        write(dir / "scene.json", R"({"shapes": [
            {"type": "mesh", "obj": "p.obj", "transform": {"translate": [1, 0, 0]}},
            {"type": "mesh", "obj": "p.obj"}]})");
        Scene s = bounce::load_scene(dir / "scene.json");
        REQUIRE(s.meshes.size() == 2);
        CHECK(s.meshes[0].positions[0] == 2.0f);
        CHECK(s.meshes[1].positions[0] == 1.0f);
        CHECK(s.meshes[1].first_prim == 1);
    }
}

TEST_CASE("parse_scene reads an already parsed document", "[scene]") {
    auto doc = nlohmann::json::parse(R"({"shapes": [{"type": "sphere", "center": [0, 0, 0],
                                                     "radius": 2}]})");
    Scene s = bounce::parse_scene(doc, "inline.json");
    REQUIRE(s.spheres.size() == 1);
    CHECK(s.spheres[0].radius == 2.0f);
    std::string m = bad_input_message([] {
        bounce::parse_scene(nlohmann::json::parse(R"({"shapes": [{"type": "cone"}]})"),
                            "inline.json");
    });
    CHECK_THAT(m, Catch::Contains("inline.json: shapes[0].type is \"cone\""));
}

TEST_CASE("OBJ files: polygons, comments, missing materials", "[scene][obj]") {
    TempDir dir;
    SECTION("a pentagon becomes three triangles over its five vertices") {
        write(dir / "a.obj", "v 0 0 0\nv 2 0 0\nv 3 1 0\nv 1 3 0\nv -1 1 0\nf 1 2 3 4 5\n");
        TriangleMesh m = bounce::load_obj(dir / "a.obj");
        CHECK(m.triangle_count() == 3);
        CHECK(m.positions.size() == 15);
        std::set<std::uint32_t> used(m.indices.begin(), m.indices.end());
        CHECK(used == std::set<std::uint32_t>{0, 1, 2, 3, 4});
    }
    SECTION("a convex polygon of 256 vertices, the most a face may have") {
        std::ostringstream obj, face;
        for (int i = 0; i < 256; ++i) {
            obj << "v " << std::cos(i * M_PI / 128) << " " << std::sin(i * M_PI / 128) << " 0\n";
            face << (i ? " " : "f ") << i + 1;
        }
        write(dir / "a.obj", obj.str() + face.str() + "\n");
        CHECK(bounce::load_obj(dir / "a.obj").triangle_count() == 254);
    }
    SECTION("relative indices, texture and normal indices, CRLF lines, a missing .mtl") {
        write(dir / "a.obj",
              "mtllib nowhere.mtl\r\nusemtl gold\r\nv 0 0 0\r\nv 1 0 0\r\nv 0 1 0\r\n"
              "vt 0 0\r\nvn 0 0 1\r\nf -3/1/1 -2/1/1 -1/1/1\r\n# done\r\n");
        TriangleMesh m = bounce::load_obj(dir / "a.obj");
        CHECK(m.indices == std::vector<std::uint32_t>{0, 1, 2});
        CHECK(m.positions == std::vector<float>{0, 0, 0, 1, 0, 0, 0, 1, 0});
    }
    SECTION("several objects and groups make one mesh") {
        write(dir / "a.obj", "o a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\ng b\nv 0 0 1\nf 1 3 4\n");
        TriangleMesh m = bounce::load_obj(dir / "a.obj");
        CHECK(m.indices == std::vector<std::uint32_t>{0, 1, 2, 0, 2, 3});
    }
}

// ---- bad scenes ---------------------------------------------------------------------------------

TEST_CASE("bad scene files name the file, the JSON path and what was expected", "[scene][bad]") {
    TempDir dir;
    write(dir / "tri.obj", kTriangleObj);
    std::filesystem::create_directory(dir.path / "adir.obj");
    const std::string file = dir / "scene.json";
    auto shape = [](const std::string& s) { return R"({"shapes": [)" + s + "]}"; };
    const std::string ok_sphere = R"({"type": "sphere", "center": [0, 0, 0], "radius": 1})";
    auto mesh_with = [&](const std::string& transform) {
        return shape(R"({"type": "mesh", "obj": "tri.obj", "transform": )" + transform + "}");
    };
    struct Case {
        const char* what;
        std::string json;
        std::vector<std::string> expected;  // substrings of the message, after "scene.json"
    };
    const std::vector<Case> cases = {
        // Syntax: the line and column of the error.
        {"malformed", R"({"shapes": [})", {":1:13: malformed JSON", "unexpected '}'"}},
        {"malformed on line 3",
         "{\n  \"shapes\": [\n    {\"type\" \"sphere\"}]}",
         {":3:20: malformed JSON", "expected ':'"}},  // the last character read
        {"empty file", "", {":1:1: malformed JSON"}},
        {"trailing garbage", R"({"shapes": []} x)", {":1:", "malformed JSON"}},
        {"overflow to inf",
         shape(R"({"type": "sphere", "center": [1e400, 0, 0], "radius": 1})"),
         {":1:43: malformed JSON: number overflow parsing '1e400'"}},
        {"overflow to -inf",
         shape(R"({"type": "sphere", "center": [0, 0, 0], "radius": -1e999})"),
         {"number overflow"}},
        {"nested too deep",
         shape(std::string(100, '[') + std::string(100, ']')),
         {"nested deeper than 64"}},
        // Structure.
        {"top level not an object", "[]", {": the top level must be an object"}},
        {"no shapes", "{}", {": the top level has no \"shapes\""}},
        {"unknown top-level key",
         R"({"shapes": [], "shape": []})",
         {": the top level has the unknown key \"shape\"", "takes shapes"}},
        {"shapes not an array", R"({"shapes": {}})", {": shapes must be an array"}},
        {"shape not an object", shape("3"), {": shapes[0] must be an object"}},
        {"no type", shape(R"({"center": [0, 0, 0]})"), {": shapes[0] has no \"type\""}},
        {"type not a string", shape(R"({"type": 1})"), {": shapes[0].type must be a string"}},
        {"unknown type",
         shape(ok_sphere + R"(, {"type": "cone"})"),
         {": shapes[1].type is \"cone\", expected one of sphere, plane, mesh"}},
        {"duplicate key",
         shape(R"({"type": "sphere", "center": [0, 0, 0], "radius": 1,
                                    "radius": 2})"),
         {": shapes[0] has the key \"radius\" twice"}},
        {"unknown shape key",
         shape(R"({"type": "sphere", "center": [0, 0, 0], "radius": 1,
                                        "material": "gold"})"),
         {": shapes[0] has the unknown key \"material\"", "center, radius"}},
        {"name not a string",
         shape(R"({"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0],
                                        "name": 7})"),
         {": shapes[0].name must be a string"}},
        // Spheres.
        {"negative radius",
         shape(ok_sphere + "," + ok_sphere + "," + ok_sphere + "," +
               R"({"type": "sphere", "center": [0, 0, 0], "radius": -1})"),
         {": shapes[3].radius must be > 0, got -1"}},
        {"zero radius",
         shape(R"({"type": "sphere", "center": [0, 0, 0], "radius": 0})"),
         {": shapes[0].radius must be > 0, got 0"}},
        {"tiny radius",
         shape(R"({"type": "sphere", "center": [0, 0, 0], "radius": 1e-30})"),
         {": shapes[0].radius must be >= 1e-15"}},
        {"huge radius",
         shape(R"({"type": "sphere", "center": [0, 0, 0], "radius": 1e20})"),
         {": shapes[0].radius must be a finite number with |x| <= 1e+15, got 1e+20"}},
        {"radius a string",
         shape(R"({"type": "sphere", "center": [0, 0, 0], "radius": "1"})"),
         {": shapes[0].radius must be a number, got \"1\""}},
        {"radius a boolean",
         shape(R"({"type": "sphere", "center": [0, 0, 0], "radius": true})"),
         {": shapes[0].radius must be a number, got true"}},
        {"no radius",
         shape(R"({"type": "sphere", "center": [0, 0, 0]})"),
         {": shapes[0] has no \"radius\""}},
        {"center of 2",
         shape(R"({"type": "sphere", "center": [0, 0], "radius": 1})"),
         {": shapes[0].center must be an array of 3 numbers"}},
        {"center with null",
         shape(R"({"type": "sphere", "center": [0, null, 0], "radius": 1})"),
         {": shapes[0].center[1] must be a number, got null"}},
        {"huge center",
         shape(R"({"type": "sphere", "center": [0, 0, -2e15], "radius": 1})"),
         {": shapes[0].center[2] must be a finite number"}},
        // Planes.
        {"zero normal",
         shape(R"({"type": "plane", "point": [0, 0, 0], "normal": [0, 0, 0]})"),
         {": shapes[0].normal must not be the zero vector"}},
        {"no point",
         shape(R"({"type": "plane", "normal": [0, 1, 0]})"),
         {": shapes[0] has no \"point\""}},
        // Meshes.
        {"no obj", shape(R"({"type": "mesh"})"), {": shapes[0] has no \"obj\""}},
        {"obj not a string",
         shape(R"({"type": "mesh", "obj": 1})"),
         {": shapes[0].obj must be the path of an OBJ file"}},
        {"obj empty",
         shape(R"({"type": "mesh", "obj": ""})"),
         {": shapes[0].obj must be the path of an OBJ file"}},
        {"obj missing",
         shape(R"({"type": "mesh", "obj": "nothere.obj"})"),
         {": shapes[0].obj cannot be used: ", "nothere.obj: cannot read"}},
        {"obj a directory",
         shape(R"({"type": "mesh", "obj": "adir.obj"})"),
         {": shapes[0].obj cannot be used: ", "adir.obj: is a directory"}},
        {"transform of 12",
         mesh_with("[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0]"),
         {": shapes[0].transform must be 16 numbers"}},
        {"transform not affine",
         mesh_with("[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]"),
         {": shapes[0].transform must be affine: its last row must be 0 0 0 1, got 0 0 1 1"}},
        {"transform singular",
         mesh_with("[1,0,0,0, 0,1,0,0, 0,0,0,0, 0,0,0,1]"),
         {": shapes[0].transform is singular"}},
        {"transform element",
         mesh_with("[1,0,0,0, 0,1,0,0, 0,0,1,\"x\", 0,0,0,1]"),
         {": shapes[0].transform[11] must be a number"}},
        {"transform a string",
         mesh_with("\"identity\""),
         {": shapes[0].transform must be 16 numbers or an object"}},
        {"scale 0",
         mesh_with(R"({"scale": [1, 0, 1]})"),
         {": shapes[0].transform.scale must not be 0"}},
        {"unknown transform key",
         mesh_with(R"({"shear": 1})"),
         {": shapes[0].transform has the unknown key \"shear\"", "translate, scale, rotate"}},
        {"rotation without degrees",
         mesh_with(R"({"rotate": {"axis": [0, 1, 0]}})"),
         {": shapes[0].transform.rotate has no \"degrees\""}},
        {"rotation axis zero",
         mesh_with(R"({"rotate": {"axis": [0, 0, 0], "degrees": 3}})"),
         {": shapes[0].transform.rotate.axis must not be the zero vector"}},
        {"translate of 2",
         mesh_with(R"({"translate": [1, 2]})"),
         {": shapes[0].transform.translate must be an array of 3 numbers"}},
        {"transform beyond the limit",
         mesh_with(R"({"scale": 1e15, "translate": [1e15, 0, 0]})"),
         {": shapes[0].transform moves vertex 2 to 2e+15"}},
    };
    for (const auto& c : cases) {
        INFO(c.what << ": " << c.json);
        std::string m = load_message(dir, c.json);
        INFO("message: " << m);
        CHECK(m.rfind(file, 0) == 0);  // starts with the file's name
        // ": shapes[3]..." right after the file's name; other parts anywhere.
        for (const auto& e : c.expected) CHECK_THAT(m, Catch::Contains(e[0] == ':' ? file + e : e));
    }
}

TEST_CASE("scene files that cannot be read", "[scene][bad]") {
    TempDir dir;
    SECTION("missing") {
        auto m = bad_input_message([&] { bounce::load_scene(dir / "none.json"); });
        CHECK_THAT(m, Catch::StartsWith(dir / "none.json") && Catch::Contains("cannot read"));
    }
    SECTION("unreadable: a path through a regular file") {
        write(dir / "f", "{}");
        auto m = bad_input_message([&] { bounce::load_scene(dir / "f/scene.json"); });
        CHECK_THAT(m, Catch::StartsWith(dir / "f/scene.json: cannot read a JSON scene file: "));
    }
    SECTION("a directory") {
        std::filesystem::create_directory(dir.path / "d.json");
        auto m = bad_input_message([&] { bounce::load_scene(dir / "d.json"); });
        CHECK_THAT(m, Catch::Contains(dir / "d.json: is a directory"));
    }
    SECTION("larger than the 64 MiB limit") {
        // A sparse file: no disk is written, and the reader stops at the limit.
        write(dir / "big.json", "{");
        std::filesystem::resize_file(dir.path / "big.json", (std::uintmax_t(64) << 20) + 1);
        auto m = bad_input_message([&] { bounce::load_scene(dir / "big.json"); });
        CHECK_THAT(m, Catch::Contains(dir / "big.json: larger than the limit of 67108864 bytes"));
    }
    SECTION("a mesh path naming a device or a FIFO, which would read to the cap or block") {
        const std::string fifo = (dir / "mesh.obj");
        REQUIRE(mkfifo(fifo.c_str(), 0600) == 0);
        for (const std::string& obj : {std::string("/dev/zero"), fifo}) {
            INFO(obj);
            write(dir / "s.json", R"({"shapes": [{"type": "mesh", "obj": ")" + obj + R"("}]})");
            auto m = bad_input_message([&] { bounce::load_scene(dir / "s.json"); });
            CHECK_THAT(m, Catch::Contains(obj + (obj == fifo ? ": is a FIFO" : ": is a character device") +
                                          ", not a regular file; expected a Wavefront OBJ file"));
        }
    }
    SECTION("a FIFO as the scene file itself: refused, not waited on") {
        const std::string fifo = (dir / "fifo.json");
        REQUIRE(mkfifo(fifo.c_str(), 0600) == 0);
        auto m = bad_input_message([&] { bounce::load_scene(fifo); });
        CHECK_THAT(m, Catch::StartsWith(fifo + ": is a FIFO, not a regular file; expected a JSON "
                                               "scene file"));
    }
}

TEST_CASE("a UTF-8 byte order mark before a scene or an OBJ file is skipped", "[scene]") {
    TempDir dir;
    const std::string bom = "\xEF\xBB\xBF";
    write(dir / "m.obj", bom + "v 0 0 7\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    const auto mesh = bounce::load_obj(dir / "m.obj");
    REQUIRE(mesh.positions.size() == 9);  // the first vertex is read, not taken with the mark
    CHECK(mesh.positions[2] == 7.0f);
    write(dir / "s.json", bom + R"({"shapes": [{"type": "mesh", "obj": "m.obj"}]})");
    CHECK(bounce::load_scene(dir / "s.json").shapes.size() == 1);
    // Only at the start: a mark inside the text is what it always was, a bad token.
    write(dir / "m.obj", "v 0 0 0\n" + bom + "v 1 0 0\n");
    CHECK_THAT(bad_input_message([&] { bounce::load_obj(dir / "m.obj"); }),
               Catch::Contains("no faces"));
}

TEST_CASE("an OBJ coordinate below double's range rounds to 0, as float parsers do", "[scene]") {
    TempDir dir;
    write(dir / "m.obj", "v 1e-400 -1e-400 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    const auto mesh = bounce::load_obj(dir / "m.obj");
    REQUIRE(mesh.positions.size() == 9);
    CHECK(mesh.positions[0] == 0.0f);
    CHECK(mesh.positions[1] == 0.0f);
}

TEST_CASE("SceneOptions: limits and the keys of another layer of the format", "[scene][bad]") {
    TempDir dir;
    write(dir / "quad.obj", kQuadObj);
    const std::string file = dir / "scene.json";
    SECTION("the file size limit") {
        write(file, R"({"shapes": []}   )");
        bounce::SceneOptions o;
        o.max_file_bytes = 17;
        CHECK(bounce::load_scene(file, o).shapes.empty());
        o.max_file_bytes = 16;
        CHECK_THAT(bad_input_message([&] { bounce::load_scene(file, o); }),
                   Catch::StartsWith(file + ": larger than the limit of 16 bytes"));
    }
    SECTION("the triangle limit, within one OBJ and over several") {
        write(file, R"({"shapes": [{"type": "mesh", "obj": "quad.obj"},
                                   {"type": "mesh", "obj": "quad.obj"}]})");
        bounce::SceneOptions o;
        o.max_triangles = 4;
        CHECK(bounce::load_scene(file, o).triangle_count() == 4);
        o.max_triangles = 3;
        CHECK_THAT(
            bad_input_message([&] { bounce::load_scene(file, o); }),
            Catch::StartsWith(file + ": shapes[1].obj brings the scene past the limit of 3"));
        o.max_triangles = 1;  // caught while reading the OBJ's face lines, before tinyobjloader
        CHECK_THAT(
            bad_input_message([&] { bounce::load_scene(file, o); }),
            Catch::StartsWith(file + ": shapes[0].obj cannot be used: " + (dir / "quad.obj") +
                              ":5: more triangles than a scene may have: 1 left of the "
                              "limit of 1"));
    }
    SECTION("extra keys are accepted where they are declared, and only there") {
        write(file, R"({"camera": {"fov": 40}, "shapes": [
            {"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "gold"}]})");
        bounce::SceneOptions o;
        CHECK_THAT(bad_input_message([&] { bounce::load_scene(file, o); }),
                   Catch::StartsWith(file + ": the top level has the unknown key \"camera\""));
        o.extra_top_keys = {"camera"};
        CHECK_THAT(bad_input_message([&] { bounce::load_scene(file, o); }),
                   Catch::StartsWith(file + ": shapes[0] has the unknown key \"material\""));
        o.extra_shape_keys = {"material"};
        Scene s = bounce::load_scene(file, o);
        CHECK(s.spheres.size() == 1);
        o.extra_top_keys = {"material"};  // a shape key is not a top-level key
        o.extra_shape_keys = {"camera"};
        CHECK_THAT(bad_input_message([&] { bounce::load_scene(file, o); }),
                   Catch::Contains("unknown key \"camera\"; a scene takes shapes, material"));
    }
    SECTION("names are kept") {
        write(file, R"({"shapes": [{"type": "mesh", "obj": "quad.obj", "name": "floor"},
                                   {"type": "sphere", "center": [0, 0, 0], "radius": 1}]})");
        Scene s = bounce::load_scene(file);
        CHECK(s.shapes[0].name == "floor");
        CHECK(s.shapes[1].name.empty());
    }
}

TEST_CASE("bad OBJ files name the file and the line", "[scene][obj][bad]") {
    TempDir dir;
    const std::string file = dir / "m.obj";
    struct Case {
        const char* what;
        std::string obj;
        std::string expected;  // after "m.obj"
    };
    const std::string tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    std::string face257 =
        "f";  // past the polygon limit (tinyobjloader's ear clipping is quadratic)
    for (int i = 0; i < 257; ++i) face257 += i % 2 ? " 2" : " 1";
    const std::vector<Case> cases = {
        {"index past the end", tri + "f 1 2 3\nf 1 2 4\n",
         ":5: face vertex index 4 is out of range: the file has 3 vertices"},
        {"index 0", tri + "f 0 1 2\n", ":4: face vertex index 0"},
        {"relative index before the start", tri + "f -1 -2 -4\n",
         ":4: face vertex index -4 reaches before the first vertex (3 so far)"},
        {"index not a number", tri + "f 1 2 x\n", ":4: face vertex \"x\" is not a vertex index"},
        {"index past int", tri + "f 1 2 99999999999\n", ":4: face vertex \"99999999999\""},
        {"face of two", tri + "f 1 2\n", ":4: a face needs at least 3 vertices, got 2"},
        {"face of 257", tri + face257 + "\n", ":4: a face of 257 vertices; at most 256"},
        {"coordinate not a number", "v 0 0 0\nv 1 abc 0\n", ":2: vertex coordinate 2 is \"abc\""},
        {"too few coordinates", "v 0 0\n", ":1: a vertex needs 3 coordinates, got 2"},
        {"coordinate overflows", tri + "v 1e400 0 0\n", ":4: vertex coordinate 1 must be a finite"},
        {"coordinate nan", "v nan 0 0\n", ":1: vertex coordinate 1 must be a finite"},
        {"coordinate huge", "v 0 0 -1e16\n", ":1: vertex coordinate 3 must be a finite"},
        {"no faces", tri, ": no faces: a mesh needs at least one triangle"},
        {"empty", "", ": no faces"},
        {"tinyobjloader's own error", tri + "vw 1 -1 0.5\nf 1 2 3\n",
         ": Failed parse `vw' line. joint_id is negative. line 4"},
        {"binary junk",
         std::string("\x7f"
                     "ELF\0\0\x01\n\xff\xfe",
                     10),
         ": no faces"},
    };
    for (const auto& c : cases) {
        INFO(c.what);
        write(file, c.obj);
        std::string m = bad_input_message([&] { bounce::load_obj(file); });
        CHECK_THAT(m, Catch::StartsWith(file + c.expected));
    }
    SECTION("through a scene: the scene's JSON path, then the OBJ file and line") {
        write(file, tri + "f 1 2 7\n");
        std::string m = load_message(
            dir, R"({"shapes": [{"type": "mesh", "obj": "m.obj", "transform": {"scale": 2}}]})");
        CHECK_THAT(m, Catch::StartsWith(dir / "scene.json: shapes[0].obj cannot be used: " + file +
                                        ":4: face vertex index 7 is out of range"));
    }
    SECTION("missing, or a directory") {
        CHECK_THAT(bad_input_message([&] { bounce::load_obj(dir / "none.obj"); }),
                   Catch::StartsWith(dir / "none.obj: cannot read"));
        CHECK_THAT(bad_input_message([&] { bounce::load_obj(dir.path); }),
                   Catch::Contains("is a directory"));
    }
}

TEST_CASE("Scene builders check their arguments and keep ids in order", "[scene]") {
    Scene s;
    s.add_sphere({0, 0, 0}, 1);
    s.add_mesh(gen::cube_mesh());
    s.add_plane({0, 0, 0}, {0, 0, -3});
    CHECK(s.planes[0].normal == Float3{0, 0, -1});
    CHECK(s.planes[0].prim == 13);
    CHECK(s.primitive_count() == 14);

    const float nan = std::nanf(""), inf = INFINITY;
    CHECK_THAT(bad_input_message([&] {
                   s.add_sphere({nan, 0, 0}, 1, "here");
               }),
               Catch::StartsWith("here: center[0] must be a finite number"));
    CHECK_THAT(bad_input_message([&] {
                   s.add_sphere({0, 0, 0}, -2, "shapes[4]");
               }),
               Catch::StartsWith("shapes[4].radius must be > 0, got -2"));
    CHECK_THAT(bad_input_message([&] {
                   s.add_sphere({0, 0, 0}, nan);
               }),
               Catch::StartsWith("generated: radius must be > 0"));
    CHECK_THAT(bad_input_message([&] {
                   s.add_plane({0, inf, 0}, {0, 1, 0});
               }),
               Catch::Contains("point[1] must be a finite number"));
    CHECK_THAT(bad_input_message([&] {
                   s.add_plane({0, 0, 0}, {0, nan, 0});
               }),
               Catch::Contains("normal must be a finite nonzero vector"));
    TriangleMesh bad = gen::cube_mesh();
    bad.indices[7] = 8;
    CHECK_THAT(bad_input_message([&] { s.add_mesh(bad); }),
               Catch::Contains("triangle 2 refers to vertex 8 of 8"));
    CHECK_THAT(bad_input_message([&] { s.add_mesh(TriangleMesh{}); }),
               Catch::Contains("at least one triangle"));
    bad = gen::cube_mesh();
    bad.positions[4] = inf;
    CHECK_THAT(bad_input_message([&] { s.add_mesh(bad); }),
               Catch::Contains("vertex 1 coordinate 1 must be a finite number"));
    // Nothing was added by the failed calls.
    CHECK(s.primitive_count() == 14);
    CHECK(s.shapes.size() == 3);
}

// ---- generators --------------------------------------------------------------------------------

TEST_CASE("generated closed meshes are closed, outward-wound and sized as stated", "[scene][gen]") {
    const double scale = GENERATE(1e-3, 1.0, 1e4);
    const std::array<double, 3> center = {scale * 3, -scale * 7, scale * 0.5};
    const gen::Placement at{scale, center};
    struct Mesh {
        const char* name;
        TriangleMesh mesh;
        std::size_t triangles;
        double volume;      // of the unit shape; the mesh approximates it
        double volume_rel;  // how close the polygonal volume is
    };
    const double icosphere3 = 20 * 64;
    std::vector<Mesh> meshes;
    meshes.push_back({"icosphere(0)", gen::icosphere_mesh(0, at), 20, 4 * M_PI / 3, 0.4});
    meshes.push_back(
        {"icosphere(3)", gen::icosphere_mesh(3, at), std::size_t(icosphere3), 4 * M_PI / 3, 0.01});
    meshes.push_back({"cube", gen::cube_mesh(at), 12, 8, 1e-6});
    meshes.push_back({"closed_mesh(100k)", gen::closed_mesh(100'000, at), 100'000,
                      2 * M_PI * M_PI * 0.25 * 0.25, 0.001});
    for (const auto& m : meshes) {
        INFO(m.name << " at scale " << scale);
        std::string why;
        CHECK(closed_and_oriented(m.mesh, why));
        INFO(why);
        CHECK(duplicate_positions(m.mesh) == 0);
        CHECK(zero_area_triangles(m.mesh) == 0);
        // At least as many triangles as asked for, within 1%.
        CHECK(m.mesh.triangle_count() >= m.triangles);
        CHECK(m.mesh.triangle_count() <= m.triangles + m.triangles / 100);
        const double v = signed_volume(m.mesh, center) / (scale * scale * scale);
        INFO("volume " << v << " of " << m.volume);
        CHECK(v > 0);
        CHECK(std::fabs(v - m.volume) <= m.volume_rel * m.volume);
    }
    // The icosphere's vertices sit on the sphere, up to the float rounding of the placement: each
    // coordinate within half an ulp of |coordinate| <= |center| + scale (kPlacementRounding).
    const auto& ico = meshes[1].mesh;
    const double kPlacementRounding =
        std::sqrt(3.0) * 0x1p-24 * (scale * (3 + 7 + 0.5) + scale) / scale;
    for (std::size_t i = 0; i < ico.positions.size(); i += 3) {
        double d2 = 0;
        for (int k = 0; k < 3; ++k) d2 += std::pow((ico.positions[i + k] - center[k]) / scale, 2);
        INFO("vertex " << i / 3);
        CHECK(std::fabs(std::sqrt(d2) - 1) <= kPlacementRounding + 1e-15);
    }
}

TEST_CASE("the mesh checks catch what they look for", "[scene][gen]") {
    // The properties the generator tests assert, shown to fail on broken meshes.
    std::string why;
    TriangleMesh m = gen::cube_mesh();
    REQUIRE(closed_and_oriented(m, why));
    TriangleMesh flipped = m;
    std::swap(flipped.indices[4], flipped.indices[5]);  // one triangle wound the other way
    CHECK_FALSE(closed_and_oriented(flipped, why));
    TriangleMesh holed = m;
    holed.indices.resize(holed.indices.size() - 3);  // one triangle missing
    CHECK_FALSE(closed_and_oriented(holed, why));
    TriangleMesh cracked = m;  // a vertex duplicated: the edges around it no longer match
    cracked.positions.insert(cracked.positions.end(),
                             {m.positions[0], m.positions[1], m.positions[2]});
    cracked.indices[std::find(cracked.indices.begin(), cracked.indices.end(), 0u) -
                    cracked.indices.begin()] = 8;
    CHECK_FALSE(closed_and_oriented(cracked, why));
    CHECK(duplicate_positions(cracked) == 1);
    TriangleMesh inside_out = m;
    for (std::size_t t = 0; t < m.indices.size(); t += 3)
        std::swap(inside_out.indices[t + 1], inside_out.indices[t + 2]);
    CHECK(closed_and_oriented(inside_out, why));  // still closed, but
    CHECK(signed_volume(inside_out) == -8);       // wound inward
    TriangleMesh flat = m;
    flat.indices[2] = flat.indices[1];
    CHECK_FALSE(closed_and_oriented(flat, why));
}

TEST_CASE("generated triangle counts: icosphere 20 * 4^s, closed_mesh just above the request",
          "[scene][gen]") {
    for (int s = 0; s <= 5; ++s) {
        INFO("subdivisions " << s);
        TriangleMesh m = gen::icosphere_mesh(s);
        CHECK(m.triangle_count() == 20 * (std::size_t(1) << (2 * s)));
        CHECK(m.positions.size() / 3 == 10 * (std::size_t(1) << (2 * s)) + 2);
    }
    for (std::size_t t : {18, 19, 100, 1000, 5000, 100'000, 1'000'000}) {
        INFO("closed_mesh(" << t << ")");
        const std::size_t n = gen::closed_mesh(t).triangle_count();
        CHECK(n >= t);
        CHECK(n < t + 2 * std::max<std::size_t>(3, std::size_t(std::ceil(std::sqrt(t / 8.0)))));
        if (t >= 5000) CHECK(n <= t + t / 100);
    }
    CHECK(gen::closed_mesh(100'000).triangle_count() == 100'128);
    CHECK_THROWS_AS(gen::closed_mesh(17), Error);
    CHECK_THROWS_AS(gen::icosphere_mesh(-1), Error);
    CHECK_THROWS_AS(gen::icosphere_mesh(9), Error);
    CHECK_THROWS_AS(gen::cube_mesh({0, {0, 0, 0}}), Error);
    CHECK_THROWS_AS(gen::torus_mesh(2, 10), Error);
}

TEST_CASE("generators are deterministic", "[scene][gen]") {
    CHECK(same_bits(gen::icosphere_mesh(4), gen::icosphere_mesh(4)));
    CHECK(same_bits(gen::closed_mesh(100'000), gen::closed_mesh(100'000)));
    const std::uint64_t seed = bounce::test::seed();
    INFO("seed " << seed);
    Scene a = gen::spheres(1000, seed), b = gen::spheres(1000, seed),
          c = gen::spheres(1000, seed + 1);
    REQUIRE(a.spheres.size() == 1000);
    bool same = true, differ = false;
    for (std::size_t i = 0; i < 1000; ++i) {
        same &= a.spheres[i].center == b.spheres[i].center &&
                a.spheres[i].radius == b.spheres[i].radius;
        differ |= a.spheres[i].center != c.spheres[i].center;
    }
    CHECK(same);
    CHECK(differ);
}

TEST_CASE("bench scenes: names, sizes, shapes and cameras", "[scene][gen][bench]") {
    CHECK(gen::bench_scene_names() ==
          std::vector<std::string>{"spheres-10", "spheres-1000", "heightfield", "mesh-2m"});
    const std::map<std::string, std::pair<std::size_t, std::size_t>> expected = {
        {"spheres-10", {10, 0}},
        {"spheres-1000", {1000, 0}},
        {"heightfield", {0, 2 * 511 * 511}},
        {"mesh-2m", {0, 2'000'000}}};
    for (const auto& name : gen::bench_scene_names()) {
        INFO(name);
        gen::BenchScene b = gen::bench_scene(name);
        CHECK(b.name == name);
        CHECK(b.scene.spheres.size() == expected.at(name).first);
        CHECK(b.scene.triangle_count() == expected.at(name).second);
        CHECK(b.scene.planes.empty());  // Embree, the bench's peer, has no infinite plane
        // The camera looks at the middle of the scene from outside its bounds.
        std::array<double, 3> lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
        auto grow = [&](const Float3& p, float r) {
            for (int k = 0; k < 3; ++k) {
                lo[k] = std::min(lo[k], double(p[k]) - r);
                hi[k] = std::max(hi[k], double(p[k]) + r);
            }
        };
        for (const auto& s : b.scene.spheres) grow(s.center, s.radius);
        for (const auto& m : b.scene.meshes)
            for (std::size_t i = 0; i < m.positions.size(); i += 3)
                grow({m.positions[i], m.positions[i + 1], m.positions[i + 2]}, 0);
        bool outside = false;
        for (int k = 0; k < 3; ++k) {
            outside |= b.camera.eye[k] < lo[k] || b.camera.eye[k] > hi[k];
            CHECK(b.camera.look_at[k] == Approx(0.5 * (lo[k] + hi[k])).margin(1e-5));
        }
        CHECK(outside);
        CHECK(b.camera.vfov_degrees > 0);
        CHECK(b.camera.vfov_degrees < 90);
        for (const auto& m : b.scene.meshes) CHECK(zero_area_triangles(m) == 0);
    }
    CHECK_THAT(bad_input_message([] { gen::bench_scene("spheres-100"); }),
               Catch::Contains("\"spheres-100\"") &&
                   Catch::Contains("spheres-10, spheres-1000, heightfield, mesh-2m"));
}

TEST_CASE("the mesh-2m tube is closed and does not run into itself", "[scene][gen][bench]") {
    TriangleMesh m = gen::bench_scene("mesh-2m").scene.meshes.at(0);
    std::string why;
    CHECK(closed_and_oriented(m, why));
    INFO(why);
    CHECK(signed_volume(m) > 0);
    // The same knot, coarser: every vertex of ring i is farther than the tube radius from the
    // centre of every ring that is not near i along the knot (a quarter of the rings away
    // covers more than 2 tube radii of arc length), so the tube does not cut through itself.
    const int along = 400, around = 16;
    const double tube = 0.4;
    TriangleMesh coarse = gen::torus_knot_mesh(along, around, 2, 3, tube);
    std::vector<std::array<double, 3>> centre(along);
    for (int i = 0; i < along; ++i)
        for (int j = 0; j < around; ++j)
            for (int k = 0; k < 3; ++k)
                centre[i][k] += coarse.positions[3 * (i * around + j) + k] / around;
    double closest = INFINITY;
    for (int i = 0; i < along; ++i)
        for (int j = 0; j < along; ++j) {
            int gap = std::abs(i - j);
            if (std::min(gap, along - gap) < along / 12) continue;
            for (int v = 0; v < around; ++v) {
                double d2 = 0;
                for (int k = 0; k < 3; ++k)
                    d2 += std::pow(coarse.positions[3 * (i * around + v) + k] - centre[j][k], 2);
                closest = std::min(closest, std::sqrt(d2));
            }
        }
    INFO("closest distance " << closest);
    CHECK(closest > tube);
}

TEST_CASE("the heightfield is a single-sided sheet wound upward", "[scene][gen]") {
    TriangleMesh h = gen::heightfield_mesh(64, 32, {2, {1, 0, 0}});
    CHECK(h.triangle_count() == 2 * 63 * 31);
    for (std::size_t t = 0; t < h.indices.size(); t += 3) {
        auto p = vertex(h, h.indices[t]), q = vertex(h, h.indices[t + 1]),
             r = vertex(h, h.indices[t + 2]);
        double ny = (q[2] - p[2]) * (r[0] - p[0]) - (q[0] - p[0]) * (r[2] - p[2]);
        INFO("triangle " << t / 3);
        REQUIRE(ny > 0);
    }
    for (std::size_t i = 1; i < h.positions.size(); i += 3) CHECK(std::fabs(h.positions[i]) <= 0.5);
}

TEST_CASE("damaged scene and OBJ files give bad_input errors, never another failure",
          "[scene][bad][fuzz]") {
    // Seeded byte mutations of a valid scene and of its OBJ: each load either succeeds or throws
    // Error(bad_input); any other exception (a type error from nlohmann, std::out_of_range, a
    // crash under the sanitizers) is a defect.
    TempDir dir;
    const std::string scene = R"({"shapes": [
        {"type": "sphere", "center": [1, 2, 3], "radius": 0.5, "name": "s"},
        {"type": "plane", "point": [0, -1, 0], "normal": [0, 1, 0]},
        {"type": "mesh", "obj": "m.obj",
         "transform": {"scale": [1, 2, 3], "translate": [0, 1, 0],
                       "rotate": {"axis": [0, 1, 0], "degrees": 45}}},
        {"type": "mesh", "obj": "m.obj", "transform": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}]})";
    const std::string obj =
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nf 1 2 3 4\nf 1/1 2/1 5/1\n"
        "f -1 -2 -3\n";
    const std::uint64_t seed = bounce::test::seed();
    std::uint64_t state = seed;
    auto next = [&] {  // SplitMix64
        std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
        z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
        z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
        return z ^ (z >> 31);
    };
    const char alphabet[] = "{}[]\",:-+.0123456789eE \n/fvnul#\\";
    auto mutate = [&](std::string s) {
        int edits = 1 + int(next() % 3);
        for (int e = 0; e < edits && !s.empty(); ++e) {
            std::size_t at = next() % s.size();
            char c = alphabet[next() % (sizeof alphabet - 1)];
            switch (next() % 3) {
                case 0:
                    s[at] = c;
                    break;
                case 1:
                    s.insert(s.begin() + at, c);
                    break;
                default:
                    s.erase(at, 1 + next() % 4);
                    break;
            }
        }
        return s;
    };
    int loaded = 0, rejected = 0;
    std::string written_scene, written_obj;
    for (int i = 0; i < 1500; ++i) {
        const bool damage_scene = i % 2 == 0;
        const std::string s = damage_scene ? mutate(scene) : scene;
        const std::string o = damage_scene ? obj : mutate(obj);
        if (s != written_scene) write(dir / "scene.json", written_scene = s);
        if (o != written_obj) write(dir / "m.obj", written_obj = o);
        INFO("seed " << seed << " case " << i << "\nscene: " << s << "\nobj: " << o);
        try {
            bounce::load_scene(dir / "scene.json");
            ++loaded;
        } catch (const Error& e) {
            REQUIRE(e.code() == Exit::bad_input);
            REQUIRE_THAT(e.what(), Catch::StartsWith(dir / "scene.json"));
            ++rejected;
        } catch (const std::exception& e) {
            FAIL("not a bounce::Error: " << e.what());
        }
    }
    INFO("loaded " << loaded << ", rejected " << rejected);
    CHECK(loaded > 0);    // some mutations keep the file valid (a digit for a digit)
    CHECK(rejected > 0);  // and most do not
}
