// The scalar formulas, shared by the tests and by `bounce bench`: the seed's formula written letter
// for letter and templated on the float type (float, double, long double). The kernels in
// kernels/*.cl perform the same roundings in the same order, so at equal precision the two agree
// bit for bit (docs/ACCURACY.md says where and why they may not).
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <utility>

#include "bounce/geometry/intersect.hpp"
#include "bounce/geometry/scene.hpp"

namespace bounce::ref {

template <class T>
struct Vec3 {
    T x{}, y{}, z{};

    template <class U>
    constexpr explicit operator Vec3<U>() const {
        return {static_cast<U>(x), static_cast<U>(y), static_cast<U>(z)};
    }
    friend constexpr bool operator==(const Vec3&, const Vec3&) = default;
};

template <class T>
constexpr Vec3<T> operator+(Vec3<T> a, Vec3<T> b) {
    return {a.x + b.x, a.y + b.y, a.z + b.z};
}
template <class T>
constexpr Vec3<T> operator-(Vec3<T> a, Vec3<T> b) {
    return {a.x - b.x, a.y - b.y, a.z - b.z};
}
template <class T>
constexpr Vec3<T> operator*(T s, Vec3<T> v) {
    return {s * v.x, s * v.y, s * v.z};
}

// D.N: x first, then y and z fused in, as dot_f32 in kernels/common.cl.
template <class T>
T dot(Vec3<T> a, Vec3<T> b) {
    return std::fma(a.z, b.z, std::fma(a.y, b.y, a.x * b.x));
}

template <class T>
Vec3<T> cross(Vec3<T> a, Vec3<T> b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

template <class T>
T length(Vec3<T> v) {
    return std::sqrt(dot(v, v));
}

// R = D - 2(D.N)N. The product 2(D.N)N_i and the subtraction are fused: one rounding per component.
template <class T>
Vec3<T> reflect(Vec3<T> d, Vec3<T> n) {
    const T s = T(2) * dot(d, n);
    return {std::fma(-s, n.x, d.x), std::fma(-s, n.y, d.y), std::fma(-s, n.z, d.z)};
}

// N/|N|, as normalize_f32_v in kernels/reflect.cl: N is first scaled by the power of two 2^k that
// brings its largest component into [1, 2) (k kept within float's normal exponents, [-126, 127]),
// so |N|^2 neither overflows nor underflows; the scaling is exact and leaves the quotient
// unchanged. Zero N gives NaN: there is no mirror without a normal.
template <class T>
Vec3<T> normalize(Vec3<T> n) {
    const T m = std::fmax(std::fmax(std::fabs(n.x), std::fabs(n.y)), std::fabs(n.z));
    int e = 0;
    if (std::isfinite(m)) std::frexp(m, &e);  // m = f 2^e, f in [0.5, 1); e = 0 for m = 0
    if (m < T(std::numeric_limits<float>::min())) e = -126;  // zero or subnormal: the largest step
    const int k = std::clamp(1 - e, -126, 127);
    n = std::ldexp(T(1), k) * n;
    const T inv = T(1) / std::sqrt(dot(n, n));
    return inv * n;
}

// ---------------------------------------------------------------------------------------------------
// Compact storage (docs/ACCURACY.md, "compact variants"). The kernels in kernels/storage.cl perform the
// same integer and float operations, so encodings agree bit for bit.

// IEEE binary16 bits -> float, exactly (every half is a float). Inf and NaN keep their class.
inline float half_to_float(std::uint16_t h) {
    const std::uint32_t sign = std::uint32_t(h & 0x8000u) << 16;
    const std::uint32_t mag = h & 0x7fffu;
    // Normal and subnormal halves alike: the bits shifted into float position, scaled by 2^112.
    const float scaled = std::bit_cast<float>(mag << 13) * 0x1p112f;
    const std::uint32_t bits = mag >= 0x7c00u ? (mag << 13) | 0x7f800000u : std::bit_cast<std::uint32_t>(scaled);
    return std::bit_cast<float>(bits | sign);
}

// float -> IEEE binary16 bits, rounded to nearest even; overflow gives Inf, NaN gives a quiet NaN.
inline std::uint16_t float_to_half(float x) {
    std::uint32_t f = std::bit_cast<std::uint32_t>(x);
    const std::uint32_t sign = (f >> 16) & 0x8000u;
    f &= 0x7fffffffu;
    std::uint32_t h;
    if (f >= 0x47800000u) {  // |x| >= 65536 (rounds to Inf), Inf or NaN
        h = f > 0x7f800000u ? 0x7e00u : 0x7c00u;
    } else if (f < 0x38800000u) {  // below half's normal range: let a float add round at 2^-24
        h = std::bit_cast<std::uint32_t>(std::bit_cast<float>(f) + 0.5f) - std::bit_cast<std::uint32_t>(0.5f);
    } else {  // rebias the exponent, round the 13 dropped bits to nearest even
        const std::uint32_t odd = (f >> 13) & 1u;
        h = (f + (std::uint32_t(15 - 127) << 23) + 0xfffu + odd) >> 13;
    }
    return std::uint16_t(h | sign);
}

// Octahedral unit vectors in 32 bits (Cigolle et al., JCGT 3(2), 2014): the vector projected onto the
// octahedron |x| + |y| + |z| = 1, the lower half folded over, and (u, v) stored as two snorm16, u in the
// low half-word. Directions only: the codec works in units of 1/32767 (the octahedron
// |x| + |y| + |z| = 32767), which saves the scaling multiplies and changes no direction, and decoding
// gives the point on that octahedron, not a unit vector.
inline constexpr float kOctScale = 32767.0f;
inline Vec3<float> oct_decode(std::uint32_t e) {
    // snorm16 in units of 1/32767; -32768 means -1 as well.
    const float u = std::max(float(std::int16_t(e & 0xffffu)), -kOctScale);
    const float v = std::max(float(std::int16_t(e >> 16)), -kOctScale);
    // Integers below 2^17: exact. In the lower half (t > 0) the fold moves each coordinate toward
    // zero by t, keeping its sign (|u| - t = S - |v| >= 0; a zero keeps u's sign).
    const float s = std::fabs(u) + std::fabs(v);
    const float t = std::max(s - kOctScale, 0.0f);
    return {std::copysign(std::fabs(u) - t, u), std::copysign(std::fabs(v) - t, v), kOctScale - s};
}
// The folded octahedral coordinates of r (any nonzero finite vector) in units of 1/32767, before
// quantization.
inline void oct_project(Vec3<float> r, float& u, float& v) {
    const float scale = kOctScale / (std::fabs(r.x) + std::fabs(r.y) + std::fabs(r.z));
    u = r.x * scale;
    v = r.y * scale;
    if (r.z < 0.0f) {
        const float fu = std::copysign(kOctScale - std::fabs(v), u);
        const float fv = std::copysign(kOctScale - std::fabs(u), v);
        u = fu;
        v = fv;
    }
}
inline std::uint32_t oct_pack(int qu, int qv) {
    return (std::uint32_t(qu) & 0xffffu) | (std::uint32_t(qv) << 16);
}
// Round-to-nearest quantization of each coordinate, as the oct32 kernel encodes R: the fold taken
// before the scaling, sign(x) (|x| + max(-z, 0)) S / |r|_1, the same point as oct_project's
// without its cancellation in S - |v|, and the product rounded once, to the integer, by an fma
// into 1.5 2^23 (whose ulp is 1). Same operations as oct_encode_v, so the same bits (the kernel
// adds 2^15 more, an even number and below the ulp's 2^23 range: the same integer, ties to even
// alike, with its words in a form that packs in two operations).
inline std::uint32_t oct_encode(Vec3<float> r) {
    const float ax = std::fabs(r.x), ay = std::fabs(r.y);
    const float scale = kOctScale / (ax + ay + std::fabs(r.z));
    const float zl = r.z < 0.0f ? r.z : 0.0f;
    constexpr float magic = 0x1.8p23f;
    const float qu = std::fma(std::copysign(ax - zl, r.x), scale, magic) - magic;
    const float qv = std::fma(std::copysign(ay - zl, r.y), scale, magic) - magic;
    return oct_pack(int(qu), int(qv));
}
// The host's encoding policy (docs/ACCURACY.md §14, "policy"): a vector with an Inf or NaN
// component, or zero, has no direction; it encodes as the word 0 (+z), and Reflector::reflect gives
// such a ray NaN and counts it as non-finite. Any other vector is first scaled by the power of two
// that brings its largest component into [1, 2) (exact; no change for vectors in float's normal
// range), so that |x| + |y| + |z| neither overflows nor underflows.
inline bool oct_has_direction(Vec3<float> r) {
    return std::isfinite(r.x) && std::isfinite(r.y) && std::isfinite(r.z) &&
           (r.x != 0.0f || r.y != 0.0f || r.z != 0.0f);
}
inline Vec3<float> oct_prescale(Vec3<float> r) {
    const std::uint32_t m = std::max(std::max(std::bit_cast<std::uint32_t>(r.x) & 0x7fffffffu,
                                              std::bit_cast<std::uint32_t>(r.y) & 0x7fffffffu),
                                     std::bit_cast<std::uint32_t>(r.z) & 0x7fffffffu);
    const int e = int(m >> 23);                    // biased exponent; 0 for subnormal
    const int se = std::clamp(254 - e, 1, 254);    // 2^(127 - e), a normal float
    const float k = std::bit_cast<float>(std::uint32_t(se) << 23);
    return {r.x * k, r.y * k, r.z * k};
}
// The "precise" encoder: of the four quantized neighbours of the projection, the one whose decoded
// direction is closest in angle to r (Cigolle et al. sec. 3.1). The host encodes D and N with it,
// after the policy above.
inline std::uint32_t oct_encode_precise(Vec3<float> r) {
    if (!oct_has_direction(r)) return 0;
    // Between 2^-100 and 2^100 the prescaling changes no word (no rounding of the projection
    // under- or overflows either way): it is skipped there.
    const float m = std::max(std::max(std::fabs(r.x), std::fabs(r.y)), std::fabs(r.z));
    if (!(m >= 0x1p-100f && m <= 0x1p100f)) r = oct_prescale(r);
    float u, v;
    oct_project(r, u, v);
    const double len = std::sqrt(double(r.x) * r.x + double(r.y) * r.y + double(r.z) * r.z);
    const int u0 = int(std::floor(u)), v0 = int(std::floor(v));
    std::uint32_t best = oct_pack(u0, v0);
    double best_cos = -2;
    for (int du = 0; du <= 1; ++du)
        for (int dv = 0; dv <= 1; ++dv) {
            const int qu = std::min(u0 + du, 32767), qv = std::min(v0 + dv, 32767);
            const std::uint32_t e = oct_pack(qu, qv);
            const Vec3<float> c = oct_decode(e);
            const double cl = std::sqrt(double(c.x) * c.x + double(c.y) * c.y + double(c.z) * c.z);
            const double cos = (double(c.x) * r.x + double(c.y) * r.y + double(c.z) * r.z) / (cl * len);
            if (cos > best_cos) best_cos = cos, best = e;
        }
    return best;
}
// R's encoder in the oct32-precise kernel (kernels/storage.cl, oct_encode_corner_v): the corner of
// the projection's cell nearest to it on the octahedron (docs/ACCURACY.md §14). A cell is two
// equilateral triangles split by its short diagonal, (1,0)-(0,1) where u and v have the same sign
// and (0,0)-(1,1) where they differ; mirroring u's fraction (a -> 1 - a) turns the second case into
// the first. There, of the cell's corners (1,0) is nearest where 2a + b >= 1 and a >= b, (1,1)
// where a + 2b > 2 as well, and symmetrically in b: the largest barycentric weight of the
// triangle holding (a, b). Same operations as the kernel, so the same bits.
inline std::uint32_t oct_encode_corner(Vec3<float> r) {
    float u, v;
    oct_project(r, u, v);
    const float fu = std::floor(u), fv = std::floor(v);
    const bool mirror = (fu < 0.0f) != (fv < 0.0f);
    const float a0 = u - fu, b = v - fv;
    const float a = mirror ? 1.0f - a0 : a0;
    const float p = std::fma(2.0f, a, b), q = std::fma(2.0f, b, a);
    const bool ge = a >= b;
    const bool du = (ge && p >= 1.0f) || p > 2.0f, dv = (!ge && q >= 1.0f) || q > 2.0f;
    const int qu = std::min(int(fu) + int(du != mirror), 32767);
    const int qv = std::min(int(fv) + int(dv), 32767);
    return oct_pack(qu, qv);
}

// The reflection the oct32 kernel computes. Neither d nor the decoded n is unit length, and only R's
// direction is stored, so it computes (n.n) R = (n.n) D - 2(D.n) n: the mirror about n/|n| scaled by
// n.n > 0, with no square root and no division.
inline Vec3<float> reflect_unnormalized(Vec3<float> d, Vec3<float> n) {
    const float s = 2.0f * dot(d, n), nn = dot(n, n);
    return {std::fma(-s, n.x, nn * d.x), std::fma(-s, n.y, nn * d.y), std::fma(-s, n.z, nn * d.z)};
}

// The magnitude of one unit in the last place of float at |x|: the spacing of floats in x's binade,
// 2^-149 for subnormal x. The accuracy bounds of docs/ACCURACY.md are stated in ulp(|D|).
inline long double ulp_f32(long double x) {
    x = std::fabs(x);
    constexpr long double min_normal = std::numeric_limits<float>::min();
    if (!(x >= min_normal)) return std::ldexp(1.0L, -149);
    int e = 0;
    std::frexp(x, &e);  // x = f 2^e, f in [0.5, 1): the binade starts at 2^(e-1)
    return std::ldexp(1.0L, e - 1 - 23);
}

// Angle between two vectors in degrees, accurate also for tiny angles (atan2 of |a x b| and a.b).
inline long double angle_deg(Vec3<long double> a, Vec3<long double> b) {
    const long double s = length(cross(a, b));
    const long double c = a.x * b.x + a.y * b.y + a.z * b.z;
    return std::atan2(s, c) * (180.0L / 3.14159265358979323846264338327950288L);
}

inline bool finite(Vec3<float> v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

}  // namespace bounce::ref

namespace bounce::ref {

// ---------------------------------------------------------------------------------------------------
// Intersection (docs/ACCURACY.md §15). One template per primitive performs kernels/intersect.cl's
// operations in its order (fma only where written, dot() as dot3): with T = float it is the
// kernel's arithmetic, so a brute-force loop over the scene (closest_hit) equals the kernel's BVH
// traversal bit for bit; with T = long double it is the exact answer for the same float inputs
// (error about 2^-63 relative, inside kIntersectSlack). The *_exact analyses add the error bounds
// of §15 on the kernel's float t and the marginal cases where hit or miss may legitimately differ.

// gamma(n) = n eps / (1 - n eps), eps the unit roundoff of T (pbrt-v4 util/float.h), evaluated in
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

template <class T>
Vec3<T> vabs(Vec3<T> v) {
    return {std::fabs(v.x), std::fabs(v.y), std::fabs(v.z)};
}
template <class T>
T comp(Vec3<T> v, int i) {
    return i == 0 ? v.x : i == 1 ? v.y : v.z;
}
template <class T>
Vec3<T> to_vec(const float (&a)[3]) {
    return {T(a[0]), T(a[1]), T(a[2])};
}
template <class T>
Vec3<T> to_vec(const std::array<float, 3>& a) {
    return {T(a[0]), T(a[1]), T(a[2])};
}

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
    bool real = false;  // delta >= 0: the line meets the sphere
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
        // As the kernel on a device with fp64: c = |o - c|^2 - r^2 cancels for an origin on the
        // sphere (every spawned ray), so it is formed in double, where o - c is exact, and rounded
        // once to float (docs/ACCURACY.md §15.1).
        const double gx = double(o.x) - double(center.x), gy = double(o.y) - double(center.y),
                     gz = double(o.z) - double(center.z);
        k.c = float(std::fma(gz, gz, std::fma(gy, gy, gx * gx)) - double(r) * double(r));
    } else {
        k.c = dot(k.f, k.f) - r * r;
    }
    k.real = !(k.delta < T(0));
    const T root = std::sqrt(k.a) * std::sqrt(k.delta);
    k.q = -(k.bh + std::copysign(root, k.bh));
    k.t0 = k.c / k.q;
    k.t1 = k.q * k.inv_a;
    return k;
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
// --- Infinite plane through q with unit normal n: t = ((q - o).n) / (d.n).
template <class T>
T plane_t_raw(Vec3<T> o, Vec3<T> d, Vec3<T> q, Vec3<T> n) {
    return dot(q - o, n) / dot(d, n);
}
// For T = float, as the kernel: a t within its own rounding bound of tmin is refused, like the
// triangle's deltaT, so that a ray never finds the plane it starts on (a secondary ray from an
// axis-aligned plane through exact points has a zero offset); the bound is
// dt = (gamma(4) sum|w_i n_i| + gamma(3) |t| sum|d_i n_i|) / |d.n| (docs/ACCURACY.md §15.2), which
// also refuses rays so near to parallel that the sign of d.n is uncertain. A hit needs a finite t.
template <class T>
T plane_t(Vec3<T> o, Vec3<T> d, T tmin, T tmax, Vec3<T> q, Vec3<T> n) {
    const T inf = std::numeric_limits<T>::infinity();
    const T t = plane_t_raw(o, d, q, n);
    if (!(std::fabs(t) < inf)) return inf;
    if constexpr (std::is_same_v<T, float>) {
        const Vec3<T> w = q - o;
        const T s_wn = (std::fabs(w.x * n.x) + std::fabs(w.y * n.y)) + std::fabs(w.z * n.z);
        const T s_dn = (std::fabs(d.x * n.x) + std::fabs(d.y * n.y)) + std::fabs(d.z * n.z);
        const T dt = (kernel_gamma<T>(4) * s_wn + kernel_gamma<T>(3) * std::fabs(t) * s_dn) /
                     std::fabs(dot(d, n));
        if (!(t > tmin + dt)) return inf;
    }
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
    // pbrt-v4's bound on the error of t (Triangle::Intersect, "deltaT"): the kernel refuses a hit
    // unless t > tmin + delta_t, so that a ray never finds the triangle it starts on.
    T delta_t = 0;
};
template <class T>
T max_kernel(T a, T b) {  // max_vf in kernels/intersect.cl: a < b ? b : a
    return a < b ? b : a;
}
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
        // deltaT, in the kernel's order (products left to right).
        const T max_zt = max_kernel(max_kernel(std::fabs(k.Az), std::fabs(k.Bz)), std::fabs(k.Cz));
        const T max_xt = max_kernel(max_kernel(std::fabs(k.Ax), std::fabs(k.Bx)), std::fabs(k.Cx));
        const T max_yt = max_kernel(max_kernel(std::fabs(k.Ay), std::fabs(k.By)), std::fabs(k.Cy));
        const T g2 = kernel_gamma<T>(2), g3 = kernel_gamma<T>(3), g5 = kernel_gamma<T>(5);
        const T delta_z = g3 * max_zt;
        const T delta_x = g5 * (max_xt + max_zt);
        const T delta_y = g5 * (max_yt + max_zt);
        const T delta_e = T(2) * ((g2 * max_xt * max_yt + delta_y * max_xt) + delta_x * max_yt);
        const T max_e = max_kernel(max_kernel(std::fabs(k.U), std::fabs(k.V)), std::fabs(k.W));
        k.delta_t = T(3) * ((g3 * max_e * max_zt + delta_e * max_zt) + delta_z * max_e) *
                    std::fabs(inv_det);
    }
    return k;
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
        const float t =
            plane_t(o, d, ray.tmin, ray.tmax, to_vec<float>(p.point), to_vec<float>(p.normal));
        if (t != std::numeric_limits<float>::infinity() && !visit(p.prim, t, 0.0f, 0.0f)) return;
    }
    for (const TriangleMesh& m : scene.meshes)
        for (std::size_t i = 0; i < m.triangle_count(); ++i) {
            Vec3<float> p0, p1, p2;
            triangle_vertices(m, i, p0, p1, p2);
            const TriangleTerms<float> k = triangle_terms(o, d, p0, p1, p2);
            if (k.hit && k.t > ray.tmin + k.delta_t && in_range(k.t, ray.tmin, ray.tmax) &&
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

// --- Surface point, normal and error bound of a hit, as the surface kernel computes them in float
// (pError: pbrt-v4 shapes.h/cpp, gamma(7) sum|b_i p_i| for triangles, gamma(5)|p| after
// re-projection for spheres; §15 derives the plane's). The normal faces against the ray (dot(n, d)
// <= 0).
inline Vec3<float> face_against(Vec3<float> n, Vec3<float> d) {
    return dot(n, d) > 0.0f ? Vec3<float>{-n.x, -n.y, -n.z} : n;
}
inline SurfacePoint surface_triangle(const Ray& ray, const Hit& hit, Vec3<float> p0, Vec3<float> p1,
                                     Vec3<float> p2) {
    const float b1 = hit.u, b2 = hit.v, b0 = (1.0f - b1) - b2, g7 = gamma<float>(7);
    SurfacePoint sp{};
    for (int i = 0; i < 3; ++i) {
        const float a = comp(p0, i), b = comp(p1, i), c = comp(p2, i);
        sp.p[i] = (b0 * a + b1 * b) + b2 * c;
        sp.err[i] = g7 * ((std::fabs(b0 * a) + std::fabs(b1 * b)) + std::fabs(b2 * c));
    }
    const Vec3<float> ng = cross(p1 - p0, p2 - p0);
    const Vec3<float> n =
        face_against((1.0f / std::sqrt(dot(ng, ng))) * ng, to_vec<float>(ray.dir));
    sp.n[0] = n.x, sp.n[1] = n.y, sp.n[2] = n.z;
    sp.u = hit.u, sp.v = hit.v, sp.prim = hit.prim;
    return sp;
}
inline SurfacePoint surface_sphere(const Ray& ray, const Hit& hit, const Sphere& s) {
    const Vec3<float> o = to_vec<float>(ray.org), d = to_vec<float>(ray.dir),
                      c = to_vec<float>(s.center);
    const Vec3<float> p0{o.x + hit.t * d.x, o.y + hit.t * d.y, o.z + hit.t * d.z};
    Vec3<float> w = p0 - c;
    w = (s.radius / std::sqrt(dot(w, w))) * w;  // re-projected onto the sphere
    const Vec3<float> p = c + w;
    // Facing: outward when the ray's origin is outside the sphere (|o - c|^2 >= r^2 in double,
    // where o - c is exact) and the hit is the near root (a ray whose tmin skips the near root
    // meets the far one from inside); not by the sign of n.d, which rounding decides for a grazing
    // hit (at the chord's midpoint n.d ~ 0), so that a spawned ray is offset to the side the ray
    // came from. The roots are those of the intersection, so t equals one of them bit for bit.
    const double gx = double(o.x) - double(c.x), gy = double(o.y) - double(c.y),
                 gz = double(o.z) - double(c.z);
    const bool outside =
        std::fma(gz, gz, std::fma(gy, gy, gx * gx)) - double(s.radius) * double(s.radius) >= 0.0;
    const bool near_root = hit.t == sphere_terms(o, d, c, s.radius).near();
    const Vec3<float> nw = (1.0f / s.radius) * w;
    const Vec3<float> n = outside && near_root ? nw : Vec3<float>{-nw.x, -nw.y, -nw.z};
    SurfacePoint sp{};
    const float g5 = gamma<float>(5), g1 = gamma<float>(1);
    for (int i = 0; i < 3; ++i) {
        sp.p[i] = comp(p, i);
        sp.n[i] = comp(n, i);
        sp.err[i] = g5 * std::fabs(comp(w, i)) + g1 * std::fabs(comp(p, i));
    }
    sp.u = hit.u, sp.v = hit.v, sp.prim = hit.prim;
    return sp;
}
inline SurfacePoint surface_plane(const Ray& ray, const Hit& hit, const Plane& pl) {
    const Vec3<float> o = to_vec<float>(ray.org), d = to_vec<float>(ray.dir),
                      q = to_vec<float>(pl.point), n = to_vec<float>(pl.normal);
    const Vec3<float> p0{o.x + hit.t * d.x, o.y + hit.t * d.y, o.z + hit.t * d.z};
    const Vec3<float> w = p0 - q;
    const float delta = dot(w, n);
    const Vec3<float> p{p0.x - delta * n.x, p0.y - delta * n.y, p0.z - delta * n.z};
    const float along = (std::fabs(w.x * n.x) + std::fabs(w.y * n.y)) + std::fabs(w.z * n.z);
    const Vec3<float> nf = face_against(n, d);
    SurfacePoint sp{};
    const float g5 = gamma<float>(5), g2 = gamma<float>(2);
    for (int i = 0; i < 3; ++i) {
        sp.p[i] = comp(p, i);
        sp.n[i] = comp(nf, i);
        sp.err[i] = g5 * along + g2 * std::fabs(comp(p, i));
    }
    sp.u = hit.u, sp.v = hit.v, sp.prim = hit.prim;
    return sp;
}
// The surface point of `hit` on whichever primitive it names; prim = -1 for a miss.
inline SurfacePoint surface(const Scene& scene, const Ray& ray, const Hit& hit) {
    SurfacePoint sp{};
    sp.prim = -1;
    if (hit.prim < 0) return sp;
    const ShapeInfo& shape = scene.shape_of(hit.prim);
    switch (shape.type) {
        case ShapeType::sphere:
            return surface_sphere(ray, hit, scene.spheres[shape.index]);
        case ShapeType::plane:
            return surface_plane(ray, hit, scene.planes[shape.index]);
        case ShapeType::mesh: {
            Vec3<float> p0, p1, p2;
            triangle_vertices(scene.meshes[shape.index], std::size_t(hit.prim - shape.first_prim),
                              p0, p1, p2);
            return surface_triangle(ray, hit, p0, p1, p2);
        }
    }
    return sp;
}

// pbrt-v4 OffsetRayOrigin (ray.h): offset p along n by d = dot(|n|, pError), to the side of w, and
// round each component away from p, so that the origin lies outside the box p +- pError that holds
// the exact surface point.
// `mirror_side`: the ray leaves on the side n faces (a reflection about a normal that faces the
// incoming ray), so w's side is not tested: for a grazing R the sign of w.n is rounding.
inline Vec3<float> offset_ray_origin(Vec3<float> p, Vec3<float> err, Vec3<float> n, Vec3<float> w,
                                     bool mirror_side = false) {
    const float dd = dot(vabs(n), err);
    Vec3<float> off = dd * n;
    if (dot(w, n) < 0.0f && !mirror_side) off = {-off.x, -off.y, -off.z};
    Vec3<float> po = p + off;
    auto away = [](float x, float o) {
        return o > 0.0f   ? std::nextafter(x, std::numeric_limits<float>::infinity())
               : o < 0.0f ? std::nextafter(x, -std::numeric_limits<float>::infinity())
                          : x;
    };
    return {away(po.x, off.x), away(po.y, off.y), away(po.z, off.z)};
}
// The mirror-reflected ray leaving a surface point: R = D - 2(D.N)N (reflect<float>), from the
// origin offset to the side N faces (kernels/intersect.cl BOUNCE_MIRROR_SIDE), tmin = 0, tmax =
// +inf. A miss gives the empty ray (0, 0, 0, 0, 0, -1).
inline Ray spawn_reflected(const Ray& in, const SurfacePoint& sp) {
    if (sp.prim < 0) return Ray{{0, 0, 0}, 0, {0, 0, 0}, -1};
    const Vec3<float> n = to_vec<float>(sp.n);
    const Vec3<float> r = reflect(to_vec<float>(in.dir), n);
    const Vec3<float> po =
        offset_ray_origin(to_vec<float>(sp.p), to_vec<float>(sp.err), n, r, true);
    return Ray{{po.x, po.y, po.z}, 0, {r.x, r.y, r.z}, std::numeric_limits<float>::infinity()};
}

// --- The exact answer of one primitive for one ray, with the §15 bounds on the kernel's t. A
// primitive is judged by: its exact roots t[i] (a sphere has two; a plane and a triangle one: the t
// of its plane), the bound dt[i] on the kernel's float t against each (+inf: ill-conditioned, not
// compared), and whether the ray is inside it exactly (the line meets the sphere, passes inside the
// triangle's edges, is not parallel to the plane) or so close to its boundary that rounding may
// decide either way (marginal: a grazing sphere, an edge or vertex, a near-parallel plane).
struct ExactCandidate {
    int roots = 0;
    long double t[2]{};
    long double dt[2]{};
    bool inside = false;
    bool marginal = false;
    // Above tmin, a band within which the kernel may refuse a hit on purpose (a triangle's deltaT):
    // a root is a definite hit only beyond tmin + dt + reject.
    long double reject = 0;
};
using LVec = Vec3<long double>;

inline ExactCandidate sphere_exact(LVec o, LVec d, LVec center, long double r) {
    const SphereTerms<long double> k = sphere_terms(o, d, center, r);
    const long double g = kIntersectSlack, inf = std::numeric_limits<long double>::infinity();
    const LVec f = k.f, v = k.v;
    const long double F2 = dot(f, f), L = std::sqrt(k.a);
    const long double Sfd = dot(vabs(f), vabs(d));
    const long double h2 = k.delta;
    const long double Eh2 = g * (gamma32(2) * (r * r + std::fabs(h2)) + gamma32(6) * dot(v, v) +
                                 2 * gamma32(1) * dot(vabs(v), vabs(f)) +
                                 2 * gamma32(10) * (Sfd / k.a) * dot(vabs(v), vabs(d)));
    ExactCandidate e;
    e.marginal = std::fabs(h2) <= Eh2;
    e.inside = h2 > Eh2;
    if (!(h2 > -Eh2)) return e;  // no real root even after rounding: a definite miss
    const long double h = h2 > 0 ? std::sqrt(h2) : 0;
    const long double dh = std::min(h > 0 ? Eh2 / h : inf, std::sqrt(Eh2));
    const long double bh = std::fabs(k.bh), qs = bh + L * h;  // |q*|
    const long double dq = gamma32(4) * Sfd + L * dh + gamma32(6) * (bh + L * (h + dh));
    const long double tq = (h2 > 0 ? k.q : -(k.bh + std::copysign(0.0L, k.bh))) / k.a;
    const long double tc = h2 > 0 ? k.c / k.q : tq;
    const long double Ec = gamma32(5) * F2 + gamma32(1) * r * r + gamma32(1) * std::fabs(k.c);
    const long double dtq = g * (dq / k.a + gamma32(5) * qs / k.a);
    const long double dtc =
        dq >= qs ? inf : g * ((Ec + std::fabs(tc) * dq) / (qs - dq) + gamma32(1) * std::fabs(tc));
    const long double dt = std::max(dtq, dtc);
    // Both roots carry the larger bound: which formula gives the near root depends on sign(bh).
    e.roots = 2;
    e.t[0] = std::min(tq, tc), e.t[1] = std::max(tq, tc);
    e.dt[0] = e.dt[1] = dt;
    return e;
}

inline ExactCandidate plane_exact(LVec o, LVec d, LVec q, LVec n) {
    const long double g = kIntersectSlack, inf = std::numeric_limits<long double>::infinity();
    const LVec w = q - o;
    const long double num = dot(w, n), den = dot(d, n);
    const long double Swn = dot(vabs(w), vabs(n)), Sdn = dot(vabs(d), vabs(n));
    ExactCandidate e;
    e.marginal = std::fabs(den) <= g * gamma32(3) * Sdn;
    e.inside = !e.marginal;
    e.roots = 1;
    if (e.marginal) {  // near-parallel: the kernel's t is unbounded (or the line lies in the plane)
        e.t[0] = den != 0 ? num / den : (num == 0 ? 0 : inf);
        e.dt[0] = inf;
        return e;
    }
    const long double t = num / den;
    e.t[0] = t;
    e.dt[0] = g * ((gamma32(4) * Swn + std::fabs(t) * gamma32(3) * Sdn) /
                       (std::fabs(den) - gamma32(3) * Sdn) * (1 + gamma32(1)) +
                   gamma32(1) * std::fabs(t));
    return e;
}

inline ExactCandidate triangle_exact(LVec o, LVec d, LVec p0, LVec p1, LVec p2) {
    const long double g = kIntersectSlack, inf = std::numeric_limits<long double>::infinity();
    const TriangleTerms<long double> k = triangle_terms(o, d, p0, p1, p2);
    const long double sx = std::fabs(k.Sx), sy = std::fabs(k.Sy);
    // Errors of the sheared coordinates of one vertex (relative vertex a).
    auto dX = [&](LVec a, long double x) {
        return gamma32(1) * std::fabs(x) + gamma32(2) * std::fabs(comp(a, k.kx)) +
               gamma32(4) * sx * std::fabs(comp(a, k.kz));
    };
    auto dY = [&](LVec a, long double y) {
        return gamma32(1) * std::fabs(y) + gamma32(2) * std::fabs(comp(a, k.ky)) +
               gamma32(4) * sy * std::fabs(comp(a, k.kz));
    };
    const long double dAx = dX(k.A, k.Ax), dAy = dY(k.A, k.Ay), dBx = dX(k.B, k.Bx),
                      dBy = dY(k.B, k.By), dCx = dX(k.C, k.Cx), dCy = dY(k.C, k.Cy);
    auto dE = [](long double ax, long double by, long double ay, long double bx, long double dax,
                 long double dby, long double day, long double dbx) {
        return gamma32(2) * (std::fabs(ax * by) + std::fabs(ay * bx)) +
               (1 + gamma32(2)) * (std::fabs(by) * dax + std::fabs(ax) * dby + std::fabs(bx) * day +
                                   std::fabs(ay) * dbx);
    };
    const long double dU = g * dE(k.Cx, k.By, k.Cy, k.Bx, dCx, dBy, dCy, dBx);
    const long double dV = g * dE(k.Ax, k.Cy, k.Ay, k.Cx, dAx, dCy, dAy, dCx);
    const long double dW = g * dE(k.Bx, k.Ay, k.By, k.Ax, dBx, dAy, dBy, dAx);
    const long double U = k.U, V = k.V, W = k.W;
    // Definitely of one sign: beyond its error. Inside: all three definitely on one side.
    const bool pu = U > dU, pv = V > dV, pw = W > dW, nu = U < -dU, nv = V < -dV, nw = W < -dW;
    const bool out_def = (pu || pv || pw) && (nu || nv || nw);
    ExactCandidate e;
    e.inside = (pu && pv && pw) || (nu && nv && nw);
    e.marginal = !e.inside && !out_def;
    if (out_def) return e;
    const long double ddet =
        dU + dV + dW + gamma32(2) * (std::fabs(U) + std::fabs(V) + std::fabs(W));
    const long double Zs[3] = {k.Az, k.Bz, k.Cz}, Es[3] = {U, V, W}, dEs[3] = {dU, dV, dW};
    long double dT = 0, sumEZ = 0;
    for (int j = 0; j < 3; ++j) {
        sumEZ += std::fabs(Es[j] * Zs[j]);
        dT += dEs[j] * std::fabs(Zs[j]) + std::fabs(Es[j]) * gamma32(3) * std::fabs(Zs[j]);
    }
    dT = gamma32(3) * sumEZ + (1 + gamma32(3)) * dT;
    e.roots = 1;
    if (!(ddet < std::fabs(k.det))) {  // degenerate (zero area seen from the ray): t unbounded
        e.t[0] = k.det != 0 ? k.Tn / k.det : 0;
        e.dt[0] = inf;
        e.inside = false;
        e.marginal = true;
        return e;
    }
    const long double t = k.Tn / k.det;
    e.t[0] = t;
    e.reject = g * k.delta_t;
    e.dt[0] = g * ((dT + std::fabs(t) * ddet) / (std::fabs(k.det) - ddet) * (1 + gamma32(2)) +
                   gamma32(2) * std::fabs(t));
    return e;
}

// The exact candidate of primitive `prim` of `scene` for `ray`.
inline ExactCandidate exact_candidate(const Scene& scene, const Ray& ray, std::int32_t prim) {
    const LVec o = to_vec<long double>(ray.org), d = to_vec<long double>(ray.dir);
    const ShapeInfo& shape = scene.shape_of(prim);
    switch (shape.type) {
        case ShapeType::sphere: {
            const Sphere& s = scene.spheres[shape.index];
            return sphere_exact(o, d, to_vec<long double>(s.center), s.radius);
        }
        case ShapeType::plane: {
            const Plane& p = scene.planes[shape.index];
            return plane_exact(o, d, to_vec<long double>(p.point), to_vec<long double>(p.normal));
        }
        case ShapeType::mesh: {
            LVec p0, p1, p2;
            triangle_vertices(scene.meshes[shape.index], std::size_t(prim - shape.first_prim), p0,
                              p1, p2);
            return triangle_exact(o, d, p0, p1, p2);
        }
    }
    return {};
}

}  // namespace bounce::ref
