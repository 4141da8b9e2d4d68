#include "bounce/render/render_scene.hpp"

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>

#include "bounce/core/error.hpp"
#include "bounce/io/exr_io.hpp"

namespace bounce {

namespace {

using json = nlohmann::json;

// Every check names the file and the JSON path of the value.
struct Checker {
    std::string file;

    [[noreturn]] void fail(const std::string& path, const std::string& what) const {
        bad_input(file + ": " + path + " " + what);
    }

    static std::string show(const json& v) {
        std::string s = v.dump();
        return s.size() > 60 ? s.substr(0, 57) + "..." : s;
    }

    // Only the listed keys; an unknown one is named with the ones allowed (in the words of the
    // shapes layer's messages).
    void keys(const json& obj, const std::string& path, const char* what,
              std::initializer_list<const char*> allowed) const {
        if (!obj.is_object()) fail(path, "must be an object, got " + show(obj));
        for (const auto& item : obj.items()) {
            // Not a structured binding: clang before 16 cannot capture one in the lambda below
            // (the libFuzzer build, tests/fuzz/, uses clang 14).
            const std::string& key = item.key();
            if (std::none_of(allowed.begin(), allowed.end(),
                             [&](const char* a) { return key == a; })) {
                std::string list;
                for (const char* a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
                fail(path, "has the unknown key \"" + key + "\"; " + what + " takes " + list);
            }
        }
    }

    double number(const json& v, const std::string& path, const char* expected) const {
        if (!v.is_number() || !std::isfinite(v.get<double>()))
            fail(path, std::string("must be ") + expected + ", got " + show(v));
        return v.get<double>();
    }

    // Every value is used as a float: a finite double past float's range is refused as that.
    void float_range(const json& v, const std::string& path) const {
        if (!(std::fabs(v.get<double>()) <= double(std::numeric_limits<float>::max())))
            fail(path, "is out of float's range (|x| <= 3.4e38), got " + show(v));
    }

    float in_range(const json& v, const std::string& path, double lo, double hi, bool lo_open,
                   const char* expected) const {
        const double x = number(v, path, expected);
        float_range(v, path);
        if ((lo_open ? x <= lo : x < lo) || x > hi)
            fail(path, std::string("must be ") + expected + ", got " + show(v));
        return float(x);
    }

    Float3 vec3(const json& v, const std::string& path) const {
        if (!v.is_array() || v.size() != 3) fail(path, "must be 3 numbers, got " + show(v));
        Float3 r;
        for (int i = 0; i < 3; ++i) r[i] = float(number(v[i], path, "3 finite numbers"));
        // The shapes layer's coordinate limit (docs/SCENES.md, "Limits"), so that the products of
        // the intersection tests cannot overflow.
        for (int i = 0; i < 3; ++i)
            if (!(std::abs(r[i]) <= 1e15f))
                fail(path, "must be 3 numbers with |x| <= 1e15, got " + show(v));
        return r;
    }

    // An RGB triple with every component in [0, hi].
    Float3 rgb(const json& v, const std::string& path, double hi) const {
        const std::string expected = hi == 1 ? "3 numbers in [0, 1]" : "3 numbers >= 0";
        if (!v.is_array() || v.size() != 3) fail(path, "must be " + expected + ", got " + show(v));
        Float3 r;
        for (int i = 0; i < 3; ++i) {
            if (!v[i].is_number() || !std::isfinite(v[i].get<double>()) || v[i].get<double>() < 0 ||
                v[i].get<double>() > hi)
                fail(path, "must be " + expected + ", got " + show(v));
            float_range(v[i], path);
            r[i] = float(v[i].get<double>());
        }
        return r;
    }

    Float3 unit_direction(const json& v, const std::string& path) const {
        const Float3 d = vec3(v, path);
        const double len =
            std::sqrt(double(d[0]) * d[0] + double(d[1]) * d[1] + double(d[2]) * d[2]);
        if (!(len > 0)) fail(path, "must be a nonzero vector, got " + show(v));
        return {float(d[0] / len), float(d[1] / len), float(d[2] / len)};
    }

    const json& required(const json& obj, const std::string& path, const char* key) const {
        if (!obj.contains(key)) fail(path.empty() ? key : path + "." + key, "is required");
        return obj.at(key);
    }
};

RenderCamera parse_camera(const Checker& c, const json& j) {
    const std::string p = "camera";
    c.keys(j, p, "a camera", {"position", "look_at", "up", "vfov_deg", "width", "height"});
    RenderCamera cam;
    cam.position = c.vec3(c.required(j, p, "position"), p + ".position");
    cam.look_at = c.vec3(c.required(j, p, "look_at"), p + ".look_at");
    if (j.contains("up")) cam.up = c.vec3(j["up"], p + ".up");
    if (j.contains("vfov_deg"))
        cam.vfov_deg =
            c.in_range(j["vfov_deg"], p + ".vfov_deg", 0, 179, true, "a number in (0, 179]");
    for (const char* key : {"width", "height"}) {
        if (!j.contains(key)) continue;
        const json& v = j[key];
        if (!v.is_number_integer() || v.get<std::int64_t>() < 1 || v.get<std::int64_t>() > 16384)
            c.fail(p + "." + key, "must be an integer in [1, 16384], got " + Checker::show(v));
        (std::string(key) == "width" ? cam.width : cam.height) = int(v.get<std::int64_t>());
    }
    // The view direction and the up vector span the image plane: they must not be parallel.
    double f[3], cr[3];
    for (int i = 0; i < 3; ++i) f[i] = double(cam.look_at[i]) - cam.position[i];
    const double fl = std::sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    if (!(fl > 0)) c.fail(p + ".look_at", "must differ from camera.position");
    const double u[3] = {cam.up[0], cam.up[1], cam.up[2]};
    cr[0] = f[1] * u[2] - f[2] * u[1], cr[1] = f[2] * u[0] - f[0] * u[2],
    cr[2] = f[0] * u[1] - f[1] * u[0];
    const double ul = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    if (!(std::sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]) > 1e-6 * fl * ul))
        c.fail(p + ".up",
               "must not be zero or parallel to the view direction (look_at - position)");
    return cam;
}

RenderLight parse_light(const Checker& c, const json& j, const std::string& p) {
    if (!j.is_object()) c.fail(p, "must be an object, got " + Checker::show(j));
    const json& type = c.required(j, p, "type");
    RenderLight l;
    if (type == "point") {
        c.keys(j, p, "a point light", {"type", "position", "intensity"});
        l.type = LightType::point;
        l.position = c.vec3(c.required(j, p, "position"), p + ".position");
    } else if (type == "directional") {
        c.keys(j, p, "a directional light", {"type", "direction", "intensity"});
        l.type = LightType::directional;
        l.direction = c.unit_direction(c.required(j, p, "direction"), p + ".direction");
    } else {
        c.fail(p + ".type", "must be \"point\" or \"directional\", got " + Checker::show(type));
    }
    l.intensity = c.rgb(c.required(j, p, "intensity"), p + ".intensity", HUGE_VAL);
    return l;
}

RenderMaterial parse_material(const Checker& c, const json& j, const std::string& name,
                              const std::string& p) {
    c.keys(j, p, "a material", {"albedo", "checker", "highlight", "mirror"});
    RenderMaterial m;
    m.name = name;
    if (j.contains("albedo")) m.albedo = c.rgb(j["albedo"], p + ".albedo", 1);
    if (j.contains("checker")) {
        const std::string q = p + ".checker";
        c.keys(j["checker"], q, "a checker", {"albedo", "size"});
        m.checker = true;
        m.checker_albedo = c.rgb(c.required(j["checker"], q, "albedo"), q + ".albedo", 1);
        if (j["checker"].contains("size"))
            m.checker_size =
                c.in_range(j["checker"]["size"], q + ".size", 0, 1e30, true, "a number > 0");
    }
    if (j.contains("highlight")) {
        const std::string q = p + ".highlight";
        c.keys(j["highlight"], q, "a highlight", {"strength", "exponent"});
        m.highlight_strength = c.in_range(c.required(j["highlight"], q, "strength"),
                                          q + ".strength", 0, 1e30, false, "a number >= 0");
        m.highlight_exponent = c.in_range(c.required(j["highlight"], q, "exponent"),
                                          q + ".exponent", 1, 1e6, false, "a number in [1, 1e6]");
    }
    if (j.contains("mirror")) {
        const std::string q = p + ".mirror";
        c.keys(j["mirror"], q, "a mirror", {"reflectance", "fresnel"});
        m.mirror = c.rgb(c.required(j["mirror"], q, "reflectance"), q + ".reflectance", 1);
        if (j["mirror"].contains("fresnel")) {
            if (!j["mirror"]["fresnel"].is_boolean())
                c.fail(q + ".fresnel",
                       "must be true or false, got " + Checker::show(j["mirror"]["fresnel"]));
            m.fresnel = j["mirror"]["fresnel"].get<bool>();
        }
    }
    return m;
}

RenderBackground parse_background(const Checker& c, const json& j,
                                  const std::filesystem::path& file, const ResourceLimits& limits) {
    const std::string p = "background";
    if (!j.is_object()) c.fail(p, "must be an object, got " + Checker::show(j));
    const json& type = c.required(j, p, "type");
    RenderBackground b;
    if (type == "constant") {
        c.keys(j, p, "a constant background", {"type", "color"});
        b.type = BackgroundType::constant;
        b.color = c.rgb(c.required(j, p, "color"), p + ".color", HUGE_VAL);
    } else if (type == "sky") {
        c.keys(j, p, "a sky", {"type", "zenith", "horizon", "ground"});
        b.type = BackgroundType::sky;
        b.zenith = c.rgb(c.required(j, p, "zenith"), p + ".zenith", HUGE_VAL);
        b.horizon = c.rgb(c.required(j, p, "horizon"), p + ".horizon", HUGE_VAL);
        b.ground = j.contains("ground") ? c.rgb(j["ground"], p + ".ground", HUGE_VAL) : b.horizon;
    } else if (type == "envmap") {
        c.keys(j, p, "an environment map", {"type", "exr", "scale"});
        b.type = BackgroundType::envmap;
        const json& exr = c.required(j, p, "exr");
        if (!exr.is_string() || exr.get<std::string>().empty())
            c.fail(p + ".exr", "must be a file name, got " + Checker::show(exr));
        b.exr = std::filesystem::path(exr.get<std::string>());
        if (b.exr.is_relative()) b.exr = file.parent_path() / b.exr;
        if (j.contains("scale"))
            b.scale = c.in_range(j["scale"], p + ".scale", 0, 1e30, false, "a number >= 0");
        // Anything else that is not a regular file (a directory, a FIFO) is refused by the reader.
        if (std::error_code ec; !std::filesystem::exists(b.exr, ec))
            c.fail(p + ".exr", "names " + b.exr.string() + ", which is not a readable file");
        // Under the image and buffer limits, checked on the header before reading.
        ExrVectors map;
        try {
            map = read_exr_channels(b.exr, {"R", "G", "B"}, limits);
        } catch (const Error& e) {
            c.fail(p + ".exr",
                   std::string("could not be read as an RGB environment map: ") + e.what());
        }
        if (map.width < 2 || map.height < 2)
            c.fail(p + ".exr", "must be at least 2 x 2 texels, got " + std::to_string(map.width) +
                                   " x " + std::to_string(map.height));
        for (float v : map.xyz)
            if (!std::isfinite(v) || v < 0)
                c.fail(p + ".exr",
                       "holds a texel that is negative, Inf or NaN (" + b.exr.string() + ")");
        b.env_width = map.width;
        b.env_height = map.height;
        b.env_rgb = std::move(map.xyz);
    } else {
        c.fail(p + ".type",
               "must be \"constant\", \"sky\" or \"envmap\", got " + Checker::show(type));
    }
    return b;
}

}  // namespace

