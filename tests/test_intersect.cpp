// Batch intersection (kernels/intersect.cl through Intersector), ray by ray:
//  - bit for bit against the brute-force float reference over the whole scene (bounce::ref::
//    closest_hit: the kernel's per-primitive arithmetic, no BVH), so that a difference is a
//    traversal defect;
//  - against the exact answer (the same formulas in long double), judged with the bounds of
//    docs/ACCURACY.md §15: hit or miss agree unless the ray is marginal, t within the derived
//    bound, the same primitive or a documented tie;
//  - and by property where a reference per ray costs too much: no miss from inside closed meshes,
//    no self-hit of spawned rays, no false occlusion of shadow rays.
// Every failure prints the seed, the ray index, the ray as hex floats and both answers.
#include <algorithm>
#include <array>
#include <bit>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "bounce/core/error.hpp"
#include "bounce/core/splitmix64.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/geometry/ray_order.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/geometry/scene_gen.hpp"
#include "bounce/reference/reference.hpp"
#include "support.hpp"

using namespace bounce;
using ref::ExactCandidate;
using ref::LVec;
using ref::Vec3;

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr long double kInfL = std::numeric_limits<long double>::infinity();
// Rays from inside each closed mesh (no misses at all over 1M rays), and spawned rays per
// scene scale (pbrt's Reintersect test: 1M).
constexpr std::size_t kInsideRays = std::size_t(1) << 20;
constexpr std::size_t kSpawnRays = std::size_t(1) << 20;
// Of those, how many are also compared with the exact reference one by one (brute force over all
// primitives in long double).
constexpr std::size_t kJudgedRays = std::size_t(1) << 12;

// ---- random numbers: SplitMix64, the same stream on every machine, with unit vectors ----------
struct Rng : bounce::SplitMix64 {
    explicit Rng(std::uint64_t seed) : SplitMix64{seed} {}
    // A uniform random unit vector (in double).
    std::array<double, 3> unit() {
        const double z = uniform(-1, 1), phi = uniform(0, 6.283185307179586);
        const double s = std::sqrt(std::max(0.0, 1 - z * z));
        return {s * std::cos(phi), s * std::sin(phi), z};
    }
};

std::uint64_t stream(std::uint64_t k) { return test::seed() ^ (0x1000193ULL * (k + 1)); }

using bounce::test::seed_text;
std::string ray_text(const Ray& r) {
    char buf[320];
    std::snprintf(buf, sizeof buf, "org (%a, %a, %a) dir (%a, %a, %a) tmin %a tmax %a", r.org[0],
                  r.org[1], r.org[2], r.dir[0], r.dir[1], r.dir[2], r.tmin, r.tmax);
    return buf;
}
std::string hit_text(const Hit& h) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "t %a (%.9g) prim %d u %a v %a", h.t, h.t, h.prim, h.u, h.v);
    return buf;
}

Ray make_ray(Vec3<float> o, Vec3<float> d, float tmin = 0, float tmax = kInf) {
    return Ray{{o.x, o.y, o.z}, tmin, {d.x, d.y, d.z}, tmax};
}
Vec3<float> f3(const std::array<double, 3>& a) { return {float(a[0]), float(a[1]), float(a[2])}; }
Vec3<float> f3(double x, double y, double z) { return {float(x), float(y), float(z)}; }
Float3 a3(Vec3<float> v) { return {v.x, v.y, v.z}; }

// ---- failures: counted, the first few kept with everything needed to replay them ----------------
struct Failures {
    std::size_t count = 0;
    std::string text;
    void add(std::size_t i, const Ray& r, const std::string& what) {
        if (++count <= 8) {
            std::ostringstream s;
            s << "  ray " << i << ": " << ray_text(r) << "\n    " << what << "\n";
            text += s.str();
        }
    }
};
#define CHECK_NO_FAILURES(f, what)                                                             \
    do {                                                                                       \
        INFO(seed_text() << "\n" << (what) << ": " << (f).count << " failures\n" << (f).text); \
        CHECK((f).count == 0);                                                                 \
    } while (0)

// ---- tracing ---------------------------------------------------------------------------------
std::vector<Hit> trace(Intersector& isect, const std::vector<Ray>& rays, Query q = Query::closest) {
    std::vector<Hit> hits(rays.size(),
                          Hit{-1, -2, -1, -1});  // garbage: every entry must be written
    isect.intersect(rays, hits, q);
    return hits;
}

bool is_triangle(const Scene& s, std::int32_t prim) {
    return prim >= 0 && s.shape_of(prim).type == ShapeType::mesh;
}

// The kernel against the brute-force float reference, bit for bit: t, prim, and (u, v) for
// triangles (a sphere's and a plane's (u, v) come from atan2/acos and the plane's basis, checked
// elsewhere).
void check_bitwise(const Scene& scene, const std::vector<Ray>& rays, const std::vector<Hit>& hits,
                   std::size_t count, const std::string& what) {
    Failures f;
    for (std::size_t i = 0; i < std::min(count, rays.size()); ++i) {
        const Hit r = ref::closest_hit(scene, rays[i]);
        const Hit& k = hits[i];
        bool same = std::bit_cast<std::uint32_t>(k.t) == std::bit_cast<std::uint32_t>(r.t) &&
                    k.prim == r.prim;
        if (same && is_triangle(scene, r.prim))
            same = std::bit_cast<std::uint32_t>(k.u) == std::bit_cast<std::uint32_t>(r.u) &&
                   std::bit_cast<std::uint32_t>(k.v) == std::bit_cast<std::uint32_t>(r.v);
        if (!same)
            f.add(i, rays[i], "kernel " + hit_text(k) + "\n    float reference " + hit_text(r));
    }
    CHECK_NO_FAILURES(f, what + ": kernel vs brute-force float reference (bit for bit)");
}

// ---- the oracle: a kernel answer judged against the exact classification (ACCURACY.md §15.5)
// -----
struct Judged {
    std::size_t rays = 0, hits = 0, ties = 0, marginal = 0;
    long double worst = 0;  // the largest |t - t*| / dt over the hits: how tight the bound is
};
std::vector<ExactCandidate> exact_all(const Scene& scene, const Ray& ray) {
    std::vector<ExactCandidate> c(scene.primitive_count());
    for (std::size_t j = 0; j < c.size(); ++j)
        c[j] = ref::exact_candidate(scene, ray, std::int32_t(j));
    return c;
}
// "" when the kernel's answer `h` to `ray` is right; else why not. `tie` is set when the kernel's
// primitive is not the exact closest one but within the bounds of it (closest queries).
// `marginal` is set when the kernel hits where exactly nothing is in range, but within the bounds
// (a root within its error of tmin, an edge or a grazing ray).
std::string judge(const Scene& scene, const Ray& ray, const Hit& h, Query q, bool* tie,
                  bool* marginal, long double* ratio) {
    char buf[400];
    if (!ref::ray_valid(ray))
        return h.prim == -1 && h.t == kInf ? "" : "an invalid ray must miss (t = +inf, prim = -1)";
    const std::vector<ExactCandidate> c = exact_all(scene, ray);
    const long double tmin = ray.tmin, tmax = ray.tmax;
    long double limit = kInfL;  // min over definite hits of t + dt: the closest may not be beyond
    int definite = -1, exact_prim = -1;
    long double exact_t = kInfL;
    for (std::size_t j = 0; j < c.size(); ++j) {
        const ExactCandidate& e = c[j];
        for (int i = 0; i < e.roots; ++i) {
            // The exact closest: inside or on the boundary, smallest t, then smallest prim.
            if ((e.inside || e.marginal) && e.t[i] >= tmin && e.t[i] <= tmax && e.t[i] < exact_t)
                exact_t = e.t[i], exact_prim = int(j);
            // (+ the rounding of the kernel's tmin + t_bound)
            const long double margin =
                std::max(2 * e.dt[i], e.dt[i] + e.reject + 0x1p-23L * std::fabs(tmin));
            if (e.inside && !e.marginal && e.t[i] >= tmin + margin && e.t[i] <= tmax - e.dt[i]) {
                if (e.t[i] + e.dt[i] < limit) limit = e.t[i] + e.dt[i], definite = int(j);
            }
        }
    }
    if (h.prim == -1) {
        if (!(h.t == kInf)) return "a miss must have t = +inf";
        if (definite < 0) return "";
        const ExactCandidate& e = c[definite];
        std::snprintf(buf, sizeof buf,
                      "kernel missed; exact: prim %d is hit at t %.12Lg (bound %.3Lg)", definite,
                      e.t[0], e.dt[0]);
        return buf;
    }
    if (h.prim < 0 || std::size_t(h.prim) >= c.size()) return "prim id out of range";
    if (!(tmin <= h.t && h.t <= tmax)) return "t outside [tmin, tmax]";
    const ExactCandidate& e = c[std::size_t(h.prim)];
    bool near_root = false;
    long double best_err = kInfL, best_dt = 0;
    for (int i = 0; i < e.roots; ++i) {
        const long double err = std::fabs(h.t - e.t[i]);
        if (err <= e.dt[i]) near_root = true;
        if (err < best_err) best_err = err, best_dt = e.dt[i];
    }
    if (best_dt > 0 && best_dt < kInfL) *ratio = best_err / best_dt;  // against the nearest root
    if (!(e.inside || e.marginal) || !near_root) {
        std::snprintf(buf, sizeof buf,
                      "kernel hit prim %d, but exactly it is %s; |t - t*| = %.3Lg, bound %.3Lg",
                      h.prim,
                      e.inside     ? "hit"
                      : e.marginal ? "marginal"
                                   : "missed",
                      best_err, best_dt);
        return buf;
    }
    if (q == Query::closest && h.t > limit) {
        std::snprintf(buf, sizeof buf, "prim %d is exactly closer: t %.12Lg + bound < kernel's t",
                      definite, limit);
        return buf;
    }
    if (exact_prim < 0)
        *marginal = true;
    else if (q == Query::closest && h.prim != exact_prim)
        *tie = true;
    return "";
}
// Judges the first `count` answers; the ties are printed, not failed (ACCURACY.md §15.5).
Judged judge_all(const Scene& scene, const std::vector<Ray>& rays, const std::vector<Hit>& hits,
                 Query q, std::size_t count, const std::string& what) {
    Judged j;
    Failures f;
    for (std::size_t i = 0; i < std::min(count, rays.size()); ++i) {
        bool tie = false, marginal = false;
        long double ratio = 0;
        const std::string why = judge(scene, rays[i], hits[i], q, &tie, &marginal, &ratio);
        j.worst = std::max(j.worst, ratio);
        ++j.rays;
        j.hits += hits[i].prim >= 0;
        j.ties += tie;
        j.marginal += marginal;
        if (!why.empty()) f.add(i, rays[i], "kernel " + hit_text(hits[i]) + ": " + why);
    }
    std::printf(
        "[intersect] %s (%s): %zu rays judged, %zu hits, %zu ties, %zu marginal hits, "
        "max |t - t*| / bound %.3Lg\n",
        what.c_str(), q == Query::closest ? "closest" : "any", j.rays, j.hits, j.ties, j.marginal,
        j.worst);
    CHECK_NO_FAILURES(f, what + (q == Query::closest ? " (closest)" : " (any)") +
                             ": kernel vs the exact answer within the §15 bounds");
    return j;
}

