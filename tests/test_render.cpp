// The renderer: the scene format's render keys and their errors, every scene of scenes/ against
// the double-precision reference renderer (tests/render_reference.hpp) pixel by pixel within the
// bound of docs/ACCURACY.md section 16, the invariants of mirrors, determinism, and the files
// written (EXR read back, PNG, the CLI); and Intersector::occluded, the shadow rays' any-hit query
// as flags, against Query::any ray by ray (random rays and the renderer's own shadow batches), and
// the shadow rays traced in shading against those batches.
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <random>
#include <span>
#include <sstream>

#include "bounce/core/error.hpp"
#include "bounce/io/exr_io.hpp"
#include "bounce/io/image_out.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/render/render.hpp"
#include "bounce/render/render_scene.hpp"
#include "bounce/render/sky_map.hpp"
#include "render_reference.hpp"
#include "support.hpp"

namespace fs = std::filesystem;
using bounce::test::require_bad_input;
using bounce::test::run;
using bounce::test::TempDir;
using json = nlohmann::json;

namespace {

const fs::path kScenes = fs::path(BOUNCE_SOURCE_DIR) / "scenes";

std::string read_text(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

json scene_json(const std::string& name) { return json::parse(read_text(kScenes / name)); }

// The message of the bad_input error that parsing `doc` throws ("" if none).
std::string parse_error(const json& doc, const fs::path& file = kScenes / "test.json") {
    try {
        bounce::parse_render_scene(doc, file);
    } catch (const bounce::Error& e) {
        CHECK(e.code() == bounce::Exit::bad_input);
        return e.what();
    }
    return "";
}

// docs/ACCURACY.md section 16: the relative bound of a pixel's float32 value against the double
// reference, from the highlight's exponent and the path length, in units of u = 2^-24.
double relative_bound(const bounce::RenderScene& s, int max_depth) {
    double e_max = 1;
    for (const auto& m : s.materials)
        if (m.highlight_strength > 0) e_max = std::max(e_max, double(m.highlight_exponent));
    return 0x1p-24 * (8 * e_max + 64 * (max_depth + 1) + 128);
}
// The share of a pixel's sensitivity to a kPerturbPixels shift that float32 sample placement and
// hit points may add (a tenth: a shift of 1e-4 pixel, section 16).
constexpr double kSlopeShare = 0.1;
// Below this, values are zero for the comparison (no cancellation: every term is >= 0).
constexpr double kAbsFloor = 1e-9;
// At most this share of the pixels may lie on edges (silhouettes, checker and shadow borders)
// at the test size; more means the comparison tested little.
constexpr double kMaxEdgeShare = 0.25;

struct Compared {
    std::size_t pixels = 0, edges = 0, bad = 0;
    double worst_ratio = 0;  // the largest |error| / tolerance over the compared pixels
};

Compared compare(const bounce::RenderScene& scene, const bounce::RenderImage& img,
                 const std::vector<bounce::refrender::Pixel>& ref, int max_depth,
                 const std::string& name) {
    Compared c;
    const double rel = relative_bound(scene, max_depth);
    for (std::size_t i = 0; i < ref.size(); ++i) {
        ++c.pixels;
        if (ref[i].edge) {
            ++c.edges;
            continue;
        }
        for (int k = 0; k < 3; ++k) {
            const double want = ref[i].value[k], got = img.rgb[3 * i + k];
            const double tol = kAbsFloor + rel * std::abs(want) + kSlopeShare * ref[i].slope;
            const double err = std::abs(got - want);
            c.worst_ratio = std::max(c.worst_ratio, err / tol);
            if (!(err <= tol)) {
                if (c.bad < 5)
                    UNSCOPED_INFO(name << ": pixel " << i % img.width << "," << i / img.width
                                       << " channel " << k << ": bounce " << got << ", reference "
                                       << want << ", error " << err << " > tolerance " << tol
                                       << " (slope " << ref[i].slope << ")");
                ++c.bad;
            }
        }
    }
    return c;
}

double total_energy(const bounce::RenderImage& img) {
    double e = 0;
    for (float v : img.rgb) e += v;
    return e;
}

}  // namespace

TEST_CASE("The built-in default scene is scenes/default.json", "[render][scene]") {
    CHECK(std::string(bounce::default_scene_json()) == read_text(kScenes / "default.json"));
    const auto s = bounce::default_render_scene();
    CHECK(s.shapes.spheres.size() == 4);
    CHECK(s.shapes.planes.size() == 1);
    CHECK(s.lights.size() == 2);
    CHECK(s.background.type == bounce::BackgroundType::sky);
}

TEST_CASE("Render keys: values and defaults are read", "[render][scene]") {
    const auto s = bounce::load_render_scene(kScenes / "mesh.json");
    CHECK(s.camera.width == 960);
    CHECK(s.camera.up == bounce::Float3{0, 1, 0});  // the default
    REQUIRE(s.lights.size() == 2);
    CHECK(s.lights[1].type == bounce::LightType::directional);
    const float l =
        std::hypot(s.lights[1].direction[0], s.lights[1].direction[1], s.lights[1].direction[2]);
    CHECK(std::abs(l - 1) < 1e-6);  // normalized
    REQUIRE(s.shape_material.size() == 3);
    CHECK(s.materials[s.shape_material[1]].name == "facets");
    CHECK(s.materials[s.shape_material[1]].fresnel);
    CHECK(s.shapes.triangle_count() == 86);
    // Every primitive of the mesh gets its shape's material.
    const auto pm = s.primitive_materials();
    REQUIRE(pm.size() == s.shapes.primitive_count());
    CHECK(pm[0] == s.shape_material[0]);
    CHECK(pm[1] == s.shape_material[1]);
    CHECK(pm[80] == s.shape_material[1]);
    CHECK(pm[81] == s.shape_material[2]);
    CHECK(s.background.ground == s.background.horizon);  // ground defaults to the horizon
}

TEST_CASE("Render keys: bad values are errors naming the file and the JSON path",
          "[render][scene]") {
    const json base = scene_json("default.json");
    struct Case {
        const char* what;
        std::function<void(json&)> edit;
        std::string message;
    };
    const std::vector<Case> cases = {
        {"negative intensity",
         [](json& d) {
             d["lights"][1]["intensity"] = {1, -1, 1};
         },
         "lights[1].intensity must be 3 numbers >= 0"},
        {"two-number intensity",
         [](json& d) {
             d["lights"][0]["intensity"] = {1, 1};
         },
         "lights[0].intensity must be 3 numbers >= 0"},
        {"unknown light type", [](json& d) { d["lights"][0]["type"] = "spot"; },
         "lights[0].type must be \"point\" or \"directional\""},
        {"zero light direction",
         [](json& d) {
             d["lights"][1]["direction"] = {0, 0, 0};
         },
         "lights[1].direction must be a nonzero vector"},
        {"unknown light key",
         [](json& d) {
             d["lights"][0]["color"] = {1, 1, 1};
         },
         "lights[0] has the unknown key \"color\"; a point light takes type, position, intensity"},
        {"no camera", [](json& d) { d.erase("camera"); }, "camera is required"},
        {"far camera",
         [](json& d) {
             d["camera"]["position"] = {0, 1e16, 0};
         },
         "camera.position must be 3 numbers with |x| <= 1e15"},
        {"field of view", [](json& d) { d["camera"]["vfov_deg"] = 180; },
         "camera.vfov_deg must be a number in (0, 179]"},
        {"width", [](json& d) { d["camera"]["width"] = 0; },
         "camera.width must be an integer in [1, 16384]"},
        {"fractional height", [](json& d) { d["camera"]["height"] = 10.5; },
         "camera.height must be an integer"},
        {"up along the view",
         [](json& d) {
             d["camera"]["up"] = {0, -0.8, -6.5};
         },
         "camera.up must not be zero or parallel"},
        {"eye on the target", [](json& d) { d["camera"]["look_at"] = d["camera"]["position"]; },
         "camera.look_at must differ from camera.position"},
        {"intensity past float's range",
         [](json& d) {
             d["lights"][0]["intensity"] = {1, 1e300, 1};
         },
         "lights[0].intensity is out of float's range (|x| <= 3.4e38), got "},
        {"exponent past float's range",
         [](json& d) { d["materials"]["red"]["highlight"]["exponent"] = 1e300; },
         "materials.red.highlight.exponent is out of float's range"},
        {"albedo above 1",
         [](json& d) {
             d["materials"]["red"]["albedo"] = {1.5, 0, 0};
         },
         "materials.red.albedo must be 3 numbers in [0, 1]"},
        {"reflectance",
         [](json& d) { d["materials"]["chrome"]["mirror"]["reflectance"] = "shiny"; },
         "materials.chrome.mirror.reflectance must be 3 numbers in [0, 1]"},
        {"fresnel", [](json& d) { d["materials"]["gold"]["mirror"]["fresnel"] = 1; },
         "materials.gold.mirror.fresnel must be true or false"},
        {"exponent", [](json& d) { d["materials"]["red"]["highlight"]["exponent"] = 0.5; },
         "materials.red.highlight.exponent must be a number in [1, 1e6]"},
        {"checker size", [](json& d) { d["materials"]["floor"]["checker"]["size"] = 0; },
         "materials.floor.checker.size must be a number > 0"},
        {"unknown material key", [](json& d) { d["materials"]["red"]["shininess"] = 3; },
         "materials.red has the unknown key \"shininess\"; a material takes"},
        {"unknown material", [](json& d) { d["shapes"][2]["material"] = "silver"; },
         "shapes[2].material names no material: \"silver\""},
        {"background type",
         [](json& d) {
             d["background"] = {{"type", "stars"}};
         },
         "background.type must be \"constant\", \"sky\" or \"envmap\""},
        {"sky without zenith", [](json& d) { d["background"].erase("zenith"); },
         "background.zenith is required"},
        {"missing map",
         [](json& d) {
             d["background"] = {{"type", "envmap"}, {"exr", "nowhere.exr"}};
         },
         "background.exr names "},
        {"unknown top-level key", [](json& d) { d["fog"] = 1; },
         "has the unknown key \"fog\"; a scene takes shapes, camera, lights, materials, "
         "background"},
        {"shape keys are the shapes layer's", [](json& d) { d["shapes"][1]["radius"] = -1; },
         "shapes[1].radius must be > 0"},
        {"unknown shape key", [](json& d) { d["shapes"][1]["color"] = "red"; },
         "shapes[1] has the unknown key \"color\"; a sphere takes type, name, center, radius, "
         "material"},
    };
    for (const auto& c : cases) {
        json doc = base;
        c.edit(doc);
        const std::string msg = parse_error(doc);
        INFO(c.what << ": " << msg);
        CHECK(msg.find((kScenes / "test.json").string() + ": ") == 0);
        CHECK(msg.find(c.message) != std::string::npos);
    }
    // The unchanged document parses.
    CHECK(parse_error(base).empty());
}

TEST_CASE("Render keys: an environment map that is not an RGB EXR is an error", "[render][scene]") {
    TempDir dir;
    std::ofstream(dir / "not.exr") << "not an exr file";
    json doc = scene_json("default.json");
    doc["background"] = {{"type", "envmap"}, {"exr", "not.exr"}};
    const std::string msg = parse_error(doc, dir.path / "scene.json");
    INFO(msg);
    CHECK(msg.find("background.exr could not be read as an RGB environment map") !=
          std::string::npos);
}

TEST_CASE("scenes/sky.exr is the procedural sky that bounce_make_sky writes", "[render][scenes]") {
    // The shipped map is made by bounce itself: its texels are those of a fresh write of
    // procedural_sky() (both rounded to half), and it has what the sky promises.
    bounce::test::TempDir dir;
    bounce::write_procedural_sky(dir.path / "sky.exr");
    const auto fresh = bounce::read_exr_channels(dir.path / "sky.exr", {"R", "G", "B"});
    const auto shipped = bounce::read_exr_channels(kScenes / "sky.exr", {"R", "G", "B"});
    REQUIRE(shipped.width == bounce::kSkyMapWidth);
    REQUIRE(shipped.height == bounce::kSkyMapHeight);
    REQUIRE(fresh.xyz.size() == shipped.xyz.size());
    std::size_t differ = 0;
    float brightest = 0;
    for (std::size_t i = 0; i < shipped.xyz.size(); ++i) {
        // One half ulp apart at most (another libm may round a texel the other way).
        if (std::abs(fresh.xyz[i] - shipped.xyz[i]) > 1e-3f * std::max(1.0f, shipped.xyz[i]))
            ++differ;
        brightest = std::max(brightest, shipped.xyz[i]);
    }
    CHECK(differ == 0);
    CHECK(brightest > 20);  // the sun disc
    CHECK(fs::file_size(kScenes / "sky.exr") < 400 * 1024);
}

TEST_CASE("Every scene in scenes/ matches the reference renderer pixel by pixel",
          "[render][reference]") {
    auto rt = bounce::test::runtime();
    for (const auto& entry : fs::directory_iterator(kScenes)) {
        if (entry.path().extension() != ".json") continue;
        const std::string name = entry.path().filename().string();
        DYNAMIC_SECTION(name) {
            bounce::RenderScene scene;
            try {
                scene = bounce::load_render_scene(entry.path());
            } catch (const bounce::Error& e) {
                FAIL(e.what());
            }
            const int depth = name == "hall.json" ? 8 : 4;
            bounce::RenderOptions opt;
            opt.width = 64;
            opt.height = 36;
            opt.spp = 2;
            opt.max_depth = depth;
            opt.seed = bounce::test::seed();
            bounce::Renderer renderer(rt, scene);
            const auto img = renderer.render(opt);
            bounce::refrender::Reference ref(scene);
            const auto want = ref.render({opt.width, opt.height, opt.spp, opt.max_depth, opt.seed});
            const Compared c = compare(scene, img, want, depth, name);
            INFO(name << " (seed " << opt.seed << "): " << c.pixels << " pixels, " << c.edges
                      << " on edges (not compared), " << c.bad
                      << " channel values outside the bound; worst " << c.worst_ratio
                      << " of the tolerance");
            CHECK(c.bad == 0);
            CHECK(double(c.edges) <= kMaxEdgeShare * double(c.pixels));
            WARN(name << ": " << c.edges << " of " << c.pixels << " pixels on edges, worst error "
                      << c.worst_ratio << " of the tolerance");
        }
    }
}

TEST_CASE("An environment map background matches the reference", "[render][reference]") {
    // A small map written here (so the test needs nothing from ../shared): smooth bands in
    // latitude and longitude plus a bright patch, 32 x 16 texels.
    TempDir dir;
    const int w = 32, h = 16;
    std::vector<float> rgb(3 * w * h);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            float* t = &rgb[3 * (y * w + x)];
            t[0] = 0.2f + 0.8f * float(y) / float(h - 1);
            t[1] = 0.5f + 0.5f * std::sin(6.2831853f * float(x) / float(w - 1));
            t[2] = (x == 20 && y == 4) ? 20.0f : 0.3f;
        }
    {
        // Channels R, G, B (and A), as the renderer writes them.
        bounce::RenderImage im;
        im.width = w, im.height = h, im.rgb.assign(rgb.begin(), rgb.end());
        bounce::write_render_exr(dir / "env.exr", im, bounce::ExrPixel::float32, false);
    }
    json doc = scene_json("default.json");
    doc["background"] = {{"type", "envmap"}, {"exr", "env.exr"}, {"scale", 0.5}};
    const auto scene = bounce::parse_render_scene(doc, dir.path / "scene.json");
    REQUIRE(scene.background.env_width == w);
    bounce::RenderOptions opt;
    opt.width = 64, opt.height = 36, opt.spp = 1, opt.max_depth = 4,
    opt.seed = bounce::test::seed();
    bounce::Renderer renderer(bounce::test::runtime(), scene);
    const auto img = renderer.render(opt);
    const auto want = bounce::refrender::Reference(scene).render({64, 36, 1, 4, opt.seed});
    const Compared c = compare(scene, img, want, 4, "envmap");
    INFO(c.edges << " edges, " << c.bad << " bad, worst " << c.worst_ratio);
    WARN("generated map: " << c.edges << " of " << c.pixels << " pixels on edges, worst error "
                           << c.worst_ratio << " of the tolerance");
    CHECK(c.bad == 0);
    CHECK(double(c.edges) <= kMaxEdgeShare * double(c.pixels));
}

