// Scenes: the builders that number primitives, the JSON scene reader and the OBJ reader.
// The format is documented key by key in docs/SCENES.md; the limits below are listed there too.
#include "bounce/geometry/scene.hpp"

#include <tiny_obj_loader.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <span>
#include <stdexcept>
#include <string_view>
#include <system_error>

#include "bounce/core/error.hpp"
#include "bounce/core/limits.hpp"

namespace bounce {

namespace {

using json = nlohmann::json;

// ---- limits (docs/SCENES.md, "Limits") ---------------------------------------------------------

// Every coordinate, radius and transformed vertex: squared distances between such points (< 1.2e31)
// stay seven orders of magnitude below FLT_MAX, so the intersection tests' products cannot
// overflow.
constexpr double kMaxCoordinate = 1e15;
// A radius's square must be a normal float (> 1.2e-38) with room to spare.
constexpr double kMinRadius = 1e-15;
// tinyobjloader's ear clipping takes time quadratic in a polygon's vertices (16,000 take 1.6 s
// here, a million would take hours); at 256 it costs about 2 us a triangle, like a triangle line.
constexpr std::size_t kMaxFaceVertices = 256;

// Against exhaustion by a hostile or mistaken file: SceneOptions' limits, and two fixed ones.
struct Limits {
    std::uintmax_t max_scene_bytes;                          // the JSON file
    std::size_t max_triangles;                               // all meshes of a scene together
    std::uintmax_t max_obj_bytes;                            // each OBJ file
    int max_depth = 64;                                      // JSON nesting; a scene needs 6 levels

