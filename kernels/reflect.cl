// Batch mirror reflection, R = D - 2(D.N)N. Host wrapper: src/bounce/reflect/reflect.cpp. Derivations of
// every bound: docs/ACCURACY.md.
//
// Variants (the table in src/bounce/reflect/reflect.cpp names them):
//   f32            float32, the formula with fixed fma order and a range guard for huge D; 16 rays
//                  a work-item, streaming, with a _tail kernel for the last rays of a batch
//   f32-normalize  as f32, after normalizing N (for normals that are not unit length); as f32, 16
//                  rays a work-item
//   f64            double arithmetic on float storage: the on-device reference; one ray a work-item
//   f16, oct32, oct32-precise: compact storage, 16 rays a work-item (below)
// Layouts: *_aos takes packed float3 (12 bytes a vector); *_soa takes three float planes.
// Non-finite policy: a ray with any Inf or NaN among its six inputs returns NaN in all three
// components.
#include "common.cl"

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

// The SoA kernels' planes: D, N in; R out (float storage).
#define BOUNCE_SOA_PLANES                                                                          \
    __global const float *restrict dx, __global const float *restrict dy,                          \
        __global const float *restrict dz, __global const float *restrict nx,                      \
        __global const float *restrict ny, __global const float *restrict nz,                      \
        __global float *restrict rx, __global float *restrict ry, __global float *restrict rz

// One AoS and one SoA entry point per variant, all of the same shape.
#define BOUNCE_REFLECT_KERNELS(NAME, FN)                                                           \
    __kernel void NAME##_aos(__global const float* restrict d, __global const float* restrict n,   \
                             __global float* restrict r) {                                         \
        const size_t i = get_global_id(0);                                                         \
        const vec3f dv = load_aos(d, i), nv = load_aos(n, i);                                      \
        store_aos(r, i, nan_unless_finite(dv, nv, FN(dv, nv)));                                    \
    }                                                                                              \
    __kernel void NAME##_soa(BOUNCE_SOA_PLANES) {                                                  \
        const size_t i = get_global_id(0);                                                         \
        const vec3f dv = make_vec3f(dx[i], dy[i], dz[i]), nv = make_vec3f(nx[i], ny[i], nz[i]);    \
        const vec3f rv = nan_unless_finite(dv, nv, FN(dv, nv));                                    \
        rx[i] = rv.x;                                                                              \
        ry[i] = rv.y;                                                                              \
        rz[i] = rv.z;                                                                              \
    }

#ifdef cl_khr_fp64
BOUNCE_REFLECT_KERNELS(reflect_f64, reflect_f64)
#endif

// ---- 16 rays a work-item (BOUNCE_LANES; lib/lanes.cl and kernels/storage.cl say why) ---------
#include "lib/aos.cl"
#include "lib/reflect16.cl"
#include "storage.cl"

// Streaming: each work-item prefetches the D and N lines BOUNCE_PREFETCH_BYTES past its own and
// stores R past the caches. PoCL's threads take work-groups in turn, so no core sees one address
// stream that the hardware prefetcher could follow, and a plain store first reads the line it
// fills. Measured on this machine's 2 cores (docs/BENCHMARKS.md): oct32 2.0-2.2x f32 before, f32
// itself 1.4x faster in this form than as one ray a work-item; 4 KiB ahead beat 12 KiB by 1-10% for
// f32.
#define BOUNCE_PREFETCH_BYTES 4096
#if __has_builtin(__builtin_prefetch)
#define BOUNCE_STREAM_PREFETCH(p)                                                                  \
    __builtin_prefetch((__global const uchar*)(p) + BOUNCE_PREFETCH_BYTES)
#else
#define BOUNCE_STREAM_PREFETCH(p)
#endif
#if __has_builtin(__builtin_nontemporal_store)
#define BOUNCE_STREAM_STORE(v, p, i) __builtin_nontemporal_store((v), (p) + (i))
#else
#define BOUNCE_STREAM_STORE(v, p, i) ((p)[i] = (v))
#endif

