// Probe kernels behind docs/BENCHMARKS.md "oct32 against its 2.5x target": appended to a copy of
// kernels/reflect.cl (so they share its helpers) and timed by oct32_probes.cpp beside the real
// kernels. Not part of the library. See oct32_probes.cpp for how to run them.
__kernel void exp_copy12(__global const uint* restrict d, __global const uint* restrict n,
                         __global uint* restrict r) {
    const size_t i = get_global_id(0);
    ((__global uv*)r)[i] = ((__global const uv*)d)[i] ^ ((__global const uv*)n)[i];
}
// decode + reflect, no encode (a cheap pack of the float bits)
BOUNCE_INLINE uv exp_noenc_v(uv ed, uv en) {
    fv x, y, z;
    reflect_unnormalized_v(ed, en, &x, &y, &z);
    return as_uint16(x) ^ as_uint16(y) ^ as_uint16(z);
}
// 1/l by Newton from a bit-trick guess, 3 steps with fma
BOUNCE_INLINE fv recip_v(fv l) {
    fv r = as_float16((uv)0x7ef311c3u - as_uint16(l));
    fv e;
    e = fma(-l, r, 1.0f); r = fma(r, e, r);
    e = fma(-l, r, 1.0f); r = fma(r, e, r);
    e = fma(-l, r, 1.0f); r = fma(r, e, r);
    return r;
}
BOUNCE_INLINE void oct_project_nd_v(fv x, fv y, fv z, fv* u, fv* v) {
    const fv scale = BOUNCE_OCT_SCALE * recip_v(abs_v(x) + abs_v(y) + abs_v(z));
    fv pu = x * scale, pv = y * scale;
    const fv fu = copysign_v(BOUNCE_OCT_SCALE - abs_v(pv), pu),
             fw = copysign_v(BOUNCE_OCT_SCALE - abs_v(pu), pv);
    const iv lower = z < 0.0f;
    *u = select(pu, fu, lower);
    *v = select(pv, fw, lower);
}
BOUNCE_INLINE uv exp_nodiv_v(uv ed, uv en) {
    fv x, y, z, u, v;
    reflect_unnormalized_v(ed, en, &x, &y, &z);
    oct_project_nd_v(x, y, z, &u, &v);
    return oct_pack_v(rint_v(u), rint_v(v));
}
// division replaced by a multiply (wrong, timing only)
BOUNCE_INLINE uv exp_mul_v(uv ed, uv en) {
    fv x, y, z;
    reflect_unnormalized_v(ed, en, &x, &y, &z);
    const fv scale = BOUNCE_OCT_SCALE * (abs_v(x) + abs_v(y) + abs_v(z));
    fv pu = x * scale, pv = y * scale;
    const fv fu = copysign_v(BOUNCE_OCT_SCALE - abs_v(pv), pu),
             fw = copysign_v(BOUNCE_OCT_SCALE - abs_v(pu), pv);
    const iv lower = z < 0.0f;
    return oct_pack_v(rint_v(select(pu, fu, lower)), rint_v(select(pv, fw, lower)));
}
#define EXP_K(NAME, FN) __kernel void NAME(__global const uint* restrict d, __global const uint* restrict n, __global uint* restrict r) { \
    const size_t i = get_global_id(0); ((__global uv*)r)[i] = FN(((__global const uv*)d)[i], ((__global const uv*)n)[i]); }
EXP_K(exp_noenc, exp_noenc_v)
EXP_K(exp_nodiv, exp_nodiv_v)
EXP_K(exp_mul, exp_mul_v)
// 32 rays a work-item
__kernel void exp_oct32_x2(__global const uint* restrict d, __global const uint* restrict n, __global uint* restrict r) {
    const size_t i = 2 * get_global_id(0);
    ((__global uv*)r)[i] = reflect_oct32_v(((__global const uv*)d)[i], ((__global const uv*)n)[i]);
    ((__global uv*)r)[i + 1] = reflect_oct32_v(((__global const uv*)d)[i + 1], ((__global const uv*)n)[i + 1]);
}
// Session 4 (streaming kernels): the current codec without the prefetch and with plain stores;
// the 12-byte copy with them (the memory ceiling of a streaming oct32); the current encoder with
// its division replaced by a multiply (wrong, timing only).
__kernel void exp_nostream(__global const uint* restrict d, __global const uint* restrict n,
                           __global uint* restrict r) {
    const size_t i = get_global_id(0);
    ((__global uv*)r)[i] = reflect_oct32_v(((__global const uv*)d)[i], ((__global const uv*)n)[i]);
}
__kernel void exp_copy12_stream(__global const uint* restrict d, __global const uint* restrict n,
                                __global uint* restrict r) {
    const size_t i = get_global_id(0);
    __global const uv *dv = (__global const uv*)d, *nv = (__global const uv*)n;
    BOUNCE_STREAM_PREFETCH(dv + i);
    BOUNCE_STREAM_PREFETCH(nv + i);
    BOUNCE_STREAM_STORE(dv[i] ^ nv[i], (__global uv*)r, i);
}
BOUNCE_INLINE uv exp_mul2_v(uv ed, uv en) {
    fv x, y, z;
    reflect_unnormalized_v(ed, en, &x, &y, &z);
    const fv ax = abs_v(x), ay = abs_v(y);
    const fv scale = BOUNCE_OCT_SCALE * (ax + ay + abs_v(z));
    const fv zl = select((fv)(0.0f), z, z < 0.0f);
    const uv qu = as_uint16(fma(copysign_v(ax - zl, x), scale, 0x1.8p23f));
    const uv qv = as_uint16(fma(copysign_v(ay - zl, y), scale, 0x1.8p23f));
    return (qu & 0xffffu) | (qv << 16);
}
__kernel void exp_mul2(__global const uint* restrict d, __global const uint* restrict n,
                       __global uint* restrict r) {
    const size_t i = get_global_id(0);
    __global const uv *dv = (__global const uv*)d, *nv = (__global const uv*)n;
    BOUNCE_STREAM_PREFETCH(dv + i);
    BOUNCE_STREAM_PREFETCH(nv + i);
    BOUNCE_STREAM_STORE(exp_mul2_v(dv[i], nv[i]), (__global uv*)r, i);
}
