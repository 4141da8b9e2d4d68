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

// pbrt-v4's bound deltaT on the error of t (Triangle::Intersect, §6.8.7): a t within it of tmin
// may belong to a surface the ray starts on (a secondary ray's own triangle) and is refused.
// Declares OUT, of vector type T with |x| ABS and maximum MAX (the 8-lane test of
// geometry/single.cl uses it too).
#define BOUNCE_DELTA_T(T, ABS, MAX, ax, ay, az, bx, by, bz, cx, cy, cz, U, V, W, inv_det, OUT) \
    const T max_zt = MAX(MAX(ABS(az), ABS(bz)), ABS(cz));                                      \
    const T max_xt = MAX(MAX(ABS(ax), ABS(bx)), ABS(cx));                                      \
    const T max_yt = MAX(MAX(ABS(ay), ABS(by)), ABS(cy));                                      \
    const T delta_z = BOUNCE_GAMMA(3) * max_zt;                                                \
    const T delta_x = BOUNCE_GAMMA(5) * (max_xt + max_zt);                                     \
    const T delta_y = BOUNCE_GAMMA(5) * (max_yt + max_zt);                                     \
    const T delta_e =                                                                          \
        2.0f * ((BOUNCE_GAMMA(2) * max_xt * max_yt + delta_y * max_xt) + delta_x * max_yt);    \
    const T max_e = MAX(MAX(ABS(U), ABS(V)), ABS(W));                                          \
    const T OUT = 3.0f *                                                                       \
                  ((BOUNCE_GAMMA(3) * max_e * max_zt + delta_e * max_zt) + delta_z * max_e) *  \
                  ABS(inv_det)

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
    BOUNCE_DELTA_T(vf, abs_vf, max_vf, ax, ay, az, bx, by, bz, cx, cy, cz, U, V, W, inv_det,
                   delta_t);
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
    triangle_sheared(p, ax, ay, azk, bx, by, bzk, cx, cy, czk, r + BOUNCE_RECORD_PRIM, any_hit);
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
                         sv[ic + 1], sv[ic + 2], pw + k, any_hit);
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
    const vf e1x = p1x - p0x, e1y = p1y - p0y, e1z = p1z - p0z;
    const vf e2x = p2x - p0x, e2y = p2y - p0y, e2z = p2z - p0z;
    const vf gx = e1y * e2z - e1z * e2y, gy = e1z * e2x - e1x * e2z, gz = e1x * e2y - e1y * e2x;
    const vf inv = 1.0f / sqrt(dot3_vf(gx, gy, gz, gx, gy, gz));
    const vf nx = inv * gx, ny = inv * gy, nz = inv * gz;
    const vi flip = dot3_vf(nx, ny, nz, dx, dy, dz) > 0.0f;
    q->nx = select3_flip(nx, flip);
    q->ny = select3_flip(ny, flip);
    q->nz = select3_flip(nz, flip);
}
#else
#define BOUNCE_WOOP_SETUP(p) (void)(p)
#endif  // BOUNCE_HAS_TRIANGLES

#endif
