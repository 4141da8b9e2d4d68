// The JSON scene reader: the document parsed with its positions and duplicate keys checked
// (SceneSax), then read shape by shape into a Scene (Reader). The format is documented key by key
// in docs/SCENES.md.
#include <cmath>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <span>
#include <string_view>

#include "bounce/core/error.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/geometry/scene_checks.hpp"

namespace bounce {

namespace {

using json = nlohmann::json;
using namespace scene_checks;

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

}  // namespace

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

}  // namespace bounce
