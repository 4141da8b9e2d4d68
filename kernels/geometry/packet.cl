// A packet: the state of 16 rays that one work-item traces together (kernels/intersect.cl's
// header comment says why), its setup from 16 rays, and how a primitive test records a hit.
#ifndef BOUNCE_GEOMETRY_PACKET_CL
#define BOUNCE_GEOMETRY_PACKET_CL

#include "lib/aos.cl"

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
#if defined(BOUNCE_HAS_SPHERES) && defined(cl_khr_fp64)
    double16 inv_a;  // 1 / d.d in double, once a packet (geometry/sphere.cl, sphere_test)
#endif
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

// Sets up the packet of 16 rays c (origin, tmin, direction, tmax as in a Ray; lanes at or past
// `count` are dead): the batch kernels' packet_load, and the renderer's shadow rays traced where
// render_shade made them (kernels/render.cl).
BOUNCE_INLINE void packet_init(const vf* c, uint count, Packet* p) {
    const vf ox = c[0], oy = c[1], oz = c[2], tmin = c[3], dx = c[4], dy = c[5], dz = c[6],
             tmax = c[7];
    const vi lane = (vi)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    // A ray is traced when its origin and direction are finite (BOUNCE_FINITE_ZERO6 is 0), the
    // direction is not zero, and tmin <= tmax (false for a NaN); tmax may be +inf. Any other ray
    // is a miss.
    const vf z = BOUNCE_FINITE_ZERO6(ox, oy, oz, dx, dy, dz);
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

#endif
