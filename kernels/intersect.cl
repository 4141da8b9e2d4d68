// Batch ray intersection: closest-hit and any-hit queries against spheres, infinite planes and
// watertight triangles through a BVH, the surface point of each hit, and mirror-reflected secondary
// rays spawned robustly from it. Host wrapper: src/bounce/geometry/intersect.cpp; the BVH layout:
// src/bounce/geometry/bvh.hpp; the formulas, letter for letter, and their error bounds: docs/ACCURACY.md
// (sections "Ray/sphere", "Ray/plane", "Ray/triangle", "Surface points and secondary rays"); the
// scalar references: src/bounce/reference/reference.hpp.
//
// Program options (one program per scene, so that a sphere-only scene carries no triangle code):
//   BOUNCE_HAS_SPHERES, BOUNCE_HAS_TRIANGLES  primitive types inside the BVH
//   BOUNCE_HAS_PLANES                         infinite planes, tested beside the BVH
//   BOUNCE_COUNT (development only)           each hit's (u, v) become the packet's node visits
//                                             and primitive tests
//
// Traversal is by packets: one work-item traces 16 consecutive rays held in float16 vectors (the
// caller orders coherent rays so that 16 neighbours are consecutive, e.g. 4x4 pixel tiles). One
// node fetch then serves 16 rays, and every box and primitive test is a handful of AVX-512
// instructions. PoCL keeps divergent per-work-item control flow scalar, so the SIMD width has to
// come from explicit vector types; a dead lane (missed, finished, or invalid) has tmax < tmin and
// fails every test.
//
// Data (all float arrays; ints stored as their bits):
//   nodes     32 floats a 4-wide node: child boxes 0..3 (lo xyz, hi xyz each), child refs 0..3,
//             the visit orders of the 8 direction octants (2 words), 0, 0 (src/bounce/geometry/bvh.hpp
//             Bvh4Node)
//   records   BOUNCE_RECORD_FLOATS a BVH primitive slot, in leaf order:
//               triangle: v0 xyz, v1 xyz, v2 xyz, prim, type = 1, 0
//               sphere:   center xyz, radius, 0 x5, prim, type = 0, 0
//             12 floats with spheres; 10 in triangle-only programs (v0 xyz, v1 xyz, v2 xyz, prim:
//             no type word), so that a 4-triangle leaf takes 160 bytes instead of 192: the
//             leaf's first record load was the traversal's largest wait on the 2M-triangle mesh
//   leaves    what the intersect kernels read in place of the records in triangle-only programs
//             (BOUNCE_LEAF_VERTICES; src/bounce/geometry/intersect.cpp shared_vertex_leaves), one block
//             per leaf, 4-float aligned, which the leaf references name (first = the block's
//             offset in units of 4 floats): m, the number of distinct vertices (equal bits); per
//             triangle a word with its vertices' offsets 3 i into the vertex list in bytes 0, 1, 2
//             (v0, v1, v2); the m vertices xyz; the triangles' prim ids; in slot order. The
//             surface kernels read the records (by slot) in every program.
//   planes    16 floats a plane: point xyz, normal xyz, Duff basis b1 xyz, b2 xyz, prim, 0, 0, 0
//   slots     per global prim id: its record slot, or BOUNCE_PLANE_BIT | plane index
#include "common.cl"

#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif

typedef float16 vf;
typedef int16 vi;
typedef uint16 vu;

#define BOUNCE_LEAF_BIT 0x80000000u
#define BOUNCE_LEAF_SHIFT 27
#define BOUNCE_LEAF_FIRST_MASK 0x07ffffffu
// The traversal stack: 3 entries a level of the 4-wide tree, whose depth is at most the binary
// tree's (<= 64, checked by the builder): src/bounce/geometry/bvh.hpp kBvh4MaxStack.
#define BOUNCE_STACK 193
#define BOUNCE_PLANE_BIT 0x80000000u
#define BOUNCE_TYPE_SPHERE 0
#define BOUNCE_TYPE_TRIANGLE 1
// Floats a record (src/bounce/geometry/intersect.cpp passes the same count) and its type test.
#ifdef BOUNCE_HAS_SPHERES
#define BOUNCE_RECORD 12
#define BOUNCE_IS_SPHERE(r) (as_int((r)[10]) == BOUNCE_TYPE_SPHERE)
#else
#define BOUNCE_RECORD 10
#define BOUNCE_IS_SPHERE(r) 0
#endif

// gamma(n) = n eps / (1 - n eps), eps = 2^-24 (pbrt-v4 util/float.h), evaluated in float at
// compile time by the front end: every use is a constant.
#define BOUNCE_EPS 0x1p-24f
#define BOUNCE_GAMMA(n) (((float)(n)*BOUNCE_EPS) / (1.0f - (float)(n)*BOUNCE_EPS))

// ---- vector helpers (bit operations and select: PoCL's fabs/fmax/copysign are library calls) ---
BOUNCE_INLINE vf abs_vf(vf x) { return as_float16(as_uint16(x) & 0x7fffffffu); }
BOUNCE_INLINE vf copysign_vf(vf mag, vf sgn) {
    return as_float16((as_uint16(mag) & 0x7fffffffu) | (as_uint16(sgn) & 0x80000000u));
}
BOUNCE_INLINE vf max_vf(vf a, vf b) { return select(a, b, a < b); }
BOUNCE_INLINE vf dot3_vf(vf ax, vf ay, vf az, vf bx, vf by, vf bz) {
    return fma(az, bz, fma(ay, by, ax * bx));  // the order of common.cl's dot3
}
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
BOUNCE_INLINE float abs_f(float x) { return as_float(as_uint(x) & 0x7fffffffu); }

// ---- AoS <-> SoA for 16 rays with shuffles (no scalar loop, no scatter) ----------------------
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
#define BOUNCE_SHUF(a, b, ...) __builtin_shufflevector(a, b, __VA_ARGS__)

// Written out with named values, no arrays: an array of vectors indexed in loops stays in memory,
// and the back end then splits every shuffle into 128-bit pieces through the stack.
#define BOUNCE_PAIR(A, B, X, Y) \
    const vf A = BOUNCE_SHUF(X, Y, BOUNCE_EVEN2), B = BOUNCE_SHUF(X, Y, BOUNCE_ODD2)
#define BOUNCE_QUAD(A, B, X, Y) \
    const vf A = BOUNCE_SHUF(X, Y, BOUNCE_EVEN4), B = BOUNCE_SHUF(X, Y, BOUNCE_ODD4)
#define BOUNCE_OCT(A, B, X, Y) \
    const vf A = BOUNCE_SHUF(X, Y, BOUNCE_EVEN8), B = BOUNCE_SHUF(X, Y, BOUNCE_ODD8)
#define BOUNCE_LANES(X) BOUNCE_SHUF(X, X, 0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15)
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
    out[0] = BOUNCE_LANES(c0), out[1] = BOUNCE_LANES(c1), out[2] = BOUNCE_LANES(c2);
    out[3] = BOUNCE_LANES(c3), out[4] = BOUNCE_LANES(c4), out[5] = BOUNCE_LANES(c5);
    out[6] = BOUNCE_LANES(c6), out[7] = BOUNCE_LANES(c7);
}
BOUNCE_INLINE void load_rays16(__global const float* p, vf* out) {
    transpose8x16(vload16(0, p), vload16(1, p), vload16(2, p), vload16(3, p), vload16(4, p),
                  vload16(5, p), vload16(6, p), vload16(7, p), out);
}

// The inverse for hits: four component vectors (t, prim, u, v) to 16 records of 4 floats.
BOUNCE_INLINE void store_hits16(__global float* p, vf h0, vf h1, vf h2, vf h3) {
    const vf a0 = BOUNCE_SHUF(h0, h1, BOUNCE_EVEN8), a1 = BOUNCE_SHUF(h0, h1, BOUNCE_ODD8);
    const vf a2 = BOUNCE_SHUF(h2, h3, BOUNCE_EVEN8), a3 = BOUNCE_SHUF(h2, h3, BOUNCE_ODD8);
    const vf b0 = BOUNCE_SHUF(a0, a2, BOUNCE_EVEN16), b2 = BOUNCE_SHUF(a0, a2, BOUNCE_ODD16);
    const vf b1 = BOUNCE_SHUF(a1, a3, BOUNCE_EVEN16), b3 = BOUNCE_SHUF(a1, a3, BOUNCE_ODD16);
#define BOUNCE_AOS4 0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15
    vstore16(BOUNCE_SHUF(b0, b0, BOUNCE_AOS4), 0, p);
    vstore16(BOUNCE_SHUF(b1, b1, BOUNCE_AOS4), 1, p);
    vstore16(BOUNCE_SHUF(b2, b2, BOUNCE_AOS4), 2, p);
    vstore16(BOUNCE_SHUF(b3, b3, BOUNCE_AOS4), 3, p);
}