    explicit Limits(const SceneOptions& o)
        : max_scene_bytes(o.max_file_bytes),
          max_triangles(o.max_triangles),
          max_obj_bytes(o.max_obj_bytes) {}
};

// ---- formatting --------------------------------------------------------------------------------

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
    switch (j.type()) {
        case json::value_t::null:
            return "null";
        case json::value_t::boolean:
            return "a boolean";
        case json::value_t::string:
            return "a string";
        case json::value_t::array:
            return "an array";
        case json::value_t::object:
            return "an object";
        case json::value_t::binary:
            return "binary";
        case json::value_t::discarded:
            return "nothing";
        default:
            return "a number";
    }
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

// ---- OBJ ---------------------------------------------------------------------------------------

// Reads at most `cap` bytes of a file; more is an error. Works for pipes too, and never sizes an
// allocation by what the file system claims.
std::string read_capped(const std::filesystem::path& file, std::uintmax_t cap, const char* what) {
    std::error_code ec;
    auto st = std::filesystem::status(file, ec);
    if (ec || !std::filesystem::exists(st))
        bad_input(file.string() + ": cannot read " + what + ": " +
                  (ec ? ec.message() : std::string("no such file")));
    if (std::filesystem::is_directory(st))
        bad_input(file.string() + ": is a directory, expected " + what);
    std::ifstream in(file, std::ios::binary);
    if (!in) bad_input(file.string() + ": cannot open " + what + ": " + std::strerror(errno));
    std::string text;
    char buf[1 << 16];
    while (in) {
        in.read(buf, sizeof buf);
        text.append(buf, std::size_t(in.gcount()));
        if (text.size() > cap)
            bad_input(file.string() + ": larger than the limit of " + std::to_string(cap) +
                      " bytes for " + what +
                      raise_hint("--max-buffer-mb N: a scene file may hold 1/64 of it, an OBJ "
                                 "file 1/2"));
    }
    if (in.bad()) bad_input(file.string() + ": read error in " + what);
    return text;
}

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
// invalid_argument for anything else.
template <typename T>
std::errc parse_whole(std::string_view s, T& out) {
    if (!s.empty() && s[0] == '+') s.remove_prefix(1);
    if (s.empty()) return std::errc::invalid_argument;
    auto r = std::from_chars(s.data(), s.data() + s.size(), out);
    if (r.ec == std::errc() && r.ptr != s.data() + s.size()) return std::errc::invalid_argument;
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

TriangleMesh load_obj_limited(const std::filesystem::path& file, const Limits& limits,
                              std::size_t max_triangles) {
    const std::string name = file.string();
    // A mesh path comes from a scene file, which may be someone else's: a device or a FIFO there
    // (/dev/zero, /dev/stdin) would read up to the size cap or block, so only regular files.
    std::error_code ec;
    if (const auto st = std::filesystem::status(file, ec);
        !ec && std::filesystem::exists(st) && !std::filesystem::is_regular_file(st) &&
        !std::filesystem::is_directory(st))
        bad_input(name + ": not a regular file, expected a Wavefront OBJ file");
    std::string text = read_capped(file, limits.max_obj_bytes, "a Wavefront OBJ file");
    ObjCounts counts = check_obj(text, name, max_triangles, limits.max_triangles);

    tinyobj::ObjReaderConfig config;
    config.triangulate = true;
    config.vertex_color = false;
    tinyobj::ObjReader reader;
    // From the text already read and checked; an empty material text: materials are not used,
    // and a missing .mtl file only leaves a warning, which is dropped.
    if (!reader.ParseFromString(text, "", config)) {
        std::string err = reader.Error();
        while (!err.empty() && (err.back() == '\n' || err.back() == '.')) err.pop_back();
        bad_input(name + ": " + (err.empty() ? "not a Wavefront OBJ file" : err));
    }
    text = {};

    const auto& v = reader.GetAttrib().vertices;
    if (v.size() != 3 * counts.vertices)  // the two readers disagree on the lines: say so
        bad_input(name + ": read " + std::to_string(v.size() / 3) + " vertices where " +
                  std::to_string(counts.vertices) + " vertex lines were found");
    TriangleMesh mesh;
    mesh.positions.assign(v.begin(), v.end());
    mesh.indices.reserve(3 * counts.triangles);
    for (const auto& shape : reader.GetShapes()) {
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
    }
    if (mesh.indices.empty()) bad_input(name + ": no triangles left after triangulation");
    return mesh;
}

// ---- JSON reading ------------------------------------------------------------------------------

// Line and column (1-based) of byte offset `pos` in `text`.
std::pair<std::size_t, std::size_t> line_column(std::string_view text, std::size_t pos) {
    pos = std::min(pos, text.size());
    std::size_t line = 1, start = 0;
    for (std::size_t i = 0; i < pos; ++i)
        if (text[i] == '\n') ++line, start = i + 1;
    return {line, pos - start + 1};
}

// nlohmann's message without its "[json.exception...] parse error at line L, column C: " prefix.
std::string bare_message(const std::string& what) {
    std::string m = what;
    if (m.rfind("[json.exception.", 0) == 0) {
        auto close = m.find("] ");
        if (close != std::string::npos) m = m.substr(close + 2);
    }
    if (m.rfind("parse error", 0) == 0) {
        auto colon = m.find(": ");
        if (colon != std::string::npos) m = m.substr(colon + 2);
    }
    return m;
}

// Builds the document like nlohmann's own parser, and adds what that one does not check: a key
// given twice in one object (nlohmann keeps the last silently), nesting deeper than the limit,
// and parse errors that keep their position (nlohmann's DOM parser drops it for number overflow).
class SceneSax : public nlohmann::json_sax<json> {
  public:
    SceneSax(std::string_view text, std::string name, int max_depth)
        : text_(text), name_(std::move(name)), max_depth_(max_depth) {}
    json root;

    bool null() override { return put(nullptr); }
    bool boolean(bool b) override { return put(b); }
    bool number_integer(number_integer_t x) override { return put(x); }
    bool number_unsigned(number_unsigned_t x) override { return put(x); }
    bool number_float(number_float_t x, const string_t&) override { return put(x); }
    bool string(string_t& s) override { return put(std::move(s)); }
    bool binary(binary_t& b) override { return put(json::binary(std::move(b))); }
    bool start_object(std::size_t) override { return open(json::object()); }
    bool start_array(std::size_t) override { return open(json::array()); }
    bool end_object() override { return close(); }
    bool end_array() override { return close(); }
    bool key(string_t& k) override {
        Frame& f = frames_.back();
        if (!f.seen.insert(k).second)
            bad_input(name_ + ": " + path() + " has the key " + quote(k) + " twice");
        f.key = k;
        return true;
    }
    bool parse_error(std::size_t position, const std::string& last_token,
                     const nlohmann::detail::exception& e) override {
        // nlohmann counts the characters read: point at the last one, or for a number that
        // overflows (whose token is the number's text) at its first.
        std::size_t at = position == 0 ? 0 : position - 1;
        if (e.id == 406 && last_token.size() <= position && position <= text_.size() &&
            text_.substr(position - last_token.size(), last_token.size()) == last_token)
            at = position - last_token.size();
        auto [line, col] = line_column(text_, at);
        std::string m = bare_message(e.what());
        if (e.id == 406) m += " (numbers must be finite, |x| <= " + num(kMaxCoordinate) + ")";
        bad_input(name_ + ":" + std::to_string(line) + ":" + std::to_string(col) +
                  ": malformed JSON: " + m);
    }

  private:
    struct Frame {
        json* value;
        std::string key;        // objects: the key being read
        std::size_t count = 0;  // arrays: the elements placed so far
        std::set<std::string> seen;
    };

    // The JSON path of the innermost open container ("shapes[2]").
    std::string path() const {
        std::string p;
        for (std::size_t i = 0; i + 1 < frames_.size(); ++i) {
            const Frame& f = frames_[i];
            if (f.value->is_array()) {
                p.append("[").append(std::to_string(f.count - 1)).append("]");
            } else {
                if (!p.empty()) p.push_back('.');
                p.append(f.key);
            }
        }
        return p.empty() ? "the top level" : p;
    }

    json* place(json v) {
        if (frames_.empty()) {
            root = std::move(v);
            return &root;
        }
        Frame& f = frames_.back();
        if (f.value->is_array()) {
            f.value->push_back(std::move(v));
            ++f.count;
            return &f.value->back();
        }
        return &((*f.value)[f.key] = std::move(v));
    }
    bool put(json v) {
        place(std::move(v));
        return true;
    }
    bool open(json v) {
        if (int(frames_.size()) >= max_depth_)
            bad_input(name_ + ": " + path() + " is nested deeper than " +
                      std::to_string(max_depth_) + " levels");
        json* p = place(std::move(v));
        frames_.push_back(Frame{p, {}, 0, {}});
        return true;
    }
    bool close() {
        frames_.pop_back();
        return true;
    }

    std::string_view text_;
    std::string name_;
    int max_depth_;
    std::vector<Frame> frames_;
};

// A value in the document with its JSON path, for messages.
struct Node {
    const json& j;
    std::string path;
};

// One shape type: its name in "type" and its keys, required or optional. The renderer adds its
// own keys (materials) by extending these tables.
struct KeyRule {
    std::string_view name;
    bool required;
};

constexpr KeyRule kTopKeys[] = {{"shapes", true}};
constexpr KeyRule kSphereKeys[] = {
    {"type", true}, {"name", false}, {"center", true}, {"radius", true}};
constexpr KeyRule kPlaneKeys[] = {
    {"type", true}, {"name", false}, {"point", true}, {"normal", true}};
constexpr KeyRule kMeshKeys[] = {
    {"type", true}, {"name", false}, {"obj", true}, {"transform", false}};
constexpr KeyRule kTransformKeys[] = {{"translate", false}, {"scale", false}, {"rotate", false}};
constexpr KeyRule kRotateKeys[] = {{"axis", true}, {"degrees", true}};

std::string key_list(std::span<const KeyRule> rules) {
    std::string s;
    for (const auto& r : rules) s += (s.empty() ? "" : ", ") + std::string(r.name);
    return s;
}

// An affine map p -> A p + b in double.
struct Affine {
    double m[3][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}};

    Affine then(const Affine& next) const {  // next * this
        Affine r;
        for (int i = 0; i < 3; ++i)
            for (int k = 0; k < 4; ++k) {
                double s = k == 3 ? next.m[i][3] : 0;
                for (int j = 0; j < 3; ++j) s += next.m[i][j] * m[j][k];
                r.m[i][k] = s;
            }
        return r;
    }
    double determinant() const {
        return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
               m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
               m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    }
};

// cos and sin of an angle in degrees, exact at multiples of 90 degrees (so that a quarter turn
// moves (1, 0, 0) to exactly (0, 1, 0)), and reduced before converting to radians.
std::pair<double, double> cos_sin_degrees(double degrees) {
    double a = std::fmod(degrees, 360.0);
    double quarter = std::nearbyint(a / 90.0);
    double rest = (a - 90.0 * quarter) * (M_PI / 180.0);
    double c = std::cos(rest), s = std::sin(rest);
    switch ((int(quarter) % 4 + 4) % 4) {
        case 1:
            return {-s, c};
        case 2:
            return {-c, -s};
        case 3:
            return {s, -c};
        default:
            return {c, s};
    }
}

class Reader {
  public:
    Reader(std::filesystem::path file, const SceneOptions& options)
        : file_(std::move(file)), name_(file_.string()), limits_(options), options_(options) {}

