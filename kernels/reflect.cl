// Batch mirror reflection, R = D - 2(D.N)N, one work-item per ray. Host wrapper: src/bounce/reflect.cpp.
// Derivations of every bound: docs/ACCURACY.md.
//
// Variants (the table in src/bounce/reflect.cpp names them):
//   f32            float32, the formula with fixed fma order and a range guard for huge D
//   f32-normalize  as f32, after normalizing N (for normals that are not unit length)
//   f64            double arithmetic on float storage: the on-device reference
// Layouts: *_aos takes packed float3 (12 bytes a vector, vload3); *_soa takes three float planes.
// Non-finite policy: a ray with any Inf or NaN among its six inputs returns NaN in all three components.
#include "common.cl"

// Above this magnitude of the largest component of D, 2(D.N) can overflow float even for unit N
// (|2 D.N| <= 2 sqrt(3) max|D_i| < 2^128 needs max|D_i| < 2^126.2). Scaling D by 1/4 there is exact for
// every component that stays normal, and the result is scaled back by 4.
#define BOUNCE_REFLECT_GUARD 0x1p125f

inline float3 reflect_f32(float3 d, float3 n) {
    float m = fmax(fmax(fabs(d.x), fabs(d.y)), fabs(d.z));
    float down = m >= BOUNCE_REFLECT_GUARD ? 0x1p-2f : 1.0f;
    float up = m >= BOUNCE_REFLECT_GUARD ? 0x1p2f : 1.0f;
    d *= down;
    float s = 2.0f * dot_f32(d, n);
    float3 r = (float3)(fma(-s, n.x, d.x), fma(-s, n.y, d.y), fma(-s, n.z, d.z));
    return r * up;
}

// N/|N| without overflow or underflow of |N|^2: N is first scaled by a power of two that brings its
// largest component into [1, 4), which is exact and changes neither the rounding of sqrt nor the
// quotient. A zero N gives 0 * Inf = NaN: there is no mirror without a normal.
inline float3 normalize_f32(float3 n) {
    float m = fmax(fmax(fabs(n.x), fabs(n.y)), fabs(n.z));
    int e = (int)(as_uint(m) >> 23);  // biased exponent; 0 for zero and subnormal m
    int se = clamp(254 - e, 1, 254);  // 2^(127-e), kept a normal float
    n *= as_float(se << 23);
    float len2 = dot_f32(n, n);
    float inv = 1.0f / sqrt(len2);
    return n * inv;
}

#define BOUNCE_NAN3 ((float3)(NAN, NAN, NAN))

inline float3 reflect_f32_normalize(float3 d, float3 n) { return reflect_f32(d, normalize_f32(n)); }

#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
inline float3 reflect_f64(float3 df, float3 nf) {
    double3 d = convert_double3(df);
    double3 n = convert_double3(nf);
    double s = 2.0 * fma(d.z, n.z, fma(d.y, n.y, d.x * n.x));
    double3 r = (double3)(fma(-s, n.x, d.x), fma(-s, n.y, d.y), fma(-s, n.z, d.z));
    return convert_float3(r);
}
#endif

// One AoS and one SoA entry point per variant, all of the same shape.
#define BOUNCE_REFLECT_KERNELS(NAME, FN)                                                           \
    __kernel void NAME##_aos(__global const float* restrict d, __global const float* restrict n,   \
                             __global float* restrict r) {                                         \
        size_t i = get_global_id(0);                                                               \
        float3 dv = vload3(i, d);                                                                  \
        float3 nv = vload3(i, n);                                                                  \
        float3 rv = FN(dv, nv);                                                                    \
        vstore3(all_finite6(dv, nv) ? rv : BOUNCE_NAN3, i, r);                                     \
    }                                                                                              \
    __kernel void NAME##_soa(__global const float* restrict dx, __global const float* restrict dy, \
                             __global const float* restrict dz, __global const float* restrict nx, \
                             __global const float* restrict ny, __global const float* restrict nz, \
                             __global float* restrict rx, __global float* restrict ry,             \
                             __global float* restrict rz) {                                        \
        size_t i = get_global_id(0);                                                               \
        float3 dv = (float3)(dx[i], dy[i], dz[i]);                                                 \
        float3 nv = (float3)(nx[i], ny[i], nz[i]);                                                 \
        float3 rv = FN(dv, nv);                                                                    \
        rv = all_finite6(dv, nv) ? rv : BOUNCE_NAN3;                                               \
        rx[i] = rv.x;                                                                              \
        ry[i] = rv.y;                                                                              \
        rz[i] = rv.z;                                                                              \
    }

BOUNCE_REFLECT_KERNELS(reflect_f32, reflect_f32)
BOUNCE_REFLECT_KERNELS(reflect_f32_normalize, reflect_f32_normalize)
#ifdef cl_khr_fp64
BOUNCE_REFLECT_KERNELS(reflect_f64, reflect_f64)
#endif
