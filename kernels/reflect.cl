// Batch mirror reflection, R = D - 2(D.N)N, one work-item per ray. Host wrapper:
// src/bounce/reflect.cpp. Derivations of every bound: docs/ACCURACY.md.
//
// Variants (the table in src/bounce/reflect.cpp names them):
//   f32            float32, the formula with fixed fma order and a range guard for huge D
//   f32-normalize  as f32, after normalizing N (for normals that are not unit length)
//   f64            double arithmetic on float storage: the on-device reference
// Layouts: *_aos takes packed float3 (12 bytes a vector); *_soa takes three float planes.
// Non-finite policy: a ray with any Inf or NaN among its six inputs returns NaN in all three
// components.
#include "common.cl"

// reflect_f32, the f32 formula, lives in common.cl: kernels/intersect.cl reflects with it too.

// N/|N| without overflow or underflow of |N|^2: N is first scaled by a power of two that brings its
// largest component into [1, 2) (into [2, 4) at the very top of the range, and as far up as a
// normal float factor reaches for subnormal N), which is exact and changes neither the rounding of
// sqrt nor the quotient. A zero N gives 0 * Inf = NaN: there is no mirror without a normal.
BOUNCE_INLINE vec3f normalize_f32(vec3f n) {
    const int e = (int)(max_abs_bits3(n) >> 23);  // biased exponent; 0 for zero and subnormal
    const int se = min(max(254 - e, 1), 254);     // 2^(127-e), kept a normal float
    n = scale3(as_float(se << 23), n);
    const float inv = 1.0f / sqrt(dot3(n, n));
    return scale3(inv, n);
}

BOUNCE_INLINE vec3f reflect_f32_normalize(vec3f d, vec3f n) {
    return reflect_f32(d, normalize_f32(n));
}

#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
BOUNCE_INLINE vec3f reflect_f64(vec3f d, vec3f n) {
    const double dx = d.x, dy = d.y, dz = d.z, nx = n.x, ny = n.y, nz = n.z;
    const double s = 2.0 * fma(dz, nz, fma(dy, ny, dx * nx));
    return make_vec3f((float)fma(-s, nx, dx), (float)fma(-s, ny, dy), (float)fma(-s, nz, dz));
}
#endif

