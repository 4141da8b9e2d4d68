// The vector type of the scalar reference (reference.hpp), templated on the float type (float,
// double, long double), with the products and norms written in the kernels' order, and the units
// its errors are measured in.
#pragma once

#include <array>
#include <cmath>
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

// D.N: x first, then y and z fused in, as dot3 in kernels/common.cl.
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