    Scene read(const json& doc) {
        Node top{doc, "the top level"};
        if (!doc.is_object())
            fail(top, "must be an object {\"shapes\": [...]}, got " + std::string(kind(doc)));
        check_keys(top, kTopKeys, "a scene", options_.extra_top_keys);
        Node shapes{doc.at("shapes"), "shapes"};
        if (!shapes.j.is_array())
            fail(shapes, "must be an array of shapes, got " + std::string(kind(shapes.j)));
        Scene scene;
        for (std::size_t i = 0; i < shapes.j.size(); ++i)
            shape(scene, Node{shapes.j[i], "shapes[" + std::to_string(i) + "]"});
        return scene;
    }

  private:
    [[noreturn]] void fail(const Node& n, const std::string& what) const {
        bad_input(name_ + ": " + n.path + " " + what);
    }
    // The builders name the JSON path; the file goes in front.
    template <typename F>
    void build(F&& f) const {
        try {
            f();
        } catch (const Error& e) {
            bad_input(name_ + ": " + e.what());
        }
    }
    Node child(const Node& n, std::string_view key) const {
        return Node{n.j.at(std::string(key)), n.path + "." + std::string(key)};
    }

    // Unknown keys are errors, and so are missing required ones.
    // `extra`: the keys of another layer of the format, accepted and left to it.
    void check_keys(const Node& n, std::span<const KeyRule> rules, const std::string& what,
                    const std::vector<std::string>& extra = {}) const {
        for (const auto& item : n.j.items()) {
            // Not a structured binding: clang before 16 cannot capture one in the lambda below
            // (the libFuzzer build, tests/fuzz/, uses clang 14).
            const std::string& key = item.key();
            bool known = std::any_of(rules.begin(), rules.end(),
                                     [&](const KeyRule& r) { return r.name == key; }) ||
                         std::find(extra.begin(), extra.end(), key) != extra.end();
            if (!known) {
                std::string keys = key_list(rules);
                for (const auto& e : extra) keys += ", " + e;
                fail(n, "has the unknown key " + quote(key) + "; " + what + " takes " + keys);
            }
        }
        for (const auto& r : rules)
            if (r.required && !n.j.contains(std::string(r.name)))
                fail(n, "has no " + quote(r.name) + "; " + what + " needs it");
    }

