// Triangles: the packet's per-ray setup, the watertight packet test (record by record, and on the
// shared-vertex leaves of triangle-only programs), and the surface point of a hit.
// Record (kernels/shared/intersect_layout.h): v0 xyz, v1 xyz, v2 xyz, prim (, type, 0).
#ifndef BOUNCE_GEOMETRY_TRIANGLE_CL
#define BOUNCE_GEOMETRY_TRIANGLE_CL

#include "geometry/base.cl"
#include "geometry/packet.cl"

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
#define BOUNCE_WOOP_SETUP(p) woop_setup(p)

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

// A bound on the rounding error of t, tight where pbrt-v4's deltaT is not (docs/ACCURACY.md
// §15.3, "Refusal near tmin"): t = T / det is the average of the vertices' scaled z (az, bz, cz)
// weighted by the edge functions, so an error e_j of edge function j moves t by
// e_j (z_j - t) / det, not by e_j max|z| / det: a ray that meets a long thin triangle squarely is
// exact to a few ulp however thin the triangle. With s_j = |x_j| + |y_j| and m_j = |z_j| before
// scaling (|Sx|, |Sy| <= 1), edge U = Cx By - Cy Bx is within
// dU = gamma(4) (|Cx By| + |Cy Bx|) + gamma(3) (s_B m_C + s_C m_B) (V, W likewise), and
// |t - t*| <= (1 + 2^-6) ((sum dE_j |z_j - t| + gamma(6) sum |E_j z_j|) / (|det| - sum dE_j)
// + gamma(3) |t|), and unbounded where sum dE_j >= |det| (the triangle seen edge-on: det's sign
// is rounding, and every hit is refused).
// A hit is taken at once where it lies beyond it: t > tmin + dt, evaluated without a division as
// ((t - tmin) - K gamma(3) |t|) (|det| - sum dE_j) > K (sum dE_j |z_j - t| + gamma(6) sum |E_j
// z_j|) with K = 1 + 2^-6. Declares OUT, the lanes beyond, of mask type TI for lanes of type T with
// |x| ABS (the 8-lane test of geometry/single.cl uses it too).
#define BOUNCE_T_BEYOND(T, TI, ABS, ax, ay, azk, az, bx, by, bzk, bz, cx, cy, czk, cz, U, V, W, t, \
                        tmin, OUT)                                                                 \
    const T sa_ = ABS(ax) + ABS(ay), sb_ = ABS(bx) + ABS(by), sc_ = ABS(cx) + ABS(cy);             \
    const T ma_ = ABS(azk), mb_ = ABS(bzk), mc_ = ABS(czk);                                        \
    const T du_ = BOUNCE_GAMMA(4) * (ABS(cx * by) + ABS(cy * bx)) +                                \
                  BOUNCE_GAMMA(3) * (sb_ * mc_ + sc_ * mb_);                                       \
    const T dv_ = BOUNCE_GAMMA(4) * (ABS(ax * cy) + ABS(ay * cx)) +                                \
                  BOUNCE_GAMMA(3) * (sc_ * ma_ + sa_ * mc_);                                       \
    const T dw_ = BOUNCE_GAMMA(4) * (ABS(bx * ay) + ABS(by * ax)) +                                \
                  BOUNCE_GAMMA(3) * (sa_ * mb_ + sb_ * ma_);                                       \
    const T spread_ = (du_ * ABS(az - t) + dv_ * ABS(bz - t)) + dw_ * ABS(cz - t);                 \
    const T mag_ = (ABS(U * az) + ABS(V * bz)) + ABS(W * cz);                                      \
    const T room_ = ABS(U + V + W) - ((du_ + dv_) + dw_);                                          \
    const float k_ = 1.0f + 0x1p-6f;                                                               \
    const TI OUT = (room_ > 0.0f) & (((t - (tmin)) - k_ * BOUNCE_GAMMA(3) * ABS(t)) * room_ >      \
                                     k_ * (spread_ + BOUNCE_GAMMA(6) * mag_))