// nan_unless_finite's policy on 16 lanes, with the same test: R is NaN where any of the six inputs
// is Inf or NaN.
BOUNCE_INLINE void nan_unless_finite_v(vf dx, vf dy, vf dz, vf nx, vf ny, vf nz, vf* rx, vf* ry,
                                       vf* rz) {
    const vi bad = not_finite6_vf(dx, dy, dz, nx, ny, nz);
    *rx = select(*rx, (vf)(NAN), bad);
    *ry = select(*ry, (vf)(NAN), bad);
    *rz = select(*rz, (vf)(NAN), bad);
}
// f32, 16 rays a work-item: reflect_f32_x16 (lib/reflect16.cl) and the non-finite policy.
BOUNCE_INLINE void reflect_f32_v(vf dx, vf dy, vf dz, vf nx, vf ny, vf nz, vf* rx, vf* ry,
                                 vf* rz) {
    reflect_f32_x16(dx, dy, dz, nx, ny, nz, rx, ry, rz);
    nan_unless_finite_v(dx, dy, dz, nx, ny, nz, rx, ry, rz);
}
// N/|N| without overflow or underflow of |N|^2, on 16 lanes: N is first scaled by a power of two
// that brings its largest component into [1, 2) (into [2, 4) at the very top of the range, and as
// far up as a normal float factor reaches for subnormal N), which is exact and changes neither the
// rounding of sqrt nor the quotient; then 1/sqrt(n.n), both correctly rounded, as
// ref::normalize. A zero N gives 0 * Inf = NaN: there is no mirror without a normal.
BOUNCE_INLINE void normalize_f32_v(vf* nx, vf* ny, vf* nz) {
    const vu m = (vu)0x7fffffffu;
    const vu ax = as_uint16(*nx) & m, ay = as_uint16(*ny) & m, az = as_uint16(*nz) & m;
    const vu axy = select(ax, ay, ax < ay);
    const vi e = as_int16(select(axy, az, axy < az) >> 23);  // biased exponent; 0 for subnormal
    vi se = (vi)254 - e;
    se = select(se, (vi)1, se < 1);
    se = select(se, (vi)254, se > 254);
    const vf k = as_float16(se << 23);
    *nx = k * *nx, *ny = k * *ny, *nz = k * *nz;
    const vf inv = 1.0f / sqrt(fma(*nz, *nz, fma(*ny, *ny, *nx * *nx)));
    *nx = inv * *nx, *ny = inv * *ny, *nz = inv * *nz;
}
BOUNCE_INLINE void reflect_f32_normalize_v(vf dx, vf dy, vf dz, vf nx, vf ny, vf nz, vf* rx,
                                           vf* ry, vf* rz) {
    // The non-finite test on N as given, as nan_unless_finite(d, n, ...) in the one-ray kernel.
    vf ux = nx, uy = ny, uz = nz;
    normalize_f32_v(&ux, &uy, &uz);
    reflect_f32_x16(dx, dy, dz, ux, uy, uz, rx, ry, rz);
    nan_unless_finite_v(dx, dy, dz, nx, ny, nz, rx, ry, rz);
}

