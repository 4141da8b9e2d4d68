// AoS <-> SoA for 16 records with shuffles (no scalar loop, no scatter): rays of 8 floats, hits
// and paths of 4, packed xyz (and rgb) of 3, each to and from their component vectors in lane
// order. A two-input lane shuffle is one AVX-512 instruction.
#ifndef BOUNCE_LIB_AOS_CL
#define BOUNCE_LIB_AOS_CL

#include "lib/lanes.cl"

#define BOUNCE_SHUF(a, b, ...) __builtin_shufflevector(a, b, __VA_ARGS__)

// 16 rays of 8 floats are 8 float16 in memory order (vector j: rays 2j and 2j+1); three rounds of
// two-input shuffles exchange the vector index bits with the lane bits, and one in-register
// permutation puts the rays in lane order: component c of ray k lands in lane k of out[c].
#define BOUNCE_EVEN2 0, 16, 2, 18, 4, 20, 6, 22, 8, 24, 10, 26, 12, 28, 14, 30
#define BOUNCE_ODD2 1, 17, 3, 19, 5, 21, 7, 23, 9, 25, 11, 27, 13, 29, 15, 31
#define BOUNCE_EVEN4 0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29
#define BOUNCE_ODD4 2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31
#define BOUNCE_EVEN8 0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27
#define BOUNCE_ODD8 4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31
#define BOUNCE_EVEN16 0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23
#define BOUNCE_ODD16 8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31
// 4 floats a record to records in lane order and back (its own inverse on 16 lanes).
#define BOUNCE_AOS4 0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15

// Written out with named values, no arrays: an array of vectors indexed in loops stays in memory,
// and the back end then splits every shuffle into 128-bit pieces through the stack.
#define BOUNCE_PAIR(A, B, X, Y) \
    const vf A = BOUNCE_SHUF(X, Y, BOUNCE_EVEN2), B = BOUNCE_SHUF(X, Y, BOUNCE_ODD2)
#define BOUNCE_QUAD(A, B, X, Y) \
    const vf A = BOUNCE_SHUF(X, Y, BOUNCE_EVEN4), B = BOUNCE_SHUF(X, Y, BOUNCE_ODD4)
#define BOUNCE_OCT(A, B, X, Y) \
    const vf A = BOUNCE_SHUF(X, Y, BOUNCE_EVEN8), B = BOUNCE_SHUF(X, Y, BOUNCE_ODD8)
#define BOUNCE_LANES_OF(X) BOUNCE_SHUF(X, X, 0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15)
// 16 records of 8 floats held two a vector (i0 = records 0 and 1, ...) to their 8 components in
// lane order.
BOUNCE_INLINE void transpose8x16(vf i0, vf i1, vf i2, vf i3, vf i4, vf i5, vf i6, vf i7, vf* out) {
    BOUNCE_PAIR(a0, a1, i0, i1);
    BOUNCE_PAIR(a2, a3, i2, i3);
    BOUNCE_PAIR(a4, a5, i4, i5);
    BOUNCE_PAIR(a6, a7, i6, i7);
    BOUNCE_QUAD(b0, b2, a0, a2);
    BOUNCE_QUAD(b1, b3, a1, a3);
    BOUNCE_QUAD(b4, b6, a4, a6);
    BOUNCE_QUAD(b5, b7, a5, a7);
    BOUNCE_OCT(c0, c4, b0, b4);
    BOUNCE_OCT(c1, c5, b1, b5);
    BOUNCE_OCT(c2, c6, b2, b6);
    BOUNCE_OCT(c3, c7, b3, b7);
    out[0] = BOUNCE_LANES_OF(c0), out[1] = BOUNCE_LANES_OF(c1), out[2] = BOUNCE_LANES_OF(c2);
    out[3] = BOUNCE_LANES_OF(c3), out[4] = BOUNCE_LANES_OF(c4), out[5] = BOUNCE_LANES_OF(c5);
    out[6] = BOUNCE_LANES_OF(c6), out[7] = BOUNCE_LANES_OF(c7);
}
BOUNCE_INLINE void load_rays16(__global const float* p, vf* out) {
    transpose8x16(vload16(0, p), vload16(1, p), vload16(2, p), vload16(3, p), vload16(4, p),
                  vload16(5, p), vload16(6, p), vload16(7, p), out);
}

