// The slab test of a packet against an axis-aligned box, the traversal's node test.
#ifndef BOUNCE_GEOMETRY_SLAB_CL
#define BOUNCE_GEOMETRY_SLAB_CL

#include "geometry/packet.cl"

// The ray's [tmin, tlim], in t0 and t1, clipped by the three slabs' near and far t, in vectors of
// any width (geometry/single.cl clips one ray's interval at four boxes with it).
#define BOUNCE_SLAB_CLIP(t0, t1, nx, fx, ny, fy, nz, fz) \
    do {                                                 \
        t0 = select(t0, nx, nx > t0);                    \
        t0 = select(t0, ny, ny > t0);                    \
        t0 = select(t0, nz, nz > t0);                    \
        t1 = select(t1, fx, fx < t1);                    \
        t1 = select(t1, fy, fy < t1);                    \
        t1 = select(t1, fz, fz < t1);                    \
    } while (0)

// The clipped interval, the far end enlarged by 1 + 2 gamma(3) (pbrt-v4) so that rounding never
// loses a box the ray touches.
BOUNCE_INLINE vi slab_interval(const Packet* p, vf nx, vf fx, vf ny, vf fy, vf nz, vf fz,
                               vf* entry) {
    vf t0 = p->tmin, t1 = p->tlim;
    BOUNCE_SLAB_CLIP(t0, t1, nx, fx, ny, fy, nz, fz);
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

#endif