// Any-hit and closest-hit agree on hit or miss exactly (the same per-primitive tests).
void check_any_agrees(const std::vector<Ray>& rays, const std::vector<Hit>& closest,
                      const std::vector<Hit>& any, const std::string& what) {
    Failures f;
    for (std::size_t i = 0; i < rays.size(); ++i)
        if ((closest[i].prim >= 0) != (any[i].prim >= 0) || (any[i].prim < 0 && any[i].t != kInf))
            f.add(i, rays[i], "closest " + hit_text(closest[i]) + ", any " + hit_text(any[i]));
    CHECK_NO_FAILURES(f, what + ": any-hit vs closest-hit on hit/miss");
}

// Traces closest and any, and checks bit for bit (first `bitwise` rays), against the exact
// answer (first `judged` rays) and any against closest (all).
void check_scene(const Scene& scene, const std::vector<Ray>& rays, const std::string& what,
                 std::size_t bitwise, std::size_t judged, Intersector* shared = nullptr) {
    std::unique_ptr<Intersector> own;
    if (!shared) own = std::make_unique<Intersector>(test::runtime(), scene);
    Intersector& isect = shared ? *shared : *own;
    const std::vector<Hit> closest = trace(isect, rays), any = trace(isect, rays, Query::any);
    check_bitwise(scene, rays, closest, bitwise, what);
    judge_all(scene, rays, closest, Query::closest, judged, what);
    judge_all(scene, rays, any, Query::any, judged, what);
    check_any_agrees(rays, closest, any, what);
}

// ---- scenes and rays ---------------------------------------------------------------------------
Scene mixed_scene(std::uint64_t seed) {
    Rng g(seed);
    Scene s;
    for (int i = 0; i < 24; ++i)
        s.add_sphere({float(g.uniform(-4, 4)), float(g.uniform(-4, 4)), float(g.uniform(-4, 4))},
                     float(g.uniform(0.05, 1.2)));
    s.add_plane({0, -5, 0}, {0, 1, 0});
    const auto n = g.unit();
    s.add_plane({0, 0, 6}, {float(n[0]), float(n[1]), float(n[2])});
    s.add_mesh(gen::icosphere_mesh(2, {1.5, {1, 1, -1}}));
    s.add_mesh(gen::cube_mesh({0.7, {-2, 2, 2}}));
    return s;
}
std::vector<Ray> random_rays(std::size_t n, std::uint64_t seed, double box = 6) {
    Rng g(seed);
    std::vector<Ray> rays(n);
    for (auto& r : rays) {
        const Vec3<float> o = f3(g.uniform(-box, box), g.uniform(-box, box), g.uniform(-box, box));
        const auto d = g.unit();
        const double scale = std::ldexp(1.0, int(g.uniform(-3, 4)));  // non-unit directions too
        float tmin = 0, tmax = kInf;
        const double k = g.uniform();
        if (k < 0.2) tmin = float(g.uniform(0, 4 / scale));
        if (k > 0.8) tmax = float(g.uniform(0, 10 / scale));
        r = make_ray(o, f3(scale * d[0], scale * d[1], scale * d[2]), tmin, tmax);
    }
    return rays;
}

// Rays from random origins in [-box, box]^3 aimed at random primitives: a sphere's centre moved by
// up to 1.2 r (hits, misses and grazing rays alike), a random point of a triangle moved by up to 1%
// of its first edge. Spheres and meshes only.
std::vector<Ray> aimed_rays(const Scene& scene, std::size_t n, std::uint64_t seed, double box) {
    Rng g(seed);
    std::vector<Ray> rays(n);
    const std::size_t prims = scene.primitive_count();
    for (auto& r : rays) {
        const auto prim =
            std::int32_t(std::min(prims - 1, std::size_t(g.uniform() * double(prims))));
        const ShapeInfo& sh = scene.shape_of(prim);
        const auto w = g.unit();
        std::array<double, 3> aim{};
        if (sh.type == ShapeType::sphere) {
            const Sphere& sp = scene.spheres[sh.index];
            const double k = 1.2 * sp.radius * g.uniform();
            for (int i = 0; i < 3; ++i) aim[i] = sp.center[i] + k * w[i];
        } else {
            Vec3<double> p0, p1, p2;
            ref::triangle_vertices(scene.meshes[sh.index], std::size_t(prim - sh.first_prim), p0,
                                   p1, p2);
            double b1 = g.uniform(), b2 = g.uniform();
            if (b1 + b2 > 1) b1 = 1 - b1, b2 = 1 - b2;
            const Vec3<double> p = p0 + (b1 * (p1 - p0) + b2 * (p2 - p0));
            const double k = 0.01 * ref::length(p1 - p0) * g.uniform();
            aim = {p.x + k * w[0], p.y + k * w[1], p.z + k * w[2]};
        }
        const Vec3<float> o = f3(g.uniform(-box, box), g.uniform(-box, box), g.uniform(-box, box));
        r = make_ray(o, f3(aim[0] - o.x, aim[1] - o.y, aim[2] - o.z));
    }
    return rays;
}

// A point uniformly inside a closed generated mesh of the given placement: inside the unit ball of
// radius `inner` (icosphere, cube), scaled and moved.
Vec3<float> inside_point(Rng& g, const gen::Placement& at, double inner) {
    for (;;) {
        const double x = g.uniform(-1, 1), y = g.uniform(-1, 1), z = g.uniform(-1, 1);
        if (x * x + y * y + z * z > 1) continue;
        return f3(at.center[0] + at.scale * inner * x, at.center[1] + at.scale * inner * y,
                  at.center[2] + at.scale * inner * z);
    }
}

}  // namespace

// =================================================================================================
TEST_CASE("the float reference stays within the derived bounds of the exact answer",
          "[intersect][reference]") {
    // No device: the judge applied to the brute-force float reference itself. If this fails, a
    // bound of ACCURACY.md §15 is wrong, not the kernel.
    const Scene scene = mixed_scene(stream(1));
    const std::vector<Ray> rays = random_rays(kJudgedRays, stream(2));
    std::vector<Hit> hits(rays.size());
    for (std::size_t i = 0; i < rays.size(); ++i) hits[i] = ref::closest_hit(scene, rays[i]);
    judge_all(scene, rays, hits, Query::closest, rays.size(), "float reference, mixed scene");
}

TEST_CASE("random rays against mixed scenes ray by ray", "[intersect][kernel]") {
    const Scene scene = mixed_scene(stream(1));
    SECTION("spheres and planes and two meshes") {
        check_scene(scene, random_rays(std::size_t(1) << 14, stream(3)), "mixed scene",
                    std::size_t(1) << 14, kJudgedRays);
    }
    SECTION("1000 spheres (the BVH of the bench scene)") {
        const Scene s = gen::spheres(1000, 7);
        check_scene(s, aimed_rays(s, std::size_t(1) << 13, stream(4), 40), "1000 spheres",
                    std::size_t(1) << 13, 512);
    }
    SECTION("height field of 8k triangles") {
        Scene s;
        s.add_mesh(gen::heightfield_mesh(65, 65));
        check_scene(s, aimed_rays(s, std::size_t(1) << 13, stream(5), 1.5), "height field",
                    std::size_t(1) << 13, 256);
    }
}

TEST_CASE("sphere hard cases", "[intersect][kernel][sphere]") {
    SECTION("tangent and grazing rays") {
        // Rays whose closest approach to the centre is r (1 + k 2^-j), j = 8..30 and k in
        // {-1, 0, 1}: from clear hits through tangency to clear misses.
        Scene s;
        s.add_sphere({0.3f, -0.7f, 1.1f}, 1.25f);
        Rng g(stream(10));
        std::vector<Ray> rays;
        for (int j = 8; j <= 30; ++j)
            for (int k = -1; k <= 1; ++k)
                for (int m = 0; m < 64; ++m) {
                    const auto d = g.unit();
                    auto w = g.unit();  // perpendicular to d, unit
                    const double dw = d[0] * w[0] + d[1] * w[1] + d[2] * w[2];
                    for (int i = 0; i < 3; ++i) w[i] -= dw * d[i];
                    const double wl = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
                    const double rho = 1.25 * (1 + k * std::ldexp(1.0, -j)),
                                 back = g.uniform(2, 50);
                    std::array<double, 3> o;
                    const double c[3] = {0.3, -0.7, 1.1};
                    for (int i = 0; i < 3; ++i) o[i] = c[i] + rho * w[i] / wl - back * d[i];
                    rays.push_back(make_ray(f3(o), f3(d)));
                }
        check_scene(s, rays, "tangent and grazing", rays.size(), rays.size());
    }
    SECTION("rays exactly tangent to a sphere hit it at the tangent point") {
        // Dyadic centres, radii and origins and axis-aligned directions: the closest approach is
        // exactly r, so delta = r^2 - |v|^2 is exactly 0 in any precision, and the closed rule
        // (delta >= 0 is a hit, ACCURACY.md §15.1) gives the double root t = -bh / a, exact here.
        Failures f;
        std::size_t n = 0;
        for (float r : {0.5f, 3.0f, 1024.0f})
            for (int axis = 0; axis < 3; ++axis)
                for (float scale : {0.25f, 1.0f, 8.0f})
                    for (float sign : {-1.0f, 1.0f}) {
                        Scene s;
                        const Vec3<float> c{2, -3, 1};
                        s.add_sphere({c.x, c.y, c.z}, r);
                        // Origin: c + r along the next axis, 10 r back along `axis`.
                        float o[3] = {c.x, c.y, c.z}, d[3] = {0, 0, 0};
                        o[(axis + 1) % 3] += r;
                        o[axis] -= sign * 10 * r;
                        d[axis] = sign * scale;
                        const Ray ray = make_ray({o[0], o[1], o[2]}, {d[0], d[1], d[2]});
                        Intersector isect(test::runtime(), s);
                        for (Query q : {Query::closest, Query::any}) {
                            const Hit h = trace(isect, {ray}, q)[0];
                            ++n;
                            if (h.prim != 0 || (q == Query::closest && h.t != 10 * r / scale))
                                f.add(n, ray, "expected the tangent point at t = " +
                                                  std::to_string(10 * r / scale) + ", got " +
                                                  hit_text(h));
                        }
                    }
        CHECK_NO_FAILURES(f, "exactly tangent rays");
    }
    SECTION("tiny spheres far away: r = 1e-3 at distance 1e4") {
        Scene s;
        const Vec3<float> c = f3(7000, 5000, 5099);  // |c| about 1e4
        s.add_sphere({c.x, c.y, c.z}, 1e-3f);
        Rng g(stream(11));
        std::vector<Ray> rays;
        std::size_t expect_hits = 0;
        for (int m = 0; m < 4096; ++m) {
            // Aimed at a point within 1.5 r of the centre, from the origin.
            const auto w = g.unit();
            const double off = 1.5e-3 * g.uniform();
            const double aim[3] = {c.x + off * w[0], c.y + off * w[1], c.z + off * w[2]};
            rays.push_back(make_ray({0, 0, 0}, f3(aim[0], aim[1], aim[2])));
            expect_hits += off < 0.9e-3;
        }
        check_scene(s, rays, "tiny far sphere", rays.size(), rays.size());
        Intersector isect(test::runtime(), s);
        const std::vector<Hit> hits = trace(isect, rays);
        std::size_t hit = 0;
        for (const Hit& h : hits) hit += h.prim == 0;
        INFO("rays aimed within 0.9 r of the centre: " << expect_hits << ", hits " << hit);
        CHECK(hit >= expect_hits);  // every clear aim hits (the judge checks each one as well)
    }
    SECTION("huge sphere as a ground: r = 1e6") {
        Scene s;
        s.add_sphere({0, -1e6f, 0}, 1e6f);
        Rng g(stream(12));
        std::vector<Ray> rays;
        for (int m = 0; m < 4096; ++m) {
            const auto d = g.unit();
            rays.push_back(
                make_ray(f3(g.uniform(-100, 100), g.uniform(0.01, 10), g.uniform(-100, 100)),
                         f3(d[0], -std::fabs(d[1]), d[2])));
        }
        check_scene(s, rays, "huge ground sphere", rays.size(), rays.size());
    }
    SECTION("ray origins on the surface") {
        Scene s;
        s.add_sphere({2.5f, -1.0f, 0.5f}, 3.0f);
        Rng g(stream(13));
        std::vector<Ray> rays;
        for (int m = 0; m < 4096; ++m) {
            const auto n = g.unit(), d = g.unit();
            rays.push_back(make_ray(f3(2.5 + 3 * n[0], -1 + 3 * n[1], 0.5 + 3 * n[2]), f3(d)));
        }
        check_scene(s, rays, "origins on the sphere", rays.size(), rays.size());
    }
}