// ---- the state of a packet of 16 rays --------------------------------------------------------
typedef struct {
    vf ox, oy, oz, dx, dy, dz;
    vf ix, iy, iz;  // 1/d, correctly rounded (the slab test's bound assumes it)
    vf tmin;
    vf tlim;  // the far end of the interval still searched: best t (closest), or -1 once done (any)
    vf t;     // the best hit so far (+inf when none)
    vi prim;  // its global prim id (INT_MAX when none: every real id is smaller)
    vf u, v;
#ifdef BOUNCE_COUNT
    int n_nodes, n_prims;  // development counters, stored in place of (u, v)
#endif
    // Bit a: the packet mostly travels towards -a (visit child 1 first). A mask, not an array: a
    // dynamically indexed array would keep the whole struct in memory instead of registers.
    int order;
    int shared_origin;  // every live lane has lane 0's origin
    // shared_origin and every live lane has lane 0's direction signs: the slab planes nearest and
    // farthest are the same for all lanes (offsets 0 = lo, 3 = hi into a child box).
    int fast_slab, near_x, near_y, near_z;
    // With a shared origin: lane 0's origin repeated (x, y, z, x, ...) over a node's 24 box
    // floats, so that one vector subtraction gives every plane's b - o (the scalar's rounding).
    vf o16;
    float8 o8;
#ifdef BOUNCE_HAS_TRIANGLES
    // Watertight test (Woop et al. 2013): per lane the axis kz of the largest |d|, kx and ky after
    // it (swapped when d[kz] < 0 to keep the winding), as selection masks, and the shear.
    vi kx1, kx2, ky1, ky2, kz1, kz2;  // k == 1, k == 2 (else 0)
    vf okx, oky, okz;                 // the origin permuted
    vf sx, sy, sz;                    // Sx = d[kx]/d[kz], Sy = d[ky]/d[kz], Sz = 1/d[kz]
    int uniform;                      // every live lane has the same (kx, ky, kz): scalar indices
    int ikx, iky, ikz;
#endif
} Packet;

BOUNCE_INLINE vf sel3(vf a0, vf a1, vf a2, vi m1, vi m2) {
    return select(select(a0, a1, m1), a2, m2);
}

// Sets up the packet of 16 rays c (origin, tmin, direction, tmax as in a Ray; lanes at or past
// `count` are dead): the batch kernels' packet_load, and the renderer's shadow rays traced where
// render_shade made them (kernels/render.cl).
BOUNCE_INLINE void packet_init(const vf* c, uint count, Packet* p) {
    const vf ox = c[0], oy = c[1], oz = c[2], tmin = c[3], dx = c[4], dy = c[5], dz = c[6],
             tmax = c[7];
    const vi lane = (vi)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    // A ray is traced when its origin and direction are finite, the direction is not zero, and
    // tmin <= tmax (false for a NaN); tmax may be +inf. Any other ray is a miss.
    // Finite: 0 * x is +-0 for finite x and NaN for Inf or NaN, and a sum of signed zeros cannot
    // overflow (common.cl's all_finite6), as float operations: integer bit tests on 16 lanes
    // come out as 256-bit packing sequences.
    const vf z = ((0.0f * ox + 0.0f * oy) + (0.0f * oz + 0.0f * dx)) + (0.0f * dy + 0.0f * dz);
    const vi ok = (z == 0.0f) & (tmin <= tmax) & ((dx != 0.0f) | (dy != 0.0f) | (dz != 0.0f)) &
                  (lane < (vi)(int)count);
    p->ox = select((vf)0.0f, ox, ok);
    p->oy = select((vf)0.0f, oy, ok);
    p->oz = select((vf)0.0f, oz, ok);
    p->dx = select((vf)0.0f, dx, ok);
    p->dy = select((vf)0.0f, dy, ok);
    p->dz = select((vf)1.0f, dz, ok);
    p->tmin = select((vf)0.0f, tmin, ok);
    p->tlim = select((vf)-1.0f, tmax, ok);
    p->ix = 1.0f / p->dx;
    p->iy = 1.0f / p->dy;
    p->iz = 1.0f / p->dz;
    p->t = (vf)INFINITY;
    p->prim = (vi)INT_MAX;
    p->u = (vf)0.0f;
    p->v = (vf)0.0f;
    const vi live0 = p->tmin <= p->tlim;
    p->shared_origin =
        all_v(((p->ox == p->ox.s0) & (p->oy == p->oy.s0) & (p->oz == p->oz.s0)) | ~live0);
    const vi sgn =
        ((as_int16(p->ix) < 0) & 1) | ((as_int16(p->iy) < 0) & 2) | ((as_int16(p->iz) < 0) & 4);
    const int sgn0 = sgn.s0;
    p->fast_slab = p->shared_origin && live0.s0 && all_v((sgn == (vi)sgn0) | ~live0);
    p->near_x = (sgn0 & 1) ? 3 : 0, p->near_y = (sgn0 & 2) ? 3 : 0, p->near_z = (sgn0 & 4) ? 3 : 0;
    const float o0 = p->ox.s0, o1 = p->oy.s0, o2 = p->oz.s0;
    p->o16 = (vf)(o0, o1, o2, o0, o1, o2, o0, o1, o2, o0, o1, o2, o0, o1, o2, o0);
    p->o8 = (float8)(o1, o2, o0, o1, o2, o0, o1, o2);
    p->order =
        (hsum_vf(p->dx) < 0.0f) | (hsum_vf(p->dy) < 0.0f) << 1 | (hsum_vf(p->dz) < 0.0f) << 2;
}

// Loads 16 rays starting at ray `first` (lanes at or past `count` are dead) and sets up the packet.
BOUNCE_INLINE void packet_load(__global const float* rays, uint first, uint count, Packet* p) {
    vf c[8];
    if (count >= 16) {
        load_rays16(rays + 8 * first, c);
    } else {
        float a[8][16];
        for (int k = 0; k < 16; ++k) {
            const uint i = first + min((uint)k, count - 1u);
            for (int j = 0; j < 8; ++j) a[j][k] = rays[8 * i + j];
        }
        c[0] = vload16(0, a[0]), c[1] = vload16(0, a[1]), c[2] = vload16(0, a[2]);
        c[3] = vload16(0, a[3]), c[4] = vload16(0, a[4]), c[5] = vload16(0, a[5]);
        c[6] = vload16(0, a[6]), c[7] = vload16(0, a[7]);
    }
    packet_init(c, count, p);
}

#ifdef BOUNCE_HAS_TRIANGLES
// The watertight test's per-ray setup, done once before the traversal. Not lazily at the first
// triangle: the fields set conditionally inside the traversal loop were written back to memory at
// every node visit (about 20 zmm stores a node, perf annotate), more than the three divisions cost.
BOUNCE_INLINE void woop_setup(Packet* p) {
    const vf ax = abs_vf(p->dx), ay = abs_vf(p->dy), az = abs_vf(p->dz);
    // kz = argmax |d|, ties to the lower axis.
    const vi z0 = (ax >= ay) & (ax >= az), z1 = ~z0 & (ay >= az), z2 = ~z0 & ~z1;
    vi kz = select(select((vi)2, (vi)1, z1), (vi)0, z0);
    vi kx = select(kz + 1, (vi)0, kz == 2);
    vi ky = select(kx + 1, (vi)0, kx == 2);
    const vf dkz = sel3(p->dx, p->dy, p->dz, z1, z2);
    const vi swap = as_int16(dkz) < 0;
    const vi tkx = kx;
    kx = select(kx, ky, swap);
    ky = select(ky, tkx, swap);
    p->kx1 = kx == 1, p->kx2 = kx == 2;
    p->ky1 = ky == 1, p->ky2 = ky == 2;
    p->kz1 = kz == 1, p->kz2 = kz == 2;
    p->okx = sel3(p->ox, p->oy, p->oz, p->kx1, p->kx2);
    p->oky = sel3(p->ox, p->oy, p->oz, p->ky1, p->ky2);
    p->okz = sel3(p->ox, p->oy, p->oz, p->kz1, p->kz2);
    const vf dkx = sel3(p->dx, p->dy, p->dz, p->kx1, p->kx2);
    const vf dky = sel3(p->dx, p->dy, p->dz, p->ky1, p->ky2);
    p->sx = dkx / dkz;
    p->sy = dky / dkz;
    p->sz = 1.0f / dkz;
    // Uniform when every live lane agrees with lane 0's (kx, ky, kz) (dead lanes may differ: they
    // cannot hit whatever their permutation).
    const vi live = p->tmin <= p->tlim;
    const vi code = kx + 4 * ky + 16 * kz;
    const int c0 = code.s0;
    const vi same = (code == (vi)c0) | ~live;
    p->uniform = all_v(same) && live.s0;
    p->ikx = c0 & 3;
    p->iky = (c0 >> 2) & 3;
    p->ikz = (c0 >> 4) & 3;
}
#endif

// Is lane i's candidate t better than its best? Inside [tmin, tlim], and on equal t the smaller
// prim id wins, so that the closest hit does not depend on the traversal order.
BOUNCE_INLINE vi better(const Packet* p, vf t, int prim) {
    // A hit needs a finite t: a ray parallel to a plane divides by 0, and with tmax = +inf (or
    // tmin = -inf) the interval alone would take t = +-inf.
    return (t >= p->tmin) & (abs_vf(t) < INFINITY) &
           ((t < p->tlim) | ((t == p->tlim) & ((vi)prim < p->prim)));
}

// Records the hits of mask `take`. Any-hit queries retire those lanes (tlim = -1 < tmin).
BOUNCE_INLINE void accept(Packet* p, vi take, vf t, int prim, vf u, vf v, int any_hit) {
    p->t = select(p->t, t, take);
    p->prim = select(p->prim, (vi)prim, take);
    p->u = select(p->u, u, take);
    p->v = select(p->v, v, take);
    p->tlim = select(p->tlim, any_hit ? (vf)-INFINITY : t, take);
    // An any-hit lane is done: tmin = +inf > tlim = -inf whatever its tmin was.
    if (any_hit) p->tmin = select(p->tmin, (vf)INFINITY, take);
}

