// The reflection formulas of the scalar reference, letter for letter as the kernels in
// kernels/reflect.cl and kernels/storage.cl compute them.
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>

#include "bounce/reference/vec.hpp"

namespace bounce::ref {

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

// The reflection the oct32 kernel computes. Neither d nor the decoded n is unit length, and only R's
// direction is stored, so it computes (n.n) R = (n.n) D - 2(D.n) n: the mirror about n/|n| scaled by
// n.n > 0, with no square root and no division.
inline Vec3<float> reflect_unnormalized(Vec3<float> d, Vec3<float> n) {
    const float s = 2.0f * dot(d, n), nn = dot(n, n);
    return {std::fma(-s, n.x, nn * d.x), std::fma(-s, n.y, nn * d.y), std::fma(-s, n.z, nn * d.z)};
}

}  // namespace bounce::ref
