// Batch mirror reflection, R = D - 2(D.N)N, one work-item per ray. Host wrapper: src/bounce/reflect.cpp.
// Derivations of every bound: docs/ACCURACY.md.
//
// Variants (the table in src/bounce/reflect.cpp names them):
//   f32            float32, the formula with fixed fma order and a range guard for huge D
//   f32-normalize  as f32, after normalizing N (for normals that are not unit length)
//   f64            double arithmetic on float storage: the on-device reference
// Layouts: *_aos takes packed float3 (12 bytes a vector); *_soa takes three float planes.
// Non-finite policy: a ray with any Inf or NaN among its six inputs returns NaN in all three components.
#include "common.cl"

// Above this magnitude of the largest component of D, 2(D.N) can overflow float even for unit N
// (|2 D.N| <= 2 sqrt(3) max|D_i| < 2^128 needs max|D_i| < 2^126.2). Scaling D by 1/4 there is exact for
// every component that stays normal, and the result is scaled back by 4.
#define BOUNCE_REFLECT_GUARD 0x1p125f

inline vec3f reflect_f32(vec3f d, vec3f n) {
    const int big = max_abs_bits3(d) >= as_uint(BOUNCE_REFLECT_GUARD);
    d = scale3(big ? 0x1p-2f : 1.0f, d);
    const float s = 2.0f * dot3(d, n);
    vec3f r = make_vec3f(fma(-s, n.x, d.x), fma(-s, n.y, d.y), fma(-s, n.z, d.z));
    return scale3(big ? 0x1p2f : 1.0f, r);
}

// N/|N| without overflow or underflow of |N|^2: N is first scaled by a power of two that brings its
// largest component into [1, 2) (into [2, 4) at the very top of the range, and as far up as a normal
// float factor reaches for subnormal N), which is exact and changes neither the rounding of sqrt nor
// the quotient. A zero N gives 0 * Inf = NaN: there is no mirror without a normal.
inline vec3f normalize_f32(vec3f n) {
    const int e = (int)(max_abs_bits3(n) >> 23);  // biased exponent; 0 for zero and subnormal
    const int se = min(max(254 - e, 1), 254);     // 2^(127-e), kept a normal float
    n = scale3(as_float(se << 23), n);
    const float inv = 1.0f / sqrt(dot3(n, n));
    return scale3(inv, n);
}

inline vec3f reflect_f32_normalize(vec3f d, vec3f n) { return reflect_f32(d, normalize_f32(n)); }

#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
inline vec3f reflect_f64(vec3f d, vec3f n) {
    const double dx = d.x, dy = d.y, dz = d.z, nx = n.x, ny = n.y, nz = n.z;
    const double s = 2.0 * fma(dz, nz, fma(dy, ny, dx * nx));
    return make_vec3f((float)fma(-s, nx, dx), (float)fma(-s, ny, dy), (float)fma(-s, nz, dz));
}
#endif

inline vec3f nan_unless_finite(vec3f d, vec3f n, vec3f r) {
    const int ok = all_finite6(d, n);
    return make_vec3f(ok ? r.x : NAN, ok ? r.y : NAN, ok ? r.z : NAN);
}

// One AoS and one SoA entry point per variant, all of the same shape.
#define BOUNCE_REFLECT_KERNELS(NAME, FN)                                                           \
    __kernel void NAME##_aos(__global const float* restrict d, __global const float* restrict n,   \
                             __global float* restrict r) {                                         \
        const size_t i = get_global_id(0);                                                         \
        const vec3f dv = load_aos(d, i), nv = load_aos(n, i);                                      \
        store_aos(r, i, nan_unless_finite(dv, nv, FN(dv, nv)));                                    \
    }                                                                                              \
    __kernel void NAME##_soa(__global const float* restrict dx, __global const float* restrict dy, \
                             __global const float* restrict dz, __global const float* restrict nx, \
                             __global const float* restrict ny, __global const float* restrict nz, \
                             __global float* restrict rx, __global float* restrict ry,             \
                             __global float* restrict rz) {                                        \
        const size_t i = get_global_id(0);                                                         \
        const vec3f dv = make_vec3f(dx[i], dy[i], dz[i]), nv = make_vec3f(nx[i], ny[i], nz[i]);    \
        const vec3f rv = nan_unless_finite(dv, nv, FN(dv, nv));                                    \
        rx[i] = rv.x;                                                                              \
        ry[i] = rv.y;                                                                              \
        rz[i] = rv.z;                                                                              \
    }

BOUNCE_REFLECT_KERNELS(reflect_f32, reflect_f32)
BOUNCE_REFLECT_KERNELS(reflect_f32_normalize, reflect_f32_normalize)
#ifdef cl_khr_fp64
BOUNCE_REFLECT_KERNELS(reflect_f64, reflect_f64)
#endif