// The float-storage kernels of 16 rays a work-item, streaming (the one-ray form of
// BOUNCE_REFLECT_KERNELS left the loads to the hardware prefetcher and paid a read of every output
// line: f32 1.4x slower), and their tails.
#define BOUNCE_F32X16_KERNELS(NAME, FN)                                                            \
    __kernel void NAME##_aos(__global const float* restrict d, __global const float* restrict n,   \
                             __global float* restrict r) {                                         \
        const size_t i = get_global_id(0);                                                         \
        __global const vf *dv = (__global const vf*)d + 3 * i, *nv = (__global const vf*)n + 3 * i; \
        for (int k = 0; k < 3; ++k) {                                                              \
            BOUNCE_STREAM_PREFETCH(dv + k);                                                        \
            BOUNCE_STREAM_PREFETCH(nv + k);                                                        \
        }                                                                                          \
        vf dx, dy, dz, nx, ny, nz, rx, ry, rz, o[3];                                               \
        deinterleave3_vf(dv[0], dv[1], dv[2], &dx, &dy, &dz);                                      \
        deinterleave3_vf(nv[0], nv[1], nv[2], &nx, &ny, &nz);                                      \
        FN(dx, dy, dz, nx, ny, nz, &rx, &ry, &rz);                                                 \
        interleave3_vf(rx, ry, rz, o);                                                             \
        __global vf* rv = (__global vf*)r + 3 * i;                                                 \
        BOUNCE_STREAM_STORE(o[0], rv, 0);                                                          \
        BOUNCE_STREAM_STORE(o[1], rv, 1);                                                          \
        BOUNCE_STREAM_STORE(o[2], rv, 2);                                                          \
    }                                                                                              \
    __kernel void NAME##_soa(BOUNCE_SOA_PLANES) {                                                  \
        const size_t i = get_global_id(0);                                                         \
        __global const vf* in[6] = {(__global const vf*)dx, (__global const vf*)dy,                \
                                    (__global const vf*)dz, (__global const vf*)nx,                \
                                    (__global const vf*)ny, (__global const vf*)nz};               \
        for (int k = 0; k < 6; ++k) BOUNCE_STREAM_PREFETCH(in[k] + i);                             \
        vf x, y, z;                                                                                \
        FN(in[0][i], in[1][i], in[2][i], in[3][i], in[4][i], in[5][i], &x, &y, &z);                \
        BOUNCE_STREAM_STORE(x, (__global vf*)rx, i);                                               \
        BOUNCE_STREAM_STORE(y, (__global vf*)ry, i);                                               \
        BOUNCE_STREAM_STORE(z, (__global vf*)rz, i);                                               \
    }                                                                                              \
    __kernel void NAME##_aos_tail(__global const float* restrict d,                                \
                                  __global const float* restrict n, __global float* restrict r,    \
                                  uint first, uint count) {                                        \
        float t[6][16], o[3][16];                                                                  \
        for (int k = 0; k < 16; ++k)                                                               \
            for (int c = 0; c < 3; ++c) {                                                          \
                t[c][k] = d[3 * BOUNCE_TAIL_LANE(k) + c];                                          \
                t[3 + c][k] = n[3 * BOUNCE_TAIL_LANE(k) + c];                                      \
            }                                                                                      \
        BOUNCE_F32_ROWS(FN, t, o);                                                                 \
        for (uint k = 0; k < count; ++k)                                                           \
            for (int c = 0; c < 3; ++c) r[3 * (first + k) + c] = o[c][k];                          \
    }                                                                                              \
    __kernel void NAME##_soa_tail(BOUNCE_SOA_PLANES, uint first, uint count) {                     \
        float t[6][16], o[3][16];                                                                  \
        for (int k = 0; k < 16; ++k) {                                                             \
            const uint j = BOUNCE_TAIL_LANE(k);                                                    \
            t[0][k] = dx[j], t[1][k] = dy[j], t[2][k] = dz[j];                                     \
            t[3][k] = nx[j], t[4][k] = ny[j], t[5][k] = nz[j];                                     \
        }                                                                                          \
        BOUNCE_F32_ROWS(FN, t, o);                                                                 \
        for (uint k = 0; k < count; ++k)                                                           \
            rx[first + k] = o[0][k], ry[first + k] = o[1][k], rz[first + k] = o[2][k];             \
    }
// A tail's 16 lanes: the six input components as rows of t, R's three as rows of o.
#define BOUNCE_F32_ROWS(FN, t, o)                                                                  \
    do {                                                                                           \
        vf x_, y_, z_;                                                                             \
        FN(vload16(0, t[0]), vload16(0, t[1]), vload16(0, t[2]), vload16(0, t[3]),                 \
           vload16(0, t[4]), vload16(0, t[5]), &x_, &y_, &z_);                                     \
        vstore16(x_, 0, o[0]);                                                                     \
        vstore16(y_, 0, o[1]);                                                                     \
        vstore16(z_, 0, o[2]);                                                                     \
    } while (0)

// f16: half storage in and out, float arithmetic. Halves are floats exactly, and |D.N| stays far
// below float's range, so this is reflect_f32_x16 without the guard, rounded to half at the end; a
// ray with a non-finite input gives NaN (which encodes as the quiet half NaN).
BOUNCE_INLINE void reflect_f16_core_v(vf dx, vf dy, vf dz, vf nx, vf ny, vf nz, vf* rx, vf* ry,
                                      vf* rz) {
    const vf s = 2.0f * fma(dz, nz, fma(dy, ny, dx * nx));
    // Not BOUNCE_FINITE_ZERO6, which holds for any floats: a finite half is at most 65504 in
    // magnitude, so the plain sum of six is finite in float (below 2^19), Inf or NaN exactly where
    // an input is, and an exponent of all ones marks it. Seven operations instead of seventeen.
    const vf sum = ((dx + dy) + (dz + nx)) + (ny + nz);
    const vi bad = (as_uint16(sum) & 0x7f800000u) == 0x7f800000u;
    // The quiet NaN 0x7fc00000, not NAN (as_float(INT_MAX) = 0x7fffffff): vcvtps2ph keeps the top
    // payload bits, so NAN would store as the half 0x7fff; this one stores as 0x7e00, the half
    // ref::float_to_half gives every NaN.
    const vf qnan = as_float16((vu)0x7fc00000u);
    *rx = select(fma(-s, nx, dx), qnan, bad);
    *ry = select(fma(-s, ny, dy), qnan, bad);
    *rz = select(fma(-s, nz, dz), qnan, bad);
}

