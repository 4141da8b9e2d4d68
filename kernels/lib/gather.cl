// Per-lane loads: lane k reads base[idx.sk]. There is no gather instruction in OpenCL C: each is
// 16 scalar loads, so the callers take one load and a broadcast where every lane that matters has
// the same index.
#ifndef BOUNCE_LIB_GATHER_CL
#define BOUNCE_LIB_GATHER_CL

#include "lib/aos.cl"

// Lane k: base[idx.sk] (16 scalar loads; every index must be in bounds).
BOUNCE_INLINE vf gather_vf(__global const float* base, vi idx) {
    return (vf)(base[idx.s0], base[idx.s1], base[idx.s2], base[idx.s3], base[idx.s4], base[idx.s5],
                base[idx.s6], base[idx.s7], base[idx.s8], base[idx.s9], base[idx.sa], base[idx.sb],
                base[idx.sc], base[idx.sd], base[idx.se], base[idx.sf]);
}
BOUNCE_INLINE vi gather_vi(__global const int* base, vi idx) {
    return (vi)(base[idx.s0], base[idx.s1], base[idx.s2], base[idx.s3], base[idx.s4], base[idx.s5],
                base[idx.s6], base[idx.s7], base[idx.s8], base[idx.s9], base[idx.sa], base[idx.sb],
                base[idx.sc], base[idx.sd], base[idx.se], base[idx.sf]);
}
// The same where `uni` says every lane that matters has index i0: one load and a broadcast (16
// hits of a packet mostly share their primitive: the floor, a sphere).
BOUNCE_INLINE vf gather_u(__global const float* base, vi idx, int uni, int i0) {
    return uni ? (vf)base[i0] : gather_vf(base, idx);
}

// 8 consecutive floats at base + idx.sk for each lane k, as 8 component vectors in lane order:
// transpose8x16 on 16 separate 8-float loads (every base + idx.sk + 7 must be in bounds).
BOUNCE_INLINE void gather8x16(__global const float* base, vi idx, vf* out) {
#define BOUNCE_G8(A, B) (vf)(vload8(0, base + idx.A), vload8(0, base + idx.B))
    transpose8x16(BOUNCE_G8(s0, s1), BOUNCE_G8(s2, s3), BOUNCE_G8(s4, s5), BOUNCE_G8(s6, s7),
                  BOUNCE_G8(s8, s9), BOUNCE_G8(sa, sb), BOUNCE_G8(sc, sd), BOUNCE_G8(se, sf), out);
#undef BOUNCE_G8
}

#endif