BOUNCE_INLINE vec3f nan_unless_finite(vec3f d, vec3f n, vec3f r) {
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

// ---- compact storage: 16 rays a work-item (kernels/storage.cl says why)
// ------------------------------
#include "storage.cl"

// f16: half storage in and out, float arithmetic. Halves are floats exactly, and |D.N| stays far
// below float's range, so this is reflect_f32 without the guard, rounded to half at the end; a ray
// with a non-finite input gives NaN (which encodes as the quiet half NaN).
BOUNCE_INLINE iv not_finite_v(fv x) { return (as_uint16(x) & 0x7f800000u) == 0x7f800000u; }
BOUNCE_INLINE void reflect_f16_core_v(fv dx, fv dy, fv dz, fv nx, fv ny, fv nz, fv* rx, fv* ry,
                                      fv* rz) {
    const fv s = 2.0f * fma(dz, nz, fma(dy, ny, dx * nx));
    const iv bad = not_finite_v(dx) | not_finite_v(dy) | not_finite_v(dz) | not_finite_v(nx) |
                   not_finite_v(ny) | not_finite_v(nz);
    // The quiet NaN 0x7fc00000, not NAN (as_float(INT_MAX) = 0x7fffffff): vcvtps2ph keeps the top
    // payload bits, so NAN would store as the half 0x7fff; this one stores as 0x7e00, the half
    // ref::float_to_half gives every NaN.
    const fv qnan = as_float16((uv)0x7fc00000u);
    *rx = select(fma(-s, nx, dx), qnan, bad);
    *ry = select(fma(-s, ny, dy), qnan, bad);
    *rz = select(fma(-s, nz, dz), qnan, bad);
}

// oct32: D, N and R as octahedral words. Neither decoded vector is unit length and only R's
// direction is stored, so the kernel computes (n.n) R = (n.n) D - 2(D.n) n: no square root, no
// division (a division costs as much as the rest of the reflection on this hardware). Every code
// decodes to a finite nonzero vector.
BOUNCE_INLINE void reflect_unnormalized_v(uv ed, uv en, fv* rx, fv* ry, fv* rz) {
    fv dx, dy, dz, nx, ny, nz;
    oct_decode_v(ed, &dx, &dy, &dz);
    oct_decode_v(en, &nx, &ny, &nz);
    const fv s = 2.0f * fma(dz, nz, fma(dy, ny, dx * nx)), nn = fma(nz, nz, fma(ny, ny, nx * nx));
    *rx = fma(-s, nx, nn * dx);
    *ry = fma(-s, ny, nn * dy);
    *rz = fma(-s, nz, nn * dz);
}
BOUNCE_INLINE uv reflect_oct32_v(uv ed, uv en) {
    fv x, y, z;
    reflect_unnormalized_v(ed, en, &x, &y, &z);
    return oct_encode_v(x, y, z);
}
// oct32-precise: the same reflection, R encoded to the nearest corner of its cell instead of
// rounding each coordinate (docs/ACCURACY.md §14): the derived bound drops below 0.01 degrees.
BOUNCE_INLINE uv reflect_oct32_precise_v(uv ed, uv en) {
    fv x, y, z;
    reflect_unnormalized_v(ed, en, &x, &y, &z);
    return oct_encode_corner_v(x, y, z);
}

// Half conversions are vload_half16 / vstore_half16_rte, which PoCL lowers to the F16C instructions
// vcvtph2ps / vcvtps2ph (IEEE, round to nearest even: the same bits as ref::half_to_float and
// ref::float_to_half for every value but NaN, whose payload they keep: docs/ACCURACY.md §13).
// Packed half3: 16 rays are 48 halves, loaded as three float16 in memory order and (de)interleaved
// as floats, where a lane shuffle is one AVX-512 instruction.
BOUNCE_INLINE void load_h3x16(__global const half* p, size_t i, fv* x, fv* y, fv* z) {
    const fv a = vload_half16(3 * i, p), b = vload_half16(3 * i + 1, p),
             c = vload_half16(3 * i + 2, p);
    const fv ax =
        __builtin_shufflevector(a, b, 0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 0, 0, 0, 0, 0);
    const fv ay =
        __builtin_shufflevector(a, b, 1, 4, 7, 10, 13, 16, 19, 22, 25, 28, 31, 0, 0, 0, 0, 0);
    const fv az =
        __builtin_shufflevector(a, b, 2, 5, 8, 11, 14, 17, 20, 23, 26, 29, 0, 0, 0, 0, 0, 0);
    *x = __builtin_shufflevector(ax, c, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 17, 20, 23, 26, 29);
    *y = __builtin_shufflevector(ay, c, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 18, 21, 24, 27, 30);
    *z = __builtin_shufflevector(az, c, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 19, 22, 25, 28, 31);
}
BOUNCE_INLINE void store_h3x16(__global half* p, size_t i, fv x, fv y, fv z) {
    const fv a = __builtin_shufflevector(x, y, 0, 16, 0, 1, 17, 0, 2, 18, 0, 3, 19, 0, 4, 20, 0, 5);
    const fv b =
        __builtin_shufflevector(x, y, 21, 0, 6, 22, 0, 7, 23, 0, 8, 24, 0, 9, 25, 0, 10, 26);
    const fv c =
        __builtin_shufflevector(x, y, 0, 11, 27, 0, 12, 28, 0, 13, 29, 0, 14, 30, 0, 15, 31, 0);
    vstore_half16_rte(
        __builtin_shufflevector(a, z, 0, 1, 16, 3, 4, 17, 6, 7, 18, 9, 10, 19, 12, 13, 20, 15),
        3 * i, p);
    vstore_half16_rte(
        __builtin_shufflevector(b, z, 0, 21, 2, 3, 22, 5, 6, 23, 8, 9, 24, 11, 12, 25, 14, 15),
        3 * i + 1, p);
    vstore_half16_rte(
        __builtin_shufflevector(c, z, 26, 1, 2, 27, 4, 5, 28, 7, 8, 29, 10, 11, 30, 13, 14, 31),
        3 * i + 2, p);
}

__kernel void reflect_f16_aos(__global const half* restrict d, __global const half* restrict n,
                              __global half* restrict r) {
    const size_t i = get_global_id(0);
    fv dx, dy, dz, nx, ny, nz, rx, ry, rz;
    load_h3x16(d, i, &dx, &dy, &dz);
    load_h3x16(n, i, &nx, &ny, &nz);
    reflect_f16_core_v(dx, dy, dz, nx, ny, nz, &rx, &ry, &rz);
    store_h3x16(r, i, rx, ry, rz);
}

__kernel void reflect_f16_soa(__global const half* restrict dx, __global const half* restrict dy,
                              __global const half* restrict dz, __global const half* restrict nx,
                              __global const half* restrict ny, __global const half* restrict nz,
                              __global half* restrict rx, __global half* restrict ry,
                              __global half* restrict rz) {
    const size_t i = get_global_id(0);
    fv x, y, z;
    reflect_f16_core_v(vload_half16(i, dx), vload_half16(i, dy), vload_half16(i, dz),
                       vload_half16(i, nx), vload_half16(i, ny), vload_half16(i, nz), &x, &y, &z);
    vstore_half16_rte(x, i, rx);
    vstore_half16_rte(y, i, ry);
    vstore_half16_rte(z, i, rz);
}

#define BOUNCE_OCT_KERNELS(NAME, FN)                                                               \
    __kernel void NAME##_aos(__global const uint* restrict d, __global const uint* restrict n,     \
                             __global uint* restrict r) {                                          \
        const size_t i = get_global_id(0);                                                         \
        ((__global uv*)r)[i] = FN(((__global const uv*)d)[i], ((__global const uv*)n)[i]);         \
    }                                                                                              \
    __kernel void NAME##_aos_tail(__global const uint* restrict d,                                 \
                                  __global const uint* restrict n, __global uint* restrict r,      \
                                  uint first, uint count) {                                        \
        uint td[16], tn[16], o[16];                                                                \
        for (int k = 0; k < 16; ++k)                                                               \
            td[k] = d[BOUNCE_TAIL_LANE(k)], tn[k] = n[BOUNCE_TAIL_LANE(k)];                        \
        vstore16(FN(vload16(0, td), vload16(0, tn)), 0, o);                                        \
        for (uint k = 0; k < count; ++k) r[first + k] = o[k];                                      \
    }