// oct32: D, N and R as octahedral words. Neither decoded vector is unit length and only R's
// direction is stored, so the kernel computes (n.n) R = (n.n) D - 2(D.n) n: no square root, no
// division (a division costs as much as the rest of the reflection on this hardware). Every code
// decodes to a finite nonzero vector.
BOUNCE_INLINE void reflect_unnormalized_v(vu ed, vu en, vf* rx, vf* ry, vf* rz) {
    vf dx, dy, dz, nx, ny, nz;
    oct_decode_v(ed, &dx, &dy, &dz);
    oct_decode_v(en, &nx, &ny, &nz);
    const vf s = 2.0f * fma(dz, nz, fma(dy, ny, dx * nx)), nn = fma(nz, nz, fma(ny, ny, nx * nx));
    *rx = fma(-s, nx, nn * dx);
    *ry = fma(-s, ny, nn * dy);
    *rz = fma(-s, nz, nn * dz);
}
BOUNCE_INLINE vu reflect_oct32_v(vu ed, vu en) {
    vf x, y, z;
    reflect_unnormalized_v(ed, en, &x, &y, &z);
    return oct_encode_v(x, y, z);
}
// oct32-precise: the same reflection, R encoded to the nearest corner of its cell instead of
// rounding each coordinate (docs/ACCURACY.md §14): the derived bound drops below 0.01 degrees.
BOUNCE_INLINE vu reflect_oct32_precise_v(vu ed, vu en) {
    vf x, y, z;
    reflect_unnormalized_v(ed, en, &x, &y, &z);
    return oct_encode_corner_v(x, y, z);
}

// Half conversions are the F16C instructions vcvtph2ps / vcvtps2ph (IEEE, round to nearest even:
// the same bits as ref::half_to_float and ref::float_to_half for every value but NaN, whose payload
// they keep: docs/ACCURACY.md §13): vload_half16 / vstore_half16_rte, which PoCL lowers to them, or
// on AVX-512 their 16-wide forms directly. Packed half3: 16 rays are 48 halves, loaded as three
// float16 in memory order and (de)interleaved as floats, where a lane shuffle is one AVX-512
// instruction. Results are stored past the caches (a non-temporal store takes a value, not a
// conversion: the portable path converts into a private array first).
#if defined(__AVX512F__) && __has_builtin(__builtin_ia32_vcvtph2ps512_mask) && \
    __has_builtin(__builtin_ia32_vcvtps2ph512_mask)
// On AVX-512 the 16-wide conversions are one instruction each way; PoCL's vload_half16 and
// vstore_half16_rte take two 8-wide ones and a lane insert or extract, and the stores go 16 bytes
// at a time.
typedef short short16_v __attribute__((ext_vector_type(16)));
BOUNCE_INLINE vf load_half16_v(__global const half* p, size_t i) {
    const short16_v h = as_short16(vload16(i, (__global const ushort*)p));
    return __builtin_ia32_vcvtph2ps512_mask(h, (vf)0.0f, (ushort)0xffff, 4);
}
BOUNCE_INLINE void stream_half16(vf x, __global half* p, size_t i) {
    const short16_v h = __builtin_ia32_vcvtps2ph512_mask(x, 0, (short16_v)0, (ushort)0xffff);
    BOUNCE_STREAM_STORE(as_ushort16(h), (__global ushort16*)p, i);
}
#else
BOUNCE_INLINE vf load_half16_v(__global const half* p, size_t i) { return vload_half16(i, p); }
BOUNCE_INLINE void stream_half16(vf x, __global half* p, size_t i) {
    ushort o[16];
    vstore_half16_rte(x, 0, (half*)o);
    BOUNCE_STREAM_STORE(vload16(0, o), (__global ushort16*)p, i);
}
#endif
BOUNCE_INLINE void load_h3x16(__global const half* p, size_t i, vf* x, vf* y, vf* z) {
    deinterleave3_vf(load_half16_v(p, 3 * i), load_half16_v(p, 3 * i + 1),
                     load_half16_v(p, 3 * i + 2), x, y, z);
}
BOUNCE_INLINE void store_h3x16(__global half* p, size_t i, vf x, vf y, vf z) {
    vf o[3];
    interleave3_vf(x, y, z, o);
    stream_half16(o[0], p, 3 * i);
    stream_half16(o[1], p, 3 * i + 1);
    stream_half16(o[2], p, 3 * i + 2);
}
// The lines of 16 half3 (96 bytes: two lines), BOUNCE_PREFETCH_BYTES ahead.
BOUNCE_INLINE void prefetch_h3x16(__global const half* p, size_t i) {
    __global const uchar* b = (__global const uchar*)p + 96 * i;
    BOUNCE_STREAM_PREFETCH(b);
    BOUNCE_STREAM_PREFETCH(b + 64);
}

