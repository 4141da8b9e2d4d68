// Compact storage for the reflect kernels: IEEE half (f16) and 32-bit octahedral unit vectors
// (oct32). The scalar definitions, which these reproduce bit for bit, are in
// src/bounce/reference/reference.hpp.
//
// 16 rays to a work-item in the vectors of lib/lanes.cl: as one ray a work-item, PoCL's SLP pass
// pairs the identical decode chains of D and N into 2-wide vectors and the work-item loop stays
// scalar (measured: 94 Mrays/s for a one-ray f16 kernel). Every operation is integer bit work,
// select, or a plain float operation (PoCL's vstore16 of shorts, too, is scalarized).
#ifndef BOUNCE_STORAGE_CL
#define BOUNCE_STORAGE_CL

#include "lib/lanes.cl"

// Round to nearest even for |x| < 2^22, by adding and removing 1.5 * 2^23.
BOUNCE_INLINE vi rint_v(vf x) {
    const vf magic = 0x1.8p23f;
    return as_int16(x + magic) - as_int16(magic);
}

// ---- oct32
// ---------------------------------------------------------------------------------------
// In units of 1/32767, as ref::oct_decode and ref::oct_project: the octahedron |x| + |y| + |z| =
// 32767.
#define BOUNCE_OCT_SCALE 32767.0f
typedef short short32 __attribute__((ext_vector_type(32)));
// copysign_vf for a magnitude known to be >= 0 (its sign bit clear): one operation less.
BOUNCE_INLINE vf copysign_nonneg_vf(vf mag, vf sign) {
    return as_float16(as_uint16(mag) | (as_uint16(sign) & 0x80000000u));
}
// ref::oct_decode, on the lattice scaled by 2^16: u is read as its word shifted to the top of the
// 32-bit lane (u 2^16, the sign in place) and v as the upper word masked in place (v 2^16), one
// integer operation each instead of a sign extension. Every value is an integer multiple of 2^16
// below 2^33, so every float operation is exact, any order gives the same bits, and the scale, a
// power of two, changes no bit of what the reflection and the encoder compute from it (their
// roundings scale with it). In the lower half (zl = min(z, 0) < 0) the folded coordinate is
// sign(u) (|u| + zl) = sign(u) (S - |v|), a non-negative magnitude: a sign-bit copy. snorm16's
// -32768 -> -32767 is a clamp of the magnitudes to S.
#define BOUNCE_OCT_SCALE_HI (BOUNCE_OCT_SCALE * 65536.0f)
#if defined(__AVX512DQ__) && __has_builtin(__builtin_ia32_rangeps512_mask) && \
    !defined(BOUNCE_NO_VRANGEPS)
