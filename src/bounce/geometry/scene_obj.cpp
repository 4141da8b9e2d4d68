// The Wavefront OBJ reader of scenes: each line checked first (so that every error names its line),
// then tinyobjloader.
#include <tiny_obj_loader.h>

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <istream>
#include <limits>
#include <sstream>
#include <streambuf>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>

#include "bounce/core/error.hpp"
#include "bounce/core/limits.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/geometry/scene_checks.hpp"

namespace bounce {

namespace scene_checks {

namespace {

bool is_space(char c) { return c == ' ' || c == '\t'; }

// The whitespace-separated tokens of one line.
std::vector<std::string_view> tokens(std::string_view line) {
    std::vector<std::string_view> out;
    std::size_t i = 0;
    while (i < line.size()) {
        while (i < line.size() && is_space(line[i])) ++i;
        std::size_t j = i;
        while (j < line.size() && !is_space(line[j])) ++j;
        if (j > i) out.push_back(line.substr(i, j - i));
        i = j;
    }
    return out;
}

// The whole token as a number: errc() on success, result_out_of_range for 1e400 and the like,
// invalid_argument for anything else. A coordinate too small for a double (1e-400) underflows to
// 0 (with the sign), as every float parser rounds it, tinyobjloader included: not an error.
template <typename T>
std::errc parse_whole(std::string_view s, T& out) {
    if (!s.empty() && s[0] == '+') s.remove_prefix(1);
    if (s.empty()) return std::errc::invalid_argument;
    auto r = std::from_chars(s.data(), s.data() + s.size(), out);
    if (r.ptr != s.data() + s.size()) return std::errc::invalid_argument;
    if constexpr (std::is_floating_point_v<T>) {
        if (r.ec == std::errc::result_out_of_range) {
            const std::string copy(s);  // strtod tells underflow (a result near 0) from overflow
            const double x = std::strtod(copy.c_str(), nullptr);
            if (std::fabs(x) < 1) {
                out = T(std::signbit(x) ? -0.0 : 0.0);
                return std::errc();
            }
        }
    }
    return r.ec;
}

struct ObjCounts {
    std::size_t vertices = 0;
    std::size_t triangles = 0;
};

// Checks what tinyobjloader takes on trust, line by line, so that each error names its line:
// vertex coordinates that are numbers within the coordinate limit, face indices that exist (tinyobj
// skips such faces or reads out of bounds), faces of at least three vertices, and the triangle
// budget before tinyobj allocates anything. Lines end at \n, \r\n or \r, as tinyobj reads them.
ObjCounts check_obj(std::string_view text, const std::string& name, std::size_t max_triangles,
                    std::size_t scene_limit) {
    ObjCounts counts;
    std::size_t line_no = 0, pos = 0;
    long long max_index = 0;  // the largest positive vertex index, checked at the end
    std::size_t max_index_line = 0;
    auto fail = [&](const std::string& what) {
        bad_input(name + ":" + std::to_string(line_no) + ": " + what);
    };
    while (pos < text.size()) {
        std::size_t end = text.find_first_of("\r\n", pos);
        if (end == std::string_view::npos) end = text.size();
        std::string_view line = text.substr(pos, end - pos);
        pos = end + (text.compare(end, 2, "\r\n") == 0 ? 2 : 1);
        ++line_no;
        std::size_t nul = line.find('\0');  // tinyobj stops a line at a NUL
        if (nul != std::string_view::npos) line = line.substr(0, nul);
        std::size_t first = 0;
        while (first < line.size() && is_space(line[first])) ++first;
        if (line.size() - first < 2 || !is_space(line[first + 1])) continue;
        char cmd = line[first];
        if (cmd != 'v' && cmd != 'f') continue;
        auto tok = tokens(line.substr(first + 2));
        if (cmd == 'v') {
            if (tok.size() < 3)
                fail("a vertex needs 3 coordinates, got " + std::to_string(tok.size()));
            for (int k = 0; k < 3; ++k) {
                double x = INFINITY;
                std::errc ec = parse_whole(tok[k], x);
                if (ec == std::errc::invalid_argument)
                    fail("vertex coordinate " + std::to_string(k + 1) + " is " + quote(tok[k]) +
                         ", expected a number");
                if (ec != std::errc() || !coordinate_ok(x))
                    fail("vertex coordinate " + std::to_string(k + 1) + " must be " +
                         coordinate_rule() + ", got " + std::string(tok[k]));
            }
            ++counts.vertices;
            continue;
        }
        if (tok.size() < 3)
            fail("a face needs at least 3 vertices, got " + std::to_string(tok.size()));
        if (tok.size() > kMaxFaceVertices)
            fail("a face of " + std::to_string(tok.size()) + " vertices; at most " +
                 std::to_string(kMaxFaceVertices) + " are read (split the polygon)");
        for (auto t : tok) {
            std::string_view v = t.substr(0, t.find('/'));
            long long idx;
            if (parse_whole(v, idx) != std::errc() || idx < std::numeric_limits<int>::min() ||
                idx > std::numeric_limits<int>::max())
                fail("face vertex " + quote(t) + " is not a vertex index");
            if (idx == 0) fail("face vertex index 0: OBJ indices start at 1 (or -1 from the end)");
            if (idx < 0 && std::size_t(-idx) > counts.vertices)
                fail("face vertex index " + std::to_string(idx) +
                     " reaches before the first vertex (" + std::to_string(counts.vertices) +
                     " so far)");
            if (idx > max_index) max_index = idx, max_index_line = line_no;
        }
        counts.triangles += tok.size() - 2;
        if (counts.triangles > max_triangles)
            fail("more triangles than a scene may have: " + std::to_string(max_triangles) +
                 " left of the limit of " + std::to_string(scene_limit) +
                 raise_hint("--max-triangles N"));
    }
    if (std::size_t(max_index) > counts.vertices) {
        line_no = max_index_line;
        fail("face vertex index " + std::to_string(max_index) + " is out of range: the file has " +
             std::to_string(counts.vertices) + " vertices");
    }
    if (counts.triangles == 0) bad_input(name + ": no faces: a mesh needs at least one triangle");
    return counts;
}

// A read-only stream buffer over the OBJ text, so that tinyobjloader reads it without a copy.
struct TextBuf : std::streambuf {
    explicit TextBuf(std::string& text) {
        setg(text.data(), text.data(), text.data() + text.size());
    }
};

// Refuses a mesh whose loading would take more than `budget` bytes of memory, from the counts of
// its lines, before tinyobjloader allocates anything (docs/ROBUSTNESS.md, "Limits").
void check_obj_memory(const std::string& name, std::size_t text_bytes, const ObjCounts& counts,
                      std::uintmax_t budget) {
    const std::uintmax_t need = obj_load_bytes(text_bytes, counts.vertices, counts.triangles);
    if (need > budget)
        bad_input(name + ": reading its " + std::to_string(counts.triangles) + " triangles and " +
                  std::to_string(counts.vertices) + " vertices needs about " + mib_text(need) +
                  " of memory, over the limit of " + mib_text(budget) +
                  raise_hint("--max-buffer-mb N"));
}

}  // namespace

TriangleMesh load_obj_limited(const std::filesystem::path& file, const Limits& limits,
                              std::size_t max_triangles) {
    const std::string name = file.string();
    std::string text = read_capped(file, limits.max_obj_bytes, "a Wavefront OBJ file");
    ObjCounts counts = check_obj(text, name, max_triangles, limits.max_triangles);

    check_obj_memory(name, text.size(), counts, limits.max_mesh_bytes);

    // tinyobjloader reads the text in place through a stream over it (ObjReader::ParseFromString
    // would copy it); an empty material stream: materials are not used, and a missing .mtl file
    // only leaves a warning, which is dropped.
    tinyobj::attrib_t attrib;
    std::vector<tinyobj::shape_t> shapes;
    {
        TextBuf text_buf(text);
        std::istream obj_in(&text_buf);
        std::stringbuf mtl_buf;
        std::istream mtl_in(&mtl_buf);
        tinyobj::MaterialStreamReader mtl(mtl_in);
        std::vector<tinyobj::material_t> materials;
        std::string warn, err;
        if (!tinyobj::LoadObj(&attrib, &shapes, &materials, &warn, &err, &obj_in, &mtl,
                              /*triangulate=*/true, /*default_vcols_fallback=*/false)) {
            while (!err.empty() && (err.back() == '\n' || err.back() == '.')) err.pop_back();
            bad_input(name + ": " + (err.empty() ? "not a Wavefront OBJ file" : err));
        }
    }
    text = {};

    if (attrib.vertices.size() != 3 * counts.vertices)  // the two readers disagree on the lines
        bad_input(name + ": read " + std::to_string(attrib.vertices.size() / 3) +
                  " vertices where " + std::to_string(counts.vertices) +
                  " vertex lines were found");
    // Each of tinyobjloader's arrays is released as soon as the mesh has what it held.
    TriangleMesh mesh;
    mesh.positions = std::move(attrib.vertices);
    attrib = {};
    mesh.indices.reserve(3 * counts.triangles);
    for (auto& shape : shapes) {
        const auto& idx = shape.mesh.indices;
        std::size_t at = 0;
        for (auto n : shape.mesh.num_face_vertices) {
            // Triangulated faces have 3 vertices; keep a triangle fan for anything else.
            for (std::size_t k = 2; k < n; ++k)
                for (std::size_t c : {std::size_t(0), k - 1, k}) {
                    int vi = idx[at + c].vertex_index;
                    if (vi < 0 || std::size_t(vi) >= counts.vertices)
                        bad_input(name + ": a face refers to vertex " + std::to_string(vi + 1) +
                                  " of " + std::to_string(counts.vertices));
                    mesh.indices.push_back(std::uint32_t(vi));
                }
            at += n;
        }
        shape = {};
    }
    if (mesh.indices.empty()) bad_input(name + ": no triangles left after triangulation");
    return mesh;
}

}  // namespace scene_checks

TriangleMesh load_obj(const std::filesystem::path& file) {
    const scene_checks::Limits limits{SceneOptions{}};
    return scene_checks::load_obj_limited(file, limits, limits.max_triangles);
}

}  // namespace bounce