std::vector<std::int32_t> RenderScene::primitive_materials() const {
    std::vector<std::int32_t> out(shapes.primitive_count(), 0);
    for (std::size_t s = 0; s < shapes.shapes.size(); ++s) {
        const ShapeInfo& info = shapes.shapes[s];
        std::fill_n(out.begin() + info.first_prim, info.prim_count, shape_material[s]);
    }
    return out;
}

RenderScene parse_render_scene(const json& doc, const std::filesystem::path& file,
                               const ResourceLimits& limits) {
    const Checker c{file.empty() ? std::string("<built-in scene>") : file.string()};
    if (!doc.is_object())
        c.fail("(the document)", "must be a JSON object, got " + Checker::show(doc));
    RenderScene rs;
    rs.file = file;

    // The render layer's keys come out of a copy; what is left is the shapes layer's to check.
    json shapes_doc = doc;
    for (const char* key : {"camera", "lights", "materials", "background", "description"})
        shapes_doc.erase(key);

    if (doc.contains("description") && !doc["description"].is_string())
        c.fail("description", "must be a string, got " + Checker::show(doc["description"]));

    if (doc.contains("camera"))
        rs.camera = parse_camera(c, doc["camera"]);
    else
        c.fail("camera", "is required");

    if (doc.contains("lights")) {
        const json& lights = doc["lights"];
        if (!lights.is_array()) c.fail("lights", "must be an array, got " + Checker::show(lights));
        // The shading kernel counts a path's shadow rays in 7 bits (kernels/render.cl).
        if (lights.size() > 64)
            c.fail("lights", "must hold at most 64 lights, got " + std::to_string(lights.size()));
        for (std::size_t i = 0; i < lights.size(); ++i)
            rs.lights.push_back(parse_light(c, lights[i], "lights[" + std::to_string(i) + "]"));
    }

    rs.materials.push_back(RenderMaterial{.name = "default"});
    if (doc.contains("materials")) {
        const json& mats = doc["materials"];
        if (!mats.is_object())
            c.fail("materials", "must be an object of named materials, got " + Checker::show(mats));
        for (const auto& [name, value] : mats.items()) {
            RenderMaterial m = parse_material(c, value, name, "materials." + name);
            if (name == "default")
                rs.materials[0] = std::move(m);
            else
                rs.materials.push_back(std::move(m));
        }
    }

    // Each shape's "material" names one of them (or "default" when absent).
    std::vector<std::int32_t> materials_in_order;
    if (shapes_doc.contains("shapes") && shapes_doc["shapes"].is_array()) {
        json& shapes = shapes_doc["shapes"];
        for (std::size_t i = 0; i < shapes.size(); ++i) {
            std::int32_t index = 0;
            if (shapes[i].is_object() && shapes[i].contains("material")) {
                const std::string p = "shapes[" + std::to_string(i) + "].material";
                const json& name = shapes[i]["material"];
                if (!name.is_string())
                    c.fail(p, "must be a material name, got " + Checker::show(name));
                auto it = std::find_if(
                    rs.materials.begin(), rs.materials.end(),
                    [&](const RenderMaterial& m) { return m.name == name.get<std::string>(); });
                if (it == rs.materials.end()) {
                    std::string list;
                    for (const auto& m : rs.materials) list += (list.empty() ? "" : ", ") + m.name;
                    c.fail(p, "names no material: " + Checker::show(name) + " (defined: " + list +
                                  ")");
                }
                index = std::int32_t(it - rs.materials.begin());
                shapes[i].erase("material");
            }
            materials_in_order.push_back(index);
        }
    }

    if (doc.contains("background"))
        rs.background = parse_background(c, doc["background"], file, limits);

    // The copy no longer holds the render keys; naming them as extra keys only makes the shapes
    // layer's messages about unknown keys list every key a scene takes.
    SceneOptions options = scene_options(limits);
    options.extra_top_keys = {"camera", "lights", "materials", "background", "description"};
    options.extra_shape_keys = {"material"};
    rs.shapes = parse_scene(shapes_doc, file, options);
    if (rs.shapes.shapes.size() != materials_in_order.size())
        c.fail("shapes", "did not give one shape per entry");  // parse_scene's contract
    rs.shape_material = std::move(materials_in_order);
    return rs;
}

