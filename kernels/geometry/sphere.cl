// Spheres: the packet test of the traversal, the (u, v) of a hit, and the surface point of a hit.
// The test takes its roots in float from terms formed in double (sphere_terms_f64), the surface
// point recomputes them fully in double (sphere_roots_f64) and tells the near root from the far by
// which of the two a hit's t lies nearer.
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

// The near and far roots from bh, delta and c, with sqrt_a = sqrt(a) and inv_a = 1/a (float).
BOUNCE_INLINE void sphere_roots(vf bh, vf delta, vf c, vf sqrt_a, vf inv_a, vf* tn, vf* tf) {
    const vf q = -(bh + copysign_vf(sqrt_a * sqrt(delta), bh));
    const vf t0 = c / q, t1 = q * inv_a;
    const vi lt = t1 < t0;
    *tn = select(t0, t1, lt), *tf = select(t1, t0, lt);
}

#ifdef cl_khr_fp64
// ---- the roots in double (devices with fp64: PoCL's CPU device) -----------------------------
// The same formulas evaluated in double from the float inputs (docs/ACCURACY.md §15.1). In float
// the rounding of f = o - c alone is u |f|, which for a planet-sized sphere (|f| ~ r = 1e6) is
// 0.03, as much as the height of an origin above the ground: t then loses every digit. In double
// f is exact (a difference of two floats), a = d.d is exact to 2^-53, and delta = r^2 - |v|^2 and
// c = |f|^2 - r^2 keep 29 more bits than float, enough for a relative t error of a few u wherever
// delta >= 1e-4 r^2, at every scale a float can hold. The roots are rounded to float once.
// A float or its lanes in double: the one value converted, then broadcast.
BOUNCE_INLINE __attribute__((overloadable)) vd sphere_vd(float x) { return (vd)(double)x; }
BOUNCE_INLINE __attribute__((overloadable)) vd sphere_vd(vf x) {
    return __builtin_convertvector(x, vd);
}
// Rays o + t d against spheres (cx, cy, cz; radius rad), every lane's in double: the near and far
// root (*tn, *tf), whether the line meets the sphere (*real: delta >= 0) and whether the origin is
// outside it (*outside: c >= 0).
BOUNCE_INLINE void sphere_roots_f64(vf ox, vf oy, vf oz, vf dx, vf dy, vf dz, vd cx, vd cy, vd cz,
                                    vd rad, vf* tn, vf* tf, vi* real, vi* outside) {
    const vd fx = sphere_vd(ox) - cx, fy = sphere_vd(oy) - cy, fz = sphere_vd(oz) - cz;
    const vd ex = sphere_vd(dx), ey = sphere_vd(dy), ez = sphere_vd(dz);
    const vd rr = rad * rad;
    const vd a = fma(ez, ez, fma(ey, ey, ex * ex));
    const vd bh = fma(fz, ez, fma(fy, ey, fx * ex));
    const vd inv_a = 1.0 / a;
    const vd s = bh * inv_a;
    const vd vx = fma(-s, ex, fx), vy = fma(-s, ey, fy), vz = fma(-s, ez, fz);
    const vd delta = rr - fma(vz, vz, fma(vy, vy, vx * vx));
    const vd c = fma(fz, fz, fma(fy, fy, fx * fx)) - rr;
    const vd q = -(bh + copysign(sqrt(a * delta), bh));
    const vd t0 = c / q, t1 = q * inv_a;
    const vl lt = t1 < t0;
    *tn = __builtin_convertvector(select(t0, t1, lt), vf);
    *tf = __builtin_convertvector(select(t1, t0, lt), vf);
    *real = __builtin_convertvector(delta >= 0.0, vi);
    *outside = __builtin_convertvector(c >= 0.0, vi);
}
// The intersection's share of that: bh, delta and c in double (inv_a = 1 / a in double, the
// packet's), each rounded to float, and whether the line meets the sphere (*real: delta >= 0).
BOUNCE_INLINE void sphere_terms_f64(vf ox, vf oy, vf oz, vf dx, vf dy, vf dz, vd cx, vd cy, vd cz,
                                    vd rad, vd inv_a, vf* bh_out, vf* delta_out, vf* c_out,
                                    vi* real) {
    const vd fx = sphere_vd(ox) - cx, fy = sphere_vd(oy) - cy, fz = sphere_vd(oz) - cz;
    const vd ex = sphere_vd(dx), ey = sphere_vd(dy), ez = sphere_vd(dz);
    const vd rr = rad * rad;
    const vd bh = fma(fz, ez, fma(fy, ey, fx * ex));
    const vd s = bh * inv_a;
    const vd vx = fma(-s, ex, fx), vy = fma(-s, ey, fy), vz = fma(-s, ez, fz);
    const vd delta = rr - fma(vz, vz, fma(vy, vy, vx * vx));
    const vd c = fma(fz, fz, fma(fy, fy, fx * fx)) - rr;
    *bh_out = __builtin_convertvector(bh, vf);
    *delta_out = __builtin_convertvector(delta, vf);
    *c_out = __builtin_convertvector(c, vf);
    *real = __builtin_convertvector(0.0 <= delta, vi);
}
#else
// ---- without fp64: the float formulation (docs/ACCURACY.md §15.1 bounds its error; it does not
// meet the relative bound of the double path for spheres much larger than their distance)
BOUNCE_INLINE vf sphere_c_f32(vf fx, vf fy, vf fz, vf r2, vi* outside) {
    const vf ff = dot3_vf(fx, fy, fz, fx, fy, fz);
    *outside = ff >= r2;
    return ff - r2;
}
#endif

