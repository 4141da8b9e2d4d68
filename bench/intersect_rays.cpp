#include "intersect_rays.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <numbers>

#include "bounce/core/error.hpp"
#include "bounce/core/splitmix64.hpp"

namespace bounce::bench {

namespace {

using V3 = std::array<double, 3>;
V3 v3(const float* p) { return {p[0], p[1], p[2]}; }
V3 sub(V3 a, V3 b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3 madd(V3 a, double s, V3 b) { return {a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]}; }
double dot(V3 a, V3 b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3 cross(V3 a, V3 b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
V3 normalize(V3 a) {
    const double s = 1 / std::sqrt(dot(a, a));
    return {s * a[0], s * a[1], s * a[2]};
}
void set_dir(Ray& r, V3 d) {
    r.dir[0] = float(d[0]), r.dir[1] = float(d[1]), r.dir[2] = float(d[2]);
}

constexpr RayKind kKinds[] = {RayKind::camera, RayKind::mirror, RayKind::diffuse, RayKind::random,
                              RayKind::shadow};

}  // namespace

const char* ray_kind_name(RayKind k) {
    switch (k) {
        case RayKind::camera:
            return "camera";
        case RayKind::mirror:
            return "mirror";
        case RayKind::diffuse:
            return "diffuse";
        case RayKind::random:
            return "random";
        case RayKind::shadow:
            return "shadow";
    }
    return "?";
}

const std::vector<RayKind>& all_ray_kinds() {
    static const std::vector<RayKind> kinds(std::begin(kKinds), std::end(kKinds));
    return kinds;
}

std::vector<RayKind> parse_ray_kinds(std::string_view list) {
    bool asked[std::size(kKinds)] = {};
    std::size_t start = 0;
    while (start <= list.size()) {
        const std::size_t end = std::min(list.find(',', start), list.size());
        const std::string_view name = list.substr(start, end - start);
        const auto* k = std::find_if(std::begin(kKinds), std::end(kKinds),
                                     [&](RayKind x) { return name == ray_kind_name(x); });
        if (k == std::end(kKinds)) {
            std::string valid;
            for (RayKind x : kKinds)
                valid += (valid.empty() ? "" : ", ") + std::string(ray_kind_name(x));
            bad_input("--rays: unknown ray kind '" + std::string(name) + "'; expected one of " +
                      valid + ", separated by commas");
        }
        asked[k - std::begin(kKinds)] = true;
        start = end + 1;
    }
    std::vector<RayKind> out;
    for (std::size_t i = 0; i < std::size(kKinds); ++i)
        if (asked[i]) out.push_back(kKinds[i]);
    return out;
}

std::array<double, 3> Box::centre() const {
    return {(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2};
}

double Box::extent() const { return std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]}); }

Box scene_box(const Scene& scene) {
    const double inf = std::numeric_limits<double>::infinity();
    Box b{{inf, inf, inf}, {-inf, -inf, -inf}};
    auto add = [&](V3 p, double r) {
        for (int a = 0; a < 3; ++a)
            b.lo[a] = std::min(b.lo[a], p[a] - r), b.hi[a] = std::max(b.hi[a], p[a] + r);
    };
    for (const Sphere& s : scene.spheres) add(v3(s.center.data()), s.radius);
    for (const TriangleMesh& m : scene.meshes)
        for (std::uint32_t i : m.indices) add(v3(&m.positions[3 * std::size_t(i)]), 0);
    if (!(b.lo[0] <= b.hi[0])) bad_input("the scene has no spheres or triangles to bound");
    return b;
}

Box grown(const Box& box, double fraction) {
    Box g = box;
    for (int a = 0; a < 3; ++a) {
        const double half = (box.hi[a] - box.lo[a]) * fraction / 2;
        g.lo[a] -= half, g.hi[a] += half;
    }
    return g;
}

std::array<double, 3> cosine_direction(const float n[3], double u1, double u2) {
    const V3 w = normalize(v3(n));
    // An orthonormal frame (t, b, w) from the axis least aligned with w.
    const int a = std::fabs(w[0]) < std::fabs(w[1]) ? (std::fabs(w[0]) < std::fabs(w[2]) ? 0 : 2)
                                                    : (std::fabs(w[1]) < std::fabs(w[2]) ? 1 : 2);
    V3 e{0, 0, 0};
    e[a] = 1;
    const V3 t = normalize(cross(e, w)), b = cross(w, t);
    const double r = std::sqrt(u1), phi = 2 * std::numbers::pi * u2;
    const double x = r * std::cos(phi), y = r * std::sin(phi), z = std::sqrt(std::max(0.0, 1 - u1));
    return normalize(madd(madd(V3{z * w[0], z * w[1], z * w[2]}, x, t), y, b));
}

aligned_vector<Ray> diffuse_rays(std::span<const Ray> mirror,
                                 std::span<const std::uint32_t> primary,
                                 std::span<const SurfacePoint> at, std::uint64_t seed) {
    if (primary.size() != mirror.size())
        throw std::invalid_argument("diffuse_rays: one camera ray index per mirror ray");
    SplitMix64 rng{seed};
    aligned_vector<Ray> out(mirror.begin(), mirror.end());
    for (std::size_t i = 0; i < out.size(); ++i) {
        const double u1 = rng.uniform(), u2 = rng.uniform();
        set_dir(out[i], cosine_direction(at[primary[i]].n, u1, u2));
    }
    return out;
}

aligned_vector<Ray> random_rays(const Box& box, std::size_t count, std::uint64_t seed) {
    SplitMix64 rng{seed};
    aligned_vector<Ray> out(count);
    for (Ray& r : out) {
        for (int a = 0; a < 3; ++a) r.org[a] = float(rng.uniform(box.lo[a], box.hi[a]));
        const double z = rng.uniform(-1, 1), phi = 2 * std::numbers::pi * rng.uniform();
        const double s = std::sqrt(std::max(0.0, 1 - z * z));
        set_dir(r, normalize({s * std::cos(phi), s * std::sin(phi), z}));
        r.tmin = 0;
        r.tmax = std::numeric_limits<float>::infinity();
    }
    return out;
}

Float3 light_position(const Box& box) {
    const V3 c = box.centre();
    return {float(c[0]), float(c[1] + 1.5 * box.extent()), float(c[2])};
}

ShadowRays shadow_rays(std::span<const Ray> mirror, std::span<const std::uint32_t> primary,
                       std::span<const SurfacePoint> at, Float3 light) {
    if (primary.size() != mirror.size())
        throw std::invalid_argument("shadow_rays: one camera ray index per mirror ray");
    const V3 l = v3(light.data());
    ShadowRays out;
    for (std::size_t i = 0; i < mirror.size(); ++i) {
        const SurfacePoint& sp = at[primary[i]];
        if (!(dot(sub(l, v3(sp.p)), v3(sp.n)) > 0)) continue;  // the light is behind the surface
        Ray r = mirror[i];
        const V3 to = sub(l, v3(r.org));
        const double dist = std::sqrt(dot(to, to));
        set_dir(r, normalize(to));
        r.tmin = 0;
        r.tmax = float(dist * (1 - 1e-4));
        out.rays.push_back(r);
        out.kept.push_back(std::uint32_t(i));
    }
    return out;
}

// --- Mesh scenes

namespace {

struct MeshName {
    const char* name;
    const char* file;
};
constexpr MeshName kMeshes[] = {
    {"teapot", "teapot.obj"}, {"bunny", "stanford-bunny.obj"}, {"sponza", "sponza-dabrovic.obj"}};

}  // namespace

const std::vector<std::string>& mesh_scene_names() {
    static const std::vector<std::string> names = [] {
        std::vector<std::string> v;
        for (const auto& m : kMeshes) v.emplace_back(m.name);
        return v;
    }();
    return names;
}

std::filesystem::path mesh_scene_file(std::string_view name, const std::filesystem::path& dir) {
    for (const auto& m : kMeshes)
        if (name == m.name) return dir / m.file;
    return {};
}

std::filesystem::path default_mesh_dir() {
    if (const char* d = std::getenv("BOUNCE_MESH_DIR"); d && *d) return d;
    return std::filesystem::path("..") / "shared" / "meshes";
}

gen::Camera framing_camera(const Box& box, double aspect) {
    constexpr double vfov = 45;
    const V3 c = box.centre(), v = normalize({1, 0.6, 1.6});  // from the centre to the eye
    const V3 right = normalize(cross(V3{-v[0], -v[1], -v[2]}, V3{0, 1, 0})),
             up = cross(right, {-v[0], -v[1], -v[2]});
    const double tan_y = std::tan(vfov * std::numbers::pi / 360), tan_x = tan_y * aspect;
    // A corner at offset k from the centre lies at depth dist - k.v in front of the eye and
    // inside the image when |k.right| <= tan_x depth and |k.up| <= tan_y depth.
    double dist = 0;
    for (int i = 0; i < 8; ++i) {
        const V3 k = sub({i & 1 ? box.hi[0] : box.lo[0], i & 2 ? box.hi[1] : box.lo[1],
                          i & 4 ? box.hi[2] : box.lo[2]},
                         c);
        dist = std::max({dist, dot(k, v) + std::fabs(dot(k, right)) / tan_x,
                         dot(k, v) + std::fabs(dot(k, up)) / tan_y});
    }
    dist = std::max(dist, 1e-30);
    const V3 eye = madd(c, dist, v);
    return {{float(eye[0]), float(eye[1]), float(eye[2])},
            {float(c[0]), float(c[1]), float(c[2])},
            {0, 1, 0},
            float(vfov)};
}

gen::BenchScene mesh_bench_scene(const std::string& name, const std::filesystem::path& file,
                                 double aspect) {
    gen::BenchScene bs;
    bs.name = name;
    bs.scene.add_mesh(load_obj(file), file.string());
    bs.camera = framing_camera(scene_box(bs.scene), aspect);
    return bs;
}

}  // namespace bounce::bench