TEST_CASE("Hall of mirrors: each bounce carries less energy than the last", "[render][invariant]") {
    const auto scene = bounce::load_render_scene(kScenes / "hall.json");
    double r_max = 0;  // the largest reflectance of any mirror in the scene
    for (const auto& m : scene.materials)
        for (float r : m.mirror) r_max = std::max(r_max, double(r));
    bounce::Renderer renderer(bounce::test::runtime(), scene);
    bounce::RenderOptions opt;
    opt.width = 160, opt.height = 90, opt.spp = 2, opt.seed = bounce::test::seed();
    constexpr int kDeep = 10;
    SECTION("the throughput of the paths at each depth falls by at least the reflectance") {
        // The paths at depth k + 1 are a subset of those at depth k, each times a reflectance
        // <= r_max: a renderer that duplicated or lost paths in the compaction, or mixed up their
        // throughputs, breaks this.
        opt.max_depth = kDeep;
        bounce::RenderStats st;
        renderer.render(opt, &st);
        REQUIRE(st.carried.size() == kDeep + 1);
        for (int k = 1; k <= kDeep; ++k) {
            INFO("depth " << k << " carries " << st.carried[k] << ", depth " << k - 1 << " "
                          << st.carried[k - 1]);
            CHECK(st.carried[k] > 0);  // the recursion is deep
            CHECK(st.carried[k] <= r_max * st.carried[k - 1]);
        }
    }
    SECTION("the light each bounce adds to the image falls with the depth") {
        // Bounce k shows the hall seen through k mirrors: farther, smaller and dimmer (the
        // reflectance to the k-th power) than through k - 1. Bounce 0 is excluded: the mirror fills
        // most of the view, so bounce 1 adds more than the direct view. Checked to depth 8, where
        // the steps are still large against the sampling noise of the test's 2 spp.
        double previous_total = 0, previous_step = HUGE_VAL;
        for (int depth = 0; depth <= 8; ++depth) {
            opt.max_depth = depth;
            const double total = total_energy(renderer.render(opt));
            if (depth > 1) {
                const double step = total - previous_total;  // what bounce `depth` added
                INFO("bounce " << depth << " adds " << step << ", bounce " << depth - 1 << " added "
                               << previous_step);
                CHECK(step > 0);
                CHECK(step < previous_step);
            }
            if (depth > 0) previous_step = total - previous_total;
            previous_total = total;
        }
    }
}

