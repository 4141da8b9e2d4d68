// Compact storage for the reflect kernels: IEEE half (f16) and 32-bit octahedral unit vectors
// (oct32). The scalar definitions, which these reproduce bit for bit, are in
// src/bounce/reference.hpp.
//
// These kernels are written 16 rays to a work-item with explicit vector types. PoCL's work-item
// vectorizer is defeated here: its pipeline runs LLVM's SLP vectorizer on the work-group function
// before the loop vectorizer, SLP pairs the identical decode chains of D and N into 2-wide vectors,
// and a vector-typed instruction keeps the work-item loop scalar (measured: 94 Mrays/s for a
// one-ray f16 kernel). Explicit vectors map directly to AVX-512 registers. Every operation is
// integer bit work, select, or a plain float operation: PoCL's vector builtins (fabs, fmax,
// convert_*_rte, vstore16 of shorts) are library calls or scalarized, so they are avoided.
#ifndef BOUNCE_STORAGE_CL
#define BOUNCE_STORAGE_CL

#include "common.cl"

#define BOUNCE_VF 16
typedef float16 fv;
typedef uint16 uv;
typedef int16 iv;

BOUNCE_INLINE fv abs_v(fv x) { return as_float16(as_uint16(x) & 0x7fffffffu); }
BOUNCE_INLINE fv max_v(fv a, fv b) { return select(a, b, a < b); }
// Round to nearest even for |x| < 2^22, by adding and removing 1.5 * 2^23.
BOUNCE_INLINE iv rint_v(fv x) {
    const fv magic = 0x1.8p23f;
    return as_int16(x + magic) - as_int16(magic);
}

// ---- oct32
// --------------------------------------------------------------------------------------- In units
// of 1/32767, as ref::oct_decode and ref::oct_project: the octahedron |x| + |y| + |z| = 32767.
#define BOUNCE_OCT_SCALE 32767.0f
BOUNCE_INLINE fv snorm16_v(uv b) {
    const iv s = as_int16(b << 16) >> 16;  // sign-extend the low half-word
    return max_v(convert_float16(s), (fv)(-BOUNCE_OCT_SCALE));
}
BOUNCE_INLINE void oct_decode_v(uv e, fv* x, fv* y, fv* z) {
    fv u = snorm16_v(e & 0xffffu), v = snorm16_v(e >> 16);
    const fv w = BOUNCE_OCT_SCALE - abs_v(u) - abs_v(v);
    const fv t = max_v(-w, (fv)(0.0f));
    u += select(t, -t, u >= 0.0f);
    v += select(t, -t, v >= 0.0f);
    *x = u;
    *y = v;
    *z = w;
}
BOUNCE_INLINE fv copysign_v(fv mag, fv sign) {
    return as_float16(as_uint16(mag) | (as_uint16(sign) & 0x80000000u));  // mag >= 0
}
BOUNCE_INLINE uv oct_encode_v(fv x, fv y, fv z) {
    const fv scale = BOUNCE_OCT_SCALE / (abs_v(x) + abs_v(y) + abs_v(z));
    fv u = x * scale, v = y * scale;
    const fv fu = copysign_v(BOUNCE_OCT_SCALE - abs_v(v), u),
             fw = copysign_v(BOUNCE_OCT_SCALE - abs_v(u), v);
    const iv lower = z < 0.0f;
    u = select(u, fu, lower);
    v = select(v, fw, lower);
    return (as_uint16(rint_v(u)) & 0xffffu) | (as_uint16(rint_v(v)) << 16);
}

#endif
