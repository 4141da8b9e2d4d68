// Compact storage (docs/ACCURACY.md, "compact variants"). The kernels in kernels/storage.cl perform the
// same integer and float operations, so encodings agree bit for bit.
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>

#include "bounce/reference/vec.hpp"

namespace bounce::ref {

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

}  // namespace bounce::ref
