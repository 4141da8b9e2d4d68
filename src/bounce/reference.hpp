// The scalar formulas, shared by the tests and by `bounce bench`: the seed's formula written letter
// for letter and templated on the float type (float, double, long double). The kernels in
// kernels/*.cl perform the same roundings in the same order, so at equal precision the two agree
// bit for bit (docs/ACCURACY.md says where and why they may not).
#pragma once

#include <algorithm>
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
