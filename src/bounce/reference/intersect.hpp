// Intersection (docs/ACCURACY.md §15). One template per primitive performs kernels/intersect.cl's
// operations in its order (fma only where written, dot() as dot3): with T = float it is the
// kernel's arithmetic, so a brute-force loop over the scene (closest_hit) equals the kernel's BVH
// traversal bit for bit; with T = long double it is the exact answer for the same float inputs
// (error about 2^-63 relative, inside kIntersectSlack). The *_exact analyses of exact.hpp add the
// error bounds of §15 on the kernel's float t and the marginal cases where hit or miss may
// legitimately differ.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <type_traits>

#include "bounce/geometry/intersect.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/reference/vec.hpp"

namespace bounce::ref {

// T: the constants the kernel's error bounds use.
template <class T>
constexpr T gamma(int n) {
    constexpr T eps = std::numeric_limits<T>::epsilon() / 2;
    return (T(n) * eps) / (T(1) - T(n) * eps);
}
// gamma_n of float (u = 2^-24) in long double: the bounds of §15 on float arithmetic.
constexpr long double gamma32(int n) { return n * 0x1p-24L / (1 - n * 0x1p-24L); }
// §15: every evaluated bound is multiplied by this: it covers the second-order terms the derivation
// drops (each below 100 u relative to the first-order term) and the long double evaluation.
inline constexpr long double kIntersectSlack = 1 + 0x1p-10L;

// A ray the kernel traces at all: finite origin and direction, a nonzero direction, tmin <= tmax
// (tmax = +inf allowed). Anything else is a miss before the traversal starts.
inline bool ray_valid(const Ray& r) {
    for (int i = 0; i < 3; ++i)
        if (!std::isfinite(r.org[i]) || !std::isfinite(r.dir[i])) return false;
    if (r.dir[0] == 0 && r.dir[1] == 0 && r.dir[2] == 0) return false;
    return r.tmin <= r.tmax;  // false for a NaN
}

// The candidate t of one primitive is accepted when it lies in [tmin, tmax] (false for NaN).
template <class T>
bool in_range(T t, T tmin, T tmax) {
    return tmin <= t && t <= tmax;
}

// --- Sphere: Haines, Guenther, Akenine-Moeller, "Precision Improvements for Ray/Sphere
// Intersection", Ray Tracing Gems ch. 7 (2019): the discriminant from the closest-approach vector
// v = f - (f.d / d.d) d as r^2 - |v|^2 (their eq. 7.5, in units of 4a), and the roots in the stable
// form q = -(b + sign(b) sqrt(b^2 - 4ac)) / 2, t0 = c/q, t1 = q/a (eq. 7.7), with b = 2 bh.
template <class T>
struct SphereTerms {
    Vec3<T> f, v;
    T a = 0, bh = 0, inv_a = 0, s = 0, delta = 0, c = 0, q = 0, t0 = 0, t1 = 0;
    bool real = false;     // delta >= 0: the line meets the sphere
    bool outside = false;  // c >= 0: the origin is not inside the sphere
    // As the kernel orders them (t1 < t0 ? swap), which also fixes what a NaN root gives.
    T near() const { return t1 < t0 ? t1 : t0; }
    T far() const { return t1 < t0 ? t0 : t1; }
};
template <class T>
SphereTerms<T> sphere_terms(Vec3<T> o, Vec3<T> d, Vec3<T> center, T r) {
    SphereTerms<T> k;
    k.f = o - center;
    k.a = dot(d, d);
    k.bh = dot(k.f, d);
    k.inv_a = T(1) / k.a;
    k.s = k.bh * k.inv_a;
    k.v = {k.f.x - k.s * d.x, k.f.y - k.s * d.y, k.f.z - k.s * d.z};
    k.delta = r * r - dot(k.v, k.v);
    if constexpr (std::is_same_v<T, float>) {
        // As the kernel's sphere_test on a device with fp64 (docs/ACCURACY.md §15.1): the float
        // delta only as a filter (below -gamma(32) (r^2 + |f|^2) the line misses beyond rounding),
        // then f = o - c (exact), bh, v, delta and c in double from the float inputs with 1 / a
        // in double (sphere_terms_f64), each rounded to float, and the roots from those in float
        // with the float 1 / a and sqrt(a) (sphere_roots). a, s and v above stay the float ones.
        const float ff = dot(k.f, k.f);
        const bool maybe = !(k.delta < -gamma<float>(32) * (r * r + ff));
        const double fx = double(o.x) - double(center.x), fy = double(o.y) - double(center.y),
                     fz = double(o.z) - double(center.z);
        const double ex = d.x, ey = d.y, ez = d.z, rr = double(r) * double(r);
        const double inv_a = 1.0 / std::fma(ez, ez, std::fma(ey, ey, ex * ex));
        const double bh = std::fma(fz, ez, std::fma(fy, ey, fx * ex));
        const double s = bh * inv_a;
        const double vx = std::fma(-s, ex, fx), vy = std::fma(-s, ey, fy),
                     vz = std::fma(-s, ez, fz);
        const double delta = rr - std::fma(vz, vz, std::fma(vy, vy, vx * vx));
        const double c = std::fma(fz, fz, std::fma(fy, fy, fx * fx)) - rr;
        k.real = maybe && delta >= 0.0;
        k.outside = c >= 0.0;
        k.bh = float(bh), k.delta = float(delta), k.c = float(c);
        const float root = std::sqrt(k.a) * std::sqrt(k.delta);
        k.q = -(k.bh + std::copysign(root, k.bh));
        k.t0 = k.c / k.q;
        k.t1 = k.q * k.inv_a;
        return k;
    } else {
        k.c = dot(k.f, k.f) - r * r;
    }
    k.real = !(k.delta < T(0));
    k.outside = !(k.c < T(0));
    const T root = std::sqrt(k.a) * std::sqrt(k.delta);
    k.q = -(k.bh + std::copysign(root, k.bh));
    k.t0 = k.c / k.q;
    k.t1 = k.q * k.inv_a;
    return k;
}
// The roots in double from the float inputs, rounded to float once, and whether the origin is
// outside (c >= 0): the surface kernel's (sphere_roots_f64 in kernels/geometry/sphere.cl), which
// tells the near root from the far.
struct SphereRoots {
    float near = 0, far = 0;
    bool outside = false;
};
inline SphereRoots sphere_double_roots(Vec3<float> o, Vec3<float> d, Vec3<float> center, float r) {
    const double fx = double(o.x) - double(center.x), fy = double(o.y) - double(center.y),
                 fz = double(o.z) - double(center.z);
    const double ex = d.x, ey = d.y, ez = d.z, rr = double(r) * double(r);
    const double a = std::fma(ez, ez, std::fma(ey, ey, ex * ex));
    const double bh = std::fma(fz, ez, std::fma(fy, ey, fx * ex));
    const double inv_a = 1.0 / a, s = bh * inv_a;
    const double vx = std::fma(-s, ex, fx), vy = std::fma(-s, ey, fy), vz = std::fma(-s, ez, fz);
    const double delta = rr - std::fma(vz, vz, std::fma(vy, vy, vx * vx));
    const double c = std::fma(fz, fz, std::fma(fy, fy, fx * fx)) - rr;
    const double q = -(bh + std::copysign(std::sqrt(a * delta), bh));
    const double t0 = c / q, t1 = q * inv_a;
    const bool lt = t1 < t0;
    return {float(lt ? t1 : t0), float(lt ? t0 : t1), c >= 0.0};
}

// The sphere's candidate t in [tmin, tmax], or +inf: the near root unless it lies before tmin.
template <class T>
T sphere_t(const SphereTerms<T>& k, T tmin, T tmax) {
    if (!k.real) return std::numeric_limits<T>::infinity();
    const T t = k.near() >= tmin ? k.near() : k.far();
    return in_range(t, tmin, tmax) ? t : std::numeric_limits<T>::infinity();
}

// The gamma constants of the kernel: float's, evaluated in float for T = float; the same values of
// u = 2^-24 in long double otherwise (the bounds on the float computation).
template <class T>
T kernel_gamma(int n) {
    if constexpr (std::is_same_v<T, float>)
        return gamma<float>(n);
    else
        return T(gamma32(n));
}
// --- Infinite plane through q with unit normal n.
// Every finite t in [tmin, tmax] is a hit (t = +-inf: a ray parallel to the plane). As the kernel
// on a device with fp64 (plane_test): the float t from the plane's anchor where its bound
// certifies 2^-18 relative; a miss where numerator and denominator have opposite signs beyond
// their rounding and tmin >= 0; elsewhere t from the plane's offset q.n (two floats, scene.hpp
// plane_offset) in double, (off - o.n) / (d.n), rounded once. The exact analysis
// (exact.hpp plane_exact) takes the user's point and normal.
inline float plane_t(Vec3<float> o, Vec3<float> d, float tmin, float tmax, const Plane& pl) {
    const float inf = std::numeric_limits<float>::infinity();
    const Vec3<float> q = to_vec<float>(plane_anchor(pl)), n = to_vec<float>(pl.normal);
    const Vec3<float> w = q - o;
    const float den = dot(d, n), num = dot(w, n);
    float t = num / den;
    const float s_wn = (std::fabs(w.x * n.x) + std::fabs(w.y * n.y)) + std::fabs(w.z * n.z);
    const float s_dn = (std::fabs(d.x * n.x) + std::fabs(d.y * n.y)) + std::fabs(d.z * n.z);
    const float s_qn = (std::fabs(q.x * n.x) + std::fabs(q.y * n.y)) + std::fabs(q.z * n.z);
    const float at = std::fabs(t), aden = std::fabs(den);
    const float e =
        2.0f * (((gamma<float>(4) * s_wn + gamma<float>(1) * s_qn) + gamma<float>(3) * at * s_dn) +
                gamma<float>(1) * at * aden);
    const bool exact = aden > 2.0f * gamma<float>(3) * s_dn && e <= 0x1p-18f * at * aden;
    const bool behind = std::fabs(num) > gamma<float>(5) * (s_wn + s_qn) &&
                        aden > gamma<float>(4) * s_dn && ((num < 0.0f) != (den < 0.0f)) &&
                        tmin >= 0.0f;
    if (behind) return inf;
    if (!exact) {
        const std::array<float, 2> off = plane_offset(pl);
        const Vec3<double> nd{n.x, n.y, n.z};
        const double on = dot(Vec3<double>{o.x, o.y, o.z}, nd),
                     dd = dot(Vec3<double>{d.x, d.y, d.z}, nd);
        t = float(((double)off[0] + (double)off[1] - on) / dd);
    }
    if (!(std::fabs(t) < inf)) return inf;
    return in_range(t, tmin, tmax) ? t : inf;
}

// --- Triangle: Woop, Benthin, Wald, "Watertight Ray/Triangle Intersection", JCGT 2(1), 2013,
// letter for letter (their Fig. 2-3): translate to the origin, permute so that the largest
// direction component is z, shear, 2D edge functions U, V, W with a double-precision fallback for
// an edge function that is exactly zero (for T = float; that edge only), and t = T / det.
template <class T>
struct TriangleTerms {
    int kx = 0, ky = 1, kz = 2;
    T Sx = 0, Sy = 0, Sz = 0;
    Vec3<T> A, B, C;                                   // vertices relative to the origin
    T Ax = 0, Ay = 0, Bx = 0, By = 0, Cx = 0, Cy = 0;  // sheared
    T Az = 0, Bz = 0, Cz = 0;                          // scaled z
    T U = 0, V = 0, W = 0, det = 0, Tn = 0;  // edge functions, their sum, the scaled distance
    bool hit = false;         // the edge tests pass and det != 0 (before the t range test)
    T t = 0, b1 = 0, b2 = 0;  // t, and the weights of the second and third vertex
    // The bound on t's rounding (BOUNCE_T_BEYOND in kernels/geometry/triangle.cl, ACCURACY.md
    // §15.3), t_bound = (1 + 2^-6) ((spread + gamma(6) mag) / room + gamma(3) |t|), and its parts:
    // dE the edge functions' bounds, spread = sum dE_j |z_j - t|, mag = sum |E_j z_j|,
    // room = |det| - sum dE_j. The kernel takes a hit at once where beyond(tmin), so that a ray
    // never finds the triangle it starts on (else the double check decides, triangle_takes).
    T t_bound = 0, dE[3] = {0, 0, 0}, spread = 0, mag = 0, room = 0;
    // t > tmin + t_bound as the kernel evaluates it, without the division: ((t - tmin) -
    // K gamma(3) |t|) room > K (spread + gamma(6) mag), K = 1 + 2^-6, and room > 0.
    bool beyond(T tmin) const {
        const T kk = T(1) + T(0x1p-6);
        return room > T(0) && ((t - tmin) - kk * kernel_gamma<T>(3) * std::fabs(t)) * room >
                                  kk * (spread + kernel_gamma<T>(6) * mag);
    }
};
template <class T>
T edge_function(T ax, T by, T ay, T bx) {  // ax*by - ay*bx, products rounded in T
    T e = ax * by - ay * bx;
    if constexpr (std::is_same_v<T, float>) {
        if (e == 0.0f) e = float(double(ax) * double(by) - double(ay) * double(bx));
    }
    return e;
}
template <class T>
TriangleTerms<T> triangle_terms(Vec3<T> o, Vec3<T> d, Vec3<T> p0, Vec3<T> p1, Vec3<T> p2) {
    TriangleTerms<T> k;
    const T ax = std::fabs(d.x), ay = std::fabs(d.y), az = std::fabs(d.z);
    k.kz = ax >= ay && ax >= az ? 0 : ay >= az ? 1 : 2;  // the first maximum: x over y over z
    k.kx = k.kz + 1 == 3 ? 0 : k.kz + 1;
    k.ky = k.kx + 1 == 3 ? 0 : k.kx + 1;
    if (comp(d, k.kz) < T(0)) std::swap(k.kx, k.ky);  // keep the winding
    const T dkz = comp(d, k.kz);
    k.Sx = comp(d, k.kx) / dkz;
    k.Sy = comp(d, k.ky) / dkz;
    k.Sz = T(1) / dkz;
    k.A = p0 - o;
    k.B = p1 - o;
    k.C = p2 - o;
    k.Ax = comp(k.A, k.kx) - k.Sx * comp(k.A, k.kz);
    k.Ay = comp(k.A, k.ky) - k.Sy * comp(k.A, k.kz);
    k.Bx = comp(k.B, k.kx) - k.Sx * comp(k.B, k.kz);
    k.By = comp(k.B, k.ky) - k.Sy * comp(k.B, k.kz);
    k.Cx = comp(k.C, k.kx) - k.Sx * comp(k.C, k.kz);
    k.Cy = comp(k.C, k.ky) - k.Sy * comp(k.C, k.kz);
    k.U = edge_function(k.Cx, k.By, k.Cy, k.Bx);
    k.V = edge_function(k.Ax, k.Cy, k.Ay, k.Cx);
    k.W = edge_function(k.Bx, k.Ay, k.By, k.Ax);
    k.Az = k.Sz * comp(k.A, k.kz);
    k.Bz = k.Sz * comp(k.B, k.kz);
    k.Cz = k.Sz * comp(k.C, k.kz);
    k.det = (k.U + k.V) + k.W;
    k.Tn = (k.U * k.Az + k.V * k.Bz) + k.W * k.Cz;
    const bool outside =
        (k.U < T(0) || k.V < T(0) || k.W < T(0)) && (k.U > T(0) || k.V > T(0) || k.W > T(0));
    k.hit = !outside && k.det != T(0);
    if (k.hit) {
        const T inv_det = T(1) / k.det;
        k.t = k.Tn * inv_det;
        k.b1 = k.V * inv_det;
        k.b2 = k.W * inv_det;
        // BOUNCE_T_BEYOND's terms, in the kernel's order.
        const T g3 = kernel_gamma<T>(3), g4 = kernel_gamma<T>(4), g6 = kernel_gamma<T>(6);
        const T sa = std::fabs(k.Ax) + std::fabs(k.Ay), sb = std::fabs(k.Bx) + std::fabs(k.By),
                sc = std::fabs(k.Cx) + std::fabs(k.Cy);
        const T ma = std::fabs(comp(k.A, k.kz)), mb = std::fabs(comp(k.B, k.kz)),
                mc = std::fabs(comp(k.C, k.kz));
        k.dE[0] = g4 * (std::fabs(k.Cx * k.By) + std::fabs(k.Cy * k.Bx)) + g3 * (sb * mc + sc * mb);
        k.dE[1] = g4 * (std::fabs(k.Ax * k.Cy) + std::fabs(k.Ay * k.Cx)) + g3 * (sc * ma + sa * mc);
        k.dE[2] = g4 * (std::fabs(k.Bx * k.Ay) + std::fabs(k.By * k.Ax)) + g3 * (sa * mb + sb * ma);
        k.spread = (k.dE[0] * std::fabs(k.Az - k.t) + k.dE[1] * std::fabs(k.Bz - k.t)) +
                   k.dE[2] * std::fabs(k.Cz - k.t);
        k.mag = (std::fabs(k.U * k.Az) + std::fabs(k.V * k.Bz)) + std::fabs(k.W * k.Cz);
        k.room = std::fabs(k.det) - ((k.dE[0] + k.dE[1]) + k.dE[2]);
        k.t_bound = k.room > T(0) ? (T(1) + T(0x1p-6)) *
                                        ((k.spread + g6 * k.mag) / k.room + g3 * std::fabs(k.t))
                                  : std::numeric_limits<T>::infinity();
    }
    return k;
}

// The kernel's check near tmin (triangle_beyond_f64 in kernels/geometry/triangle.cl, ACCURACY.md
// §15.3): where the float t is not beyond tmin + t_bound, the plane's t in double from the float
// vertices and ray, n = (v1 - v0) x (v2 - v0), t = ((v0 - o).n) / (d.n), with its bound
// dt = 2^-48 (sum |w_i| P_i + |t| sum |d_i| P_i) / |d.n|; the hit is taken iff t > tmin + dt.
// Returns that t and dt (in T: double for the kernel's values, long double for the bound's
// exact evaluation).
template <class T>
struct PlaneCheck {
    T t = 0, dt = 0;
    bool beyond(T tmin) const { return t > tmin + dt; }
};
template <class T>
PlaneCheck<T> triangle_plane_check(Vec3<T> o, Vec3<T> d, Vec3<T> v0, Vec3<T> v1, Vec3<T> v2) {
    const Vec3<T> e1 = v1 - v0, e2 = v2 - v0;
    const Vec3<T> n = cross(e1, e2);
    const Vec3<T> P{std::fabs(e1.y * e2.z) + std::fabs(e1.z * e2.y),
                    std::fabs(e1.z * e2.x) + std::fabs(e1.x * e2.z),
                    std::fabs(e1.x * e2.y) + std::fabs(e1.y * e2.x)};
    const Vec3<T> w = v0 - o;
    const T num = dot(w, n), den = dot(d, n);
    PlaneCheck<T> c;
    c.t = num / den;
    const T sw = (std::fabs(w.x) * P.x + std::fabs(w.y) * P.y) + std::fabs(w.z) * P.z;
    const T sd = (std::fabs(d.x) * P.x + std::fabs(d.y) * P.y) + std::fabs(d.z) * P.z;
    c.dt = T(0x1p-48) * (sw + std::fabs(c.t) * sd) / std::fabs(den);
    return c;
}
// Whether the kernel takes the hit k of a ray at [tmin, ...]: beyond tmin + t_bound in float
// (TriangleTerms::beyond, the kernel's form), or else beyond it by the double check.
inline bool triangle_takes(const TriangleTerms<float>& k, Vec3<float> o, Vec3<float> d, float tmin,
                           Vec3<float> p0, Vec3<float> p1, Vec3<float> p2) {
    if (k.beyond(tmin)) return true;
    auto dv = [](Vec3<float> v) { return Vec3<double>{v.x, v.y, v.z}; };
    return triangle_plane_check(dv(o), dv(d), dv(p0), dv(p1), dv(p2)).beyond(double(tmin));
}

// The vertices of triangle i of a mesh.
template <class T>
void triangle_vertices(const TriangleMesh& m, std::size_t i, Vec3<T>& p0, Vec3<T>& p1,
                       Vec3<T>& p2) {
    const float* p = m.positions.data();
    const std::uint32_t* ix = m.indices.data() + 3 * i;
    p0 = {T(p[3 * ix[0]]), T(p[3 * ix[0] + 1]), T(p[3 * ix[0] + 2])};
    p1 = {T(p[3 * ix[1]]), T(p[3 * ix[1] + 1]), T(p[3 * ix[1] + 2])};
    p2 = {T(p[3 * ix[2]]), T(p[3 * ix[2] + 1]), T(p[3 * ix[2] + 2])};
}

// --- Brute force over a whole scene, in float, with the kernel's rules: a candidate t in [tmin,
// tmax]; the closest wins, and of equal t the smaller primitive id (independent of any traversal
// order). No BVH: the independent check of the kernel's. (u, v) are the triangle's b1, b2; spheres
// and planes get (0, 0) here (their surface (u, v) come from surface()).
inline constexpr float kInfF = std::numeric_limits<float>::infinity();
template <class Visit>
void for_each_candidate(const Scene& scene, const Ray& ray, Visit&& visit) {
    if (!ray_valid(ray)) return;
    const Vec3<float> o = to_vec<float>(ray.org), d = to_vec<float>(ray.dir);
    for (const Sphere& s : scene.spheres) {
        const float t =
            sphere_t(sphere_terms(o, d, to_vec<float>(s.center), s.radius), ray.tmin, ray.tmax);
        if (t != std::numeric_limits<float>::infinity() && !visit(s.prim, t, 0.0f, 0.0f)) return;
    }
    for (const Plane& p : scene.planes) {
        const float t = plane_t(o, d, ray.tmin, ray.tmax, p);
        if (t != std::numeric_limits<float>::infinity() && !visit(p.prim, t, 0.0f, 0.0f)) return;
    }
    for (const TriangleMesh& m : scene.meshes)
        for (std::size_t i = 0; i < m.triangle_count(); ++i) {
            Vec3<float> p0, p1, p2;
            triangle_vertices(m, i, p0, p1, p2);
            const TriangleTerms<float> k = triangle_terms(o, d, p0, p1, p2);
            if (k.hit && in_range(k.t, ray.tmin, ray.tmax) && std::fabs(k.t) < kInfF &&
                triangle_takes(k, o, d, ray.tmin, p0, p1, p2) &&
                !visit(m.first_prim + std::int32_t(i), k.t, k.b1, k.b2))
                return;
        }
}
inline Hit closest_hit(const Scene& scene, const Ray& ray) {
    Hit best{std::numeric_limits<float>::infinity(), -1, 0, 0};
    float best_t = ray.tmax;
    std::int32_t best_prim = std::numeric_limits<std::int32_t>::max();
    for_each_candidate(scene, ray, [&](std::int32_t prim, float t, float u, float v) {
        if (t < best_t || (t == best_t && prim < best_prim)) {
            best_t = t, best_prim = prim;
            best = {t, prim, u, v};
        }
        return true;
    });
    return best;
}
// Any hit: whether some primitive has a candidate in [tmin, tmax] (which one is unspecified).
inline bool any_hit(const Scene& scene, const Ray& ray) {
    bool hit = false;
    for_each_candidate(scene, ray, [&](std::int32_t, float, float, float) {
        hit = true;
        return false;
    });
    return hit;
}

}  // namespace bounce::ref
