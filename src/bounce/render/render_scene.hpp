// The render part of the scene format (docs/SCENES.md, "Rendering"): the camera, the lights, the
// materials, each shape's material and the background, read from the same JSON document as the
// shapes. This layer checks its own keys and hands a copy of the document without them to
// bounce::parse_scene, which checks the shapes' keys; so every unknown key is an error in one of
// the two layers, and every error names the file and the JSON path before any rendering starts.
#pragma once

#include <cstdint>
#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "bounce/geometry/scene.hpp"

namespace bounce {

// A pinhole camera. The image plane spans vfov_deg vertically and width/height times as much
// horizontally; pixel (0, 0) is the top left.
struct RenderCamera {
    Float3 position{0, 0, 0};
    Float3 look_at{0, 0, -1};
    Float3 up{0, 1, 0};
    float vfov_deg = 45;  // in (0, 180)
    int width = 640;      // in [1, 16384]
    int height = 360;
};

enum class LightType : std::uint8_t { point, directional };

struct RenderLight {
    LightType type = LightType::point;
    Float3 position{};   // point: where it is
    Float3 direction{};  // directional: the unit direction the light travels in
    Float3 intensity{};  // RGB, >= 0: point lights fall off as 1/r^2, directional ones do not
};

// One material: a diffuse (Lambert) albedo, optionally a checker of two albedos, a Phong highlight
// from the reflected light direction, and a mirror.
struct RenderMaterial {
    std::string name;
    Float3 albedo{0.5f, 0.5f, 0.5f};  // each in [0, 1]
    bool checker = false;             // the cells alternate albedo and checker_albedo
    Float3 checker_albedo{0, 0, 0};
    float checker_size = 1;        // > 0, world units
    float highlight_strength = 0;  // >= 0
    float highlight_exponent = 1;  // >= 1
    Float3 mirror{0, 0, 0};        // reflectance at normal incidence, each in [0, 1]
    bool fresnel = false;          // Schlick: F = R0 + (1 - R0)(1 - cos)^5, R0 = mirror
    bool is_mirror() const { return mirror[0] > 0 || mirror[1] > 0 || mirror[2] > 0; }
};

enum class BackgroundType : std::uint8_t { constant, sky, envmap };

// What a ray that leaves the scene sees.
struct RenderBackground {
    BackgroundType type = BackgroundType::constant;
    Float3 color{0, 0, 0};    // constant
    Float3 zenith{0, 0, 0};   // sky: straight up
    Float3 horizon{0, 0, 0};  // sky: at the horizon, blended linearly in the direction's y
    Float3 ground{0, 0, 0};   // sky: straight down
    // envmap: a latitude-longitude map in OpenEXR's convention (ImfEnvmap.h: +y up, the top row is
    // straight up, longitude atan2(x, z) runs from +pi at the left column to -pi at the right),
    // RGB of env_width x env_height texels, rows top to bottom, times `scale`.
    std::filesystem::path exr;
    float scale = 1;
    int env_width = 0;
    int env_height = 0;
    std::vector<float> env_rgb;
};

struct RenderScene {
    std::filesystem::path file;  // where it was read from, for messages ("" for built-in)
    Scene shapes;
    RenderCamera camera;
    std::vector<RenderLight> lights;
    std::vector<RenderMaterial> materials;     // [0] is "default" unless the file defines its own
    std::vector<std::int32_t> shape_material;  // per entry of shapes.shapes, into materials
    RenderBackground background;
    // The material index of every primitive id (what the shading kernel reads).
    std::vector<std::int32_t> primitive_materials() const;
};

// Reads a scene file (shapes and render keys). Errors throw Error(Exit::bad_input) naming the file
// and the JSON path: "scene.json: lights[1].intensity must be 3 numbers >= 0".
// Under `limits` (src/bounce/core/limits.hpp): the scene file's size, the triangles, the environment
// map's pixels and bytes.
RenderScene load_render_scene(const std::filesystem::path& file, const ResourceLimits& limits = {});
// The same from a parsed document; `file` names it in messages and anchors relative paths (OBJ
// meshes, the environment map).
RenderScene parse_render_scene(const nlohmann::json& doc, const std::filesystem::path& file,
                               const ResourceLimits& limits = {});

// The built-in default scene (the text of scenes/default.json, embedded at build time) and the
// scene parsed from it.
std::string_view default_scene_json();
RenderScene default_render_scene();

}  // namespace bounce
