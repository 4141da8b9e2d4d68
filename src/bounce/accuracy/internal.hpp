// Long double helpers shared by the accuracy model's sources (models.cpp, bounds.cpp, report.cpp,
// rays.cpp); not part of the accuracy API.
#pragma once

#include <cmath>
#include <limits>

#include "bounce/accuracy/accuracy.hpp"

namespace bounce::accuracy::internal {

using L = long double;
inline constexpr L kUL = 0x1p-24L;
inline constexpr L kUdL = 0x1p-53L;
// Magnitudes evaluated in long double carry a rounding of 2^-64 per operation; raising them by
// 2^-50 before taking their ulp keeps ulp(M) an upper bound at a binade edge (docs/ACCURACY.md §1).
inline constexpr L kPad = 1 + 0x1p-50L;
inline constexpr L kInf = std::numeric_limits<L>::infinity();
inline constexpr L kPi = 3.14159265358979323846264338327950288L;
// |x| >= kOverflow rounds to Inf in float: FLT_MAX plus half its ulp.
inline constexpr L kOverflow = 0x1p128L - 0x1p103L;
inline constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

inline V3l wide(V3f v) { return static_cast<V3l>(v); }
inline L dotl(V3l a, V3l b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline L norml(V3l v) { return std::sqrt(dotl(v, v)); }
inline V3l absl(V3l v) { return {std::fabs(v.x), std::fabs(v.y), std::fabs(v.z)}; }
inline L get(V3l v, int i) { return i == 0 ? v.x : i == 1 ? v.y : v.z; }
inline float& at(V3f& v, int i) { return i == 0 ? v.x : i == 1 ? v.y : v.z; }
inline float get(V3f v, int i) { return i == 0 ? v.x : i == 1 ? v.y : v.z; }
inline bool is_zero(V3f v) { return v.x == 0 && v.y == 0 && v.z == 0; }
inline float max_abs(V3f v) {
    return std::fmax(std::fmax(std::fabs(v.x), std::fabs(v.y)), std::fabs(v.z));
}

// |v| in long double. For float components the squares are exact and the sum and root round three
// times by 2^-64: as accurate as ref::length (whose fmal is slow on x87) for every use here.
inline L length_of(V3f v) { return norml(wide(v)); }

// ref::angle_deg's formula, atan2(|a x b|, a.b), in plain long double: its error, about 2^-62
// rad, is far below every angle bound.
inline L angle_of(V3l a, V3l b) {
    const V3l c = {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
    return std::atan2(norml(c), dotl(a, b)) * (180 / kPi);
}

}  // namespace bounce::accuracy::internal