// The ray's [tmin, tlim] clipped by the three slabs' near and far t, the far end enlarged by
// 1 + 2 gamma(3) (pbrt-v4) so that rounding never loses a box the ray touches.
BOUNCE_INLINE vi slab_interval(const Packet* p, vf nx, vf fx, vf ny, vf fy, vf nz, vf fz,
                              vf* entry) {
    vf t0 = p->tmin, t1 = p->tlim;
    t0 = select(t0, nx, nx > t0);
    t0 = select(t0, ny, ny > t0);
    t0 = select(t0, nz, nz > t0);
    t1 = select(t1, fx, fx < t1);
    t1 = select(t1, fy, fy < t1);
    t1 = select(t1, fz, fz < t1);
    const vi in = t0 <= t1 * (1.0f + 2.0f * BOUNCE_GAMMA(3));
    *entry = select((vf)INFINITY, t0, in);
    return in;
}

// ---- slab test (pbrt-v4 Bounds3::IntersectP) ------------------------------------------------
// Per axis t = (b - o) * (1/d) for both planes; the near one is chosen by the direction's sign,
// not by comparing the values, so that a NaN (0 * inf: the origin on a slab plane with d parallel
// to it) stands where it belongs and is then ignored by the comparisons: such a ray lies in the
// box's face and counts as inside. The far end is enlarged by 1 + 2 gamma(3) (pbrt-v4 §6.8.2), so
// that rounding never loses a box the ray touches.
// Returns the lanes that enter the box; *entry gets their entry t (+inf for the others), which the
// stack keeps so that a subtree popped after closer hits were found can be skipped unopened.
// With a shared origin (a camera's packet) the differences b - o are scalars: the same roundings.
BOUNCE_INLINE vi slab(const Packet* p, __global const float* b, vf* entry) {
    if (p->fast_slab) {
        // The same roundings as below, with the planes picked once per packet.
        const float ox = p->ox.s0, oy = p->oy.s0, oz = p->oz.s0;
        const vf nx = (b[p->near_x] - ox) * p->ix, fx = (b[3 - p->near_x] - ox) * p->ix;
        const vf ny = (b[1 + p->near_y] - oy) * p->iy, fy = (b[4 - p->near_y] - oy) * p->iy;
        const vf nz = (b[2 + p->near_z] - oz) * p->iz, fz = (b[5 - p->near_z] - oz) * p->iz;
        return slab_interval(p, nx, fx, ny, fy, nz, fz, entry);
    }
    vf lx, hx, ly, hy, lz, hz;
    if (p->shared_origin) {
        const float ox = p->ox.s0, oy = p->oy.s0, oz = p->oz.s0;
        lx = (b[0] - ox) * p->ix, hx = (b[3] - ox) * p->ix;
        ly = (b[1] - oy) * p->iy, hy = (b[4] - oy) * p->iy;
        lz = (b[2] - oz) * p->iz, hz = (b[5] - oz) * p->iz;
    } else {
        lx = (b[0] - p->ox) * p->ix, hx = (b[3] - p->ox) * p->ix;
        ly = (b[1] - p->oy) * p->iy, hy = (b[4] - p->oy) * p->iy;
        lz = (b[2] - p->oz) * p->iz, hz = (b[5] - p->oz) * p->iz;
    }
    // The sign bit of 1/d is that of d (1/-0 = -inf): one mask move from a register already loaded.
    const vi sx = as_int16(p->ix) < 0, sy = as_int16(p->iy) < 0, sz = as_int16(p->iz) < 0;
    const vf nx = select(lx, hx, sx), fx = select(hx, lx, sx);
    const vf ny = select(ly, hy, sy), fy = select(hy, ly, sy);
    const vf nz = select(lz, hz, sz), fz = select(hz, lz, sz);
    return slab_interval(p, nx, fx, ny, fy, nz, fz, entry);
}

// The same for a packet with a shared origin, from the differences d = b - o of a box's planes
// (lo xyz, hi xyz): the same roundings as slab()'s shared-origin paths.
BOUNCE_INLINE vi slab_shared(const Packet* p, const float* d, vf* entry) {
    if (p->fast_slab) {
        const vf nx = d[p->near_x] * p->ix, fx = d[3 - p->near_x] * p->ix;
        const vf ny = d[1 + p->near_y] * p->iy, fy = d[4 - p->near_y] * p->iy;
        const vf nz = d[2 + p->near_z] * p->iz, fz = d[5 - p->near_z] * p->iz;
        return slab_interval(p, nx, fx, ny, fy, nz, fz, entry);
    }
    const vf lx = d[0] * p->ix, hx = d[3] * p->ix;
    const vf ly = d[1] * p->iy, hy = d[4] * p->iy;
    const vf lz = d[2] * p->iz, hz = d[5] * p->iz;
    const vi sx = as_int16(p->ix) < 0, sy = as_int16(p->iy) < 0, sz = as_int16(p->iz) < 0;
    const vf nx = select(lx, hx, sx), fx = select(hx, lx, sx);
    const vf ny = select(ly, hy, sy), fy = select(hy, ly, sy);
    const vf nz = select(lz, hz, sz), fz = select(hz, lz, sz);
    return slab_interval(p, nx, fx, ny, fy, nz, fz, entry);
}

#ifdef BOUNCE_HAS_SPHERES
// ---- sphere (Haines, Guenther, Akenine-Moeller, Ray Tracing Gems ch. 7) --------------------
// f = o - c; a = d.d; bh = f.d; v = f - (bh/a) d; delta = r^2 - v.v (the discriminant over 4a,
// from the closest-approach vector: no cancellation of b^2 - 4ac); c = f.f - r^2;
// q = -(bh + sign(bh) sqrt(a delta)); t0 = c/q, t1 = q/a (both roots without cancellation).
BOUNCE_INLINE void sphere_test(Packet* p, __global const float* r, vf inv_a, vf sqrt_a,
                               int any_hit) {
    const float rad = r[3], r2 = rad * rad;
    const int prim = as_int(r[9]);
    const vf fx = p->ox - r[0], fy = p->oy - r[1], fz = p->oz - r[2];
    const vf bh = dot3_vf(fx, fy, fz, p->dx, p->dy, p->dz);
    const vf s = bh * inv_a;
    const vf vx = fx - s * p->dx, vy = fy - s * p->dy, vz = fz - s * p->dz;
    const vf delta = r2 - dot3_vf(vx, vy, vz, vx, vy, vz);
    const vi ok = (delta >= 0.0f) & (p->tmin <= p->tlim);
    if (!any_v(ok)) return;
#ifdef cl_khr_fp64
    // c = |o - c|^2 - r^2 cancels for an origin on the sphere (every secondary ray): in float the
    // rounding of o - c alone is eps |f|^2, enough to flip the sign of c and report the surface a
    // ray leaves at t = c/q > 0. In double o - c is exact and the dot product's error ~2^-52 |f|^2,
    // so c's sign is right whenever |c| is above that (docs/ACCURACY.md "Ray/sphere").
    const double16 gx = __builtin_convertvector(p->ox, double16) - (double)r[0];
    const double16 gy = __builtin_convertvector(p->oy, double16) - (double)r[1];
    const double16 gz = __builtin_convertvector(p->oz, double16) - (double)r[2];
    const double16 cd = fma(gz, gz, fma(gy, gy, gx * gx)) - (double)rad * (double)rad;
    const vf c = __builtin_convertvector(cd, vf);
#else
    const vf c = dot3_vf(fx, fy, fz, fx, fy, fz) - r2;
#endif
    const vf q = -(bh + copysign_vf(sqrt_a * sqrt(delta), bh));
    const vf t0 = c / q, t1 = q * inv_a;
    const vi lt = t1 < t0;
    const vf tn = select(t0, t1, lt), tf = select(t1, t0, lt);
    const vf t = select(tf, tn, tn >= p->tmin);
    const vi take = ok & better(p, t, prim);
    if (any_v(take)) accept(p, take, t, prim, (vf)0.0f, (vf)0.0f, any_hit);
}

#endif  // BOUNCE_HAS_SPHERES

#ifdef BOUNCE_HAS_TRIANGLES
// ---- triangle (Woop, Benthin, Wald, "Watertight Ray/Triangle Intersection", JCGT 2(1), 2013) --
// In the ray's sheared frame: A = v0 - o permuted, A'x = A[kx] - Sx A[kz], A'y = A[ky] - Sy A[kz],
// A'z = Sz A[kz] (and B, C from v1, v2). Edge functions U = C'x B'y - C'y B'x,
// V = A'x C'y - A'y C'x, W = B'x A'y - B'y A'x: a shared edge gives the two triangles the same two
// products, so their signs agree exactly and no ray slips between them. An edge function that is
// exactly 0 is recomputed in double where the device has it (the double difference of the exact
// products has the exact sign); without fp64 the float difference stands (docs/ACCURACY.md).
// Hit when U, V, W all >= 0 or all <= 0 and det = U + V + W != 0; T = U A'z + V B'z + W C'z,
// t = T / det, barycentrics b1 = V / det, b2 = W / det.
#define BOUNCE_SHEAR(P, VX, VY, VZ, AX, AY, AZ)        \
    const vf AZ##k = (VZ) - (P)->okz;                  \
    const vf AX = ((VX) - (P)->okx) - (P)->sx * AZ##k; \
    const vf AY = ((VY) - (P)->oky) - (P)->sy * AZ##k;