TEST_CASE("max_depth 0 shows no reflections", "[render][invariant]") {
    // The same scene with every mirror's reflectance set to 0 renders the same bits at any depth.
    json doc = scene_json("default.json");
    json flat = doc;
    for (auto& [name, m] : flat["materials"].items())
        if (m.contains("mirror")) m.erase("mirror");
    auto rt = bounce::test::runtime();
    bounce::Renderer with(rt, bounce::parse_render_scene(doc, kScenes / "default.json"));
    bounce::Renderer without(rt, bounce::parse_render_scene(flat, kScenes / "default.json"));
    bounce::RenderOptions opt;
    opt.width = 80, opt.height = 45, opt.spp = 2, opt.seed = bounce::test::seed();
    opt.max_depth = 0;
    const auto a = with.render(opt);
    opt.max_depth = 6;
    const auto b = without.render(opt);
    const auto c = with.render(opt);
    CHECK(a.rgb == b.rgb);
    CHECK(a.rgb != c.rgb);  // and the mirrors do reflect at depth 6
}

TEST_CASE("With no lights, mirrors show only the background", "[render][invariant]") {
    json doc = scene_json("default.json");
    doc["lights"] = json::array();
    const auto scene = bounce::parse_render_scene(doc, kScenes / "default.json");
    bounce::Renderer renderer(bounce::test::runtime(), scene);
    bounce::RenderOptions opt;
    opt.width = 80, opt.height = 45, opt.spp = 1, opt.max_depth = 6, opt.aov = true,
    opt.seed = bounce::test::seed();
    const auto img = renderer.render(opt);
    const auto& bg = scene.background;
    const float brightest =
        std::max({bg.zenith[0], bg.zenith[1], bg.zenith[2], bg.horizon[0], bg.horizon[1],
                  bg.horizon[2], bg.ground[0], bg.ground[1], bg.ground[2]});
    std::size_t dark = 0, mirrored = 0;
    for (std::size_t i = 0; i < img.rgb.size() / 3; ++i) {
        const float* p = &img.rgb[3 * i];
        const bool zero = p[0] == 0 && p[1] == 0 && p[2] == 0;
        INFO("pixel " << i << ": " << p[0] << " " << p[1] << " " << p[2] << ", bounces "
                      << img.bounces[i]);
        // A path that ends on a surface with no light is black; one that leaves the scene shows
        // the sky times reflectances <= 1.
        CHECK((zero || std::max({p[0], p[1], p[2]}) <= brightest));
        dark += zero;
        mirrored += !zero && img.bounces[i] > 0;
    }
    CHECK(dark > 0);      // the floor
    CHECK(mirrored > 0);  // the sky in the mirrors
    const auto want = bounce::refrender::Reference(scene).render({80, 45, 1, 6, opt.seed});
    const Compared c = compare(scene, img, want, 6, "no lights");
    CHECK(c.bad == 0);
}