// The inverse of load_rays16: eight component vectors to 16 rays of 8 floats (the same three
// rounds of shuffles, each its own inverse, after the inverse of the lane permutation), at a
// 64-byte aligned p.
#define BOUNCE_UNLANES(X) BOUNCE_SHUF(X, X, 0, 2, 4, 6, 8, 10, 12, 14, 1, 3, 5, 7, 9, 11, 13, 15)
BOUNCE_INLINE void store_rays16(__global float* p, vf ox, vf oy, vf oz, vf tmin, vf dx, vf dy,
                                vf dz, vf tmax) {
    const vf c0 = BOUNCE_UNLANES(ox), c1 = BOUNCE_UNLANES(oy), c2 = BOUNCE_UNLANES(oz);
    const vf c3 = BOUNCE_UNLANES(tmin), c4 = BOUNCE_UNLANES(dx), c5 = BOUNCE_UNLANES(dy);
    const vf c6 = BOUNCE_UNLANES(dz), c7 = BOUNCE_UNLANES(tmax);
    BOUNCE_OCT(b0, b4, c0, c4);
    BOUNCE_OCT(b1, b5, c1, c5);
    BOUNCE_OCT(b2, b6, c2, c6);
    BOUNCE_OCT(b3, b7, c3, c7);
    BOUNCE_QUAD(a0, a2, b0, b2);
    BOUNCE_QUAD(a1, a3, b1, b3);
    BOUNCE_QUAD(a4, a6, b4, b6);
    BOUNCE_QUAD(a5, a7, b5, b7);
    BOUNCE_PAIR(i0, i1, a0, a1);
    BOUNCE_PAIR(i2, i3, a2, a3);
    BOUNCE_PAIR(i4, i5, a4, a5);
    BOUNCE_PAIR(i6, i7, a6, a7);
    // Streaming stores (p is 64-byte aligned: 16 rays from a multiple of 16): the rays are read
    // back by the next kernel only after hundreds of MB of other traffic.
    __global vf* q = (__global vf*)p;
    __builtin_nontemporal_store(i0, q), __builtin_nontemporal_store(i1, q + 1);
    __builtin_nontemporal_store(i2, q + 2), __builtin_nontemporal_store(i3, q + 3);
    __builtin_nontemporal_store(i4, q + 4), __builtin_nontemporal_store(i5, q + 5);
    __builtin_nontemporal_store(i6, q + 6), __builtin_nontemporal_store(i7, q + 7);
}

// Four component vectors (a hit's t, prim, u, v; a path's throughput and pixel) to 16 records of
// 4 floats.
BOUNCE_INLINE void store_hits16(__global float* p, vf h0, vf h1, vf h2, vf h3) {
    const vf a0 = BOUNCE_SHUF(h0, h1, BOUNCE_EVEN8), a1 = BOUNCE_SHUF(h0, h1, BOUNCE_ODD8);
    const vf a2 = BOUNCE_SHUF(h2, h3, BOUNCE_EVEN8), a3 = BOUNCE_SHUF(h2, h3, BOUNCE_ODD8);
    const vf b0 = BOUNCE_SHUF(a0, a2, BOUNCE_EVEN16), b2 = BOUNCE_SHUF(a0, a2, BOUNCE_ODD16);
    const vf b1 = BOUNCE_SHUF(a1, a3, BOUNCE_EVEN16), b3 = BOUNCE_SHUF(a1, a3, BOUNCE_ODD16);
    vstore16(BOUNCE_SHUF(b0, b0, BOUNCE_AOS4), 0, p);
    vstore16(BOUNCE_SHUF(b1, b1, BOUNCE_AOS4), 1, p);
    vstore16(BOUNCE_SHUF(b2, b2, BOUNCE_AOS4), 2, p);
    vstore16(BOUNCE_SHUF(b3, b3, BOUNCE_AOS4), 3, p);
}

