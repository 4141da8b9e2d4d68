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
// The streaming kernels' probes: the current codec without the prefetch and with plain stores;
// the 12-byte copy with them (the memory ceiling of a streaming oct32); the current encoder with
// its division replaced by a multiply (wrong, timing only).
__kernel void exp_nostream(__global const uint* restrict d, __global const uint* restrict n,
                           __global uint* restrict r) {
    const size_t i = get_global_id(0);
    ((__global uv*)r)[i] = reflect_oct32_v(((__global const uv*)d)[i], ((__global const uv*)n)[i]);
}
// The streaming kernels through reflect.cl's own BOUNCE_OCT_KERNELS: exp_copy12_stream_aos and
// exp_mul2_aos (with _aos_tail kernels, unused here).
BOUNCE_INLINE uv exp_xor_v(uv ed, uv en) { return ed ^ en; }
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
BOUNCE_OCT_KERNELS(exp_copy12_stream, exp_xor_v)
BOUNCE_OCT_KERNELS(exp_mul2, exp_mul2_v)
// 32 rays a work-item, streaming (exp_oct32_x2_stream:32:32 is 1024 rays a work-group).
__kernel void exp_oct32_x2_stream(__global const uint* restrict d, __global const uint* restrict n,
                                  __global uint* restrict r) {
    const size_t i = 2 * get_global_id(0);
    __global const uv *dv = (__global const uv*)d, *nv = (__global const uv*)n;
    for (int k = 0; k < 2; ++k) BOUNCE_STREAM_PREFETCH(dv + i + k), BOUNCE_STREAM_PREFETCH(nv + i + k);
    const uv a = reflect_oct32_v(dv[i], nv[i]), b = reflect_oct32_v(dv[i + 1], nv[i + 1]);
    BOUNCE_STREAM_STORE(a, (__global uv*)r, i);
    BOUNCE_STREAM_STORE(b, (__global uv*)r, i + 1);
}
// f32 with its lines prefetched 12 KiB ahead (64 work-items of 192 bytes) instead of 4 KiB.
__kernel void exp_f32_ahead12k(__global const float* restrict d, __global const float* restrict n,
                               __global float* restrict r) {
    const size_t i = get_global_id(0);
    __global const fv *dv = (__global const fv*)d + 3 * i, *nv = (__global const fv*)n + 3 * i;
    for (int k = 0; k < 3; ++k)  // BOUNCE_STREAM_PREFETCH adds 4 KiB (64 fv) to 8 KiB more
        BOUNCE_STREAM_PREFETCH(dv + 128 + k), BOUNCE_STREAM_PREFETCH(nv + 128 + k);
    fv dx, dy, dz, nx, ny, nz, rx, ry, rz, o0, o1, o2;
    BOUNCE_DEINTERLEAVE3(dv[0], dv[1], dv[2], &dx, &dy, &dz);
    BOUNCE_DEINTERLEAVE3(nv[0], nv[1], nv[2], &nx, &ny, &nz);
    reflect_f32_v(dx, dy, dz, nx, ny, nz, &rx, &ry, &rz);
    BOUNCE_INTERLEAVE3(rx, ry, rz, &o0, &o1, &o2);
    __global fv* rv = (__global fv*)r + 3 * i;
    BOUNCE_STREAM_STORE(o0, rv, 0);
    BOUNCE_STREAM_STORE(o1, rv, 1);
    BOUNCE_STREAM_STORE(o2, rv, 2);
}