TEST_CASE("The same seed gives the same image and another seed another image", "[render]") {
    const auto scene = bounce::default_render_scene();
    bounce::Renderer renderer(bounce::test::runtime(), scene);
    bounce::RenderOptions opt;
    opt.width = 48, opt.height = 27, opt.spp = 3, opt.max_depth = 3, opt.seed = 7;
    const auto a = renderer.render(opt), b = renderer.render(opt);
    opt.seed = 8;
    const auto c = renderer.render(opt);
    CHECK(a.rgb == b.rgb);
    CHECK(a.rgb != c.rgb);
}

TEST_CASE("An image in many chunks has the bits of one chunk", "[render]") {
    // Chunks of 1000 pixels (not a multiple of a row or of a work-group) give the same bits: each
    // path keeps its pixel's index, random numbers and accumulation order.
    const auto scene = bounce::load_render_scene(kScenes / "hall.json");
    bounce::Renderer renderer(bounce::test::runtime(), scene);
    bounce::RenderOptions opt;
    opt.width = 64, opt.height = 36, opt.spp = 2, opt.max_depth = 6, opt.aov = true;
    const auto whole = renderer.render(opt);
    opt.chunk_pixels = 1000;
    const auto chunked = renderer.render(opt);
    CHECK(whole.rgb == chunked.rgb);
    CHECK(whole.depth == chunked.depth);
    CHECK(whole.bounces == chunked.bounces);
}

