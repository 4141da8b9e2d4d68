// The scalar formulas, shared by the tests and by `bounce bench`: the seed's formula written letter
// for letter and templated on the float type (float, double, long double). The kernels in
// kernels/*.cl perform the same roundings in the same order, so at equal precision the two agree
// bit for bit (docs/ACCURACY.md says where and why they may not).
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>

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

// N/|N|, as normalize_f32 in kernels/reflect.cl: N is first scaled by the power of two 2^k that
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
    float u = std::max(float(std::int16_t(e & 0xffffu)), -kOctScale);
    float v = std::max(float(std::int16_t(e >> 16)), -kOctScale);
    const float z = kOctScale - std::fabs(u) - std::fabs(v);
    const float t = std::max(-z, 0.0f);
    u += u >= 0.0f ? -t : t;
    v += v >= 0.0f ? -t : t;
    return {u, v, z};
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
// Round-to-nearest quantization of each coordinate, as the kernels encode R.
inline std::uint32_t oct_encode(Vec3<float> r) {
    float u, v;
    oct_project(r, u, v);
    return oct_pack(int(std::nearbyint(u)), int(std::nearbyint(v)));
}
// The "precise" encoder: of the four quantized neighbours of the projection, the one whose decoded
// direction is closest in angle to r (Cigolle et al. sec. 3.1). The host encodes D and N with it.
inline std::uint32_t oct_encode_precise(Vec3<float> r) {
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