RenderScene load_render_scene(const std::filesystem::path& file, const ResourceLimits& limits) {
    // The shapes layer's checked read: the size cap, and malformed JSON reported at its line and
    // column.
    return parse_render_scene(read_scene_json(file, scene_options(limits)), file, limits);
}

std::string_view default_scene_json() {
    // The text of scenes/default.json (a test checks that the two are equal).
    static constexpr std::string_view kDefault = R"json({
  "camera": {"position": [0, 1.6, 6.5], "look_at": [0, 0.8, 0], "up": [0, 1, 0], "vfov_deg": 40,
             "width": 960, "height": 540},
  "lights": [
    {"type": "point", "position": [4, 6, 5], "intensity": [250, 235, 210]},
    {"type": "directional", "direction": [-0.3, -1, -0.4], "intensity": [1.0, 1.05, 1.2]}
  ],
  "materials": {
    "floor": {"albedo": [0.85, 0.85, 0.82], "checker": {"albedo": [0.08, 0.08, 0.1], "size": 1}},
    "chrome": {"albedo": [0, 0, 0], "mirror": {"reflectance": [0.9, 0.9, 0.92]},
               "highlight": {"strength": 1, "exponent": 300}},
    "gold": {"albedo": [0.1, 0.07, 0.02],
             "mirror": {"reflectance": [0.95, 0.7, 0.3], "fresnel": true},
             "highlight": {"strength": 0.8, "exponent": 120}},
    "red": {"albedo": [0.7, 0.08, 0.06], "highlight": {"strength": 0.5, "exponent": 60}}
  },
  "background": {"type": "sky", "zenith": [0.25, 0.45, 0.9], "horizon": [0.85, 0.9, 1.0],
                 "ground": [0.3, 0.28, 0.25]},
  "shapes": [
    {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "floor"},
    {"type": "sphere", "center": [0, 1, 0], "radius": 1, "material": "chrome"},
    {"type": "sphere", "center": [-2.2, 0.7, 0.8], "radius": 0.7, "material": "gold"},
    {"type": "sphere", "center": [2.1, 0.6, 0.9], "radius": 0.6, "material": "red"},
    {"type": "sphere", "center": [1.0, 0.35, 2.2], "radius": 0.35, "material": "chrome"}
  ]
}
)json";
    return kDefault;
}

RenderScene default_render_scene() {
    return parse_render_scene(json::parse(default_scene_json()), {});
}

}  // namespace bounce