TEST_CASE("Rendering into an image reuses its memory and gives the bits of a fresh render",
          "[render]") {
    // The radiance accumulates in the image's own memory: a second frame into the same image
    // overwrites the first (no clearing), a frame of another size resizes it, and every frame has
    // the bits of a render into a new image. Poisoned memory shows any pixel left unwritten.
    const auto scene = bounce::default_render_scene();
    bounce::Renderer renderer(bounce::test::runtime(), scene);
    bounce::RenderOptions opt;
    opt.width = 40, opt.height = 24, opt.spp = 2, opt.max_depth = 4, opt.seed = 3;
    const auto fresh = renderer.render(opt);
    bounce::RenderImage image;
    image.rgb.assign(3 * 40 * 24, std::numeric_limits<float>::quiet_NaN());
    const float* memory = image.rgb.data();
    renderer.render(opt, image);
    CHECK(image.rgb.data() == memory);
    CHECK(image.width == 40);
    CHECK(image.height == 24);
    CHECK(image.rgb == fresh.rgb);
    renderer.render(opt, image);  // again: the sums restart
    CHECK(image.rgb == fresh.rgb);
    opt.width = 24, opt.height = 12, opt.spp = 1;
    const auto small = renderer.render(opt);
    renderer.render(opt, image);
    CHECK(image.rgb.size() == 3 * 24 * 12);
    CHECK(image.rgb == small.rgb);
}