TEST_CASE("spheres at every scale: relative t error within kSphereRelT of the exact root",
          "[intersect][kernel][sphere][scale]") {
    // Radii 1e-6 to 1e9; origins from just above the surface (a few ulp of the origin's
    // coordinates) to 1e4 radii away, around a centre that is itself 10 radii from the world origin
    // (a planet's ground: the origin's coordinates are about r); directions whose exact closest
    // approach |v| ranges over [0, 2 r]. Against the exact roots of the same float inputs (long
    // double): where delta* = r^2 - |v|^2 >= kSphereDisc r^2 the kernel must hit, at the near root
    // (the far one from inside), with |t - t*| <= kSphereRelT t*; where delta* <= -kSphereDisc r^2
    // it must miss (docs/ACCURACY.md §15.1: the double path's band at tangency is far narrower).
    constexpr long double kSphereRelT = 1e-5L, kSphereDisc = 1e-4L;
    Rng g(stream(14));
    std::size_t judged = 0, hits = 0;
    long double worst = 0;
    for (double r : {1e-6, 1e-3, 1.0, 1e3, 1e6, 1e9})
        for (bool ground : {false, true}) {
            // Away: the centre 10 r from the world origin, so that the origins' coordinates are
            // about r. Ground: the world origin on the sphere (a planet under a scene at the
            // origin), origins within 100 units (or 1 r) of it along the surface: their coordinates
            // are much smaller than the centre's, and f = o - c rounds in float by u |c| ~ u r.
            const auto cu = g.unit();
            const double away = ground ? -1 : 10;
            const Vec3<float> c = f3(away * r * cu[0], away * r * cu[1], away * r * cu[2]);
            const std::string what =
                "sphere of radius " + std::to_string(r) + (ground ? ", ground" : "");
            Scene s;
            s.add_sphere({c.x, c.y, c.z}, float(r));
            std::vector<Ray> rays;
            for (int m = 0; m < 4096; ++m) {
                // Height above the surface: 2^-24 r up to 1e4 r, log-uniform.
                const double h = r * std::exp2(g.uniform(-24, std::log2(1e4)));
                auto u = g.unit();
                if (ground) {  // within min(1, 100 / r) rad of the point over the world origin
                    const double spread = std::min(1.0, 100 / r) * g.uniform();
                    for (int i = 0; i < 3; ++i) u[i] = cu[i] + spread * u[i];
                    const double ul = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
                    for (double& x : u) x /= ul;
                }
                const Vec3<float> o =
                    f3(c.x + (r + h) * u[0], c.y + (r + h) * u[1], c.z + (r + h) * u[2]);
                // Half the rays aimed through c + rho r w, w perpendicular to u, rho in [0, 2);
                // half going down at an angle of 0.1 to 90 degrees below the local horizontal.
                auto w = g.unit();
                const double uw = u[0] * w[0] + u[1] * w[1] + u[2] * w[2];
                for (int i = 0; i < 3; ++i) w[i] -= uw * u[i];
                const double wl = std::sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
                for (double& x : w) x /= wl;
                double dir[3];
                if (m % 2) {
                    const double rho = g.uniform(0, 2);
                    for (int i = 0; i < 3; ++i) dir[i] = rho * r * w[i] - (r + h) * u[i];
                } else {
                    const double alpha =
                        0.1 * std::pow(900.0, g.uniform()) * 3.14159265358979 / 180;
                    for (int i = 0; i < 3; ++i)
                        dir[i] = std::cos(alpha) * w[i] - std::sin(alpha) * u[i];
                }
                const double len = std::sqrt(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
                const double k = std::ldexp(1.0, int(g.uniform(-3, 4))) / len;  // non-unit too
                rays.push_back(make_ray(o, f3(k * dir[0], k * dir[1], k * dir[2])));
            }
            Intersector isect(test::runtime(), s);
            const std::vector<Hit> got = trace(isect, rays);
            check_bitwise(s, rays, got, rays.size(), what);
            Failures f;
            for (std::size_t i = 0; i < rays.size(); ++i) {
                const Ray& ray = rays[i];
                const ref::SphereTerms<long double> k = ref::sphere_terms(
                    ref::to_vec<long double>(ray.org), ref::to_vec<long double>(ray.dir),
                    ref::to_vec<long double>(s.spheres[0].center),
                    (long double)s.spheres[0].radius);
                const long double rr = (long double)s.spheres[0].radius * s.spheres[0].radius;
                char buf[300];
                if (k.delta >= kSphereDisc * rr) {
                    const long double t = k.near() >= 0 ? k.near() : k.far();
                    if (t < 0) continue;  // behind the origin: a miss is right
                    ++judged;
                    const long double err = got[i].prim == 0 ? std::fabs(got[i].t - t) / t : kInfL;
                    worst = std::max(worst, err);
                    hits += got[i].prim == 0;
                    std::snprintf(buf, sizeof buf,
                                  "r %g, centre (%a, %a, %a): t* %.12Lg, relative error %.3Lg", r,
                                  c.x, c.y, c.z, t, err);
                    if (!(err <= kSphereRelT))
                        f.add(i, ray, "kernel " + hit_text(got[i]) + ", " + buf);
                } else if (k.delta <= -kSphereDisc * rr) {
                    ++judged;
                    std::snprintf(buf, sizeof buf, "r %g: exactly a miss, delta* / r^2 = %.3Lg", r,
                                  k.delta / rr);
                    if (got[i].prim != -1) f.add(i, ray, "kernel " + hit_text(got[i]) + ", " + buf);
                }
            }
            CHECK_NO_FAILURES(f, what);
        }
    std::printf(
        "[intersect] spheres of radius 1e-6 to 1e9: %zu rays judged, %zu hits, worst "
        "relative t error %.3Lg (bound %.0Le)\n",
        judged, hits, worst, kSphereRelT);
    CHECK(hits > judged / 4);
}

TEST_CASE("a planet-sized ground: no acne, and no light through the contacts",
          "[intersect][kernel][sphere][spawn][planet]") {
    // scenes/planet.json's geometry: a sphere of radius 1e6 whose top is the world origin, a ball
    // of radius 1 resting on it at the origin and one of radius 0.6 beside it. Rays from above hit
    // the ground (a third of them within 0.1 of a contact point), the hits spawn offset origins
    // (spawn_reflected's), and from each a ray towards a light at least 2 degrees above the
    // horizon asks Query::any whether it is occluded. The exact answer (long double, per ball; the
    // ground cannot occlude a ray above its tangent plane): occluded iff the ray definitely
    // meets a ball; rays that graze a ball within its marginal band are not judged. False
    // occlusion is acne, a missed one light through the contact.
    Scene s;
    s.add_sphere({0, -1e6f, 0}, 1e6f);
    s.add_sphere({0, 1, 0}, 1);
    s.add_sphere({-2.1f, 0.6f, 0.7f}, 0.6f);
    Rng g(stream(15));
    std::vector<Ray> in;
    for (int m = 0; m < 1 << 16; ++m) {
        double x, z;
        Vec3<float> o;
        if (m % 3 == 0) {
            // Near a contact, k from it under the ball: seen from outside the ball, low enough to
            // pass under it (the gap at distance rho from the contact is about rho^2 / 2r).
            const bool first = m % 2;
            const double k = 0.1 * g.uniform(), phi = g.uniform(0, 6.283185307179586);
            const double cx = first ? 0 : -2.1, cz = first ? 0 : 0.7, rad = first ? 1 : 0.6;
            x = cx + k * std::cos(phi), z = cz + k * std::sin(phi);
            const double far = k + g.uniform(0.5, 2), h = std::min(0.2, k * far / rad);
            o = f3(cx + far * std::cos(phi), h * g.uniform(0.1, 0.9), cz + far * std::sin(phi));
        } else {
            x = g.uniform(-20, 20), z = g.uniform(-20, 20);
            o = f3(x + g.uniform(-3, 3), g.uniform(2.5, 6), z + g.uniform(-3, 3));
        }
        const double y = std::sqrt(1e12 - x * x - z * z) - 1e6;  // on the ground
        in.push_back(make_ray(o, f3(x - o.x, y - o.y, z - o.z)));
    }
    Intersector isect(test::runtime(), s);
    const std::vector<Hit> hits = trace(isect, in);
    std::vector<SurfacePoint> sp(in.size());
    std::vector<Ray> out(in.size());
    isect.surface(in, hits, sp);
    isect.spawn_reflected(in, hits, out);
    std::vector<Ray> shadow;
    std::vector<int> expect;  // 1 occluded, 0 lit
    for (std::size_t i = 0; i < in.size(); ++i) {
        if (hits[i].prim != 0) continue;
        // The exact hit on the ground: the near root in long double from the float ray.
        const Vec3<long double> io = ref::to_vec<long double>(in[i].org),
                                id = ref::to_vec<long double>(in[i].dir);
        const ref::SphereTerms<long double> k0 = ref::sphere_terms(io, id, LVec{0, -1e6L, 0}, 1e6L);
        const LVec p = io + k0.near() * id;
        const LVec n = (1 / ref::length(p - LVec{0, -1e6L, 0})) * (p - LVec{0, -1e6L, 0});
        // A light direction 2 to 90 degrees above the ground's tangent plane: near a contact
        // mostly up into the ball (within about 30 degrees of the normal), elsewhere uniform.
        auto l = g.unit();
        if (i % 3 == 0)
            for (int k = 0; k < 3; ++k) l[k] = 0.5 * l[k] + double(comp(n, k));
        const long double ln = l[0] * n.x + l[1] * n.y + l[2] * n.z;
        if (ln < 0)
            for (int k = 0; k < 3; ++k) l[k] = -l[k];
        const Ray r = make_ray(ref::to_vec<float>(out[i].org), f3(l));
        const LVec rd = ref::to_vec<long double>(r.dir);
        if (ref::dot(rd, n) < std::sin(2 * 3.14159265358979L / 180) * ref::length(rd)) continue;
        // Occluded iff the ray from the exact point meets a ball; not judged where its closest
        // approach to a ball is within 1e-4 r of tangency, or the point within 1e-5 of a ball
        // (the contact itself: the spawned origin's offset decides there).
        int occluded = 0;
        bool unclear = false;
        for (int b = 1; b <= 2; ++b) {
            const Sphere& ball = s.spheres[std::size_t(b)];
            const ref::SphereTerms<long double> k = ref::sphere_terms(
                p, rd, ref::to_vec<long double>(ball.center), (long double)ball.radius);
            const long double rr = (long double)ball.radius * ball.radius;
            if (std::fabs(k.delta) < 2e-4L * rr || std::fabs(k.c) < 2e-5L * ball.radius)
                unclear = true;
            else if (k.delta > 0 && k.far() > 0)
                occluded = 1;
        }
        if (unclear) continue;
        shadow.push_back(r);
        expect.push_back(occluded);
    }
    const std::vector<Hit> occl = trace(isect, shadow, Query::any);
    Failures acne, leak;
    std::size_t dark = 0;
    for (std::size_t j = 0; j < shadow.size(); ++j) {
        dark += expect[j];
        if (!expect[j] && occl[j].prim >= 0)
            acne.add(j, shadow[j], "exactly lit, occluded by " + hit_text(occl[j]));
        if (expect[j] && occl[j].prim < 0) leak.add(j, shadow[j], "exactly occluded, not found");
    }
    std::printf(
        "[intersect] planet ground: %zu shadow rays, %zu exactly occluded, %zu acne, %zu "
        "leaks\n",
        shadow.size(), dark, acne.count, leak.count);
    CHECK(shadow.size() > in.size() / 2);
    CHECK(dark > shadow.size() / 20);
    CHECK_NO_FAILURES(acne, "planet ground: shadow rays falsely occluded (acne)");
    CHECK_NO_FAILURES(leak, "planet ground: shadow rays through a ball (light leaks)");
}

TEST_CASE("needle triangles are hit from near and far", "[intersect][kernel][triangle][needle]") {
    // Needles 10 long and 1e-3 wide at random orientations, hit well inside (a tenth of the way in
    // from every edge) from 0.02 to 0.5 away, and an eighth from 1e3 away: every ray
    // reaches its needle, at the exact t within the triangle's bound (§15.3), unless another
    // needle is exactly nearer. With a refusal of t below tmin + deltaT (pbrt-v4's bound, the last
    // release's kernels), 6,791 of the 14,913 rays that pass exactly inside went through.
    Rng g(stream(32));
    TriangleMesh m;
    constexpr int kNeedles = 64;
    for (int k = 0; k < kNeedles; ++k) {
        const auto a = g.unit(), b0 = g.unit();
        const double ab = a[0] * b0[0] + a[1] * b0[1] + a[2] * b0[2];
        double b[3];
        for (int i = 0; i < 3; ++i) b[i] = b0[i] - ab * a[i];
        const double bl = std::sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
        const double p[3] = {g.uniform(-20, 20), g.uniform(-20, 20), g.uniform(-20, 20)};
        for (int i = 0; i < 3; ++i) m.positions.push_back(float(p[i]));
        for (int i = 0; i < 3; ++i) m.positions.push_back(float(p[i] + 10 * a[i]));
        for (int i = 0; i < 3; ++i)
            m.positions.push_back(float(p[i] + 10 * a[i] + 1e-3 * b[i] / bl));
        m.indices.insert(m.indices.end(), {std::uint32_t(3 * k), std::uint32_t(3 * k + 1),
                                           std::uint32_t(3 * k + 2)});
    }
    Scene s;
    s.add_mesh(std::move(m));
    std::vector<Ray> rays;
    std::vector<std::int32_t> aimed;
    for (int k = 0; k < 1 << 14; ++k) {
        const auto prim = std::int32_t(g.uniform() * kNeedles) % kNeedles;
        Vec3<double> p0, p1, p2;
        ref::triangle_vertices(s.meshes[0], std::size_t(prim), p0, p1, p2);
        // q = p0 + sa (p1 - p0) + ta (p2 - p1), inside for 0 <= ta <= sa <= 1: sa along the
        // needle, ta across it, both at least a tenth of the way in.
        const double sa = g.uniform(0.1, 0.9), ta = sa * g.uniform(0.1, 0.9);
        const Vec3<double> q = p0 + (sa * (p1 - p0) + ta * (p2 - p1));
        const auto d = g.unit();
        const double back = k % 8 == 0 ? 1e3 : g.uniform(0.02, 0.5);
        const Vec3<float> o = f3(q.x - back * d[0], q.y - back * d[1], q.z - back * d[2]);
        rays.push_back(make_ray(o, f3(q.x - o.x, q.y - o.y, q.z - o.z)));
        aimed.push_back(prim);
    }
    Intersector isect(test::runtime(), s);
    const std::vector<Hit> hits = trace(isect, rays);
    Failures f;
    std::size_t inside = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
        const Ray& r = rays[i];
        const ExactCandidate e = ref::exact_candidate(s, r, aimed[i]);
        if (!e.inside || e.t[0] < 0) continue;  // the rounded ray passes outside its needle
        ++inside;
        if (hits[i].prim < 0 || hits[i].t > e.t[0] + e.dt[0]) {
            Vec3<float> p0, p1, p2;
            ref::triangle_vertices(s.meshes[0], std::size_t(aimed[i]), p0, p1, p2);
            const auto k = ref::triangle_terms(ref::to_vec<float>(r.org), ref::to_vec<float>(r.dir),
                                               p0, p1, p2);
            char buf[240];
            std::snprintf(
                buf, sizeof buf,
                "aimed at prim %d: exact t %.9Lg, float t %.9g with bound %.3g (det %.3g, "
                "dE %.3g %.3g %.3g); kernel ",
                aimed[i], e.t[0], k.t, k.t_bound, k.det, k.dE[0], k.dE[1], k.dE[2]);
            f.add(i, r, buf + hit_text(hits[i]));
        }
    }
    std::printf(
        "[intersect] needles: %zu rays, %zu pass exactly inside their needle, %zu skip it\n",
        rays.size(), inside, f.count);
    CHECK(inside > rays.size() / 2);
    CHECK_NO_FAILURES(f, "needle triangles: rays that go through the needle they reach first");
    check_bitwise(s, rays, hits, rays.size(), "needles");
    judge_all(s, rays, hits, Query::closest, 2048, "needles");
}