    double number(const Node& n) const {
        if (!n.j.is_number()) fail(n, "must be a number, got " + show(n.j));
        double x = n.j.get<double>();
        if (!coordinate_ok(x)) fail(n, "must be " + coordinate_rule() + ", got " + num(x));
        return x;
    }
    std::array<double, 3> vec3(const Node& n) const {
        if (!n.j.is_array() || n.j.size() != 3)
            fail(n, "must be an array of 3 numbers [x, y, z], got " + show(n.j));
        std::array<double, 3> v;
        for (int k = 0; k < 3; ++k)
            v[k] = number(Node{n.j[k], n.path + "[" + std::to_string(k) + "]"});
        return v;
    }
    // The float the scene stores, checked again after rounding.
    Float3 float3(const Node& n) const {
        auto v = vec3(n);
        return {float(v[0]), float(v[1]), float(v[2])};
    }
    std::array<double, 3> nonzero_direction(const Node& n) const {
        auto v = vec3(n);
        auto u = normalized(v);
        if (u[0] == 0 && u[1] == 0 && u[2] == 0) fail(n, "must not be the zero vector");
        return u;
    }

    // The shape types: "type", the keys, and the reader of the rest. A new type is one row.
    struct ShapeRule {
        std::string_view type;
        std::span<const KeyRule> keys;
        const char* what;
        void (Reader::*read)(Scene&, const Node&);
    };
    void shape(Scene& scene, const Node& n) {
        static constexpr ShapeRule kShapes[] = {
            {"sphere", kSphereKeys, "a sphere", &Reader::sphere},
            {"plane", kPlaneKeys, "a plane", &Reader::plane},
            {"mesh", kMeshKeys, "a mesh", &Reader::mesh}};
        std::string types;
        for (const auto& r : kShapes) types += (types.empty() ? "" : ", ") + std::string(r.type);
        if (!n.j.is_object())
            fail(n, "must be an object {\"type\": ..., ...}, got " + std::string(kind(n.j)));
        if (!n.j.contains("type")) fail(n, "has no \"type\"; expected one of " + types);
        Node type = child(n, "type");
        if (!type.j.is_string())
            fail(type, "must be a string (" + types + "), got " + show(type.j));
        const std::string& t = type.j.get_ref<const std::string&>();
        auto rule = std::find_if(std::begin(kShapes), std::end(kShapes),
                                 [&](const ShapeRule& r) { return r.type == t; });
        if (rule == std::end(kShapes)) fail(type, "is " + quote(t) + ", expected one of " + types);
        check_keys(n, rule->keys, rule->what, options_.extra_shape_keys);
        std::string name;
        if (n.j.contains("name")) {
            Node nm = child(n, "name");
            if (!nm.j.is_string()) fail(nm, "must be a string, got " + show(nm.j));
            name = nm.j.get<std::string>();
        }
        (this->*rule->read)(scene, n);
        scene.shapes.back().name = std::move(name);
    }