TEST_CASE("Render options out of range are errors", "[render]") {
    bounce::Renderer renderer(bounce::test::runtime(), bounce::default_render_scene());
    bounce::RenderOptions opt;
    opt.width = 8, opt.height = 8;
    opt.spp = 0;
    CHECK_THROWS_AS(renderer.render(opt), bounce::Error);
    opt.spp = 1, opt.max_depth = -1;
    CHECK_THROWS_AS(renderer.render(opt), bounce::Error);
    opt.max_depth = 1, opt.width = 20000;
    CHECK_THROWS_AS(renderer.render(opt), bounce::Error);
}

TEST_CASE("A wrong image given to the writers is bad input naming the file; nothing written",
          "[render][output]") {
    TempDir dir;
    const std::string exr = dir / "bad.exr", png = dir / "bad.png";
    bounce::RenderImage empty;
    require_bad_input([&] { bounce::write_render_exr(exr, empty, bounce::ExrPixel::half, false); },
                      {exr, "the image has no pixels or the wrong size (0 x 0, 0 floats of rgb)"});
    require_bad_input([&] { bounce::write_render_png(png, empty, 0); },
                      {png, "the image has no pixels or the wrong size (0 x 0, 0 floats of rgb)"});
    bounce::RenderImage img;
    img.width = 4, img.height = 2;
    img.rgb.assign(3 * 8 - 1, 0.5f);
    require_bad_input([&] { bounce::write_render_png(png, img, 0); },
                      {png, "(4 x 2, 23 floats of rgb)"});
    img.rgb.assign(3 * 8, 0.5f);
    require_bad_input([&] { bounce::write_render_exr(exr, img, bounce::ExrPixel::float32, true); },
                      {exr, "AOVs asked for but not rendered"});
    CHECK(dir.entries().empty());
    // The same image is written where it is whole.
    bounce::write_render_exr(exr, img, bounce::ExrPixel::float32, false);
    bounce::write_render_png(png, img, 0);
    CHECK(dir.entries() == std::vector<std::string>{"bad.exr", "bad.png"});
}

TEST_CASE("The EXR written is read back: size, channels, no NaN", "[render][output]") {
    TempDir dir;
    bounce::Renderer renderer(bounce::test::runtime(), bounce::default_render_scene());
    bounce::RenderOptions opt;
    opt.width = 40, opt.height = 24, opt.spp = 1, opt.max_depth = 3, opt.aov = true;
    const auto img = renderer.render(opt);
    for (auto pixel : {bounce::ExrPixel::half, bounce::ExrPixel::float32}) {
        const std::string file = dir / (pixel == bounce::ExrPixel::half ? "h.exr" : "f.exr");
        bounce::write_render_exr(file, img, pixel, true);
        Imf::InputFile in(file.c_str());
        const auto dw = in.header().dataWindow();
        CHECK(dw.max.x - dw.min.x + 1 == 40);
        CHECK(dw.max.y - dw.min.y + 1 == 24);
        std::vector<std::string> names;
        for (auto it = in.header().channels().begin(); it != in.header().channels().end(); ++it) {
            names.push_back(it.name());
            CHECK(it.channel().type == (pixel == bounce::ExrPixel::half ? Imf::HALF : Imf::FLOAT));
        }
        CHECK(names ==
              std::vector<std::string>{"A", "B", "G", "N.X", "N.Y", "N.Z", "R", "Z", "bounces"});
        const auto rgb = bounce::read_exr_channels(file, {"R", "G", "B"});
        REQUIRE(rgb.xyz.size() == img.rgb.size());
        for (std::size_t i = 0; i < rgb.xyz.size(); ++i) {
            REQUIRE(!std::isnan(rgb.xyz[i]));
            if (pixel == bounce::ExrPixel::float32)
                REQUIRE(rgb.xyz[i] == img.rgb[i]);
            else
                REQUIRE(std::abs(rgb.xyz[i] - img.rgb[i]) <=
                        0x1p-11f * std::abs(img.rgb[i]) + 0x1p-24f);
        }
        const auto n = bounce::read_exr_channels(file, {"N.X", "N.Y", "N.Z"});
        for (float v : n.xyz) REQUIRE(!std::isnan(v));
    }
    // Nothing else was left in the directory (the temporary files were renamed).
    CHECK(dir.entries() == std::vector<std::string>{"f.exr", "h.exr"});
}