TEST_CASE("plane hard cases", "[intersect][kernel][plane]") {
    SECTION("rays parallel to an axis-aligned plane miss") {
        // d.n is exactly 0 in float: t = x/0 is +-inf or NaN, never in range.
        Scene s;
        s.add_plane({0, 1, 0}, {0, 1, 0});
        Rng g(stream(20));
        std::vector<Ray> rays;
        for (int m = 0; m < 2048; ++m) {
            const auto d = g.unit();
            const float y = m % 2 ? 1.0f : float(g.uniform(-3, 3));  // in the plane, or off it
            rays.push_back(make_ray(f3(g.uniform(-3, 3), y, g.uniform(-3, 3)), f3(d[0], 0, d[2])));
        }
        Intersector isect(test::runtime(), s);
        const std::vector<Hit> hits = trace(isect, rays), any = trace(isect, rays, Query::any);
        Failures f;
        for (std::size_t i = 0; i < rays.size(); ++i)
            if (hits[i].prim != -1 || any[i].prim != -1)
                f.add(i, rays[i], "hit " + hit_text(hits[i]));
        CHECK_NO_FAILURES(f, "parallel rays");
    }
    SECTION("random planes with near-parallel rays and origins on the plane") {
        Scene s;
        Rng g(stream(21));
        const auto n = g.unit();
        s.add_plane({0.5f, -0.25f, 2.0f}, a3(f3(n)));
        const Plane& pl = s.planes[0];
        std::vector<Ray> rays;
        for (int m = 0; m < 4096; ++m) {
            auto d = g.unit();
            const double dn = d[0] * pl.normal[0] + d[1] * pl.normal[1] + d[2] * pl.normal[2];
            const double eps =
                m % 3 == 0 ? 0 : std::ldexp(g.uniform(-1, 1), -int(g.uniform(4, 30)));
            for (int i = 0; i < 3; ++i) d[i] += (eps - dn) * pl.normal[i];  // d.n = eps
            Vec3<float> o = f3(g.uniform(-5, 5), g.uniform(-5, 5), g.uniform(-5, 5));
            if (m % 4 == 1) {  // on the plane (rounded)
                const double k = (pl.point[0] - o.x) * pl.normal[0] +
                                 (pl.point[1] - o.y) * pl.normal[1] +
                                 (pl.point[2] - o.z) * pl.normal[2];
                o = f3(o.x + k * pl.normal[0], o.y + k * pl.normal[1], o.z + k * pl.normal[2]);
            }
            rays.push_back(make_ray(o, f3(d)));
        }
        check_scene(s, rays, "plane", rays.size(), rays.size());
    }
    SECTION("a plane through a point 1e6 away, rays from near the origin") {
        // The user's point is 1e6 along the plane from where the rays are; the plane passes 2.5
        // from the world origin. Measured from that point, q - o rounds by u 1e6 = 0.06 and t
        // with it; from the plane's anchor (its point nearest the origin) t is exact to a few ulp
        // (ACCURACY.md §15.2). Judged against the exact answer, and non-grazing hits
        // (|d.n| >= 0.01 |d|) within kPlaneRelT of the exact t.
        constexpr long double kPlaneRelT = 1e-5L;
        Rng g(stream(22));
        const auto n = g.unit();
        auto a = g.unit();
        const double an = a[0] * n[0] + a[1] * n[1] + a[2] * n[2];
        for (int i = 0; i < 3; ++i) a[i] -= an * n[i];
        const double al = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        Scene s;
        s.add_plane(a3(f3(1e6 * a[0] / al + 2.5 * n[0], 1e6 * a[1] / al + 2.5 * n[1],
                          1e6 * a[2] / al + 2.5 * n[2])),
                    a3(f3(n)));
        const Plane& pl = s.planes[0];
        std::vector<Ray> rays;
        for (int m = 0; m < 4096; ++m) {
            // From heights 1e-3 to 10 on either side of the plane, near the world origin.
            const double h = (m % 2 ? 1 : -1) * std::exp2(g.uniform(-10, 3.3));
            const Vec3<float> o =
                f3(g.uniform(-10, 10) + (2.5 + h) * n[0], g.uniform(-10, 10) + (2.5 + h) * n[1],
                   g.uniform(-10, 10) + (2.5 + h) * n[2]);
            rays.push_back(make_ray(o, f3(g.unit())));
        }
        check_scene(s, rays, "plane through a point 1e6 away", rays.size(), rays.size());
        Intersector isect(test::runtime(), s);
        const std::vector<Hit> hits = trace(isect, rays);
        Failures f;
        std::size_t judged = 0;
        for (std::size_t i = 0; i < rays.size(); ++i) {
            const LVec o = ref::to_vec<long double>(rays[i].org),
                       d = ref::to_vec<long double>(rays[i].dir),
                       q = ref::to_vec<long double>(pl.point),
                       nn = ref::to_vec<long double>(pl.normal);
            const long double dn = ref::dot(d, nn), t = ref::dot(q - o, nn) / dn;
            if (std::fabs(dn) < 0.01L * ref::length(d) || !(t > 0)) continue;
            ++judged;
            const long double err = hits[i].prim == 0 ? std::fabs(hits[i].t - t) / t : kInfL;
            if (!(err <= kPlaneRelT))
                f.add(i, rays[i],
                      "kernel " + hit_text(hits[i]) + ", exact t " + std::to_string(double(t)));
        }
        CHECK(judged > rays.size() / 4);
        CHECK_NO_FAILURES(f, "plane through a point 1e6 away: relative t error");
    }
}