#ifdef cl_khr_fp64
// Near tmin, where the float bound leaves it open whether t lies beyond tmin (hits within a few
// float roundings of the origin, or a triangle nearly edge-on), the plane's t is recomputed in
// double from the float vertices and the ray: n = (v1 - v0) x (v2 - v0), t = ((v0 - o).n) / (d.n).
// v1 - v0 and v0 - o are exact, and each component of n rounds within 2^-52 P_i with
// P_x = |e1y e2z| + |e1z e2y| (P_y, P_z likewise), so
// |t - t*| <= dt = 2^-48 (sum |w_i| P_i + |t| sum |d_i| P_i) / |d.n| (docs/ACCURACY.md §15.3, with
// a factor of 6 to spare), about 1e-16 of t on a well-shaped triangle. A hit there is taken iff
// t > tmin + dt: the interval is [tmin, tmax] up to that band, and a ray spawned off a triangle
// (offset by pbrt-v4's bound on the point, ~1e-7 |p|) never finds it again.
// BOUNCE_BEYOND_F64(VD, CVTD, ox, .., v0x, .., tmin, OUT): lanes of VD, CVTD converting a float
// vector to VD; vertices as VD too.
#define BOUNCE_BEYOND_F64(VD, CVTD, ox, oy, oz, dx, dy, dz, v0x, v0y, v0z, v1x, v1y, v1z, v2x, \
                          v2y, v2z, tmin, OUT)                                                 \
    const VD e1x_ = v1x - v0x, e1y_ = v1y - v0y, e1z_ = v1z - v0z;                             \
    const VD e2x_ = v2x - v0x, e2y_ = v2y - v0y, e2z_ = v2z - v0z;                             \
    const VD nx_ = e1y_ * e2z_ - e1z_ * e2y_, ny_ = e1z_ * e2x_ - e1x_ * e2z_,                 \
             nz_ = e1x_ * e2y_ - e1y_ * e2x_;                                                  \
    const VD px_ = fabs(e1y_ * e2z_) + fabs(e1z_ * e2y_),                                      \
             py_ = fabs(e1z_ * e2x_) + fabs(e1x_ * e2z_),                                      \
             pz_ = fabs(e1x_ * e2y_) + fabs(e1y_ * e2x_);                                      \
    const VD wx_ = v0x - CVTD(ox), wy_ = v0y - CVTD(oy), wz_ = v0z - CVTD(oz);                 \
    const VD fx_ = CVTD(dx), fy_ = CVTD(dy), fz_ = CVTD(dz);                                   \
    const VD num_ = fma(wz_, nz_, fma(wy_, ny_, wx_ * nx_));                                   \
    const VD den_ = fma(fz_, nz_, fma(fy_, ny_, fx_ * nx_));                                   \
    const VD td_ = num_ / den_;                                                                \
    const VD sw_ = (fabs(wx_) * px_ + fabs(wy_) * py_) + fabs(wz_) * pz_;                      \
    const VD sd_ = (fabs(fx_) * px_ + fabs(fy_) * py_) + fabs(fz_) * pz_;                      \
    const VD dtd_ = 0x1p-48 * (sw_ + fabs(td_) * sd_) / fabs(den_);                            \
    OUT = td_ > CVTD(tmin) + dtd_

BOUNCE_INLINE vd cvt_vd(vf x) { return __builtin_convertvector(x, vd); }
// For the 16 rays of a packet against one triangle (vertices at v0, v1, v2): the lanes where the
// double t lies beyond tmin + dt.
__attribute__((noinline)) vi triangle_beyond_f64(const Packet* p, __global const float* v0,
                                                 __global const float* v1,
                                                 __global const float* v2) {
    const vd a0 = (vd)(double)v0[0], a1 = (vd)(double)v0[1], a2 = (vd)(double)v0[2];
    const vd b0 = (vd)(double)v1[0], b1 = (vd)(double)v1[1], b2 = (vd)(double)v1[2];
    const vd c0 = (vd)(double)v2[0], c1 = (vd)(double)v2[1], c2 = (vd)(double)v2[2];
    vl beyond;
    BOUNCE_BEYOND_F64(vd, cvt_vd, p->ox, p->oy, p->oz, p->dx, p->dy, p->dz, a0, a1, a2, b0, b1, b2,
                      c0, c1, c2, p->tmin, beyond);
    return __builtin_convertvector(beyond, vi);
}
#endif

// The test on vertices already in the ray's sheared frame (BOUNCE_SHEAR: ax, ay and azk for v0,
// and so on); `pw` points to the word holding the triangle's global prim id, v0, v1, v2 to its
// vertices (x, y, z each, as in the scene).
BOUNCE_INLINE void triangle_sheared(Packet* p, vf ax, vf ay, vf azk, vf bx, vf by, vf bzk, vf cx,
                                    vf cy, vf czk, __global const float* pw,
                                    __global const float* v0, __global const float* v1,
                                    __global const float* v2, int any_hit) {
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
    BOUNCE_T_BEYOND(vf, vi, abs_vf, ax, ay, azk, az, bx, by, bzk, bz, cx, cy, czk, cz, U, V, W, t,
                    p->tmin, beyond);
    vi take = better_t & beyond;
#ifdef cl_khr_fp64
    const vi open = better_t & ~take;
    if (any_v(open)) take = take | (open & triangle_beyond_f64(p, v0, v1, v2));
#else
    (void)v0, (void)v1, (void)v2;
#endif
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
    triangle_sheared(p, ax, ay, azk, bx, by, bzk, cx, cy, czk, r + BOUNCE_RECORD_PRIM, r, r + 3,
                     r + 6, any_hit);
}