TEST_CASE("bounce render writes EXR and PNG, and rejects bad scenes before rendering",
          "[render][cli]") {
    TempDir dir;
    auto r = run("render -o " + dir / "out.exr" + " --png " + dir / "out.png" +
                 " --width 32 --height 18 --spp 2 --max-depth 2 --aov --exposure 1");
    INFO(r.output);
    REQUIRE(r.code == 0);
    CHECK(r.output.find("Mrays/s") != std::string::npos);
    CHECK(r.output.find("camera 1152 ") != std::string::npos);  // 32 x 18 x 2 camera rays
    const auto rgb = bounce::read_exr_channels(dir / "out.exr", {"R", "G", "B"});
    CHECK(rgb.width == 32);
    CHECK(rgb.height == 18);
    const std::string png = read_text(dir / "out.png");
    REQUIRE(png.size() > 8);
    CHECK(png.substr(1, 3) == "PNG");

    // A bad scene: exit code 3, the JSON path named, no output written.
    json doc = scene_json("default.json");
    doc["lights"][1]["intensity"] = {1, 2};
    std::ofstream(dir / "bad.json") << doc.dump();
    auto bad = run("render " + dir / "bad.json" + " -o " + dir / "bad.exr");
    INFO(bad.output);
    CHECK(bad.code == 3);
    CHECK(bad.output.find("bad.json: lights[1].intensity must be 3 numbers >= 0") !=
          std::string::npos);
    CHECK(!fs::exists(dir / "bad.exr"));
    auto missing = run("render " + dir / "none.json" + " -o " + dir / "none.exr");
    CHECK(missing.code == 3);
    CHECK(!fs::exists(dir / "none.exr"));
}

namespace {

// Intersector::occluded against Intersector::intersect(..., Query::any) on the same rays: the flag
// must be 1 exactly where the any-hit query finds a hit, ray by ray, and stats.hits the same
// count. Prints the seed, the ray and its inputs at the first difference.
void check_occluded(bounce::Intersector& ix, const std::vector<bounce::Ray>& rays,
                    const std::string& what, std::size_t* occluded_out = nullptr) {
    std::vector<bounce::Hit> hits(rays.size());
    std::vector<std::uint8_t> flags(rays.size(), 0xee);
    const auto any = ix.intersect(rays, hits, bounce::Query::any);
    const auto occ = ix.occluded(rays, flags);
    std::size_t bad = 0, occluded = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
        const bool want = hits[i].prim >= 0;
        occluded += flags[i] == 1;
        if (flags[i] != (want ? 1 : 0)) {
            if (bad++ == 0) {
                const bounce::Ray& r = rays[i];
                FAIL_CHECK(what << ": ray " << i << " of " << rays.size() << " (org " << r.org[0]
                                << " " << r.org[1] << " " << r.org[2] << ", dir " << r.dir[0] << " "
                                << r.dir[1] << " " << r.dir[2] << ", [" << r.tmin << ", " << r.tmax
                                << "]): occluded flag " << int(flags[i]) << ", any-hit prim "
                                << hits[i].prim << "; " << bounce::test::seed_text());
            }
        }
    }
    CHECK(bad == 0);
    CHECK(occ.hits == any.hits);
    CHECK(occ.hits == occluded);
    if (occluded_out) *occluded_out = occluded;
}

// Random rays about the scene's camera: origins in a box around it and the scene, random
// directions (not normalized), intervals from [0, inf] to short ones, and some empty or
// non-finite rays (which the kernels treat as misses).
std::vector<bounce::Ray> random_rays(const bounce::RenderScene& s, std::size_t n,
                                     std::mt19937_64& rng) {
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    std::vector<bounce::Ray> rays(n);
    for (auto& r : rays) {
        for (int a = 0; a < 3; ++a) {
            // Between the camera and the origin, widened: rays start inside and outside objects.
            const float c = s.camera.position[a];
            r.org[a] = (u(rng) * 1.4f - 0.2f) * c + (u(rng) - 0.5f) * 6.0f;
            r.dir[a] = u(rng) * 2.0f - 1.0f;
        }
        r.tmin = u(rng) < 0.5f ? 0.0f : 0x1p-126f;
        const float k = u(rng);
        r.tmax = k < 0.4f ? INFINITY : k < 0.9f ? u(rng) * 12.0f : -1.0f;  // 10% empty
        if (u(rng) < 0.02f) r.dir[rng() % 3] = std::numeric_limits<float>::quiet_NaN();
        if (u(rng) < 0.02f) r.org[rng() % 3] = INFINITY;
    }
    return rays;
}

}  // namespace

TEST_CASE("Intersector::occluded flags exactly the rays the any-hit query hits",
          "[render][occluded]") {
    std::mt19937_64 rng(bounce::test::seed());
    for (const std::string name : {"default", "hall", "glossy", "mesh", "chrome"}) {
        DYNAMIC_SECTION(name) {
            const auto scene = bounce::load_render_scene(kScenes / (name + ".json"));
            bounce::Intersector ix(bounce::test::runtime(), scene.shapes);
            const auto rays = random_rays(scene, 20000, rng);
            std::size_t occluded = 0;
            check_occluded(ix, rays, std::string(name) + ", random rays", &occluded);
            // Both answers occur (at least 1% each; chrome's one ball blocks 4% of these rays):
            // a constant flag would fail.
            CHECK(occluded > rays.size() / 100);
            CHECK(occluded < rays.size() - rays.size() / 100);
            // Partial packets (the last work-item's lanes past the count) and small batches.
            for (std::size_t count : {0, 1, 15, 17, 1007}) {
                const std::vector<bounce::Ray> part(rays.begin(), rays.begin() + count);
                check_occluded(ix, part,
                               std::string(name) + ", " + std::to_string(count) + " rays");
            }
            // Chunks of 64 rays: the flags of each chunk land at its offset.
            bounce::IntersectOptions small;
            small.chunk_rays = 64;
            bounce::Intersector chunked(bounce::test::runtime(), scene.shapes, small);
            check_occluded(chunked, std::vector<bounce::Ray>(rays.begin(), rays.begin() + 1001),
                           std::string(name) + ", chunks of 64");
        }
    }
}

