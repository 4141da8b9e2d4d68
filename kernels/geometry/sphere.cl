// Spheres: the packet test of the traversal, the (u, v) of a hit, and the surface point of a hit.
// The roots are computed by the same helpers in the test and in the surface point, so that a
// hit's t equals one of the roots the surface point recomputes, bit for bit.
// Record (kernels/shared/intersect_layout.h): center xyz, radius, ..., prim, type.
#ifndef BOUNCE_GEOMETRY_SPHERE_CL
#define BOUNCE_GEOMETRY_SPHERE_CL

#include "geometry/base.cl"
#include "geometry/packet.cl"

#ifdef BOUNCE_HAS_SPHERES
// ---- the roots (Haines, Guenther, Akenine-Moeller, Ray Tracing Gems ch. 7) ------------------
// f = o - c; a = d.d; bh = f.d; v = f - (bh/a) d; delta = r^2 - v.v (the discriminant over 4a,
// from the closest-approach vector: no cancellation of b^2 - 4ac); c = f.f - r^2;
// q = -(bh + sign(bh) sqrt(a delta)); t0 = c/q, t1 = q/a (both roots without cancellation).

// delta from f = o - c, the direction d, inv_a = 1/a and r2 = r^2; *bh gets f.d.
BOUNCE_INLINE vf sphere_delta(vf fx, vf fy, vf fz, vf dx, vf dy, vf dz, vf inv_a, vf r2, vf* bh) {
    *bh = dot3_vf(fx, fy, fz, dx, dy, dz);
    const vf s = *bh * inv_a;
    const vf vx = fx - s * dx, vy = fy - s * dy, vz = fz - s * dz;
    return r2 - dot3_vf(vx, vy, vz, vx, vy, vz);
}

// c = |o - c|^2 - r^2 of origin o and center c, with f = o - c and r2 = r^2 in float; *outside:
// the origin is not inside the sphere (c >= 0). BOUNCE_SPHERE_C takes the center and radius as
// floats (one sphere's, the traversal) or as vectors (each lane's, the surface points).
#ifdef cl_khr_fp64
// c cancels for an origin on the sphere (every secondary ray): in float the rounding of o - c
// alone is eps |f|^2, enough to flip the sign of c and report the surface a ray leaves at
// t = c/q > 0. In double o - c is exact and the dot product's error ~2^-52 |f|^2, so c's sign is
// right whenever |c| is above that (docs/ACCURACY.md "Ray/sphere").
typedef double16 vd;
// A float or its lanes in double: the one value converted, then broadcast.
BOUNCE_INLINE __attribute__((overloadable)) vd sphere_vd(float x) { return (vd)(double)x; }
BOUNCE_INLINE __attribute__((overloadable)) vd sphere_vd(vf x) {
    return __builtin_convertvector(x, vd);
}
BOUNCE_INLINE vf sphere_c_f64(vf ox, vf oy, vf oz, vd cx, vd cy, vd cz, vd rr, vi* outside) {
    const vd gx = __builtin_convertvector(ox, vd) - cx;
    const vd gy = __builtin_convertvector(oy, vd) - cy;
    const vd gz = __builtin_convertvector(oz, vd) - cz;
    const vd cd = fma(gz, gz, fma(gy, gy, gx * gx)) - rr;
    *outside = __builtin_convertvector(cd >= 0.0, vi);
    return __builtin_convertvector(cd, vf);
}
#define BOUNCE_SPHERE_C(ox, oy, oz, cx, cy, cz, rad, fx, fy, fz, r2, outside) \
    sphere_c_f64(ox, oy, oz, sphere_vd(cx), sphere_vd(cy), sphere_vd(cz),     \
                 sphere_vd(rad) * sphere_vd(rad), outside)
#else
BOUNCE_INLINE vf sphere_c_f32(vf fx, vf fy, vf fz, vf r2, vi* outside) {
    const vf ff = dot3_vf(fx, fy, fz, fx, fy, fz);
    *outside = ff >= r2;
    return ff - r2;
}
#define BOUNCE_SPHERE_C(ox, oy, oz, cx, cy, cz, rad, fx, fy, fz, r2, outside) \
    sphere_c_f32(fx, fy, fz, r2, outside)
#endif

// The near and far roots from bh, delta and c, with sqrt_a = sqrt(a) and inv_a = 1/a.
BOUNCE_INLINE void sphere_roots(vf bh, vf delta, vf c, vf sqrt_a, vf inv_a, vf* tn, vf* tf) {
    const vf q = -(bh + copysign_vf(sqrt_a * sqrt(delta), bh));
    const vf t0 = c / q, t1 = q * inv_a;
    const vi lt = t1 < t0;
    *tn = select(t0, t1, lt), *tf = select(t1, t0, lt);
}