#if !defined(BOUNCE_HAS_SPHERES)
// ---- triangle leaves with shared vertices (triangle-only programs) ---------------------------
// A mesh's leaf triangles share their vertices (on the bench meshes a leaf of n triangles has
// about 1.8 n distinct vertices, not 3 n): each distinct vertex is moved into the ray's frame
// once, into private memory, and the triangles' tests read it from there.
// A vertex's sheared coordinates depend only on it and the ray, so every triangle's test sees the
// bits the record-by-record test computes, in the same order: the same hits.
// The leaf blocks' layout: kernels/intersect.cl's header comment, "leaves"; at most
// BOUNCE_LEAF_MAX_VERTICES vertices (kernels/shared/intersect_layout.h).
#define BOUNCE_LEAF_VERTICES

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
        triangle_sheared(p, sv[ia], sv[ia + 1], sv[ia + 2], sv[ib], sv[ib + 1], sv[ib + 2], sv[ic],
                         sv[ic + 1], sv[ic + 2], pw + k, vt + ia, vt + ib, vt + ic, any_hit);
    }
}
#endif

// ---- the surface point: hits with barycentrics (u, v) on the records at rb (rb0 with uni:
// gather_u), rays of direction d
BOUNCE_INLINE void triangle_surface16(__global const float* records, vi rb, int uni, int rb0, vf dx,
                                      vf dy, vf dz, vf u, vf v, Surface16* q) {
    // p = b0 p0 + b1 p1 + b2 p2 with b1 = u, b2 = v, b0 = (1 - u) - v; error gamma(7) sum |b_i p_i|
    // (pbrt-v4 Triangle::InteractionFromIntersection).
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
    const vf g = BOUNCE_GAMMA(7);
    q->px = (b0 * p0x + b1 * p1x) + b2 * p2x, q->py = (b0 * p0y + b1 * p1y) + b2 * p2y;
    q->pz = (b0 * p0z + b1 * p1z) + b2 * p2z;
    q->ex = g * ((abs_vf(b0 * p0x) + abs_vf(b1 * p1x)) + abs_vf(b2 * p2x));
    q->ey = g * ((abs_vf(b0 * p0y) + abs_vf(b1 * p1y)) + abs_vf(b2 * p2y));
    q->ez = g * ((abs_vf(b0 * p0z) + abs_vf(b1 * p1z)) + abs_vf(b2 * p2z));
#ifdef cl_khr_fp64
    // The normal in double: in float the cross product of two edges of a needle cancels (its
    // terms are |e1| |e2|, the result 2 area), which tilts the normal of a triangle 1e4 times
    // longer than wide by ~1e-3 rad, and a ray reflected about it at grazing incidence then goes
    // through the surface. In double the edges are exact and the tilt is 2^-53 of that.
    const vd d0x = __builtin_convertvector(p0x, vd), d0y = __builtin_convertvector(p0y, vd),
             d0z = __builtin_convertvector(p0z, vd);
    const vd e1x = __builtin_convertvector(p1x, vd) - d0x,
             e1y = __builtin_convertvector(p1y, vd) - d0y,
             e1z = __builtin_convertvector(p1z, vd) - d0z;
    const vd e2x = __builtin_convertvector(p2x, vd) - d0x,
             e2y = __builtin_convertvector(p2y, vd) - d0y,
             e2z = __builtin_convertvector(p2z, vd) - d0z;
    const vd gx = e1y * e2z - e1z * e2y, gy = e1z * e2x - e1x * e2z, gz = e1x * e2y - e1y * e2x;
    const vd inv = 1.0 / sqrt(fma(gz, gz, fma(gy, gy, gx * gx)));
    const vf nx = __builtin_convertvector(inv * gx, vf), ny = __builtin_convertvector(inv * gy, vf),
             nz = __builtin_convertvector(inv * gz, vf);
#else
    const vf e1x = p1x - p0x, e1y = p1y - p0y, e1z = p1z - p0z;
    const vf e2x = p2x - p0x, e2y = p2y - p0y, e2z = p2z - p0z;
    const vf gx = e1y * e2z - e1z * e2y, gy = e1z * e2x - e1x * e2z, gz = e1x * e2y - e1y * e2x;
    const vf inv = 1.0f / sqrt(dot3_vf(gx, gy, gz, gx, gy, gz));
    const vf nx = inv * gx, ny = inv * gy, nz = inv * gz;
#endif
    const vi flip = dot3_vf(nx, ny, nz, dx, dy, dz) > 0.0f;
    q->nx = select3_flip(nx, flip);
    q->ny = select3_flip(ny, flip);
    q->nz = select3_flip(nz, flip);
}
#else
#define BOUNCE_WOOP_SETUP(p) (void)(p)
#endif  // BOUNCE_HAS_TRIANGLES

#endif