TEST_CASE("The renderer's shadow batches get the any-hit query's answers from occluded",
          "[render][occluded]") {
    // The very batches a render hands Intersector::occluded (empty slots included), through
    // RenderOptions::on_trace, checked against the any-hit query ray by ray. Chrome is left out:
    // nothing in it casts a shadow.
    for (const char* name : {"default", "hall", "glossy", "mesh"}) {
        DYNAMIC_SECTION(name) {
            const auto scene = bounce::load_render_scene(kScenes / (std::string(name) + ".json"));
            bounce::Renderer renderer(bounce::test::runtime(), scene);
            bounce::Intersector ix(bounce::test::runtime(), scene.shapes);
            bounce::RenderOptions opt;
            opt.width = 80, opt.height = 45, opt.spp = 1, opt.max_depth = 3;
            std::vector<std::vector<bounce::Ray>> batches;
            std::size_t closest = 0;
            opt.on_trace = [&](std::span<const bounce::Ray> rays, bounce::TraceCall call) {
                if (call == bounce::TraceCall::occluded)
                    batches.emplace_back(rays.begin(), rays.end());
                else
                    ++closest;
            };
            renderer.render(opt);
            REQUIRE(!batches.empty());
            CHECK(closest == batches.size());  // one shadow batch after each closest-hit batch
            std::size_t occluded = 0, slots = 0;
            for (std::size_t b = 0; b < batches.size(); ++b) {
                std::size_t o = 0;
                check_occluded(ix, batches[b],
                               std::string(name) + ", shadow batch " + std::to_string(b), &o);
                occluded += o, slots += batches[b].size();
            }
            CHECK(occluded > 0);  // some shadows: the flags were tested on both answers
            CHECK(occluded < slots);
        }
    }
}

TEST_CASE("Shadow rays traced in shading give the bits of the shadow batches through occluded",
          "[render][occluded]") {
    // render_shade traces its shadow rays itself (the default); with RenderOptions::on_trace set
    // they go as batches through Intersector::occluded, and render_finish adds their light. The
    // same rays, traversal and additions: the same bits, the same counts. Odd sizes leave partial
    // work-items, chunks of 1000 pixels partial wavefronts, 3 samples the read-modify-write of
    // pixels after the first.
    for (const std::string name : {"default", "hall", "glossy", "mesh", "chrome"}) {
        DYNAMIC_SECTION(name) {
            const auto scene = bounce::load_render_scene(kScenes / (name + ".json"));
            bounce::Renderer renderer(bounce::test::runtime(), scene);
            for (const std::size_t chunk : {std::size_t(1) << 21, std::size_t(1000)}) {
                INFO("chunk_pixels " << chunk);
                bounce::RenderOptions opt;
                opt.width = 67, opt.height = 29, opt.spp = 3, opt.max_depth = 4, opt.aov = true;
                opt.chunk_pixels = chunk;
                bounce::RenderStats in_shade, batched;
                const auto a = renderer.render(opt, &in_shade);
                std::size_t shadow_batches = 0;
                opt.on_trace = [&](std::span<const bounce::Ray>, bounce::TraceCall call) {
                    shadow_batches += call == bounce::TraceCall::occluded;
                };
                const auto b = renderer.render(opt, &batched);
                CHECK(a.rgb == b.rgb);
                CHECK(a.depth == b.depth);
                CHECK(a.bounces == b.bounces);
                CHECK(in_shade.shadow_rays == batched.shadow_rays);
                CHECK(in_shade.mirror_rays == batched.mirror_rays);
                CHECK(in_shade.shadow_intersect == 0);  // no batch of shadow rays
                CHECK(shadow_batches > 0);
                CHECK(batched.shadow_intersect > 0);
            }
        }
    }
}

TEST_CASE("Intersector::occluded rejects a flag buffer of the wrong length", "[render][occluded]") {
    bounce::Intersector ix(bounce::test::runtime(), bounce::default_render_scene().shapes);
    std::vector<bounce::Ray> rays(5);
    std::vector<std::uint8_t> flags(4);
    try {
        ix.occluded(rays, flags);
        FAIL("no error");
    } catch (const bounce::Error& e) {
        CHECK(e.code() == bounce::Exit::bad_input);
        CHECK(std::string(e.what()).find("5 rays but room for 4 flags") != std::string::npos);
    }
}