TEST_CASE("triangle hard cases", "[intersect][kernel][triangle]") {
    SECTION("rays aimed exactly at shared edges and vertices") {
        // An 8 x 8 grid of unit squares in z = 0, each split along a diagonal that alternates, so
        // that vertices are shared by 4, 6 or 8 triangles. The aim points (vertices, edge
        // midpoints, diagonal points) are dyadic and the origins too, so dir = aim - org is exact
        // and the ray passes exactly through the aim point: it must hit one of the triangles around
        // it.
        TriangleMesh m;
        const int n = 8;
        for (int y = 0; y <= n; ++y)
            for (int x = 0; x <= n; ++x)
                m.positions.insert(m.positions.end(), {float(x), float(y), 0});
        for (int y = 0; y < n; ++y)
            for (int x = 0; x < n; ++x) {
                const std::uint32_t a = y * (n + 1) + x, b = a + 1, c = a + n + 1, d = c + 1;
                if ((x + y) % 2)
                    m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
                else
                    m.indices.insert(m.indices.end(), {a, b, c, b, d, c});
            }
        Scene s;
        s.add_mesh(std::move(m));
        Rng g(stream(30));
        std::vector<Ray> rays;
        std::vector<Vec3<float>> aims;
        for (int k = 0; k < 8192; ++k) {
            const int x = 1 + int(g.uniform(0, n - 2)), y = 1 + int(g.uniform(0, n - 2));
            const int kind = k % 4;  // vertex, horizontal edge, vertical edge, diagonal
            const float fx = float(x) + (kind == 1 || kind == 3 ? 0.5f : 0.0f);
            const float fy = float(y) + (kind == 2 || kind == 3 ? 0.5f : 0.0f);
            const Vec3<float> aim{fx, fy, 0};
            // Dyadic offsets of the origin: multiples of 2^-8 within +-4, z in (1, 9].
            const Vec3<float> o{fx + float(std::ldexp(std::floor(g.uniform(-1024, 1024)), -8)),
                                fy + float(std::ldexp(std::floor(g.uniform(-1024, 1024)), -8)),
                                float(std::ldexp(std::floor(g.uniform(257, 2304)), -8))};
            const Vec3<float> d = aim - o;  // exact: dyadic values of small magnitude
            rays.push_back(make_ray(o, d));
            aims.push_back(aim);
        }
        Intersector isect(test::runtime(), s);
        const std::vector<Hit> hits = trace(isect, rays);
        Failures f;
        for (std::size_t i = 0; i < rays.size(); ++i)
            if (hits[i].prim < 0)
                f.add(i, rays[i], "expected a hit at t* = 1, got " + hit_text(hits[i]));
        CHECK_NO_FAILURES(f, "aimed at shared edges and vertices: every ray hits");
        // o + 1 d = aim exactly, so t* = 1; the judge checks the t bound and that the primitive is
        // one around the aim point (an edge or vertex is marginal for each of them).
        check_bitwise(s, rays, hits, rays.size(), "shared edges and vertices");
        judge_all(s, rays, hits, Query::closest, rays.size(), "shared edges and vertices");
    }
    SECTION("zero-area triangles") {
        // Coincident vertices: the edge functions are exactly -U, U, 0 (or all 0), so no ray ever
        // hits (ACCURACY.md §15.3). Collinear distinct vertices: marginal, judged.
        TriangleMesh coincident;
        coincident.positions = {0, 0, 0, 1, 1, 0, 1, 1, 0, 2, 0, 0, 2, 0, 0, 2, 0, 0};
        coincident.indices = {0, 1, 2, 3, 4, 5, 1, 2, 0};
        TriangleMesh collinear;
        collinear.positions = {0,  0, 1, 0.5f, 0.5f, 1, 1, 1,    1,
                               -1, 0, 1, 0.3f, 0.1f, 1, 2, 0.6f, 1};
        collinear.indices = {0, 1, 2, 3, 4, 5};
        Scene sc, sl;
        sc.add_mesh(coincident);
        sl.add_mesh(collinear);
        Rng g(stream(31));
        std::vector<Ray> rays;
        for (int k = 0; k < 4096; ++k) {
            // Aimed at points on the degenerate triangles' lines, from random origins.
            const double s = g.uniform(-0.5, 2.5);
            const Vec3<float> aim = k % 2 ? f3(s, s, 0) : f3(s, 0.3 * s, 1);
            const Vec3<float> o = f3(g.uniform(-3, 3), g.uniform(-3, 3), g.uniform(2, 5));
            rays.push_back(make_ray(o, aim - o));
        }
        Intersector isect(test::runtime(), sc);
        const std::vector<Hit> hits = trace(isect, rays), any = trace(isect, rays, Query::any);
        Failures f;
        for (std::size_t i = 0; i < rays.size(); ++i)
            if (hits[i].prim != -1 || any[i].prim != -1)
                f.add(i, rays[i], "hit " + hit_text(hits[i]));
        CHECK_NO_FAILURES(f, "coincident-vertex triangles are never hit");
        check_scene(sl, rays, "collinear triangles", rays.size(), rays.size());
    }
    SECTION("rays from 1e4 and 1e6 away toward a unit mesh") {
        // An icosphere(2) of radius 1 at the origin, rays from 1e4 and 1e6 away aimed at points
        // within 0.9 of its centre (inside it: each must hit) and at random points out to 1.2.
        Scene s;
        s.add_mesh(gen::icosphere_mesh(2, {}));
        Rng g(stream(33));
        std::vector<Ray> rays;
        std::vector<char> must;
        for (int m = 0; m < 4096; ++m) {
            const auto w = g.unit(), u = g.unit();
            const double far = m % 2 ? 1e4 : 1e6, k = g.uniform(0, 1.2);
            const Vec3<float> o = f3(far * u[0], far * u[1], far * u[2]);
            rays.push_back(make_ray(o, f3(k * w[0] - o.x, k * w[1] - o.y, k * w[2] - o.z)));
            must.push_back(k < 0.9);
        }
        check_scene(s, rays, "unit mesh from far away", rays.size(), rays.size());
        Intersector isect(test::runtime(), s);
        const std::vector<Hit> hits = trace(isect, rays);
        Failures f;
        for (std::size_t i = 0; i < rays.size(); ++i)
            if (must[i] && hits[i].prim < 0) f.add(i, rays[i], "aimed inside the mesh, missed");
        CHECK_NO_FAILURES(f, "unit mesh from far away: rays aimed inside it");
    }
}

TEST_CASE("triangle leaves of every size give the reference's hits bit for bit",
          "[intersect][kernel][triangle][leaves]") {
    // Triangle-only scenes trace leaf blocks in which each distinct vertex (equal bits) is moved
    // into the ray's frame once (src/bounce/geometry/intersect.cpp shared_vertex_leaves): a height
    // field, whose leaves share vertices, and a soup of separate triangles that share no vertex
    // index (3 distinct vertices a triangle: 45 in a leaf of 15), a third of whose vertices repeat
    // another one's coordinates, exact zeros of both signs among them; at leaf sizes 1 to 15. Rays:
    // aimed from random origins, and packets of 16 rays from one origin (a camera's: the
    // traversal's shared-origin paths), the origin at 0 in a quarter of them (where -0 - o and 0 -
    // o differ).
    Rng g(stream(40));
    Scene field;
    field.add_mesh(gen::heightfield_mesh(17, 17));
    TriangleMesh soup;
    std::size_t copied = 0;  // the source of the triangle's first vertex, if it is a copy
    for (std::uint32_t k = 0; k < 3 * 400; ++k) {
        float v[3];
        // Copies come from earlier triangles' vertices, at most two a triangle and not the same
        // one twice, so that no triangle has coincident vertices (zero-area triangles have their
        // own test above).
        const std::size_t have = k / 3 * 3;
        std::size_t j = have;
        if (k % 3 < 2 && have > 0 && g.uniform() < 0.5)
            j = std::min(have - 1, std::size_t(g.uniform() * double(have)));
        if (k % 3 == 0) copied = j;
        if (k % 3 == 1 && j == copied) j = have;
        if (j < have) {
            for (int a = 0; a < 3; ++a) v[a] = soup.positions[3 * j + a];
            if (g.uniform() < 0.3)
                for (float& x : v)
                    if (x == 0) x = -x;  // the same value, other bits: not the same vertex
        } else {
            for (float& x : v) {
                const double u = g.uniform();
                x = u < 0.1 ? 0.0f : u < 0.2 ? -0.0f : float(g.uniform(-1, 1));
            }
        }
        soup.positions.insert(soup.positions.end(), v, v + 3);
        soup.indices.push_back(k);
    }
    Scene scattered;
    scattered.add_mesh(std::move(soup));
    for (const Scene* scene : {&field, &scattered}) {
        std::vector<Ray> rays = aimed_rays(*scene, 2048, g.next(), 1.5);
        const std::vector<Ray> aims = aimed_rays(*scene, 64 * 16, g.next(), 1.5);
        for (std::size_t p = 0; p < 64; ++p) {
            const Vec3<float> o =
                p % 4 == 0 ? f3(0, 0, 0)
                           : f3(g.uniform(-1.5, 1.5), g.uniform(-1.5, 1.5), g.uniform(-1.5, 1.5));
            for (std::size_t k = 16 * p; k < 16 * p + 16; ++k) {
                const Ray& a = aims[k];  // its aim point: org + dir
                rays.push_back(make_ray(
                    o, f3(double(a.org[0]) + a.dir[0] - o.x, double(a.org[1]) + a.dir[1] - o.y,
                          double(a.org[2]) + a.dir[2] - o.z)));
            }
        }
        for (std::size_t leaf : {1, 2, 4, 9, 15}) {
            IntersectOptions options;
            options.leaf_size = leaf;
            Intersector isect(test::runtime(), *scene, options);
            const std::string what = std::string(scene == &field ? "height field" : "soup") +
                                     ", leaves of up to " + std::to_string(leaf);
            check_scene(*scene, rays, what, rays.size(), 64, &isect);
        }
    }
}