// ---- the packet test: the near root, or the far one where the near is below tmin -------------
BOUNCE_INLINE void sphere_test(Packet* p, __global const float* r, vf inv_a, vf sqrt_a,
                               int any_hit) {
    const float rad = r[3], r2 = rad * rad;
    const int prim = as_int(r[BOUNCE_RECORD_PRIM]);
    const vf fx = p->ox - r[0], fy = p->oy - r[1], fz = p->oz - r[2];
    vf bh;
    const vf delta = sphere_delta(fx, fy, fz, p->dx, p->dy, p->dz, inv_a, (vf)r2, &bh);
    vf tn, tf;
#ifdef cl_khr_fp64
    // The float delta as a filter: below -gamma(32) (r^2 + |f|^2) it is negative beyond its
    // rounding (ACCURACY.md §15.1), so the line misses and the packet needs no double arithmetic;
    // a NaN passes. Then f = o - c (exact), bh, v, delta and c in double, with the packet's double
    // 1 / a, rounded to float once each, and the roots from them in float: bh, delta and c within
    // u, the roots within gamma(6) relative. (Computing the roots in double too, or keeping the
    // float formulation where a first-order bound certified it, both measured slower.)
    const vf ff = dot3_vf(fx, fy, fz, fx, fy, fz);
    vi ok = ~(delta < -BOUNCE_GAMMA(32) * (r2 + ff)) & (p->tmin <= p->tlim);
    if (!any_v(ok)) return;
    vf bhf, df, cf;
    vi real;
    sphere_terms_f64(p->ox, p->oy, p->oz, p->dx, p->dy, p->dz, sphere_vd(r[0]), sphere_vd(r[1]),
                     sphere_vd(r[2]), sphere_vd(rad), p->inv_a, &bhf, &df, &cf, &real);
    sphere_roots(bhf, df, cf, sqrt_a, inv_a, &tn, &tf);
    ok = ok & real;
#else
    const vi ok = (delta >= 0.0f) & (p->tmin <= p->tlim);
    if (!any_v(ok)) return;
    vi outside;
    const vf c = sphere_c_f32(fx, fy, fz, (vf)r2, &outside);
    sphere_roots(bh, delta, c, sqrt_a, inv_a, &tn, &tf);
#endif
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
    const vf cx = gather_u(records, rb, uni, rb0), cy = gather_u(records + 1, rb, uni, rb0),
             cz = gather_u(records + 2, rb, uni, rb0), rad = gather_u(records + 3, rb, uni, rb0);
    vf tn, tf, px, py, pz, wx, wy, wz;
    vi outside;
#ifdef cl_khr_fp64
    // In double: p~ = o + t d (t d exact), w = p~ - c re-projected to radius r, p = c + w, rounded
    // to float once; n = w / r. Error: the final rounding, gamma(1) |p_i|, plus the double
    // arithmetic's, below 2^-48 (|c_i| + r + |o_i| + |t d_i|) (ACCURACY.md §15.5).
    vi real;
    const vd dcx = sphere_vd(cx), dcy = sphere_vd(cy), dcz = sphere_vd(cz), drad = sphere_vd(rad);
    sphere_roots_f64(ox, oy, oz, dx, dy, dz, dcx, dcy, dcz, drad, &tn, &tf, &real, &outside);
    const vd dt = sphere_vd(t);
    vd gx = fma(dt, sphere_vd(dx), sphere_vd(ox)) - dcx;
    vd gy = fma(dt, sphere_vd(dy), sphere_vd(oy)) - dcy;
    vd gz = fma(dt, sphere_vd(dz), sphere_vd(oz)) - dcz;
    const vd gs = drad / sqrt(fma(gz, gz, fma(gy, gy, gx * gx)));
    gx = gs * gx, gy = gs * gy, gz = gs * gz;
    px = __builtin_convertvector(dcx + gx, vf);
    py = __builtin_convertvector(dcy + gy, vf);
    pz = __builtin_convertvector(dcz + gz, vf);
    wx = __builtin_convertvector(gx / drad, vf);
    wy = __builtin_convertvector(gy / drad, vf);
    wz = __builtin_convertvector(gz / drad, vf);
    const float g48 = 0x1p-48f;
    q->ex =
        BOUNCE_GAMMA(1) * abs_vf(px) + g48 * (((abs_vf(cx) + rad) + abs_vf(ox)) + abs_vf(t * dx));
    q->ey =
        BOUNCE_GAMMA(1) * abs_vf(py) + g48 * (((abs_vf(cy) + rad) + abs_vf(oy)) + abs_vf(t * dy));
    q->ez =
        BOUNCE_GAMMA(1) * abs_vf(pz) + g48 * (((abs_vf(cz) + rad) + abs_vf(oz)) + abs_vf(t * dz));
    (void)ptx, (void)pty, (void)ptz;
#else
    // Sphere: w = p - c re-projected to radius r, p = c + w. Error: gamma(5) |w_i| (pbrt-v4's
    // bound for the re-projected point) plus the rounding of adding c back, gamma(1) |p_i|.
    wx = ptx - cx, wy = pty - cy, wz = ptz - cz;
    const vf ws = rad / sqrt(dot3_vf(wx, wy, wz, wx, wy, wz));
    wx = ws * wx, wy = ws * wy, wz = ws * wz;
    px = cx + wx, py = cy + wy, pz = cz + wz;
    const vf fx = ox - cx, fy = oy - cy, fz = oz - cz;
    const vf a = dot3_vf(dx, dy, dz, dx, dy, dz), inv_a = 1.0f / a;
    vf bh;
    const vf delta = sphere_delta(fx, fy, fz, dx, dy, dz, inv_a, rad * rad, &bh);
    const vf cf = sphere_c_f32(fx, fy, fz, rad * rad, &outside);
    sphere_roots(bh, delta, cf, sqrt(a), inv_a, &tn, &tf);
    q->ex = BOUNCE_GAMMA(5) * abs_vf(wx) + BOUNCE_GAMMA(1) * abs_vf(px);
    q->ey = BOUNCE_GAMMA(5) * abs_vf(wy) + BOUNCE_GAMMA(1) * abs_vf(py);
    q->ez = BOUNCE_GAMMA(5) * abs_vf(wz) + BOUNCE_GAMMA(1) * abs_vf(pz);
    const vf inv_r = 1.0f / rad;
    wx = inv_r * wx, wy = inv_r * wy, wz = inv_r * wz;
#endif
    // The normal faces the side the ray comes from: outward when the origin is outside and the hit
    // is the near root (a ray whose tmin skips the near root meets the far one from inside). Not
    // the sign of n.d, which a grazing ray leaves to rounding (n.d ~ 0 at a tangent, where n.d may
    // come out slightly positive): a normal flipped inward there would offset the secondary ray
    // into the sphere and put a shadow ray's light inside it.
    // The hit is the near root when it lies nearer the near root than the far one (a grazing hit,
    // the roots together, counts as near): it does not depend on t's bits equalling a root's.
    const vi flip = ~(outside & (abs_vf(t - tn) <= abs_vf(t - tf)));
    (void)tf;
    q->px = px, q->py = py, q->pz = pz;
    q->nx = select3_flip(wx, flip);
    q->ny = select3_flip(wy, flip);
    q->nz = select3_flip(wz, flip);
}
#endif  // BOUNCE_HAS_SPHERES

#endif