#ifdef cl_khr_fp64
BOUNCE_INLINE vf edge_f64(vf e, vf a, vf b, vf c, vf d) {
    // e = a*b - c*d in float; where it is 0, the double product difference, rounded to float.
    const vi z = e == 0.0f;
    if (!any_v(z)) return e;
    float ea[16], aa[16], ba[16], ca[16], da[16];
    vstore16(e, 0, ea);
    vstore16(a, 0, aa);
    vstore16(b, 0, ba);
    vstore16(c, 0, ca);
    vstore16(d, 0, da);
    for (int k = 0; k < 16; ++k)
        if (ea[k] == 0.0f)
            ea[k] = (float)((double)aa[k] * (double)ba[k] - (double)ca[k] * (double)da[k]);
    return vload16(0, ea);
}
#endif

// The test on vertices already in the ray's sheared frame (BOUNCE_SHEAR: ax, ay and azk for v0,
// and so on); `pw` points to the word holding the triangle's global prim id.
BOUNCE_INLINE void triangle_sheared(Packet* p, vf ax, vf ay, vf azk, vf bx, vf by, vf bzk, vf cx,
                                    vf cy, vf czk, __global const float* pw, int any_hit) {
    vf U = cx * by - cy * bx;
    vf V = ax * cy - ay * cx;
    // Most tests miss: lanes whose first two edge functions have strictly opposite signs are out
    // whatever W is (and the double recomputation below only changes zeros, which pass here).
    // !(U V < 0) lets through every lane with U, V >= 0 or U, V <= 0, and a few more that the
    // exact test below refuses (a product that underflows to -0; a NaN, from 0 * inf where an
    // edge function overflowed): one product and one compare instead of four compares.
    if (!any_v(~(U * V < 0.0f) & (p->tmin <= p->tlim))) return;
    vf W = bx * ay - by * ax;
#ifdef cl_khr_fp64
    if (any_v((U == 0.0f) | (V == 0.0f) | (W == 0.0f))) {
        U = edge_f64(U, cx, by, cy, bx);
        V = edge_f64(V, ax, cy, ay, cx);
        W = edge_f64(W, bx, ay, by, ax);
    }
#endif
    const vf det = (U + V) + W;
    const vi ok =
        (((U >= 0.0f) & (V >= 0.0f) & (W >= 0.0f)) | ((U <= 0.0f) & (V <= 0.0f) & (W <= 0.0f))) &
        (det != 0.0f) & (p->tmin <= p->tlim);
    if (!any_v(ok)) return;
    const vf az = p->sz * azk, bz = p->sz * bzk, cz = p->sz * czk;
    const vf T = (U * az + V * bz) + W * cz;
    const vf inv_det = 1.0f / det;
    const vf t = T * inv_det;
    const int prim = as_int(*pw);
    // Lanes whose t is no better than their best need no error bound: most hits found behind a
    // closer one end here.
    const vi better_t = ok & better(p, t, prim);
    if (!any_v(better_t)) return;
    // pbrt-v4's bound deltaT on the error of t (Triangle::Intersect, §6.8.7): a t within it of
    // tmin may belong to a surface the ray starts on (a secondary ray's own triangle) and is
    // refused.
    const vf max_zt = max_vf(max_vf(abs_vf(az), abs_vf(bz)), abs_vf(cz));
    const vf max_xt = max_vf(max_vf(abs_vf(ax), abs_vf(bx)), abs_vf(cx));
    const vf max_yt = max_vf(max_vf(abs_vf(ay), abs_vf(by)), abs_vf(cy));
    const vf delta_z = BOUNCE_GAMMA(3) * max_zt;
    const vf delta_x = BOUNCE_GAMMA(5) * (max_xt + max_zt);
    const vf delta_y = BOUNCE_GAMMA(5) * (max_yt + max_zt);
    const vf delta_e =
        2.0f * ((BOUNCE_GAMMA(2) * max_xt * max_yt + delta_y * max_xt) + delta_x * max_yt);
    const vf max_e = max_vf(max_vf(abs_vf(U), abs_vf(V)), abs_vf(W));
    const vf delta_t = 3.0f *
                       ((BOUNCE_GAMMA(3) * max_e * max_zt + delta_e * max_zt) + delta_z * max_e) *
                       abs_vf(inv_det);
    const vi take = better_t & (t > p->tmin + delta_t);
    if (any_v(take)) accept(p, take, t, prim, V * inv_det, W * inv_det, any_hit);
}

// The vertices of a 40-byte record in the ray's frame: permuted (scalar loads where the packet
// agrees on the permutation), translated to the origin, sheared.
BOUNCE_INLINE void triangle_test(Packet* p, __global const float* r, int any_hit) {
    vf v0x, v0y, v0z, v1x, v1y, v1z, v2x, v2y, v2z;
    if (p->uniform) {
        v0x = r[p->ikx], v0y = r[p->iky], v0z = r[p->ikz];
        v1x = r[3 + p->ikx], v1y = r[3 + p->iky], v1z = r[3 + p->ikz];
        v2x = r[6 + p->ikx], v2y = r[6 + p->iky], v2z = r[6 + p->ikz];
    } else {
        const vf a0 = r[0], a1 = r[1], a2 = r[2], b0 = r[3], b1 = r[4], b2 = r[5], c0 = r[6],
                 c1 = r[7], c2 = r[8];
        v0x = sel3(a0, a1, a2, p->kx1, p->kx2);
        v0y = sel3(a0, a1, a2, p->ky1, p->ky2);
        v0z = sel3(a0, a1, a2, p->kz1, p->kz2);
        v1x = sel3(b0, b1, b2, p->kx1, p->kx2);
        v1y = sel3(b0, b1, b2, p->ky1, p->ky2);
        v1z = sel3(b0, b1, b2, p->kz1, p->kz2);
        v2x = sel3(c0, c1, c2, p->kx1, p->kx2);
        v2y = sel3(c0, c1, c2, p->ky1, p->ky2);
        v2z = sel3(c0, c1, c2, p->kz1, p->kz2);
    }
    BOUNCE_SHEAR(p, v0x, v0y, v0z, ax, ay, az)
    BOUNCE_SHEAR(p, v1x, v1y, v1z, bx, by, bz)
    BOUNCE_SHEAR(p, v2x, v2y, v2z, cx, cy, cz)
    triangle_sheared(p, ax, ay, azk, bx, by, bzk, cx, cy, czk, r + 9, any_hit);
}

#if !defined(BOUNCE_HAS_SPHERES)
// ---- triangle leaves with shared vertices (triangle-only programs) ---------------------------
// A mesh's leaf triangles share their vertices (on the bench meshes a leaf of n triangles has
// about 1.8 n distinct vertices, not 3 n): each distinct vertex is moved into the ray's frame
// once, into private memory, and the triangles' tests read it from there.
// A vertex's sheared coordinates depend only on it and the ray, so every triangle's test sees the
// bits the record-by-record test computes, in the same order: the same hits.
#define BOUNCE_LEAF_VERTICES
#define BOUNCE_LEAF_MAX_VERTICES 45  // 3 a triangle, at most 15 triangles a leaf

BOUNCE_INLINE void shear_vertex(const Packet* p, __global const float* v, vf* out) {
    vf vx, vy, vz;
    if (p->uniform) {
        vx = v[p->ikx], vy = v[p->iky], vz = v[p->ikz];
    } else {
        const vf a0 = v[0], a1 = v[1], a2 = v[2];
        vx = sel3(a0, a1, a2, p->kx1, p->kx2);
        vy = sel3(a0, a1, a2, p->ky1, p->ky2);
        vz = sel3(a0, a1, a2, p->kz1, p->kz2);
    }
    BOUNCE_SHEAR(p, vx, vy, vz, ax, ay, az)
    out[0] = ax, out[1] = ay, out[2] = azk;
}

// The `n` triangles of the leaf block at `b` (the layout: the header comment, "leaves").
BOUNCE_INLINE void leaf_triangles(Packet* p, __global const float* b, uint n, int any_hit) {
    const uint m = min(as_uint(b[0]), (uint)BOUNCE_LEAF_MAX_VERTICES);
    __global const float* vt = b + 1 + n;
    vf sv[3 * BOUNCE_LEAF_MAX_VERTICES];
    for (uint j = 0; j < m; ++j) shear_vertex(p, vt + 3 * j, sv + 3 * j);
    __global const float* pw = vt + 3 * m;
    for (uint k = 0; k < n; ++k) {
        const uint w = as_uint(b[1 + k]);
        const uint ia = w & 0xffu, ib = (w >> 8) & 0xffu, ic = (w >> 16) & 0xffu;
        triangle_sheared(p, sv[ia], sv[ia + 1], sv[ia + 2], sv[ib], sv[ib + 1], sv[ib + 2],
                         sv[ic], sv[ic + 1], sv[ic + 2], pw + k, any_hit);
    }
}
#endif

#endif  // BOUNCE_HAS_TRIANGLES