    void sphere(Scene& scene, const Node& n) {
        Float3 c = float3(child(n, "center"));
        Node r = child(n, "radius");
        double radius = number(r);
        if (!(radius > 0)) fail(r, "must be > 0, got " + num(radius));
        if (radius < kMinRadius) fail(r, "must be >= " + num(kMinRadius) + ", got " + num(radius));
        build([&] { scene.add_sphere(c, float(radius), n.path); });
    }

    void plane(Scene& scene, const Node& n) {
        Float3 p = float3(child(n, "point"));
        auto u = nonzero_direction(child(n, "normal"));
        build([&] { scene.add_plane(p, {float(u[0]), float(u[1]), float(u[2])}, n.path); });
    }

    void mesh(Scene& scene, const Node& n) {
        Node obj = child(n, "obj");
        if (!obj.j.is_string() || obj.j.get_ref<const std::string&>().empty())
            fail(obj, "must be the path of an OBJ file (a non-empty string), got " + show(obj.j));
        std::optional<Affine> xf;
        if (n.j.contains("transform")) xf = transform(child(n, "transform"));

        std::filesystem::path path = obj.j.get<std::string>();
        if (path.is_relative()) path = file_.parent_path() / path;
        std::size_t budget = limits_.max_triangles - scene.triangle_count();
        auto cached = objs_.find(path);
        if (cached == objs_.end()) {
            try {
                cached = objs_.emplace(path, load_obj_limited(path, limits_, budget)).first;
            } catch (const Error& e) {
                fail(obj, std::string("cannot be used: ") + e.what());
            }
        }
        if (cached->second.triangle_count() > budget)
            fail(obj, "brings the scene past the limit of " +
                          std::to_string(limits_.max_triangles) + " triangles" +
                          raise_hint("--max-triangles N"));
        TriangleMesh m = cached->second;
        if (xf) apply(*xf, m, child(n, "transform"));
        build([&] { scene.add_mesh(std::move(m), n.path); });
    }