// vrangeps selects the operand of smaller magnitude and sets its sign from its first operand
// (imm 2) or clears it (imm 10): one operation for |u| clamped to S, and one for each folded
// coordinate, sign(u) min(|u|, S - |v|), which is sign(u) (|u| + zl) with both terms exact
// (S - |v| >= 0). The clamp of -32768 then needs no separate integer max: a clamped |u| gives the
// same S - |u|, and min(|u|, S - |v|) is the same for |u| = 2^31 as for S. 22 operations for D
// and N instead of 28 (the portable path below, which test_reflect builds with
// BOUNCE_NO_VRANGEPS and checks on the same words): oct32/f32 went from 2.27-2.35 to 2.55-2.62 in
// alternated runs (docs/BENCHMARKS.md, "oct32's decoder on vrangeps").
#define BOUNCE_RANGE(a, b, imm) __builtin_ia32_rangeps512_mask((a), (b), (imm), (a), (ushort)0xffff, 4)
BOUNCE_INLINE void oct_decode_v(vu c, vf* x, vf* y, vf* z) {
    const vf u = convert_float16(as_int16(c << 16)), v = convert_float16(as_int16(c & 0xffff0000u));
    const vf s = BOUNCE_OCT_SCALE_HI;
    const vf su = s - BOUNCE_RANGE(u, s, 10), av = BOUNCE_RANGE(v, s, 10), sv = s - av;
    *x = BOUNCE_RANGE(u, sv, 2);
    *y = BOUNCE_RANGE(v, su, 2);
    *z = su - av;
}
#else
BOUNCE_INLINE void oct_decode_v(vu e, vf* x, vf* y, vf* z) {
    const vu c = __builtin_astype(
        __builtin_elementwise_max(__builtin_astype(e, short32), (short32)(-32767)), vu);
    const vf u = convert_float16(as_int16(c << 16)), v = convert_float16(as_int16(c & 0xffff0000u));
    const vf au = abs_vf(u), av = abs_vf(v);
    const vf zz = (BOUNCE_OCT_SCALE_HI - au) - av;
    const vf zl = select((vf)(0.0f), zz, zz < 0.0f);
    *x = copysign_nonneg_vf(au + zl, u);
    *y = copysign_nonneg_vf(av + zl, v);
    *z = zz;
}
#endif
// The folded octahedral coordinates of (x, y, z) in lattice units, before quantization, as
// ref::oct_project.
BOUNCE_INLINE void oct_project_v(vf x, vf y, vf z, vf* u, vf* v) {
    const vf scale = BOUNCE_OCT_SCALE / (abs_vf(x) + abs_vf(y) + abs_vf(z));
    vf pu = x * scale, pv = y * scale;
    const vf fu = copysign_nonneg_vf(BOUNCE_OCT_SCALE - abs_vf(pv), pu),
             fw = copysign_nonneg_vf(BOUNCE_OCT_SCALE - abs_vf(pu), pv);
    const vi lower = z < 0.0f;
    *u = select(pu, fu, lower);
    *v = select(pv, fw, lower);
}
BOUNCE_INLINE vu oct_pack_v(vi qu, vi qv) {
    return (as_uint16(qu) & 0xffffu) | (as_uint16(qv) << 16);
}
// Round to nearest, coordinate by coordinate: ref::oct_encode. The fold is taken before the
// scaling, sign(x) (|x| + max(-z, 0)) S / |r|_1 (the same point as S - |v| of the projection, without
// its cancellation), and one fma rounds that product to the integer: with 1.5 2^23 added, the
// float's ulp is 1, and the low 16 bits of its encoding are the integer's (docs/ACCURACY.md §14).
// 2^15 more is added (an even number: the same rounding, ties to the even code), so that the low
// 16 bits are the code with its top bit flipped and the 16 above them the constant 0x4b40, for
// every code in [-32767, 32767]: the two words pack with one shift and one three-way xor that
// restores both top bits and clears 0x4b40 (a 16-bit shuffle, which the and-or form compiles
// to, costs one operation more on AVX-512).
#define BOUNCE_OCT_ROUND (0x1.8p23f + 32768.0f)
#define BOUNCE_OCT_PACK_FIX (((0x4b40u ^ 0x8000u) << 16) | 0x8000u)
BOUNCE_INLINE vu oct_encode_v(vf x, vf y, vf z) {
    const vf ax = abs_vf(x), ay = abs_vf(y);
    const vf scale = BOUNCE_OCT_SCALE / (ax + ay + abs_vf(z));
    const vf zl = select((vf)(0.0f), z, z < 0.0f);
    const vu qu = as_uint16(fma(copysign_nonneg_vf(ax - zl, x), scale, BOUNCE_OCT_ROUND));
    const vu qv = as_uint16(fma(copysign_nonneg_vf(ay - zl, y), scale, BOUNCE_OCT_ROUND));
    return qu ^ (qv << 16) ^ BOUNCE_OCT_PACK_FIX;
}
// floor(x) for |x| < 2^22: round to nearest, one less where that rounded up.
BOUNCE_INLINE vf floor_v(vf x) {
    const vf magic = 0x1.8p23f;
    const vf r = (x + magic) - magic;
    return select(r, r - 1.0f, r > x);
}
// The corner of the projection's cell nearest to it on the octahedron: ref::oct_encode_corner,
// which derives the rule (docs/ACCURACY.md §14, "nearest corner").
BOUNCE_INLINE vu oct_encode_corner_v(vf x, vf y, vf z) {
    vf u, v;
    oct_project_v(x, y, z, &u, &v);
    const vf fu = floor_v(u), fv0 = floor_v(v);
    const vi mirror = (fu < 0.0f) ^ (fv0 < 0.0f);
    const vf a0 = u - fu, b = v - fv0;
    const vf a = select(a0, 1.0f - a0, mirror);
    const vf p = fma(2.0f, a, b), q = fma(2.0f, b, a);
    const vi ge = a >= b;
    const vi du = (ge & (p >= 1.0f)) | (p > 2.0f), dv = (~ge & (q >= 1.0f)) | (q > 2.0f);
    // The corner, an integer in float; u and v can exceed 32767 by their float error
    // (kOctProjectionErr): the corner past the square's edge is the one on it.
    vf cu = select(fu, fu + 1.0f, du ^ mirror), cv = select(fv0, fv0 + 1.0f, dv);
    cu = select(cu, (vf)(BOUNCE_OCT_SCALE), cu > BOUNCE_OCT_SCALE);
    cv = select(cv, (vf)(BOUNCE_OCT_SCALE), cv > BOUNCE_OCT_SCALE);
    return oct_pack_v(rint_v(cu), rint_v(cv));
}

#endif