// ---- the packet test: the near root, or the far one where the near is below tmin -------------
BOUNCE_INLINE void sphere_test(Packet* p, __global const float* r, vf inv_a, vf sqrt_a,
                               int any_hit) {
    const float rad = r[3], r2 = rad * rad;
    const int prim = as_int(r[BOUNCE_RECORD_PRIM]);
    const vf fx = p->ox - r[0], fy = p->oy - r[1], fz = p->oz - r[2];
    vf bh;
    const vf delta = sphere_delta(fx, fy, fz, p->dx, p->dy, p->dz, inv_a, (vf)r2, &bh);
    const vi ok = (delta >= 0.0f) & (p->tmin <= p->tlim);
    if (!any_v(ok)) return;
    vi outside;
    const vf c =
        BOUNCE_SPHERE_C(p->ox, p->oy, p->oz, r[0], r[1], r[2], rad, fx, fy, fz, (vf)r2, &outside);
    vf tn, tf;
    sphere_roots(bh, delta, c, sqrt_a, inv_a, &tn, &tf);
    const vf t = select(tf, tn, tn >= p->tmin);
    const vi take = ok & better(p, t, prim);
    if (any_v(take)) accept(p, take, t, prim, (vf)0.0f, (vf)0.0f, any_hit);
}

// ---- the (u, v) of a hit at p (docs/SCENES.md), scalar: the winners of a packet only ----------
BOUNCE_INLINE float sphere_u(float wx, float wy) {
    float phi = atan2(wy, wx);
    if (phi < 0.0f) phi += 2.0f * M_PI_F;
    return phi * (1.0f / (2.0f * M_PI_F));
}
BOUNCE_INLINE float sphere_v(float wz, float r) {
    return acos(clamp(wz / r, -1.0f, 1.0f)) * (1.0f / M_PI_F);
}
BOUNCE_INLINE void sphere_uv(__global const float* r, float px, float py, float pz, float* u,
                             float* v) {
    const vec3f w = make_vec3f(px - r[0], py - r[1], pz - r[2]);
    *u = sphere_u(w.x, w.y);
    *v = sphere_v(w.z, sqrt(dot3(w, w)));
}

// ---- the surface point: hits at t of rays o + t d on the records at rb (rb0 with uni:
// gather_u), at pt = o + t d
BOUNCE_INLINE void sphere_surface16(__global const float* records, vi rb, int uni, int rb0, vf ox,
                                    vf oy, vf oz, vf dx, vf dy, vf dz, vf t, vf ptx, vf pty, vf ptz,
                                    Surface16* q) {
    // Sphere: w = p - c re-projected to radius r, p = c + w. Error: gamma(5) |w_i| (pbrt-v4's
    // bound for the re-projected point) plus the rounding of adding c back, gamma(1) |p_i|.
    const vf cx = gather_u(records, rb, uni, rb0), cy = gather_u(records + 1, rb, uni, rb0),
             cz = gather_u(records + 2, rb, uni, rb0), rad = gather_u(records + 3, rb, uni, rb0);
    vf wx = ptx - cx, wy = pty - cy, wz = ptz - cz;
    const vf ws = rad / sqrt(dot3_vf(wx, wy, wz, wx, wy, wz));
    wx = ws * wx, wy = ws * wy, wz = ws * wz;
    const vf px = cx + wx, py = cy + wy, pz = cz + wz;
    // The normal faces the side the ray comes from: outward when the origin is outside and the hit
    // is the near root (a ray whose tmin skips the near root meets the far one from inside). Not
    // the sign of n.d, which a grazing ray leaves to rounding (n.d ~ 0 at a tangent, where n.d may
    // come out slightly positive): a normal flipped inward there would offset the secondary ray
    // into the sphere and put a shadow ray's light inside it.
    const vf fx = ox - cx, fy = oy - cy, fz = oz - cz;
    const vf a = dot3_vf(dx, dy, dz, dx, dy, dz), inv_a = 1.0f / a;
    vf bh;
    const vf delta = sphere_delta(fx, fy, fz, dx, dy, dz, inv_a, rad * rad, &bh);
    vi outside;
    const vf cf = BOUNCE_SPHERE_C(ox, oy, oz, cx, cy, cz, rad, fx, fy, fz, rad * rad, &outside);
    vf tn, tf;
    sphere_roots(bh, delta, cf, sqrt(a), inv_a, &tn, &tf);
    const vf inv_r = 1.0f / rad;
    const vi flip = ~(outside & (t == tn));
    q->px = px, q->py = py, q->pz = pz;
    q->ex = BOUNCE_GAMMA(5) * abs_vf(wx) + BOUNCE_GAMMA(1) * abs_vf(px);
    q->ey = BOUNCE_GAMMA(5) * abs_vf(wy) + BOUNCE_GAMMA(1) * abs_vf(py);
    q->ez = BOUNCE_GAMMA(5) * abs_vf(wz) + BOUNCE_GAMMA(1) * abs_vf(pz);
    q->nx = select3_flip(inv_r * wx, flip);
    q->ny = select3_flip(inv_r * wy, flip);
    q->nz = select3_flip(inv_r * wz, flip);
}
#endif  // BOUNCE_HAS_SPHERES

#endif