    // A 4x4 row-major matrix (16 numbers, last row 0 0 0 1) or {translate, scale, rotate},
    // applied as scale, then rotate, then translate.
    Affine transform(const Node& n) const {
        Affine a;
        if (n.j.is_array()) {
            if (n.j.size() != 16)
                fail(n, "must be 16 numbers (a row-major 4x4 matrix), got " +
                            std::to_string(n.j.size()));
            double last[4];
            for (int i = 0; i < 16; ++i) {
                double x = number(Node{n.j[i], n.path + "[" + std::to_string(i) + "]"});
                if (i < 12)
                    a.m[i / 4][i % 4] = x;
                else
                    last[i - 12] = x;
            }
            if (last[0] != 0 || last[1] != 0 || last[2] != 0 || last[3] != 1)
                fail(n, "must be affine: its last row must be 0 0 0 1, got " + num(last[0]) + " " +
                            num(last[1]) + " " + num(last[2]) + " " + num(last[3]));
        } else if (n.j.is_object()) {
            check_keys(n, kTransformKeys, "a transform");
            if (n.j.contains("scale")) {
                Node s = child(n, "scale");
                std::array<double, 3> f;
                if (s.j.is_number())
                    f.fill(number(s));
                else
                    f = vec3(s);
                for (int k = 0; k < 3; ++k)
                    if (f[k] == 0) fail(s, "must not be 0 (it would flatten the mesh)");
                Affine m;
                for (int k = 0; k < 3; ++k) m.m[k][k] = f[k];
                a = a.then(m);
            }
            if (n.j.contains("rotate")) {
                Node r = child(n, "rotate");
                if (!r.j.is_object())
                    fail(r, "must be an object {\"axis\": [x, y, z], \"degrees\": a}, got " +
                                show(r.j));
                check_keys(r, kRotateKeys, "a rotation");
                auto u = nonzero_direction(child(r, "axis"));
                auto [c, s] = cos_sin_degrees(number(child(r, "degrees")));
                // Rodrigues: R = c I + s [u]x + (1 - c) u u^T.
                double k = 1 - c;
                Affine m;
                m.m[0][0] = c + k * u[0] * u[0];
                m.m[0][1] = k * u[0] * u[1] - s * u[2];
                m.m[0][2] = k * u[0] * u[2] + s * u[1];
                m.m[1][0] = k * u[1] * u[0] + s * u[2];
                m.m[1][1] = c + k * u[1] * u[1];
                m.m[1][2] = k * u[1] * u[2] - s * u[0];
                m.m[2][0] = k * u[2] * u[0] - s * u[1];
                m.m[2][1] = k * u[2] * u[1] + s * u[0];
                m.m[2][2] = c + k * u[2] * u[2];
                a = a.then(m);
            }
            if (n.j.contains("translate")) {
                auto t = vec3(child(n, "translate"));
                Affine m;
                for (int k = 0; k < 3; ++k) m.m[k][3] = t[k];
                a = a.then(m);
            }
        } else {
            fail(n, "must be 16 numbers or an object {\"translate\", \"scale\", \"rotate\"}, got " +
                        std::string(kind(n.j)));
        }
        double det = a.determinant();
        if (!(det != 0) || !std::isfinite(det))
            fail(n, "is singular (determinant " + num(det) + "): it would flatten the mesh");
        return a;
    }

    void apply(const Affine& a, TriangleMesh& m, const Node& n) const {
        auto& p = m.positions;
        for (std::size_t i = 0; i < p.size(); i += 3) {
            double x = p[i], y = p[i + 1], z = p[i + 2];
            for (int r = 0; r < 3; ++r) {
                double w = a.m[r][0] * x + a.m[r][1] * y + a.m[r][2] * z + a.m[r][3];
                if (!coordinate_ok(w) || !coordinate_ok(float(w)))
                    fail(n, "moves vertex " + std::to_string(i / 3 + 1) + " to " + num(w) +
                                ", beyond |x| <= " + num(kMaxCoordinate));
                p[i + r] = float(w);
            }
        }
    }

    std::filesystem::path file_;
    std::string name_;
    Limits limits_;
    const SceneOptions& options_;
    std::map<std::filesystem::path, TriangleMesh> objs_;  // each OBJ file read once
};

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

// ---- files -------------------------------------------------------------------------------------

// load_scene's checked read of the file, for the renderer too, which reads its own layer of the
// format from the same document. (Its declaration in scene.hpp is requested.)
nlohmann::json read_scene_json(const std::filesystem::path& file, const SceneOptions& options) {
    const Limits limits(options);
    std::string text = read_capped(file, limits.max_scene_bytes, "a JSON scene file");
    SceneSax sax(text, file.string(), limits.max_depth);
    json::sax_parse(text, &sax);  // errors throw from inside, with their position
    return std::move(sax.root);
}

Scene load_scene(const std::filesystem::path& file, const SceneOptions& options) {
    return Reader(file, options).read(read_scene_json(file, options));
}

Scene parse_scene(const nlohmann::json& doc, const std::filesystem::path& file,
                  const SceneOptions& options) {
    return Reader(file, options).read(doc);
}

TriangleMesh load_obj(const std::filesystem::path& file) {
    const Limits limits{SceneOptions{}};
    return load_obj_limited(file, limits, limits.max_triangles);
}

}  // namespace bounce