__kernel void reflect_f16_aos(__global const half* restrict d, __global const half* restrict n,
                              __global half* restrict r) {
    const size_t i = get_global_id(0);
    prefetch_h3x16(d, i);
    prefetch_h3x16(n, i);
    vf dx, dy, dz, nx, ny, nz, rx, ry, rz;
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
    __global const half* in[6] = {dx, dy, dz, nx, ny, nz};
    for (int k = 0; k < 6; ++k)  // 32 bytes a plane: every other work-item starts a line
        BOUNCE_STREAM_PREFETCH(in[k] + 16 * i);
    vf x, y, z;
    reflect_f16_core_v(load_half16_v(dx, i), load_half16_v(dy, i), load_half16_v(dz, i),
                       load_half16_v(nx, i), load_half16_v(ny, i), load_half16_v(nz, i), &x, &y, &z);
    stream_half16(x, rx, i);
    stream_half16(y, ry, i);
    stream_half16(z, rz, i);
}

#define BOUNCE_OCT_KERNELS(NAME, FN)                                                               \
    __kernel void NAME##_aos(__global const uint* restrict d, __global const uint* restrict n,     \
                             __global uint* restrict r) {                                          \
        const size_t i = get_global_id(0);                                                         \
        __global const vu *dv = (__global const vu*)d, *nv = (__global const vu*)n;                \
        BOUNCE_STREAM_PREFETCH(dv + i);                                                            \
        BOUNCE_STREAM_PREFETCH(nv + i);                                                            \
        BOUNCE_STREAM_STORE(FN(dv[i], nv[i]), (__global vu*)r, i);                                 \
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

// A tail's 16 lanes: the six input components as rows of t, R's three as rows of o, as halves.
BOUNCE_INLINE void reflect_f16_rows(float (*t)[16], ushort (*o)[16]) {
    vf x, y, z;
    reflect_f16_core_v(vload16(0, t[0]), vload16(0, t[1]), vload16(0, t[2]), vload16(0, t[3]),
                       vload16(0, t[4]), vload16(0, t[5]), &x, &y, &z);
    vstore_half16_rte(x, 0, (half*)o[0]);
    vstore_half16_rte(y, 0, (half*)o[1]);
    vstore_half16_rte(z, 0, (half*)o[2]);
}

__kernel void reflect_f16_aos_tail(__global const half* restrict d, __global const half* restrict n,
                                   __global half* restrict r, uint first, uint count) {
    float t[6][16];
    ushort o[3][16];  // the results as halves
    for (int k = 0; k < 16; ++k)
        for (int c = 0; c < 3; ++c) {
            t[c][k] = vload_half(3 * BOUNCE_TAIL_LANE(k) + c, d);
            t[3 + c][k] = vload_half(3 * BOUNCE_TAIL_LANE(k) + c, n);
        }
    reflect_f16_rows(t, o);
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
    reflect_f16_rows(t, o);
    __global ushort *bx = (__global ushort*)rx, *by = (__global ushort*)ry,
                    *bz = (__global ushort*)rz;
    for (uint k = 0; k < count; ++k)
        bx[first + k] = o[0][k], by[first + k] = o[1][k], bz[first + k] = o[2][k];
}

BOUNCE_F32X16_KERNELS(reflect_f32, reflect_f32_v)
BOUNCE_F32X16_KERNELS(reflect_f32_normalize, reflect_f32_normalize_v)
BOUNCE_OCT_KERNELS(reflect_oct32, reflect_oct32_v)
BOUNCE_OCT_KERNELS(reflect_oct32_precise, reflect_oct32_precise_v)
