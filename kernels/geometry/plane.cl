// Infinite planes, tested beside the BVH: the packet test, the (u, v) of a hit, and the surface
// point of a hit. Record (kernels/shared/intersect_layout.h): point xyz, normal xyz, b1 xyz,
// b2 xyz, prim, anchor xyz.
#ifndef BOUNCE_GEOMETRY_PLANE_CL
#define BOUNCE_GEOMETRY_PLANE_CL

#include "geometry/base.cl"
#include "geometry/packet.cl"

#ifdef BOUNCE_HAS_PLANES
// ---- plane ---------------------------------------------------------------------------------
// t = ((q' - o).n) / (d.n), with q' = (q.n) n the plane's point nearest the world origin (the
// record's anchor, BOUNCE_PLANE_ANCHOR: src/bounce/geometry/scene.hpp plane_anchor): the rounding
// of q' - o is then that of o's own coordinates, not of a point the user put far away along the
// plane. Every finite t in [tmin, tlim] is a hit, t = tmin included; a ray parallel to the plane
// divides by 0 and gets +-inf or NaN, which better() refuses.
// On a device with fp64, lanes whose float t is not certified to 2^-18 relative are recomputed in
// double from the plane's offset, q.n held as two floats (BOUNCE_PLANE_OFFSET: scene.hpp
// plane_offset), as q.n - o.n (o.n within 2^-52 of sum |o_i n_i|) over d.n, rounded once: exact
// to a few ulp even from an origin 1e-3 off the plane and 10 from its anchor, where float's
// rounding of q' - o alone is 1e-3 of t, and wherever along the plane the user put q. The float t
// is certified where 2 (gamma(4) S_wn + gamma(1) S_qn + gamma(3) |t| S_dn + gamma(1) |t| |d.n|)
// <= 2^-18 |t| |d.n| (its first-order error against the exact plane, the anchor's rounding
// included: ACCURACY.md §15.2); lanes whose numerator and denominator have opposite signs beyond
// their rounding (t < 0) with tmin >= 0 miss without it (every ray spawned off the plane).
#ifdef cl_khr_fp64
// The double t of plane_test's open lanes; not inlined, so that the packet loop keeps its
// registers.
__attribute__((noinline)) vf plane_t_f64(const Packet* p, __global const float* pl) {
    const double nx = pl[3], ny = pl[4], nz = pl[5];
    const double off = (double)pl[BOUNCE_PLANE_OFFSET] + (double)pl[BOUNCE_PLANE_OFFSET + 1];
    const vd on =
        fma(__builtin_convertvector(p->oz, vd), nz,
            fma(__builtin_convertvector(p->oy, vd), ny, __builtin_convertvector(p->ox, vd) * nx));
    const vd dd =
        fma(__builtin_convertvector(p->dz, vd), nz,
            fma(__builtin_convertvector(p->dy, vd), ny, __builtin_convertvector(p->dx, vd) * nx));
    return __builtin_convertvector((off - on) / dd, vf);
}
#endif

BOUNCE_INLINE void plane_test(Packet* p, __global const float* pl, int any_hit) {
    const vf wx = pl[BOUNCE_PLANE_ANCHOR] - p->ox, wy = pl[BOUNCE_PLANE_ANCHOR + 1] - p->oy,
             wz = pl[BOUNCE_PLANE_ANCHOR + 2] - p->oz;
    const float nx = pl[3], ny = pl[4], nz = pl[5];
    const vf den = dot3_vf(p->dx, p->dy, p->dz, nx, ny, nz);
    const vf num = dot3_vf(wx, wy, wz, nx, ny, nz);
    vf t = num / den;
#ifdef cl_khr_fp64
    const vf s_wn = (abs_vf(wx * nx) + abs_vf(wy * ny)) + abs_vf(wz * nz);
    const vf s_dn = (abs_vf(p->dx * nx) + abs_vf(p->dy * ny)) + abs_vf(p->dz * nz);
    const float s_qn =
        (fabs(pl[BOUNCE_PLANE_ANCHOR] * nx) + fabs(pl[BOUNCE_PLANE_ANCHOR + 1] * ny)) +
        fabs(pl[BOUNCE_PLANE_ANCHOR + 2] * nz);
    const vf at = abs_vf(t), aden = abs_vf(den);
    const vf e =
        2.0f * (((BOUNCE_GAMMA(4) * s_wn + BOUNCE_GAMMA(1) * s_qn) + BOUNCE_GAMMA(3) * at * s_dn) +
                BOUNCE_GAMMA(1) * at * aden);
    const vi exact = (aden > 2.0f * BOUNCE_GAMMA(3) * s_dn) & (e <= 0x1p-18f * at * aden);
    const vi behind = (abs_vf(num) > BOUNCE_GAMMA(5) * (s_wn + s_qn)) &
                      (aden > BOUNCE_GAMMA(4) * s_dn) & ((num < 0.0f) ^ (den < 0.0f)) &
                      (p->tmin >= 0.0f);
    const vi open = ~exact & ~behind & (p->tmin <= p->tlim);
    if (any_v(open)) t = select(t, plane_t_f64(p, pl), open);
    t = select(t, (vf)INFINITY, behind);
#endif
    const int prim = as_int(pl[BOUNCE_PLANE_PRIM]);
    const vi take = better(p, t, prim) & (p->tmin <= p->tlim);
    if (any_v(take)) accept(p, take, t, prim, (vf)0.0f, (vf)0.0f, any_hit);
}