// Tails: the last count < 16 rays of a batch, starting at ray `first`, by one work-item. The lanes
// past `count` repeat the last ray and are not stored. Results are converted to half with
// vstore_half16_rte, as in the main kernels: PoCL's scalar vstore_half_rte stores every NaN as
// 0x7fff.
#define BOUNCE_TAIL_LANE(k) (first + min((uint)(k), count - 1u))

__kernel void reflect_f16_aos_tail(__global const half* restrict d, __global const half* restrict n,
                                   __global half* restrict r, uint first, uint count) {
    float t[6][16];
    ushort o[3][16];  // the results as halves
    for (int k = 0; k < 16; ++k)
        for (int c = 0; c < 3; ++c) {
            t[c][k] = vload_half(3 * BOUNCE_TAIL_LANE(k) + c, d);
            t[3 + c][k] = vload_half(3 * BOUNCE_TAIL_LANE(k) + c, n);
        }
    fv rx, ry, rz;
    reflect_f16_core_v(vload16(0, t[0]), vload16(0, t[1]), vload16(0, t[2]), vload16(0, t[3]),
                       vload16(0, t[4]), vload16(0, t[5]), &rx, &ry, &rz);
    vstore_half16_rte(rx, 0, (half*)o[0]);
    vstore_half16_rte(ry, 0, (half*)o[1]);
    vstore_half16_rte(rz, 0, (half*)o[2]);
    __global ushort* rb = (__global ushort*)r;
    for (uint k = 0; k < count; ++k)
        for (int c = 0; c < 3; ++c) rb[3 * (first + k) + c] = o[c][k];
}

__kernel void reflect_f16_soa_tail(
    __global const half* restrict dx, __global const half* restrict dy,
    __global const half* restrict dz, __global const half* restrict nx,
    __global const half* restrict ny, __global const half* restrict nz, __global half* restrict rx,
    __global half* restrict ry, __global half* restrict rz, uint first, uint count) {
    float t[6][16];
    ushort o[3][16];  // the results as halves
    for (int k = 0; k < 16; ++k) {
        const uint j = BOUNCE_TAIL_LANE(k);
        t[0][k] = vload_half(j, dx), t[1][k] = vload_half(j, dy), t[2][k] = vload_half(j, dz);
        t[3][k] = vload_half(j, nx), t[4][k] = vload_half(j, ny), t[5][k] = vload_half(j, nz);
    }
    fv x, y, z;
    reflect_f16_core_v(vload16(0, t[0]), vload16(0, t[1]), vload16(0, t[2]), vload16(0, t[3]),
                       vload16(0, t[4]), vload16(0, t[5]), &x, &y, &z);
    vstore_half16_rte(x, 0, (half*)o[0]);
    vstore_half16_rte(y, 0, (half*)o[1]);
    vstore_half16_rte(z, 0, (half*)o[2]);
    __global ushort *bx = (__global ushort*)rx, *by = (__global ushort*)ry,
                    *bz = (__global ushort*)rz;
    for (uint k = 0; k < count; ++k)
        bx[first + k] = o[0][k], by[first + k] = o[1][k], bz[first + k] = o[2][k];
}

BOUNCE_OCT_KERNELS(reflect_oct32, reflect_oct32_v)
BOUNCE_OCT_KERNELS(reflect_oct32_precise, reflect_oct32_precise_v)