#ifdef BOUNCE_HAS_PLANES
// ---- plane ---------------------------------------------------------------------------------
// t = ((q - o).n) / (d.n); a ray parallel to the plane divides by 0 and gets +-inf or NaN, which
// the interval test refuses.
BOUNCE_INLINE void plane_test(Packet* p, __global const float* pl, int any_hit) {
    const vf wx = pl[0] - p->ox, wy = pl[1] - p->oy, wz = pl[2] - p->oz;
    const float nx = pl[3], ny = pl[4], nz = pl[5];
    const vf den = dot3_vf(p->dx, p->dy, p->dz, nx, ny, nz);
    const vf t = dot3_vf(wx, wy, wz, nx, ny, nz) / den;
    // A t within its rounding error of tmin may be the plane the ray starts on (a secondary ray
    // from an axis-aligned plane through exact points has a zero offset): refused, as the
    // triangle's deltaT. dt = (gamma(4) sum|w_i n_i| + gamma(3) |t| sum|d_i n_i|) / |d.n|.
    const vf s_wn = (abs_vf(wx * nx) + abs_vf(wy * ny)) + abs_vf(wz * nz);
    const vf s_dn = (abs_vf(p->dx * nx) + abs_vf(p->dy * ny)) + abs_vf(p->dz * nz);
    const vf dt = (BOUNCE_GAMMA(4) * s_wn + BOUNCE_GAMMA(3) * abs_vf(t) * s_dn) / abs_vf(den);
    const int prim = as_int(pl[12]);
    const vi take = better(p, t, prim) & (t > p->tmin + dt) & (p->tmin <= p->tlim);
    if (any_v(take)) accept(p, take, t, prim, (vf)0.0f, (vf)0.0f, any_hit);
}

#endif  // BOUNCE_HAS_PLANES

#if __has_builtin(__builtin_prefetch)
#define BOUNCE_PREFETCH(p) __builtin_prefetch(p)
#else
#define BOUNCE_PREFETCH(p) (void)(p)
#endif

// Starts fetching what a node's child reference names: its first two cache lines and its last
// (a node's two; a leaf block whole up to 3 lines, its size guessed from a strip's n + 2 distinct
// vertices; an empty slot fetches the first block's line, which costs nothing). Without loops or
// branches: it runs for every child of every node entered. On the 2M-triangle mesh most of the
// traversal's time was the wait for these lines (perf annotate: the first load of a leaf and of
// a node).
BOUNCE_INLINE void prefetch_child(__global const float* nodes, __global const float* records,
                                  uint ref) {
    const int leaf = (ref & BOUNCE_LEAF_BIT) != 0;
    const uint n = (ref >> BOUNCE_LEAF_SHIFT) & 15u;
#ifdef BOUNCE_LEAF_VERTICES
    const uint lf = 4 * (ref & BOUNCE_LEAF_FIRST_MASK), lw = 5 * n + 7;
#else
    const uint lf = BOUNCE_RECORD * (ref & BOUNCE_LEAF_FIRST_MASK), lw = BOUNCE_RECORD * n + 1;
#endif
    __global const float* b = leaf ? records + lf : nodes + 32 * (leaf ? 0u : ref);
    const uint last = leaf ? lw - 1 : 31;
    BOUNCE_PREFETCH(b);
    BOUNCE_PREFETCH(b + 16);
    BOUNCE_PREFETCH(b + last);
}

// ---- traversal ---------------------------------------------------------------------------------
BOUNCE_INLINE void trace_packet(Packet* p, __global const float* nodes,
                                __global const float* records, uint root,
                                __global const float* planes, uint plane_count, int any_hit) {
#ifdef BOUNCE_HAS_PLANES
    for (uint k = 0; k < plane_count; ++k) plane_test(p, planes + 16 * k, any_hit);
#else
    (void)planes, (void)plane_count;
#endif
#ifdef BOUNCE_HAS_SPHERES
    const vf a = dot3_vf(p->dx, p->dy, p->dz, p->dx, p->dy, p->dz);
    const vf inv_a = 1.0f / a, sqrt_a = sqrt(a);
#endif
    uint stack[BOUNCE_STACK];
    vf entry[BOUNCE_STACK];  // per lane, where the ray enters the pushed subtree's box
    int sp = 0;
    uint ref = root;
#ifdef BOUNCE_COUNT
    p->n_nodes = 0, p->n_prims = 0;
#endif
    // Terminates: the nodes form a tree whose every reference points to a later node, each node is
    // entered at most once, and the stack is bounded (BOUNCE_STACK: 3 entries a wide level).
    for (;;) {
        if (ref & BOUNCE_LEAF_BIT) {
            const uint first = ref & BOUNCE_LEAF_FIRST_MASK,
                       end = first + (ref >> BOUNCE_LEAF_SHIFT & 15u);
#ifdef BOUNCE_COUNT
            p->n_prims += end - first;
#endif
#ifdef BOUNCE_LEAF_VERTICES
            leaf_triangles(p, records + 4 * first, end - first, any_hit);
#else
            for (uint k = first; k < end; ++k) {
                __global const float* r = records + BOUNCE_RECORD * k;
#if defined(BOUNCE_HAS_SPHERES) && defined(BOUNCE_HAS_TRIANGLES)
                if (BOUNCE_IS_SPHERE(r))
                    sphere_test(p, r, inv_a, sqrt_a, any_hit);
                else
                    triangle_test(p, r, any_hit);
#elif defined(BOUNCE_HAS_SPHERES)
                sphere_test(p, r, inv_a, sqrt_a, any_hit);
#elif defined(BOUNCE_HAS_TRIANGLES)
                triangle_test(p, r, any_hit);
#else
                (void)r;
#endif
            }
#endif
            if (any_hit && !any_v(p->tmin <= p->tlim)) break;
        } else {
            // A 4-wide node (src/bounce/geometry/bvh.hpp Bvh4Node): child boxes at 6 c, references at
            // 24 + c, the visit orders at 28 and 29. All four boxes are tested (an unused slot's
            // box is empty), then the children hit are pushed in reverse visit order, and the
            // first is popped.
            __global const float* nd = nodes + 32 * ref;
#ifdef BOUNCE_COUNT
            p->n_nodes++;
#endif
            // Every child is prefetched before the box tests, hit or not: the loads of the one
            // visited next follow at once, and the tests hide part of their wait (measured: 3-6%
            // on the triangle scenes over prefetching only the children pushed, after the tests).
            for (int c = 0; c < 4; ++c) prefetch_child(nodes, records, as_uint(nd[24 + c]));
            vf e0, e1, e2, e3;
            int h0, h1, h2, h3;
            if (p->shared_origin) {
                // The planes' b - o for all four boxes in two vector subtractions; the slab
                // tests then read them as broadcast operands (3-9% on camera rays).
                float d[24];
                vstore16(vload16(0, nd) - p->o16, 0, d);
                vstore8(vload8(0, nd + 16) - p->o8, 0, d + 16);
                h0 = any_v(slab_shared(p, d, &e0)), h1 = any_v(slab_shared(p, d + 6, &e1));
                h2 = any_v(slab_shared(p, d + 12, &e2)), h3 = any_v(slab_shared(p, d + 18, &e3));
            } else {
                h0 = any_v(slab(p, nd, &e0)), h1 = any_v(slab(p, nd + 6, &e1));
                h2 = any_v(slab(p, nd + 12, &e2)), h3 = any_v(slab(p, nd + 18, &e3));
            }
            if (h0 | h1 | h2 | h3) {
                // The slots in the order the binary tree visits them for this packet's direction
                // octant (bvh.hpp Bvh4Node::visit: two bits a slot, the first visited lowest),
                // pushed last first. The stack holds 3 entries a level at most (BOUNCE_STACK):
                // never full here.
                const uint perm =
                    (as_uint(nd[28 + (p->order >> 2)]) >> (8 * (p->order & 3))) & 0xffu;
#define BOUNCE_PUSH(K)                                                                   \
    {                                                                                    \
        const uint c = (perm >> (2 * (K))) & 3u;                                         \
        const int h = c == 0 ? h0 : c == 1 ? h1 : c == 2 ? h2 : h3;                      \
        if (h) {                                                                         \
            const uint r = as_uint(nd[24 + c]);                                          \
            stack[sp] = r;                                                               \
            entry[sp++] = c == 0 ? e0 : c == 1 ? e1 : c == 2 ? e2 : e3;                  \
        }                                                                                \
    }
                BOUNCE_PUSH(3)
                BOUNCE_PUSH(2)
                BOUNCE_PUSH(1)
                BOUNCE_PUSH(0)
#undef BOUNCE_PUSH
                ref = stack[--sp];
                continue;
            }
        }
        // Pop the nearest pushed subtree that some lane can still reach: entered no farther than
        // its current best (with the slab test's enlargement, so that nothing the test would accept
        // is skipped).
        int found = 0;
        while (sp > 0) {
            --sp;
            if (any_v(entry[sp] <= p->tlim * (1.0f + 2.0f * BOUNCE_GAMMA(3)))) {
                found = 1;
                break;
            }
        }
        if (!found) break;
        ref = stack[sp];
    }
}