TEST_CASE("rays from inside closed meshes never miss", "[intersect][kernel][watertight]") {
    // No misses at all over 1M rays (Embree's verifier allows 0.002%). The first
    // kJudgedRays rays of the small meshes are also judged against the exact answer, and 256 of
    // the 100k mesh's against the brute-force float reference bit for bit.
    struct Case {
        std::string name;
        Scene scene;
        gen::Placement at;
        double inner;  // origins within this radius of the centre, in unit-mesh coordinates
    };
    std::vector<Case> cases;
    for (double scale : {1e-3, 1.0, 1e4}) {
        const gen::Placement at{scale, {0.25 * scale, -0.5 * scale, 3 * scale}};
        const std::string sc = " at scale " + std::to_string(scale);
        cases.push_back({"icosphere(3)" + sc, gen::icosphere(3, at), at, 0.9});
        cases.push_back({"cube" + sc, gen::cube(at), at, 0.999});
    }
    const gen::Placement unit{};
    // The 100k torus: origins on its core circle (major radius 1, in the xy plane), within half
    // the minor radius.
    cases.push_back({"closed 100k-triangle torus", gen::closed(100'000, unit), unit, 0});
    for (std::size_t ci = 0; ci < cases.size(); ++ci) {
        const Case& c = cases[ci];
        DYNAMIC_SECTION(c.name) {
            Rng g(stream(40 + ci));
            std::vector<Ray> rays(kInsideRays);
            for (auto& r : rays) {
                Vec3<float> o;
                if (c.inner > 0) {
                    o = inside_point(g, c.at, c.inner);
                } else {
                    const double phi = g.uniform(0, 6.283185307179586);
                    const auto w = g.unit();
                    const double k = 0.5 * 0.25 * std::cbrt(g.uniform());
                    o = f3(std::cos(phi) + k * w[0], std::sin(phi) + k * w[1], k * w[2]);
                }
                const auto d = g.unit();
                r = make_ray(o, f3(d));
            }
            Intersector isect(test::runtime(), c.scene);
            const std::vector<Hit> hits = trace(isect, rays), any = trace(isect, rays, Query::any);
            Failures f;
            std::size_t misses = 0, any_misses = 0;
            for (std::size_t i = 0; i < rays.size(); ++i) {
                misses += hits[i].prim < 0;
                any_misses += any[i].prim < 0;
                if (hits[i].prim < 0 || any[i].prim < 0)
                    f.add(i, rays[i], "closest " + hit_text(hits[i]) + ", any " + hit_text(any[i]));
            }
            std::printf("[intersect] inside %s: %zu rays, %zu misses (closest), %zu (any)\n",
                        c.name.c_str(), rays.size(), misses, any_misses);
            CHECK_NO_FAILURES(f, "rays from inside " + c.name);
            const bool big = c.scene.triangle_count() > 10'000;
            check_bitwise(c.scene, rays, hits, big ? 256 : kJudgedRays, c.name);
            if (!big) judge_all(c.scene, rays, hits, Query::closest, kJudgedRays, c.name);
        }
    }
}

TEST_CASE("non-finite and empty rays miss and the call returns", "[intersect][kernel][nonfinite]") {
    const Scene scene = mixed_scene(stream(1));
    Intersector isect(test::runtime(), scene);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::vector<Ray> rays;
    const Ray good = make_ray({0.1f, 0.2f, -9}, {0, 0, 1});
    for (int c = 0; c < 8; ++c)
        for (float bad : {nan, kInf, -kInf}) {
            Ray r = good;
            float* fields[8] = {&r.org[0], &r.org[1], &r.org[2], &r.tmin,
                                &r.dir[0], &r.dir[1], &r.dir[2], &r.tmax};
            *fields[c] = bad;
            rays.push_back(r);
        }
    Ray r = good;
    r.dir[0] = r.dir[1] = r.dir[2] = 0;  // zero direction
    rays.push_back(r);
    r = good;
    r.tmin = 2, r.tmax = 1;  // empty interval
    rays.push_back(r);
    const std::vector<Hit> hits = trace(isect, rays), any = trace(isect, rays, Query::any);
    Failures f;
    for (std::size_t i = 0; i < rays.size(); ++i) {
        // tmax = +inf and tmin = -inf are legitimate intervals: those rays are judged, not missed.
        const bool valid = ref::ray_valid(rays[i]);
        const Hit expect = ref::closest_hit(scene, rays[i]);
        if (!valid && (hits[i].prim != -1 || hits[i].t != kInf || any[i].prim != -1))
            f.add(i, rays[i], "expected a miss, got " + hit_text(hits[i]));
        if (valid && (hits[i].prim != expect.prim || hits[i].t != expect.t))
            f.add(i, rays[i], "got " + hit_text(hits[i]) + ", float reference " + hit_text(expect));
    }
    CHECK_NO_FAILURES(f, "non-finite rays");
}

TEST_CASE("batch sizes 0 and 1 and at chunk boundaries", "[intersect][kernel][batch]") {
    const Scene scene = mixed_scene(stream(1));
    // A chunk of 1024 rays (a multiple of the kernel's 16 rays a work-item, so used as given).
    IntersectOptions opt;
    opt.chunk_rays = 1024;
    Intersector isect(test::runtime(), scene, opt);
    for (std::size_t n :
         {std::size_t(0), std::size_t(1), std::size_t(15), std::size_t(17), std::size_t(1023),
          std::size_t(1024), std::size_t(1025), std::size_t(2500)}) {
        const std::vector<Ray> rays = random_rays(n, stream(50 + n));
        std::vector<Hit> hits(n, Hit{-1, -2, -1, -1});
        const IntersectStats st = isect.intersect(rays, hits);
        INFO("batch of " << n << " rays");
        CHECK(st.rays == n);
        CHECK(st.chunks == (n + 1023) / 1024);
        std::size_t expect_hits = 0;
        for (std::size_t i = 0; i < n; ++i)
            expect_hits += ref::closest_hit(scene, rays[i]).prim >= 0;
        CHECK(st.hits == expect_hits);
        check_bitwise(scene, rays, hits, n, "batch of " + std::to_string(n));
    }
}

TEST_CASE("surface points and spawned rays equal the scalar reference bit for bit",
          "[intersect][kernel][spawn]") {
    const Scene scene = mixed_scene(stream(1));
    Intersector isect(test::runtime(), scene);
    const std::vector<Ray> rays = random_rays(std::size_t(1) << 14, stream(60));
    const std::vector<Hit> hits = trace(isect, rays);
    std::vector<SurfacePoint> sp(rays.size());
    std::vector<Ray> out(rays.size());
    isect.surface(rays, hits, sp);
    isect.spawn_reflected(rays, hits, out);
    Failures fs, fr, fuv, fface;
    auto bits = [](const float* a, const float* b, int n) {
        for (int i = 0; i < n; ++i)
            if (std::bit_cast<std::uint32_t>(a[i]) != std::bit_cast<std::uint32_t>(b[i]))
                return false;
        return true;
    };
    for (std::size_t i = 0; i < rays.size(); ++i) {
        const SurfacePoint e = ref::surface(scene, rays[i], hits[i]);
        const SurfacePoint& k = sp[i];
        const bool same =
            k.prim == e.prim &&
            (e.prim < 0 || (bits(k.p, e.p, 3) && bits(k.n, e.n, 3) && bits(k.err, e.err, 3)));
        if (!same) {
            char buf[600];
            std::snprintf(buf, sizeof buf,
                          "%s\n    kernel p (%a %a %a) n (%a %a %a) err (%a %a %a) prim %d\n"
                          "    ref    p (%a %a %a) n (%a %a %a) err (%a %a %a) prim %d",
                          hit_text(hits[i]).c_str(), k.p[0], k.p[1], k.p[2], k.n[0], k.n[1], k.n[2],
                          k.err[0], k.err[1], k.err[2], k.prim, e.p[0], e.p[1], e.p[2], e.n[0],
                          e.n[1], e.n[2], e.err[0], e.err[1], e.err[2], e.prim);
            fs.add(i, rays[i], buf);
        }
        if (hits[i].prim >= 0 && !is_triangle(scene, hits[i].prim) &&
            (!std::isfinite(k.u) || !std::isfinite(k.v) || k.u != hits[i].u || k.v != hits[i].v ||
             (scene.shape_of(hits[i].prim).type == ShapeType::sphere &&
              !(k.u >= 0 && k.u <= 1 && k.v >= 0 && k.v <= 1))))
            fuv.add(i, rays[i],
                    "surface (u, v) " + std::to_string(k.u) + ", " + std::to_string(k.v) +
                        " vs hit " + hit_text(hits[i]));
        // The normal faces against the ray (SurfacePoint's contract), except for a sphere hit in
        // the grazing band of §15.1, where rounding decides the root and n.d is ~0.
        if (k.prim >= 0) {
            const float nd = ref::dot(ref::to_vec<float>(k.n), ref::to_vec<float>(rays[i].dir));
            const bool grazing = scene.shape_of(k.prim).type == ShapeType::sphere &&
                                 ref::exact_candidate(scene, rays[i], k.prim).marginal;
            if (nd > 0 && !grazing)
                fface.add(i, rays[i], hit_text(hits[i]) + ": n.d = " + std::to_string(nd) + " > 0");
        }
        const Ray er = ref::spawn_reflected(rays[i], e);
        if (!bits(&out[i].org[0], &er.org[0], 8))
            fr.add(i, rays[i],
                   "kernel spawned " + ray_text(out[i]) + "\n    ref spawned " + ray_text(er));
    }
    CHECK_NO_FAILURES(fs, "surface points");
    CHECK_NO_FAILURES(fuv,
                      "sphere and plane (u, v): finite, in [0, 1] for spheres, same as the hit's");
    CHECK_NO_FAILURES(fr, "spawned reflected rays");
    CHECK_NO_FAILURES(fface, "surface normals facing against the ray");
}

TEST_CASE("spawned rays never re-hit their surface and shadow rays are not falsely occluded",
          "[intersect][kernel][spawn][reintersect]") {
    // pbrt-v4's Reintersect test through spawn_reflected: incoming rays aimed at random surface
    // points from random directions (uniform, and grazing down to 1e-6 rad), traced, reflected and
    // offset; the spawned ray must not hit the primitive it leaves (a convex shape seen from
    // outside: nothing at all), at scene scales 1e-3, 1 and 1e4. Then a shadow ray from the
    // spawned origin to a light just above the surface (4 to 1000 times the offset, along the
    // normal and to the side): Query::any must find nothing. The cube is also hit from inside,
    // where the reflected ray goes on to another face, never the same one.
    for (double scale : {1e-3, 1.0, 1e4}) {
        const gen::Placement at{scale, {1.75 * scale, -0.5 * scale, 0.25 * scale}};
        struct Case {
            std::string name;
            Scene scene;
            bool convex_outside;   // spawned rays must miss everything
            gen::Placement place;  // of the icosphere and the cube
        };
        std::vector<Case> cases;
        {
            Scene s;
            s.add_sphere({float(at.center[0]), float(at.center[1]), float(at.center[2])},
                         float(scale));
            cases.push_back({"sphere", std::move(s), true, at});
        }
        {
            Scene s;
            Rng g(stream(70));
            const auto n = g.unit();
            s.add_plane({float(at.center[0]), float(at.center[1]), float(at.center[2])}, a3(f3(n)));
            cases.push_back({"plane", std::move(s), true, at});
        }
        {
            // Axis-aligned surfaces through the origin (a ground plane y = 0, a square of two
            // triangles in z = 0): the hit point's error along the normal is exactly 0, so the
            // offset is 0 and the spawned origin lies on the surface; only a refusal of t near tmin
            // keeps the surface from being found again at t = 0.
            Scene s;
            s.add_plane({0, 0, 0}, {0, 1, 0});
            cases.push_back({"ground plane y = 0", std::move(s), true, at});
            TriangleMesh m;
            const float h = float(4 * scale);
            m.positions = {-h, -h, 0, h, -h, 0, h, h, 0, -h, h, 0};
            m.indices = {0, 1, 2, 0, 2, 3};
            Scene q;
            q.add_mesh(std::move(m));
            cases.push_back({"square in z = 0", std::move(q), true, at});
        }
        cases.push_back({"icosphere(3)", gen::icosphere(3, at), true, at});
        cases.push_back({"cube", gen::cube(at), true, at});
        cases.push_back({"cube from inside", gen::cube(at), false, at});
        {
            // A needle: 10 long and 1e-3 wide (in units of the scale), a single triangle, so that
            // a spawned ray must miss everything.
            TriangleMesh m;
            const double a[3] = {0.6, 0.48, 0.64}, b[3] = {-0.8, 0.36, 0.48};  // orthonormal
            for (int v = 0; v < 3; ++v)
                for (int i = 0; i < 3; ++i)
                    m.positions.push_back(float(
                        at.center[i] + scale * ((v ? 10 * a[i] : 0) + (v == 2 ? 1e-3 * b[i] : 0))));
            m.indices = {0, 1, 2};
            Scene q;
            q.add_mesh(std::move(m));
            cases.push_back({"needle", std::move(q), true, at});
        }
        if (scale == 1.0)
            for (double far : {1e4, 1e6}) {
                // Unit-sized meshes far from the world origin: their points' coordinates carry
                // the rounding of |p| ~ far.
                const gen::Placement there{1, {far, -0.7 * far, 0.3 * far}};
                const std::string w = far == 1e4 ? " moved 1e4" : " moved 1e6";
                cases.push_back({"icosphere(3)" + w, gen::icosphere(3, there), true, there});
                cases.push_back({"cube" + w, gen::cube(there), true, there});
            }
        const std::size_t per = kSpawnRays / cases.size();
        for (std::size_t ci = 0; ci < cases.size(); ++ci) {
            const Case& c = cases[ci];
            const std::string name = c.name + " at scale " + std::to_string(scale);
            DYNAMIC_SECTION(name) {
                Rng g(stream(80 + 10 * ci) ^ std::bit_cast<std::uint64_t>(scale));
                std::vector<Ray> in(per);
                const bool inside = c.name == "cube from inside";
                for (auto& r : in) {
                    if (inside) {  // from a random interior point in a random direction
                        r = make_ray(inside_point(g, at, 0.9), f3(g.unit()));
                        continue;
                    }
                    if (c.name == "needle") {
                        // Aimed at a random point of the needle from either side, at a random
                        // (in a quarter of the rays grazing) angle to its plane.
                        Vec3<double> p0, p1, p2;
                        ref::triangle_vertices(c.scene.meshes[0], 0, p0, p1, p2);
                        const double sa = g.uniform(), ta = sa * g.uniform();
                        const Vec3<double> q = p0 + (sa * (p1 - p0) + ta * (p2 - p1));
                        const Vec3<double> ng = ref::cross(p1 - p0, p2 - p0);
                        const Vec3<double> n = (1 / ref::length(ng)) * ng;
                        const double grazing =
                            g.uniform() < 0.25 ? std::ldexp(1.0, -int(g.uniform(3, 21))) : 1;
                        auto d = g.unit();
                        const double dn = d[0] * n.x + d[1] * n.y + d[2] * n.z;
                        d[0] -= (1 - grazing) * dn * n.x, d[1] -= (1 - grazing) * dn * n.y;
                        d[2] -= (1 - grazing) * dn * n.z;
                        const double back = scale * g.uniform(0.5, 3) /
                                            std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                        r = make_ray(f3(q.x - back * d[0], q.y - back * d[1], q.z - back * d[2]),
                                     f3(d[0], d[1], d[2]));
                        continue;
                    }
                    if (c.name == "ground plane y = 0" || c.name == "square in z = 0") {
                        // Aimed at a random point within 3 scale of the origin on the surface, from
                        // the +normal side, at a random (sometimes grazing) angle.
                        const bool ground = c.name[0] == 'g';
                        const double x = scale * g.uniform(-3, 3), y = scale * g.uniform(-3, 3);
                        auto d = g.unit();
                        double& dn = ground ? d[1] : d[2];
                        dn = -std::fabs(dn) *
                             (g.uniform() < 0.25 ? std::ldexp(1.0, -int(g.uniform(3, 21))) : 1);
                        const double aim[3] = {x, ground ? 0 : y, ground ? y : 0};
                        const double back = scale * g.uniform(0.5, 3) /
                                            std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                        r = make_ray(
                            f3(aim[0] - back * d[0], aim[1] - back * d[1], aim[2] - back * d[2]),
                            f3(d[0], d[1], d[2]));
                        continue;
                    }
                    // Aimed at a random point w of the unit sphere around the centre (on the
                    // sphere, just outside the icosphere, inside the cube), from 3 units back,
                    // along a direction whose angle to the sphere's tangent plane at w is random
                    // and in a quarter of the rays tiny (2^-3 to 2^-20 of the uniform angle).
                    const auto w = g.unit();
                    const double grazing =
                        g.uniform() < 0.25 ? std::ldexp(1.0, -int(g.uniform(3, 21))) : 1;
                    auto d = g.unit();
                    const double dw = d[0] * w[0] + d[1] * w[1] + d[2] * w[2];
                    for (int i = 0; i < 3; ++i) d[i] -= (1 - grazing) * dw * w[i];
                    const double len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                    const double inward = dw > 0 ? -1 : 1;  // towards the centre
                    double o[3];
                    for (int i = 0; i < 3; ++i) {
                        d[i] *= inward / len;
                        o[i] = c.place.center[i] + c.place.scale * (w[i] - 3 * d[i]);
                    }
                    r = make_ray(f3(o[0], o[1], o[2]), f3(d[0], d[1], d[2]));
                }
                Intersector isect(test::runtime(), c.scene);
                const std::vector<Hit> hits = trace(isect, in);
                std::vector<SurfacePoint> sp(per);
                std::vector<Ray> out(per);
                isect.surface(in, hits, sp);
                isect.spawn_reflected(in, hits, out);
                const std::vector<Hit> again = trace(isect, out);
                // Shadow rays towards a light just above the surface.
                std::vector<Ray> shadow;
                std::vector<std::size_t> shadow_of;
                for (std::size_t i = 0; i < per; ++i) {
                    if (hits[i].prim < 0 || !c.convex_outside) continue;
                    const SurfacePoint& s = sp[i];
                    const float dd =
                        ref::dot(ref::vabs(ref::to_vec<float>(s.n)), ref::to_vec<float>(s.err));
                    // 4 to 1024 offsets above; where the offset is 0 (an axis-aligned surface,
                    // exactly representable points) 4 to 1024 ulp of the point's largest
                    // coordinate.
                    const float pmax =
                        std::max({std::fabs(s.p[0]), std::fabs(s.p[1]), std::fabs(s.p[2])});
                    const double base = std::max(double(dd), 0x1p-23 * double(pmax));
                    const double h = base * std::exp2(g.uniform(2, 10));
                    const auto side = g.unit();
                    const double lat =
                        g.uniform() < 0.5 ? 0 : g.uniform(0, 8);  // grazing shadow rays
                    double light[3];
                    for (int k = 0; k < 3; ++k) light[k] = s.p[k] + h * s.n[k] + lat * h * side[k];
                    // The light must lie strictly outside: above the tangent plane at p by more
                    // than its rounding (checked exactly, else the sample is not used).
                    const Vec3<float> lf = f3(light[0], light[1], light[2]);
                    const long double above = (lf.x - (long double)s.p[0]) * s.n[0] +
                                              (lf.y - (long double)s.p[1]) * s.n[1] +
                                              (lf.z - (long double)s.p[2]) * s.n[2];
                    if (!(above > 2 * (long double)base)) continue;
                    const Vec3<float> po = ref::to_vec<float>(out[i].org);
                    shadow.push_back(make_ray(po, lf - po, 0, 1));
                    shadow_of.push_back(i);
                }
                const std::vector<Hit> occl = trace(isect, shadow, Query::any);
                Failures fself, fshadow;
                std::size_t hit = 0;
                for (std::size_t i = 0; i < per; ++i) {
                    if (hits[i].prim < 0) continue;
                    ++hit;
                    const bool bad =
                        again[i].prim == hits[i].prim || (c.convex_outside && again[i].prim >= 0);
                    if (bad)
                        fself.add(i, in[i],
                                  "first " + hit_text(hits[i]) + "\n    spawned " +
                                      ray_text(out[i]) + "\n    hit again " + hit_text(again[i]));
                }
                for (std::size_t j = 0; j < shadow.size(); ++j)
                    if (occl[j].prim >= 0)
                        fshadow.add(shadow_of[j], in[shadow_of[j]],
                                    "shadow ray " + ray_text(shadow[j]) + " occluded by " +
                                        hit_text(occl[j]));
                std::printf(
                    "[intersect] spawn %s: %zu incoming, %zu hits, %zu spawned, %zu self-hits, "
                    "%zu shadow rays, %zu falsely occluded\n",
                    name.c_str(), per, hit, hit, fself.count, shadow.size(), fshadow.count);
                CHECK(hit > per / 4);  // the construction aims at the surface (a plane: about half)
                CHECK_NO_FAILURES(fself, name + ": spawned rays hitting the surface they leave");
                CHECK_NO_FAILURES(fshadow, name + ": shadow rays falsely occluded");
            }
        }
    }
}

// ---- coherent ray order (IntersectOptions::order, src/bounce/geometry/ray_order.hpp) ------------
namespace {

// Diffuse-like rays: from the hits of `rays` (their spawned origins, offset off the surface),
// cosine-distributed about the normal on the side the ray came from; misses keep their empty ray.
std::vector<Ray> diffuse_rays(Intersector& isect, const std::vector<Ray>& rays,
                              std::uint64_t seed) {
    const std::vector<Hit> hits = trace(isect, rays);
    std::vector<SurfacePoint> sp(rays.size());
    std::vector<Ray> out(rays.size());
    isect.surface(rays, hits, sp);
    isect.spawn_reflected(rays, hits, out);
    Rng g(seed);
    for (std::size_t i = 0; i < rays.size(); ++i) {
        if (sp[i].prim < 0) continue;
        const auto u = g.unit();
        double d[3];
        for (int a = 0; a < 3; ++a) d[a] = u[a] + sp[i].n[a];
        out[i].dir[0] = float(d[0]), out[i].dir[1] = float(d[1]), out[i].dir[2] = float(d[2]);
    }
    return out;
}

// The first index where two result arrays differ in their bytes, or n.
template <class T>
std::size_t first_difference(const std::vector<T>& a, const std::vector<T>& b) {
    for (std::size_t i = 0; i < a.size(); ++i)
        if (std::memcmp(&a[i], &b[i], sizeof(T)) != 0) return i;
    return a.size();
}

// `expect` and `got` byte for byte, else the seed, the first differing ray and both hits.
void check_same_hits(const std::vector<Ray>& rays, const std::vector<Hit>& expect,
                     const std::vector<Hit>& got, const std::string& what) {
    const std::size_t d = first_difference(expect, got);
    INFO(seed_text() << "\n"
                     << what << ": first difference at ray " << d
                     << (d < rays.size() ? ": " + ray_text(rays[d]) + "\n  expected " +
                                               hit_text(expect[d]) + "\n  got " + hit_text(got[d])
                                         : std::string()));
    CHECK(d == expect.size());
}

IntersectOptions ordered(RayOrder order) {
    IntersectOptions o;
    o.order = order;
    return o;
}

// Traces `rays` as given and in coherent order (closest, any, occluded) and compares: closest hits
// and occlusion flags byte for byte, any-hit queries on hit or miss (which of a ray's hits an
// any-hit query reports depends on its packet).
void check_orders(const Scene& scene, const std::vector<Ray>& rays, const std::string& what) {
    Intersector given(test::runtime(), scene, ordered(RayOrder::as_given));
    Intersector sorted(test::runtime(), scene, ordered(RayOrder::coherent));
    for (Query q : {Query::closest, Query::any}) {
        std::vector<Hit> a(rays.size(), Hit{-1, -2, -1, -1}), b = a;
        const IntersectStats sa = given.intersect(rays, a, q), sb = sorted.intersect(rays, b, q);
        CHECK(!sa.reordered);
        CHECK(sb.reordered);
        CHECK(sa.hits == sb.hits);
        Failures f;
        for (std::size_t i = 0; i < rays.size(); ++i) {
            const bool same = q == Query::closest ? std::memcmp(&a[i], &b[i], sizeof(Hit)) == 0
                                                  : (a[i].prim >= 0) == (b[i].prim >= 0);
            if (!same)
                f.add(i, rays[i],
                      "as given " + hit_text(a[i]) + "\n    coherent " + hit_text(b[i]));
        }
        std::printf("[intersect] order %s (%s): %zu rays, %zu hits, %zu differ\n", what.c_str(),
                    q == Query::closest ? "closest" : "any", rays.size(), sa.hits, f.count);
        CHECK_NO_FAILURES(
            f, what + (q == Query::closest ? " (closest, bit for bit)" : " (any, hit or miss)") +
                   ": coherent order vs as given");
        if (q == Query::closest) check_bitwise(scene, rays, b, 2048, what + ", coherent order");
    }
    std::vector<std::uint8_t> fa(rays.size(), 2), fb = fa;
    given.occluded(rays, fa);
    CHECK(sorted.occluded(rays, fb).reordered);
    const std::size_t d = first_difference(fa, fb);
    INFO(seed_text() << "\n"
                     << what << ": occlusion flags, first difference at ray " << d
                     << (d < rays.size() ? ": " + ray_text(rays[d]) : std::string()));
    CHECK(d == rays.size());
}

}  // namespace

TEST_CASE("coherent order sorts by the key, stably, as a permutation", "[intersect][order]") {
    // No device. The key's octant is its top 3 bits: sorted rays go octant by octant, and within
    // equal keys in input order.
    std::vector<Ray> rays = random_rays(std::size_t(1) << 16, stream(70));
    for (std::size_t i = 0; i < 64; ++i) rays[i].org[0] = std::numeric_limits<float>::quiet_NaN();
    for (const RayKeySpec& spec : {default_ray_key(), origin_ray_key(),
                                   direction_then_origin_ray_key(), interleaved_ray_key()}) {
        for (unsigned threads : {1u, 2u}) {
            CoherentOrder order;
            order.sort(rays, spec, threads);
            REQUIRE(order.size() == rays.size());
            std::vector<std::uint8_t> seen(rays.size());
            std::size_t bad = 0;
            int last_octant = -1;
            for (std::size_t i = 0; i < rays.size(); ++i) {
                const std::uint32_t k = order.index(i);
                bad += k >= rays.size() || seen[k]++;
                const Ray& r = rays[k];
                const int octant = std::signbit(r.dir[0]) | std::signbit(r.dir[1]) << 1 |
                                   std::signbit(r.dir[2]) << 2;
                bad += octant < last_octant;
                last_octant = octant;
            }
            INFO(spec.bits.size() << "-bit key, " << threads << " threads");
            CHECK(bad == 0);
            // gather then scatter is the identity
            std::vector<Ray> g(rays.size()), back(rays.size());
            order.gather(rays, g);
            std::vector<Hit> h(rays.size()), hb(rays.size());
            for (std::size_t i = 0; i < h.size(); ++i) h[i] = Hit{float(i), std::int32_t(i), 0, 0};
            std::vector<Hit> hs(rays.size());
            for (std::size_t i = 0; i < h.size(); ++i) hs[i] = h[order.index(i)];
            order.scatter<Hit>(hs, hb);
            CHECK(first_difference(h, hb) == h.size());
            CHECK(std::memcmp(&g[0], &rays[order.index(0)], sizeof(Ray)) == 0);
        }
    }
}

TEST_CASE("coherent order gives the hits of the given order bit for bit",
          "[intersect][kernel][order]") {
    // Seeded random rays (origins in the box, random directions) and diffuse-like rays off the
    // hits, on a triangle mesh scene and a sphere scene; more rays than one thread's share of the
    // sort (ray_order.cpp kParallelRays), in several chunks.
    const std::size_t n = std::size_t(1) << 16;
    Scene torus = gen::closed(20'000, gen::Placement{2, {0.5f, -0.25f, 1}});
    Scene spheres = gen::spheres(1000, 7);
    struct Case {
        std::string name;
        const Scene* scene;
        double box;
    };
    for (const Case& c :
         {Case{"closed 20k-triangle torus", &torus, 3}, Case{"1000 spheres", &spheres, 40}}) {
        DYNAMIC_SECTION(c.name) {
            const std::vector<Ray> rays = random_rays(n, stream(71), c.box);
            check_orders(*c.scene, rays, c.name + ", random rays");
            Intersector isect(test::runtime(), *c.scene, ordered(RayOrder::as_given));
            const std::vector<Ray> diffuse =
                diffuse_rays(isect, aimed_rays(*c.scene, n, stream(72), c.box), stream(73));
            check_orders(*c.scene, diffuse, c.name + ", diffuse rays");
        }
    }
    SECTION("more rays than one sort segment (2^20 rays, intersect.cpp kOrderSegment)") {
        const Scene scene = gen::icosphere(3);
        const std::vector<Ray> rays = random_rays((std::size_t(1) << 20) + 5000, stream(78), 2);
        Intersector given(test::runtime(), scene, ordered(RayOrder::as_given)),
            sorted(test::runtime(), scene, ordered(RayOrder::coherent));
        const std::vector<Hit> a = trace(given, rays), b = trace(sorted, rays);
        check_same_hits(rays, a, b, "as given vs coherent order");
    }
    SECTION("mixed scene, chunks of 1024 rays") {
        const Scene scene = mixed_scene(stream(1));
        IntersectOptions o = ordered(RayOrder::coherent);
        o.chunk_rays = 1024;
        Intersector small(test::runtime(), scene, o),
            given(test::runtime(), scene, ordered(RayOrder::as_given));
        const std::vector<Ray> rays = random_rays(20'000, stream(74));
        const std::vector<Hit> a = trace(given, rays), b = trace(small, rays);
        check_same_hits(rays, a, b, "as given vs coherent order");
    }
}

TEST_CASE("shuffled rays give the shuffled hits", "[intersect][kernel][order]") {
    const Scene scene = mixed_scene(stream(1));
    const std::vector<Ray> rays = random_rays(std::size_t(1) << 15, stream(75));
    std::vector<std::size_t> perm(rays.size());
    for (std::size_t i = 0; i < perm.size(); ++i) perm[i] = i;
    Rng g(stream(76));
    for (std::size_t i = perm.size() - 1; i > 0; --i)
        std::swap(perm[i], perm[std::min(i, std::size_t(g.uniform() * double(i + 1)))]);
    std::vector<Ray> shuffled(rays.size());
    for (std::size_t i = 0; i < rays.size(); ++i) shuffled[i] = rays[perm[i]];
    for (RayOrder order : {RayOrder::as_given, RayOrder::coherent, RayOrder::automatic}) {
        Intersector isect(test::runtime(), scene, ordered(order));
        const std::vector<Hit> hits = trace(isect, rays), again = trace(isect, shuffled);
        std::vector<Hit> expect(rays.size());
        for (std::size_t i = 0; i < rays.size(); ++i) expect[i] = hits[perm[i]];
        check_same_hits(shuffled, expect, again,
                        "order " + std::to_string(int(order)) + ", shuffled rays");
    }
}

TEST_CASE("automatic order sorts incoherent batches only", "[intersect][kernel][order]") {
    const Scene scene = mixed_scene(stream(1));
    Intersector isect(test::runtime(), scene);  // RayOrder::automatic
    // Camera rays in 4x4 tiles from one eye, and their mirror rays: as given.
    const int w = 256;
    std::vector<Ray> camera;
    for (int by = 0; by < w; by += 4)
        for (int bx = 0; bx < w; bx += 4)
            for (int y = by; y < by + 4; ++y)
                for (int x = bx; x < bx + 4; ++x)
                    camera.push_back(make_ray({0.3f, 0.2f, -12},
                                              f3((x + 0.5) / w - 0.5, (y + 0.5) / w - 0.5, 1)));
    std::vector<Hit> hits(camera.size());
    CHECK(!isect.intersect(camera, hits).reordered);
    std::vector<Ray> mirror(camera.size());
    isect.spawn_reflected(camera, hits, mirror);
    std::vector<Hit> mh(camera.size());
    CHECK(!isect.intersect(mirror, mh).reordered);
    // The same origins in random directions (diffuse bounces of the tiles): as given too.
    std::vector<Ray> scattered = mirror;
    std::mt19937_64 dir_rng(test::seed());
    std::normal_distribution<float> gauss;
    for (Ray& r : scattered) {
        const float x = gauss(dir_rng), y = gauss(dir_rng), z = gauss(dir_rng);
        const float n = std::sqrt(x * x + y * y + z * z);
        if (n > 0) r.dir[0] = x / n, r.dir[1] = y / n, r.dir[2] = z / n;
    }
    CHECK(!isect.intersect(scattered, mh).reordered);
    // Random rays: sorted for closest hits and occlusion, as given for any-hit records.
    const std::vector<Ray> rays = random_rays(std::size_t(1) << 14, stream(77));
    std::vector<Hit> rh(rays.size());
    std::vector<std::uint8_t> flags(rays.size());
    CHECK(isect.intersect(rays, rh).reordered);
    CHECK(!isect.intersect(rays, rh, Query::any).reordered);
    CHECK(isect.occluded(rays, flags).reordered);
    // Too few rays to pay for a sort.
    std::vector<Hit> few(100);
    CHECK(!isect.intersect(std::span(rays).first(100), few).reordered);
}
