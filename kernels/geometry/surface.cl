// Surface points and secondary rays: the hit point, the geometric unit normal facing against the
// ray, and pbrt-v4's per-axis bound on the point's rounding error (docs/ACCURACY.md, "Surface
// points and secondary rays"), for 16 hits in float16 lanes as the traversal holds its rays, each
// primitive's by its file (sphere_surface16, ...); and the origin of a ray that leaves the point.
// Every lane performs the scalar formulas' operations in their order
// (src/bounce/reference/reference.hpp), so the vector code gives their bits. The surface and
// spawn_reflected kernels (kernels/intersect.cl) and the renderer's shading kernel
// (kernels/render.cl) all compute their surface points with surface16.
#ifndef BOUNCE_GEOMETRY_SURFACE_CL
#define BOUNCE_GEOMETRY_SURFACE_CL

#include "geometry/base.cl"
#include "geometry/plane.cl"
#include "geometry/sphere.cl"
#include "geometry/triangle.cl"

// Where `m` is set: the lanes of q in s.
BOUNCE_INLINE void surface_take(Surface16* s, const Surface16* q, vi m) {
    s->px = select(s->px, q->px, m), s->py = select(s->py, q->py, m);
    s->pz = select(s->pz, q->pz, m);
    s->ex = select(s->ex, q->ex, m), s->ey = select(s->ey, q->ey, m);
    s->ez = select(s->ez, q->ez, m);
    s->nx = select(s->nx, q->nx, m), s->ny = select(s->ny, q->ny, m);
    s->nz = select(s->nz, q->nz, m);
}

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
    Surface16 q;
    (void)records, (void)planes, (void)u, (void)v, (void)ptx, (void)pty, (void)ptz, (void)q;
#ifdef BOUNCE_HAS_PLANES
    const vi isp = hit & (slot < 0);
    if (any_v(isp)) {
        const vi b = select((vi)0, (slot & (int)~BOUNCE_PLANE_BIT) * BOUNCE_PLANE_FLOATS, isp);
        // with uni: every lane's
        const int b0 = uni ? (slot.s0 & (int)~BOUNCE_PLANE_BIT) * BOUNCE_PLANE_FLOATS : 0;
        plane_surface16(planes, b, uni, b0, dx, dy, dz, ptx, pty, ptz, &q);
        surface_take(s, &q, isp);
    }
    todo = todo & ~isp;
#endif
    const vi rb = select((vi)0, slot * BOUNCE_RECORD, todo);
    const int rb0 = uni && slot.s0 >= 0 ? slot.s0 * BOUNCE_RECORD : 0;  // with uni: every lane's
    (void)rb, (void)rb0;
#ifdef BOUNCE_HAS_SPHERES
    const vi iss = todo & (as_int16(gather_u(records + BOUNCE_RECORD_TYPE, rb, uni, rb0)) ==
                           BOUNCE_TYPE_SPHERE);
    if (any_v(iss)) {
        sphere_surface16(records, rb, uni, rb0, ox, oy, oz, dx, dy, dz, t, ptx, pty, ptz, &q);
        surface_take(s, &q, iss);
    }
    todo = todo & ~iss;
#endif
#ifdef BOUNCE_HAS_TRIANGLES
    if (any_v(todo)) {
        triangle_surface16(records, rb, uni, rb0, dx, dy, dz, u, v, &q);
        surface_take(s, &q, todo);
    }
#endif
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
// The offset is at least u max|p_i| (and 2^-100 at p = 0): a bound of exactly 0, a point with
// exact coordinates on an axis-aligned surface, would leave the origin on the surface, where the
// closed interval [0, tmax] finds it again at t = 0 (docs/ACCURACY.md §15.5).
BOUNCE_INLINE void offset_ray_origin16(const Surface16* s, vf* ox, vf* oy, vf* oz) {
    const vf pmax = max_vf(max_vf(abs_vf(s->px), abs_vf(s->py)), abs_vf(s->pz));
    const vf d = max_vf(dot3_vf(abs_vf(s->nx), abs_vf(s->ny), abs_vf(s->nz), s->ex, s->ey, s->ez),
                        max_vf(BOUNCE_GAMMA(1) * pmax, (vf)0x1p-100f));
    *ox = offset_component_vf(s->px, d * s->nx);
    *oy = offset_component_vf(s->py, d * s->ny);
    *oz = offset_component_vf(s->pz, d * s->nz);
}

#endif