// ---- the (u, v) of sphere and plane hits (docs/SCENES.md) --------------------------------------
BOUNCE_INLINE float sphere_u(float wx, float wy) {
    float phi = atan2(wy, wx);
    if (phi < 0.0f) phi += 2.0f * M_PI_F;
    return phi * (1.0f / (2.0f * M_PI_F));
}
BOUNCE_INLINE float sphere_v(float wz, float r) {
    return acos(clamp(wz / r, -1.0f, 1.0f)) * (1.0f / M_PI_F);
}

// Stores a packet's hits; the (u, v) of sphere and plane hits are computed here, for the winners
// only, with the scalar helpers the surface kernel uses.
BOUNCE_INLINE void packet_store(const Packet* p, __global float* hits, __global const float* rays,
                                __global const float* records, __global const float* planes,
                                __global const uint* slots, uint first, uint count) {
    const vi hit = p->prim != (vi)INT_MAX;
    const vf t = select((vf)INFINITY, p->t, hit);
    const vi prim = select((vi)-1, p->prim, hit);
    vf u = select((vf)0.0f, p->u, hit), v = select((vf)0.0f, p->v, hit);
#if defined(BOUNCE_HAS_SPHERES) || defined(BOUNCE_HAS_PLANES)
    if (any_v(hit)) {
        float ta[16], ua[16], va[16];
        int pa[16];
        vstore16(t, 0, ta);
        vstore16(u, 0, ua);
        vstore16(v, 0, va);
        vstore16(prim, 0, pa);
        for (uint k = 0; k < min(count, 16u); ++k) {
            if (pa[k] < 0) continue;
            const uint i = first + k;
            const float ox = rays[8 * i], oy = rays[8 * i + 1], oz = rays[8 * i + 2];
            const float dx = rays[8 * i + 4], dy = rays[8 * i + 5], dz = rays[8 * i + 6];
            const float px = ox + ta[k] * dx, py = oy + ta[k] * dy, pz = oz + ta[k] * dz;
            const uint slot = slots[pa[k]];
#ifdef BOUNCE_HAS_PLANES
            if (slot & BOUNCE_PLANE_BIT) {
                __global const float* pl = planes + 16 * (slot & ~BOUNCE_PLANE_BIT);
                const vec3f w = make_vec3f(px - pl[0], py - pl[1], pz - pl[2]);
                ua[k] = dot3(w, make_vec3f(pl[6], pl[7], pl[8]));
                va[k] = dot3(w, make_vec3f(pl[9], pl[10], pl[11]));
            }
#endif
#ifdef BOUNCE_HAS_SPHERES
            if (!(slot & BOUNCE_PLANE_BIT)) {
                __global const float* r = records + BOUNCE_RECORD * slot;
                if (BOUNCE_IS_SPHERE(r)) {
                    const vec3f w = make_vec3f(px - r[0], py - r[1], pz - r[2]);
                    ua[k] = sphere_u(w.x, w.y);
                    va[k] = sphere_v(w.z, sqrt(dot3(w, w)));
                }
            }
#endif
        }
        u = vload16(0, ua);
        v = vload16(0, va);
    }
#endif
    (void)rays, (void)records, (void)planes, (void)slots;
#ifdef BOUNCE_COUNT
    u = (vf)(float)p->n_nodes, v = (vf)(float)p->n_prims;
#endif
    if (count >= 16) {
        store_hits16(hits + 4 * first, t, as_float16(prim), u, v);
        return;
    }
    float ta[16], ua[16], va[16];
    int pa[16];
    vstore16(t, 0, ta);
    vstore16(u, 0, ua);
    vstore16(v, 0, va);
    vstore16(prim, 0, pa);
    for (uint k = 0; k < count; ++k) {
        const uint i = first + k;
        hits[4 * i] = ta[k], hits[4 * i + 1] = as_float(pa[k]), hits[4 * i + 2] = ua[k],
                 hits[4 * i + 3] = va[k];
    }
}

#ifdef BOUNCE_HAS_TRIANGLES
#define BOUNCE_WOOP_SETUP(p) woop_setup(p)
#else
#define BOUNCE_WOOP_SETUP(p) (void)(p)
#endif

// Starts fetching the rays of the packet two work-items ahead (8 cache lines), and its hits' 4
// lines for writing: the traversal between two packets' ray loads is too long and irregular for
// the hardware prefetcher, and the first load of a packet's rays was one of the kernel's largest
// waits (perf annotate). Measured: 4-7% on the bench's triangle scenes for the rays, 1-3% more for
// the hits.
BOUNCE_INLINE void prefetch_ahead(__global const float* rays, __global float* hits, uint first,
                                  uint count) {
    const uint ahead = first + 32u;
    if (ahead + 16u > count) return;
    __global const float* r = rays + 8 * ahead;
    for (int k = 0; k < 8; ++k) BOUNCE_PREFETCH(r + 16 * k);
#if __has_builtin(__builtin_prefetch)
    __global float* h = hits + 4 * ahead;
    for (int k = 0; k < 4; ++k) __builtin_prefetch(h + 16 * k, 1);
#endif
}

// One work-item per 16 consecutive rays; `count` rays in all (the last packet may be partial).
#define BOUNCE_INTERSECT_KERNEL(NAME, ANY)                                                 \
    __kernel void NAME(__global const float* restrict rays, __global float* restrict hits, \
                       uint count, __global const float* restrict nodes,                   \
                       __global const float* restrict records, uint root,                  \
                       __global const float* restrict planes, uint plane_count,            \
                       __global const uint* restrict slots) {                              \
        const uint first = 16u * (uint)get_global_id(0);                                   \
        if (first >= count) return;                                                        \
        Packet p;                                                                          \
        prefetch_ahead(rays, hits, first, count);                                          \
        packet_load(rays, first, count - first, &p);                                       \
        BOUNCE_WOOP_SETUP(&p);                                                             \
        trace_packet(&p, nodes, records, root, planes, plane_count, ANY);                  \
        packet_store(&p, hits, rays, records, planes, slots, first, count - first);        \
    }

BOUNCE_INTERSECT_KERNEL(intersect_closest, 0)
BOUNCE_INTERSECT_KERNEL(intersect_any, 1)

// The any-hit query as one byte a ray (Embree's rtcOccluded): 1 where intersect_any finds a hit
// (its prim >= 0), else 0, from the same packet load and traversal, without the hit record and
// its (u, v): a shadow ray needs only the flag (the renderer's shadow rays, kernels/render.cl).
// The arguments are intersect_any's, with the flags in place of the hits (`slots` unused).
__kernel void intersect_occluded(__global const float* restrict rays,
                                 __global uchar* restrict occluded, uint count,
                                 __global const float* restrict nodes,
                                 __global const float* restrict records, uint root,
                                 __global const float* restrict planes, uint plane_count,
                                 __global const uint* restrict slots) {
    (void)slots;
    const uint first = 16u * (uint)get_global_id(0);
    if (first >= count) return;
    // The rays two packets ahead, as prefetch_ahead does (the flags are 16 bytes a packet).
    if (first + 48u <= count)
        for (int k = 0; k < 8; ++k) BOUNCE_PREFETCH(rays + 8 * (first + 32u) + 16 * k);
    Packet p;
    packet_load(rays, first, count - first, &p);
    BOUNCE_WOOP_SETUP(&p);
    trace_packet(&p, nodes, records, root, planes, plane_count, 1);
    const uchar16 flags = __builtin_convertvector(p.prim != (vi)INT_MAX, uchar16) & (uchar)1;
    if (count - first >= 16u) {
        vstore16(flags, 0, occluded + first);
        return;
    }
    uchar a[16];
    vstore16(flags, 0, a);
    for (uint k = 0; k < count - first; ++k) occluded[first + k] = a[k];
}

// ---- surface points ----------------------------------------------------------------------------
// The hit point, the geometric unit normal facing against the ray, and pbrt-v4's per-axis bound on
// the point's rounding error (docs/ACCURACY.md, "Surface points and secondary rays"), for 16 hits
// in float16 lanes as the traversal holds its rays: every lane performs the scalar formulas'
// operations in their order (src/bounce/reference/reference.hpp), so the vector code gives their bits. The
// surface and spawn_reflected kernels below and the renderer's shading kernel (kernels/render.cl
// includes this file) all compute their surface points with surface16.
typedef struct {
    vf px, py, pz;  // the point
    vf nx, ny, nz;  // the unit normal, facing the side the ray arrived from
    vf ex, ey, ez;  // the bound on the point's error
    vi hit;         // -1 where the ray hit a primitive; elsewhere the rest is 0
} Surface16;

// Lane k: base[idx.sk] (16 scalar loads; every index must be in bounds).
#define BOUNCE_GATHER(B, I)                                                                      \
    ((vf)((B)[(I).s0], (B)[(I).s1], (B)[(I).s2], (B)[(I).s3], (B)[(I).s4], (B)[(I).s5],           \
          (B)[(I).s6], (B)[(I).s7], (B)[(I).s8], (B)[(I).s9], (B)[(I).sa], (B)[(I).sb],           \
          (B)[(I).sc], (B)[(I).sd], (B)[(I).se], (B)[(I).sf]))