// ---- the (u, v) of a hit at p (docs/SCENES.md): p - q in the plane's basis (b1, b2), scalar --
BOUNCE_INLINE void plane_uv(__global const float* pl, float px, float py, float pz, float* u,
                            float* v) {
    const vec3f w = make_vec3f(px - pl[0], py - pl[1], pz - pl[2]);
    *u = dot3(w, make_vec3f(pl[6], pl[7], pl[8]));
    *v = dot3(w, make_vec3f(pl[9], pl[10], pl[11]));
}

// ---- the surface point of hits at pt = o + t d on the planes at b (b0 with uni: gather_u) ------
BOUNCE_INLINE void plane_surface16(__global const float* planes, vi b, int uni, int b0, vf dx,
                                   vf dy, vf dz, vf ptx, vf pty, vf ptz, Surface16* q) {
    // p = o + t d re-projected onto the plane, p -= ((p - q').n) n. Its distance from the plane:
    // the rounding of (p - q').n (gamma(4) of sum |w_i n_i|, with w's own rounding: gamma(5)) and
    // of the final subtraction and product (gamma(2) |p_i|). Added to that, so that a ray spawned
    // here cannot find the plane again: the rounding of the plane test's own numerator from an
    // origin next to p, gamma(4) sum |(q' - o)_i n_i| <= gamma(4) sum (|q'_i| + |p_i|) |n_i|
    // (docs/ACCURACY.md §15.5): in all gamma(5) sum|w_i n_i| + gamma(6) |p_i| + gamma(5) |q'_i|.
    const vf qx = gather_u(planes + BOUNCE_PLANE_ANCHOR, b, uni, b0),
             qy = gather_u(planes + BOUNCE_PLANE_ANCHOR + 1, b, uni, b0),
             qz = gather_u(planes + BOUNCE_PLANE_ANCHOR + 2, b, uni, b0);
    const vf nx = gather_u(planes + 3, b, uni, b0), ny = gather_u(planes + 4, b, uni, b0),
             nz = gather_u(planes + 5, b, uni, b0);
    const vf wx = ptx - qx, wy = pty - qy, wz = ptz - qz;
    const vf dist = dot3_vf(wx, wy, wz, nx, ny, nz);
    const vf px = ptx - dist * nx, py = pty - dist * ny, pz = ptz - dist * nz;
    const vf e = BOUNCE_GAMMA(5) * ((abs_vf(wx * nx) + abs_vf(wy * ny)) + abs_vf(wz * nz));
    const vi flip = dot3_vf(nx, ny, nz, dx, dy, dz) > 0.0f;
    q->px = px, q->py = py, q->pz = pz;
    q->ex = (e + BOUNCE_GAMMA(6) * abs_vf(px)) + BOUNCE_GAMMA(5) * abs_vf(qx);
    q->ey = (e + BOUNCE_GAMMA(6) * abs_vf(py)) + BOUNCE_GAMMA(5) * abs_vf(qy);
    q->ez = (e + BOUNCE_GAMMA(6) * abs_vf(pz)) + BOUNCE_GAMMA(5) * abs_vf(qz);
    q->nx = select3_flip(nx, flip);
    q->ny = select3_flip(ny, flip);
    q->nz = select3_flip(nz, flip);
}
#endif  // BOUNCE_HAS_PLANES

#endif