// 16 records of 4 floats (hits, render paths) to their four components in lane order: the
// inverse of store_hits16.
#define BOUNCE_LO4 0, 1, 2, 3, 16, 17, 18, 19, 4, 5, 6, 7, 20, 21, 22, 23
#define BOUNCE_HI4 8, 9, 10, 11, 24, 25, 26, 27, 12, 13, 14, 15, 28, 29, 30, 31
#define BOUNCE_LO8 0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23
#define BOUNCE_HI8 8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31
BOUNCE_INLINE void load_quads16(__global const float* p, vf* h) {
    const vf b0 = BOUNCE_SHUF(vload16(0, p), vload16(0, p), BOUNCE_AOS4);
    const vf b1 = BOUNCE_SHUF(vload16(1, p), vload16(1, p), BOUNCE_AOS4);
    const vf b2 = BOUNCE_SHUF(vload16(2, p), vload16(2, p), BOUNCE_AOS4);
    const vf b3 = BOUNCE_SHUF(vload16(3, p), vload16(3, p), BOUNCE_AOS4);
    const vf p01 = BOUNCE_SHUF(b0, b1, BOUNCE_LO4), q01 = BOUNCE_SHUF(b2, b3, BOUNCE_LO4);
    const vf p23 = BOUNCE_SHUF(b0, b1, BOUNCE_HI4), q23 = BOUNCE_SHUF(b2, b3, BOUNCE_HI4);
    h[0] = BOUNCE_SHUF(p01, q01, BOUNCE_LO8), h[1] = BOUNCE_SHUF(p01, q01, BOUNCE_HI8);
    h[2] = BOUNCE_SHUF(p23, q23, BOUNCE_LO8), h[3] = BOUNCE_SHUF(p23, q23, BOUNCE_HI8);
}

// Packed triples, 16 of them: 48 floats as three float16 in memory order, (de)interleaved to and
// from their three components (x y z x y z ...; the renderer's r g b). The shuffle index 0 in a
// first round marks a lane that the second round replaces.
BOUNCE_INLINE void deinterleave3_vf(vf a, vf b, vf c, vf* x, vf* y, vf* z) {
    const vf ax = BOUNCE_SHUF(a, b, 0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 0, 0, 0, 0, 0);
    const vf ay = BOUNCE_SHUF(a, b, 1, 4, 7, 10, 13, 16, 19, 22, 25, 28, 31, 0, 0, 0, 0, 0);
    const vf az = BOUNCE_SHUF(a, b, 2, 5, 8, 11, 14, 17, 20, 23, 26, 29, 0, 0, 0, 0, 0, 0);
    *x = BOUNCE_SHUF(ax, c, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 17, 20, 23, 26, 29);
    *y = BOUNCE_SHUF(ay, c, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 18, 21, 24, 27, 30);
    *z = BOUNCE_SHUF(az, c, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 19, 22, 25, 28, 31);
}
BOUNCE_INLINE void interleave3_vf(vf x, vf y, vf z, vf* o) {
    const vf a = BOUNCE_SHUF(x, y, 0, 16, 0, 1, 17, 0, 2, 18, 0, 3, 19, 0, 4, 20, 0, 5);
    const vf b = BOUNCE_SHUF(x, y, 21, 0, 6, 22, 0, 7, 23, 0, 8, 24, 0, 9, 25, 0, 10, 26);
    const vf c = BOUNCE_SHUF(x, y, 0, 11, 27, 0, 12, 28, 0, 13, 29, 0, 14, 30, 0, 15, 31, 0);
    o[0] = BOUNCE_SHUF(a, z, 0, 1, 16, 3, 4, 17, 6, 7, 18, 9, 10, 19, 12, 13, 20, 15);
    o[1] = BOUNCE_SHUF(b, z, 0, 21, 2, 3, 22, 5, 6, 23, 8, 9, 24, 11, 12, 25, 14, 15);
    o[2] = BOUNCE_SHUF(c, z, 26, 1, 2, 27, 4, 5, 28, 7, 8, 29, 10, 11, 30, 13, 14, 31);
}

#endif