BOUNCE_INLINE vf gather_vf(__global const float* base, vi idx) { return BOUNCE_GATHER(base, idx); }
BOUNCE_INLINE vi gather_vi(__global const int* base, vi idx) {
    return (vi)(base[idx.s0], base[idx.s1], base[idx.s2], base[idx.s3], base[idx.s4], base[idx.s5],
                base[idx.s6], base[idx.s7], base[idx.s8], base[idx.s9], base[idx.sa], base[idx.sb],
                base[idx.sc], base[idx.sd], base[idx.se], base[idx.sf]);
}
BOUNCE_INLINE vi gather_bits(__global const float* base, vi idx) {
    return as_int16(gather_vf(base, idx));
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

// 16 records of 4 floats (hits, render paths) to their four components in lane order: the
// inverse of store_hits16.
BOUNCE_INLINE void load_quads16(__global const float* p, vf* h) {
    const vf b0 = BOUNCE_SHUF(vload16(0, p), vload16(0, p), BOUNCE_AOS4);
    const vf b1 = BOUNCE_SHUF(vload16(1, p), vload16(1, p), BOUNCE_AOS4);
    const vf b2 = BOUNCE_SHUF(vload16(2, p), vload16(2, p), BOUNCE_AOS4);
    const vf b3 = BOUNCE_SHUF(vload16(3, p), vload16(3, p), BOUNCE_AOS4);
#define BOUNCE_LO4 0, 1, 2, 3, 16, 17, 18, 19, 4, 5, 6, 7, 20, 21, 22, 23
#define BOUNCE_HI4 8, 9, 10, 11, 24, 25, 26, 27, 12, 13, 14, 15, 28, 29, 30, 31
#define BOUNCE_LO8 0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23
#define BOUNCE_HI8 8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31
    const vf p01 = BOUNCE_SHUF(b0, b1, BOUNCE_LO4), q01 = BOUNCE_SHUF(b2, b3, BOUNCE_LO4);
    const vf p23 = BOUNCE_SHUF(b0, b1, BOUNCE_HI4), q23 = BOUNCE_SHUF(b2, b3, BOUNCE_HI4);
    h[0] = BOUNCE_SHUF(p01, q01, BOUNCE_LO8), h[1] = BOUNCE_SHUF(p01, q01, BOUNCE_HI8);
    h[2] = BOUNCE_SHUF(p23, q23, BOUNCE_LO8), h[3] = BOUNCE_SHUF(p23, q23, BOUNCE_HI8);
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

// 16 rays and hits from `first`, `count` of them there (lanes at or past count: a miss).
BOUNCE_INLINE void load_rays_hits16(__global const float* rays, __global const float* hits,
                                    uint first, uint count, vf* c, vf* h) {
    if (count >= 16) {
        load_rays16(rays + 8 * first, c);
        load_quads16(hits + 4 * first, h);
        return;
    }
    float a[12][16];
    for (int k = 0; k < 16; ++k) {
        const uint i = first + min((uint)k, count - 1u);
        for (int j = 0; j < 8; ++j) a[j][k] = rays[8 * i + j];
        for (int j = 0; j < 4; ++j) a[8 + j][k] = hits[4 * i + j];
        if ((uint)k >= count) a[9][k] = as_float(-1);
    }
    for (int j = 0; j < 8; ++j) c[j] = vload16(0, a[j]);
    for (int j = 0; j < 4; ++j) h[j] = vload16(0, a[8 + j]);
}

BOUNCE_INLINE vf select3_flip(vf x, vi flip) { return select(x, -x, flip); }

// The surface points of 16 hits: ray origins o, directions d, hit t, prim (< 0: a miss), (u, v).
BOUNCE_INLINE void surface16(vf ox, vf oy, vf oz, vf dx, vf dy, vf dz, vf t, vi prim, vf u, vf v,
                             __global const float* records, __global const float* planes,
                             __global const uint* slots, Surface16* s) {
    const vi hit = prim >= 0;
    s->hit = hit;
    s->px = s->py = s->pz = s->nx = s->ny = s->nz = s->ex = s->ey = s->ez = (vf)0.0f;
    // A slot with the plane bit set reads as a negative int. Where every hit has the first hit's
    // primitive (uni), the loads below are broadcasts.
    int pa[16];
    vstore16(prim, 0, pa);
    int first_hit = 0;
    while (first_hit < 15 && pa[first_hit] < 0) ++first_hit;
    const int prim0 = max(pa[first_hit], 0);
    const int uni = all_v((prim == prim0) | ~hit);
    const vi slot = uni ? (vi)(int)slots[prim0]
                        : gather_vi((__global const int*)slots, select((vi)0, prim, hit));
    const vf ptx = ox + t * dx, pty = oy + t * dy, ptz = oz + t * dz;
    vi todo = hit;
    (void)records, (void)planes, (void)u, (void)v, (void)ptx, (void)pty, (void)ptz;
#ifdef BOUNCE_HAS_PLANES
    const vi isp = hit & (slot < 0);
    if (any_v(isp)) {
        // Plane: p = o + t d re-projected onto the plane, p -= ((p - q).n) n. Error: the rounding
        // of (p - q).n (gamma(4) of sum |w_i n_i|, with w's own rounding: gamma(5)) and of the
        // final subtraction and product (gamma(2) |p_i|).
        const vi b = select((vi)0, (slot & 0x7fffffff) * 16, isp);
        const int b0 = uni ? (slot.s0 & 0x7fffffff) * 16 : 0;  // with uni: every lane's
        const vf qx = gather_u(planes, b, uni, b0), qy = gather_u(planes + 1, b, uni, b0),
                 qz = gather_u(planes + 2, b, uni, b0);
        const vf nx = gather_u(planes + 3, b, uni, b0), ny = gather_u(planes + 4, b, uni, b0),
                 nz = gather_u(planes + 5, b, uni, b0);
        const vf wx = ptx - qx, wy = pty - qy, wz = ptz - qz;
        const vf dist = dot3_vf(wx, wy, wz, nx, ny, nz);
        const vf px = ptx - dist * nx, py = pty - dist * ny, pz = ptz - dist * nz;
        const vf e =
            BOUNCE_GAMMA(5) * ((abs_vf(wx * nx) + abs_vf(wy * ny)) + abs_vf(wz * nz));
        const vi flip = dot3_vf(nx, ny, nz, dx, dy, dz) > 0.0f;
        s->px = select(s->px, px, isp), s->py = select(s->py, py, isp);
        s->pz = select(s->pz, pz, isp);
        s->ex = select(s->ex, e + BOUNCE_GAMMA(2) * abs_vf(px), isp);
        s->ey = select(s->ey, e + BOUNCE_GAMMA(2) * abs_vf(py), isp);
        s->ez = select(s->ez, e + BOUNCE_GAMMA(2) * abs_vf(pz), isp);
        s->nx = select(s->nx, select3_flip(nx, flip), isp);
        s->ny = select(s->ny, select3_flip(ny, flip), isp);
        s->nz = select(s->nz, select3_flip(nz, flip), isp);
    }
    todo = todo & ~isp;
#endif
    const vi rb = select((vi)0, slot * BOUNCE_RECORD, todo);
    const int rb0 = uni && slot.s0 >= 0 ? slot.s0 * BOUNCE_RECORD : 0;  // with uni: every lane's
    (void)rb, (void)rb0;
#ifdef BOUNCE_HAS_SPHERES
    const vi iss = todo & (as_int16(gather_u(records + 10, rb, uni, rb0)) == BOUNCE_TYPE_SPHERE);
    if (any_v(iss)) {
        // Sphere: w = p - c re-projected to radius r, p = c + w. Error: gamma(5) |w_i| (pbrt-v4's
        // bound for the re-projected point) plus the rounding of adding c back, gamma(1) |p_i|.
        const vf cx = gather_u(records, rb, uni, rb0), cy = gather_u(records + 1, rb, uni, rb0),
                 cz = gather_u(records + 2, rb, uni, rb0),
                 rad = gather_u(records + 3, rb, uni, rb0);
        vf wx = ptx - cx, wy = pty - cy, wz = ptz - cz;
        const vf ws = rad / sqrt(dot3_vf(wx, wy, wz, wx, wy, wz));
        wx = ws * wx, wy = ws * wy, wz = ws * wz;
        const vf px = cx + wx, py = cy + wy, pz = cz + wz;
        // The normal faces the side the ray comes from: outward when the origin is outside and
        // the hit is the near root (a ray whose tmin skips the near root meets the far one from
        // inside). Not the sign of n.d, which a grazing ray leaves to rounding (n.d ~ 0 at a
        // tangent, where n.d may come out slightly positive): a normal flipped inward there would
        // offset the secondary ray into the sphere and put a shadow ray's light inside it. The
        // roots are recomputed with sphere_test's operations, so t equals one of them bit for bit.
        const vf fx = ox - cx, fy = oy - cy, fz = oz - cz;
        const vf a = dot3_vf(dx, dy, dz, dx, dy, dz), inv_a = 1.0f / a;
        const vf bh = dot3_vf(fx, fy, fz, dx, dy, dz), sc = bh * inv_a;
        const vf vx = fx - sc * dx, vy = fy - sc * dy, vz = fz - sc * dz;
        const vf delta = rad * rad - dot3_vf(vx, vy, vz, vx, vy, vz);
#ifdef cl_khr_fp64
        typedef double16 vd;
        const vd gx = __builtin_convertvector(ox, vd) - __builtin_convertvector(cx, vd);
        const vd gy = __builtin_convertvector(oy, vd) - __builtin_convertvector(cy, vd);
        const vd gz = __builtin_convertvector(oz, vd) - __builtin_convertvector(cz, vd);
        const vd rd = __builtin_convertvector(rad, vd);
        const vd cd = fma(gz, gz, fma(gy, gy, gx * gx)) - rd * rd;
        const vi outside = __builtin_convertvector(cd >= 0.0, vi);
        const vf cf = __builtin_convertvector(cd, vf);
#else
        const vf ff = dot3_vf(fx, fy, fz, fx, fy, fz);
        const vf cf = ff - rad * rad;
        const vi outside = ff >= rad * rad;
#endif
        const vf q = -(bh + copysign_vf(sqrt(a) * sqrt(delta), bh));
        const vf t0 = cf / q, t1 = q * inv_a, tn = select(t0, t1, t1 < t0);
        const vf inv_r = 1.0f / rad;
        const vi flip = ~(outside & (t == tn));
        s->px = select(s->px, px, iss), s->py = select(s->py, py, iss);
        s->pz = select(s->pz, pz, iss);
        s->ex = select(s->ex, BOUNCE_GAMMA(5) * abs_vf(wx) + BOUNCE_GAMMA(1) * abs_vf(px), iss);
        s->ey = select(s->ey, BOUNCE_GAMMA(5) * abs_vf(wy) + BOUNCE_GAMMA(1) * abs_vf(py), iss);
        s->ez = select(s->ez, BOUNCE_GAMMA(5) * abs_vf(wz) + BOUNCE_GAMMA(1) * abs_vf(pz), iss);
        s->nx = select(s->nx, select3_flip(inv_r * wx, flip), iss);
        s->ny = select(s->ny, select3_flip(inv_r * wy, flip), iss);
        s->nz = select(s->nz, select3_flip(inv_r * wz, flip), iss);
    }
    todo = todo & ~iss;
#endif
#ifdef BOUNCE_HAS_TRIANGLES
    if (any_v(todo)) {
        // Triangle: p = b0 p0 + b1 p1 + b2 p2 with b1 = u, b2 = v, b0 = (1 - u) - v; error
        // gamma(7) sum |b_i p_i| (pbrt-v4 Triangle::InteractionFromIntersection).
        // The vertices: floats 0-7 of each record in one shuffled load (records hold 10 or 12).
        vf r8[8];
        if (uni) {
            for (int k = 0; k < 8; ++k) r8[k] = (vf)records[rb0 + k];
        } else {
            gather8x16(records, rb, r8);
        }
        const vf p0x = r8[0], p0y = r8[1], p0z = r8[2], p1x = r8[3], p1y = r8[4], p1z = r8[5];
        const vf p2x = r8[6], p2y = r8[7], p2z = gather_u(records + 8, rb, uni, rb0);
        const vf b1 = u, b2 = v, b0 = (1.0f - b1) - b2;
        const vf px = (b0 * p0x + b1 * p1x) + b2 * p2x, py = (b0 * p0y + b1 * p1y) + b2 * p2y,
                 pz = (b0 * p0z + b1 * p1z) + b2 * p2z;
        const vf g = BOUNCE_GAMMA(7);
        s->px = select(s->px, px, todo), s->py = select(s->py, py, todo);
        s->pz = select(s->pz, pz, todo);
        s->ex = select(s->ex, g * ((abs_vf(b0 * p0x) + abs_vf(b1 * p1x)) + abs_vf(b2 * p2x)), todo);
        s->ey = select(s->ey, g * ((abs_vf(b0 * p0y) + abs_vf(b1 * p1y)) + abs_vf(b2 * p2y)), todo);
        s->ez = select(s->ez, g * ((abs_vf(b0 * p0z) + abs_vf(b1 * p1z)) + abs_vf(b2 * p2z)), todo);
        const vf e1x = p1x - p0x, e1y = p1y - p0y, e1z = p1z - p0z;
        const vf e2x = p2x - p0x, e2y = p2y - p0y, e2z = p2z - p0z;
        const vf gx = e1y * e2z - e1z * e2y, gy = e1z * e2x - e1x * e2z, gz = e1x * e2y - e1y * e2x;
        const vf inv = 1.0f / sqrt(dot3_vf(gx, gy, gz, gx, gy, gz));
        const vf nx = inv * gx, ny = inv * gy, nz = inv * gz;
        const vi flip = dot3_vf(nx, ny, nz, dx, dy, dz) > 0.0f;
        s->nx = select(s->nx, select3_flip(nx, flip), todo);
        s->ny = select(s->ny, select3_flip(ny, flip), todo);
        s->nz = select(s->nz, select3_flip(nz, flip), todo);
    }
#endif
}

// 16 records of `width` floats from component vectors, lanes below `count` only (private
// staging, then scalar stores: the kernels below are not the renderer's hot path).
#define BOUNCE_STORE_LANES(OUT, WIDTH, FIRST, COUNT, ...)                    \
    do {                                                                     \
        const vf cols_[WIDTH] = {__VA_ARGS__};                               \
        float a_[WIDTH][16];                                                 \
        for (int j_ = 0; j_ < (WIDTH); ++j_) vstore16(cols_[j_], 0, a_[j_]); \
        for (uint k_ = 0; k_ < min((COUNT), 16u); ++k_)                      \
            for (int j_ = 0; j_ < (WIDTH); ++j_)                             \
                (OUT)[(WIDTH) * ((FIRST) + k_) + j_] = a_[j_][k_];           \
    } while (0)

// One work-item per 16 consecutive hits; `count` in all (the last 16 may be partial).
__kernel void surface(__global const float* restrict rays, __global const float* restrict hits,
                      uint count, __global const float* restrict records,
                      __global const float* restrict planes, __global const uint* restrict slots,
                      __global float* restrict out) {
    const uint first = 16u * (uint)get_global_id(0);
    if (first >= count) return;
    vf c[8], h[4];
    load_rays_hits16(rays, hits, first, count - first, c, h);
    Surface16 s;
    const vi prim = select((vi)-1, as_int16(h[1]), as_int16(h[1]) >= 0);
    surface16(c[0], c[1], c[2], c[4], c[5], c[6], h[0], prim, h[2], h[3], records, planes,
              slots, &s);
    BOUNCE_STORE_LANES(out, 12, first, count - first, s.px, s.py, s.pz, h[2], s.nx, s.ny, s.nz,
                       h[3], s.ex, s.ey, s.ez, as_float16(prim));
}

// ---- secondary rays ----------------------------------------------------------------------------
// pbrt-v4 OffsetRayOrigin (ray.h): push p along n by d = |n|.err, then round every moved
// component one more float away from p. pbrt turns the offset to the side w leaves by; a mirror
// always leaves by n's side (n faces against the incoming ray), and at grazing incidence the
// rounding of R can put R.n slightly below 0, where pbrt's rule would push the origin into the
// surface: so the offset here always follows n. NextFloatUp/Down by the bits (nextafter is a
// library call in PoCL).
BOUNCE_INLINE vf next_up_vf(vf x) {
    x = select(x, (vf)0.0f, x == 0.0f);  // -0 -> +0
    const vf r = as_float16(as_int16(x) + select((vi)-1, (vi)1, x >= 0.0f));
    return select(r, x, x == INFINITY);
}
BOUNCE_INLINE vf next_down_vf(vf x) {
    x = select(x, (vf)-0.0f, x == 0.0f);  // +0 -> -0
    const vf r = as_float16(as_int16(x) + select((vi)1, (vi)-1, x > 0.0f));
    return select(r, x, x == -INFINITY);
}
BOUNCE_INLINE vf offset_component_vf(vf p, vf off) {
    const vf po = p + off;
    return select(select(po, next_down_vf(po), off < 0.0f), next_up_vf(po), off > 0.0f);
}
BOUNCE_INLINE void offset_ray_origin16(const Surface16* s, vf* ox, vf* oy, vf* oz) {
    const vf d = dot3_vf(abs_vf(s->nx), abs_vf(s->ny), abs_vf(s->nz), s->ex, s->ey, s->ez);
    *ox = offset_component_vf(s->px, d * s->nx);
    *oy = offset_component_vf(s->py, d * s->ny);
    *oz = offset_component_vf(s->pz, d * s->nz);
}

__kernel void spawn_reflected(__global const float* restrict rays,
                              __global const float* restrict hits, uint count,
                              __global const float* restrict records,
                              __global const float* restrict planes,
                              __global const uint* restrict slots, __global float* restrict out) {
    const uint first = 16u * (uint)get_global_id(0);
    if (first >= count) return;
    vf c[8], h[4];
    load_rays_hits16(rays, hits, first, count - first, c, h);
    Surface16 s;
    const vi prim = as_int16(h[1]);
    surface16(c[0], c[1], c[2], c[4], c[5], c[6], h[0], prim, h[2], h[3], records, planes,
              slots, &s);
    vf rx, ry, rz, px, py, pz;
    reflect_f32_x16(c[4], c[5], c[6], s.nx, s.ny, s.nz, &rx, &ry, &rz);
    offset_ray_origin16(&s, &px, &py, &pz);
    // Rays that missed get an empty ray: 0 origin and direction, [0, -1].
    const vf z = (vf)0.0f;
    BOUNCE_STORE_LANES(out, 8, first, count - first, select(z, px, s.hit), select(z, py, s.hit),
                       select(z, pz, s.hit), z, select(z, rx, s.hit), select(z, ry, s.hit),
                       select(z, rz, s.hit), select((vf)-1.0f, (vf)INFINITY, s.hit));
}
