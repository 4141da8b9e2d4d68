// 16 lanes in explicit vectors: the type set of every 16-lane kernel and its elementwise helpers.
//
// The 16-lane kernels (the compact and f32 reflect variants, the traversal, the renderer) hold 16
// rays a work-item in float16 vectors. PoCL keeps divergent per-work-item control flow scalar, and
// its pipeline runs LLVM's SLP vectorizer before the work-item loop vectorizer (a vector-typed
// instruction then keeps that loop scalar), so the SIMD width has to come from explicit vector
// types; they map directly to AVX-512 registers. Branches become select and bit operations: PoCL's
// vector builtins fabs, fmax, copysign, any and convert_*_rte are library calls or scalarized.
#ifndef BOUNCE_LIB_LANES_CL
#define BOUNCE_LIB_LANES_CL

#include "common.cl"
#include "shared/types.h"

#if BOUNCE_LANES != 16
#error "the 16-lane kernels hold BOUNCE_LANES rays in float16 vectors"
#endif

typedef float16 vf;
typedef int16 vi;
typedef uint16 vu;

BOUNCE_INLINE vf abs_vf(vf x) { return as_float16(as_uint16(x) & 0x7fffffffu); }
BOUNCE_INLINE vf copysign_vf(vf mag, vf sgn) {
    return as_float16((as_uint16(mag) & 0x7fffffffu) | (as_uint16(sgn) & 0x80000000u));
}
BOUNCE_INLINE vf max_vf(vf a, vf b) { return select(a, b, a < b); }
BOUNCE_INLINE vf dot3_vf(vf ax, vf ay, vf az, vf bx, vf by, vf bz) {
    return fma(az, bz, fma(ay, by, ax * bx));  // the order of common.cl's dot3
}
// a0, a1 or a2 by the masks of index 1 and index 2 (neither: a0).
BOUNCE_INLINE vf sel3(vf a0, vf a1, vf a2, vi m1, vi m2) {
    return select(select(a0, a1, m1), a2, m2);
}
BOUNCE_INLINE vf select3_flip(vf x, vi flip) { return select(x, -x, flip); }

// Any lane set? __builtin_reduce_or compiles to one kortest of the compare mask; PoCL's any()
// builds the same from a tree of shuffles (8 instructions), and it runs at every node.
#if __has_builtin(__builtin_reduce_or)
#define any_v(m) (__builtin_reduce_or(m) != 0)
#define all_v(m) (__builtin_reduce_and(m) != 0)
#else
#define any_v(m) any(m)
#define all_v(m) all(m)
#endif
// Horizontal sum of 16 lanes (once per packet).
BOUNCE_INLINE float hsum_vf(vf x) {
    float8 a = x.lo + x.hi;
    float4 b = a.lo + a.hi;
    float2 c = b.lo + b.hi;
    return c.x + c.y;
}

// The lanes where one of six inputs is Inf or NaN (common.cl's BOUNCE_FINITE_ZERO6).
BOUNCE_INLINE vi not_finite6_vf(vf a, vf b, vf c, vf d, vf e, vf f) {
    const vf z = BOUNCE_FINITE_ZERO6(a, b, c, d, e, f);
    return z != z;
}

#endif
