// Single-ray traversal of the 4-wide BVH, where a packet's rays go different ways (random rays,
// diffuse bounces): there about 1.5 to 4 of the 16 lanes are active at a node the packet visits,
// and the packet pays 16 lanes for each ray's box and triangle tests. Here one ray tests a node's
// four child boxes in one 4-lane vector and a leaf's triangles in 8 lanes (triangle-only programs:
// the shared-vertex leaves, BOUNCE_LEAF_VERTICES); traverse.cl hands a subtree over when few lanes
// enter it.
//
// The same hits as the packet test: every box and triangle test below performs, per lane, the
// floating-point operations of slab() and triangle_sheared() for that ray, in the same order (the
// lanes only hold other boxes or other triangles), and the closest hit does not depend on the
// visit order (the tie rule, packet.cl better()). Any-hit queries visit the children in the
// packet's order (its `order`), so that each ray meets the leaves in the packet traversal's order
// and keeps the first hit that traversal gives it.
#ifndef BOUNCE_GEOMETRY_SINGLE_CL
#define BOUNCE_GEOMETRY_SINGLE_CL

#include "geometry/slab.cl"
#include "geometry/triangle.cl"
#include "shared/bvh_layout.h"

#ifdef BOUNCE_LEAF_VERTICES
typedef float8 tf;  // 8 triangles of a leaf, one a lane
typedef int8 ti;

// One ray of a packet, its lane's values (packet.cl, woop_setup) as scalars.
typedef struct {
    float ox, oy, oz, ix, iy, iz;
    float dx, dy, dz;  // the direction (the double check near tmin, triangle.cl)
    float tmin, tlim, t, u, v;
    int prim;
    int negx, negy, negz;  // the direction's signs (the far box plane is lo): -1 or 0
    float okx, oky, okz, sx, sy, sz;
    int ikx, iky, ikz;
    int order;  // the children's visit order (bounce_bvh4_node.visit)
} Ray1;

// The slab test of one ray against a node's four child boxes (kernels/shared/bvh_layout.h: lo xyz,
// hi xyz at 6 c), lanes = children: slab() and slab_interval() lane by lane. Returns the children
// entered; *entry gets their entry t (+inf for the others).
BOUNCE_INLINE int4 slab4(const Ray1* r, __global const float* nd, float4* entry) {
    const float16 a = vload16(0, nd);
    const float8 b8 = vload8(0, nd + 16);
    const float16 b = (float16)(b8, b8);
    const float4 lx = __builtin_shufflevector(a, b, 0, 6, 12, 18);
    const float4 ly = __builtin_shufflevector(a, b, 1, 7, 13, 19);
    const float4 lz = __builtin_shufflevector(a, b, 2, 8, 14, 20);
    const float4 hx = __builtin_shufflevector(a, b, 3, 9, 15, 21);
    const float4 hy = __builtin_shufflevector(a, b, 4, 10, 16, 22);
    const float4 hz = __builtin_shufflevector(a, b, 5, 11, 17, 23);
    const int4 sx = (int4)r->negx, sy = (int4)r->negy, sz = (int4)r->negz;
    const float4 ox = (float4)r->ox, oy = (float4)r->oy, oz = (float4)r->oz;
    const float4 ix = (float4)r->ix, iy = (float4)r->iy, iz = (float4)r->iz;
    const float4 nx = (select(lx, hx, sx) - ox) * ix, fx = (select(hx, lx, sx) - ox) * ix;
    const float4 ny = (select(ly, hy, sy) - oy) * iy, fy = (select(hy, ly, sy) - oy) * iy;
    const float4 nz = (select(lz, hz, sz) - oz) * iz, fz = (select(hz, lz, sz) - oz) * iz;
    float4 t0 = (float4)r->tmin, t1 = (float4)r->tlim;
    BOUNCE_SLAB_CLIP(t0, t1, nx, fx, ny, fy, nz, fz);
    const int4 in = t0 <= t1 * (1.0f + 2.0f * BOUNCE_GAMMA(3));
    *entry = select((float4)INFINITY, t0, in);
    return in;
}

BOUNCE_INLINE tf abs_tf(tf x) { return as_float8(as_uint8(x) & 0x7fffffffu); }

// Lane k: base[idx.sk + o] (8 scalar loads).
BOUNCE_INLINE tf gather8(__global const float* base, ti idx, int o) {
    return (tf)(base[idx.s0 + o], base[idx.s1 + o], base[idx.s2 + o], base[idx.s3 + o],
                base[idx.s4 + o], base[idx.s5 + o], base[idx.s6 + o], base[idx.s7 + o]);
}

#ifdef cl_khr_fp64
// triangle_beyond_f64 (triangle.cl) lane by lane, each lane its own triangle (vertex offsets
// ia, ib, ic into vt); not inlined, as the packet path's.
__attribute__((noinline)) ti leaf8_beyond_f64(const Ray1* r, __global const float* vt, ti ia, ti ib,
                                              ti ic, tf tmin) {
    typedef double8 td;
    typedef long8 tl;
#define BOUNCE_CVT8(x) __builtin_convertvector(x, td)
#define BOUNCE_V8(i, k) BOUNCE_CVT8(gather8(vt, i, k))
    tl beyond;
    BOUNCE_BEYOND_F64(td, BOUNCE_CVT8, (tf)r->ox, (tf)r->oy, (tf)r->oz, (tf)r->dx, (tf)r->dy,
                      (tf)r->dz, BOUNCE_V8(ia, 0), BOUNCE_V8(ia, 1), BOUNCE_V8(ia, 2),
                      BOUNCE_V8(ib, 0), BOUNCE_V8(ib, 1), BOUNCE_V8(ib, 2), BOUNCE_V8(ic, 0),
                      BOUNCE_V8(ic, 1), BOUNCE_V8(ic, 2), tmin, beyond);
#undef BOUNCE_V8
#undef BOUNCE_CVT8
    return __builtin_convertvector(beyond, ti);
}
#endif

// triangle_sheared (triangle.cl) for one ray and up to 8 triangles of a leaf block (from slot k0:
// `cnt` of them), then the hits taken in the order the packet test would take them: the first in
// slot order for any-hit, else the smallest (t, prim). Returns 1 when an any-hit query is done.
BOUNCE_INLINE int leaf8(Ray1* r, __global const float* b, __global const float* vt,
                        __global const float* pw, uint k0, uint cnt, int any_hit) {
    const ti lane = (ti)(0, 1, 2, 3, 4, 5, 6, 7);
    const ti live = lane < (ti)(int)cnt;
    // Lanes past the leaf's end repeat its first triangle of this group, masked off by `live`.
    const ti slot = (ti)(int)k0 + select((ti)0, lane, live);
    const ti w = (ti)(as_int(b[1 + slot.s0]), as_int(b[1 + slot.s1]), as_int(b[1 + slot.s2]),
                      as_int(b[1 + slot.s3]), as_int(b[1 + slot.s4]), as_int(b[1 + slot.s5]),
                      as_int(b[1 + slot.s6]), as_int(b[1 + slot.s7]));
    const ti ia = w & 0xff, ib = (w >> 8) & 0xff, ic = (w >> 16) & 0xff;
    const tf okx = (tf)r->okx, oky = (tf)r->oky, okz = (tf)r->okz;
    const tf sx = (tf)r->sx, sy = (tf)r->sy, sz = (tf)r->sz;
    // BOUNCE_SHEAR on each vertex, lane by lane.
    const tf azk = gather8(vt, ia, r->ikz) - okz;
    const tf ax = (gather8(vt, ia, r->ikx) - okx) - sx * azk;
    const tf ay = (gather8(vt, ia, r->iky) - oky) - sy * azk;
    const tf bzk = gather8(vt, ib, r->ikz) - okz;
    const tf bx = (gather8(vt, ib, r->ikx) - okx) - sx * bzk;
    const tf by = (gather8(vt, ib, r->iky) - oky) - sy * bzk;
    const tf czk = gather8(vt, ic, r->ikz) - okz;
    const tf cx = (gather8(vt, ic, r->ikx) - okx) - sx * czk;
    const tf cy = (gather8(vt, ic, r->iky) - oky) - sy * czk;
    tf U = cx * by - cy * bx;
    tf V = ax * cy - ay * cx;
    if (!any_v(~(U * V < 0.0f) & live)) return 0;
    tf W = bx * ay - by * ax;
#ifdef cl_khr_fp64
    if (any_v((U == 0.0f) | (V == 0.0f) | (W == 0.0f))) {
        // edge_f64 on 16 lanes, the 8 twice (rare: an edge function exactly 0).
#define BOUNCE_W16(x) (vf)(x, x)
        U = edge_f64(BOUNCE_W16(U), BOUNCE_W16(cx), BOUNCE_W16(by), BOUNCE_W16(cy), BOUNCE_W16(bx))
                .lo;
        V = edge_f64(BOUNCE_W16(V), BOUNCE_W16(ax), BOUNCE_W16(cy), BOUNCE_W16(ay), BOUNCE_W16(cx))
                .lo;
        W = edge_f64(BOUNCE_W16(W), BOUNCE_W16(bx), BOUNCE_W16(ay), BOUNCE_W16(by), BOUNCE_W16(ax))
                .lo;
#undef BOUNCE_W16
    }
#endif
    const tf det = (U + V) + W;
    const ti ok =
        (((U >= 0.0f) & (V >= 0.0f) & (W >= 0.0f)) | ((U <= 0.0f) & (V <= 0.0f) & (W <= 0.0f))) &
        (det != 0.0f) & live;
    if (!any_v(ok)) return 0;
    const tf az = sz * azk, bz = sz * bzk, cz = sz * czk;
    const tf T = (U * az + V * bz) + W * cz;
    const tf inv_det = 1.0f / det;
    const tf t = T * inv_det;
    const ti prim =
        (ti)(as_int(pw[slot.s0]), as_int(pw[slot.s1]), as_int(pw[slot.s2]), as_int(pw[slot.s3]),
             as_int(pw[slot.s4]), as_int(pw[slot.s5]), as_int(pw[slot.s6]), as_int(pw[slot.s7]));
    const tf tmin = (tf)r->tmin, tlim = (tf)r->tlim;
    // better() against the ray's best before this group: each lane taken beats it.
    const ti better_t = ok & (t >= tmin) & (abs_tf(t) < INFINITY) &
                        ((t < tlim) | ((t == tlim) & (prim < (ti)r->prim)));
    if (!any_v(better_t)) return 0;
    BOUNCE_T_BEYOND(tf, ti, abs_tf, ax, ay, azk, az, bx, by, bzk, bz, cx, cy, czk, cz, U, V, W, t,
                    tmin, beyond);
    ti take = better_t & beyond;
#ifdef cl_khr_fp64
    const ti open = better_t & ~take;
    if (any_v(open)) take = take | (open & leaf8_beyond_f64(r, vt, ia, ib, ic, tmin));
#endif
    if (!any_v(take)) return 0;
    float ta[8], ua[8], va[8];
    int ka[8], pa[8];
    vstore8(t, 0, ta);
    vstore8(V * inv_det, 0, ua);
    vstore8(W * inv_det, 0, va);
    vstore8(take, 0, ka);
    vstore8(prim, 0, pa);
    for (int k = 0; k < 8; ++k) {
        if (!ka[k]) continue;
        if (any_hit) {
            r->t = ta[k], r->prim = pa[k], r->u = ua[k], r->v = va[k];
            r->tlim = -INFINITY, r->tmin = INFINITY;
            return 1;
        }
        if (ta[k] < r->t || (ta[k] == r->t && pa[k] < r->prim))
            r->t = ta[k], r->prim = pa[k], r->u = ua[k], r->v = va[k];
    }
    r->tlim = r->t;
    return 0;
}

// One step of a ray's traversal (trace_packet's loop body for one ray): the leaf or node `*ref`
// tested, then the next subtree taken from the stack (`*sp` entries), its first cache lines
// prefetched. Returns 0 when the ray is done. Adds the nodes and triangles tested to *count.
BOUNCE_INLINE int step_one(Ray1* r, uint* ref_, int* sp_, uint* stack, float* entry,
                           __global const float* nodes, __global const float* leaves, int any_hit,
                           int* count) {
    const uint ref = *ref_;
    int sp = *sp_;
    if (ref & BOUNCE_LEAF_BIT) {
        const uint first = ref & BOUNCE_LEAF_FIRST_MASK,
                   n = ref >> BOUNCE_LEAF_SHIFT & BOUNCE_LEAF_COUNT_MASK;
        __global const float* b = leaves + 4 * first;
        __global const float* vt = b + 1 + n;
        __global const float* pw = vt + 3 * min(as_uint(b[0]), (uint)BOUNCE_LEAF_MAX_VERTICES);
        count[1] += n;
        for (uint k0 = 0; k0 < n; k0 += 8)
            if (leaf8(r, b, vt, pw, k0, min(n - k0, 8u), any_hit)) return 0;
    } else {
        __global const float* nd = nodes + BOUNCE_BVH4_NODE_FLOATS * ref;
        ++count[0];
        // Every child prefetched before the box tests, as trace_packet does.
        uint ca[4];
        vstore4(as_uint4(vload4(0, nd + BOUNCE_BVH4_CHILD)), 0, ca);
        for (int c = 0; c < 4; ++c) prefetch_child(nodes, leaves, ca[c]);
        float4 e;
        const int4 in = slab4(r, nd, &e);
        if (any_v(in)) {
            int ha[4];
            float ea[4];
            vstore4(in, 0, ha);
            vstore4(e, 0, ea);
            const uint perm =
                (as_uint(nd[BOUNCE_BVH4_VISIT + (r->order >> 2)]) >> (8 * (r->order & 3))) & 0xffu;
            // The children entered, pushed last first; without branches (a child missed is
            // written and then overwritten).
            for (int k = 3; k >= 0; --k) {
                const uint c = (perm >> (2 * k)) & 3u;
                stack[sp] = ca[c];
                entry[sp] = ea[c];
                sp -= ha[c];
            }
            *ref_ = stack[--sp];
            *sp_ = sp;
            return 1;
        }
    }
    while (sp > 0) {
        --sp;
        if (entry[sp] <= r->tlim * (1.0f + 2.0f * BOUNCE_GAMMA(3))) {
            *ref_ = stack[sp];
            *sp_ = sp;
            return 1;
        }
    }
    return 0;
}

// The rays of the lanes in `act` one by one through the subtree at `start`, their hits written
// back into the packet. Not inlined: inside the packet loop it made camera packets, which never
// get here, 5% slower. (Stepping the 16 rays in turn, to overlap their memory waits, measured 10%
// slower than one after the other.)
__attribute__((noinline)) void trace_lanes(Packet* p, __global const float* nodes,
                                           __global const float* leaves, uint start, vi act,
                                           int any_hit) {
    float ox[16], oy[16], oz[16], ix[16], iy[16], iz[16], tmin[16], tlim[16], t[16], u[16], v[16];
    float dx[16], dy[16], dz[16];
    float okx[16], oky[16], okz[16], sx[16], sy[16], sz[16];
    int prim[16], ikx[16], iky[16], ikz[16], ta[16];
    vstore16(act, 0, ta);
    vstore16(p->ox, 0, ox), vstore16(p->oy, 0, oy), vstore16(p->oz, 0, oz);
    vstore16(p->ix, 0, ix), vstore16(p->iy, 0, iy), vstore16(p->iz, 0, iz);
    vstore16(p->dx, 0, dx), vstore16(p->dy, 0, dy), vstore16(p->dz, 0, dz);
    vstore16(p->tmin, 0, tmin), vstore16(p->tlim, 0, tlim), vstore16(p->t, 0, t);
    vstore16(p->u, 0, u), vstore16(p->v, 0, v), vstore16(p->prim, 0, prim);
    vstore16(p->okx, 0, okx), vstore16(p->oky, 0, oky), vstore16(p->okz, 0, okz);
    vstore16(p->sx, 0, sx), vstore16(p->sy, 0, sy), vstore16(p->sz, 0, sz);
    vstore16(select(select((vi)0, (vi)1, p->kx1), (vi)2, p->kx2), 0, ikx);
    vstore16(select(select((vi)0, (vi)1, p->ky1), (vi)2, p->ky2), 0, iky);
    vstore16(select(select((vi)0, (vi)1, p->kz1), (vi)2, p->kz2), 0, ikz);
    uint stack[BOUNCE_STACK];
    float entry[BOUNCE_STACK];
    int count[2] = {0, 0};
    for (int k = 0; k < 16; ++k) {
        if (!ta[k]) continue;
        Ray1 r;
        r.ox = ox[k], r.oy = oy[k], r.oz = oz[k], r.ix = ix[k], r.iy = iy[k], r.iz = iz[k];
        r.dx = dx[k], r.dy = dy[k], r.dz = dz[k];
        r.tmin = tmin[k], r.tlim = tlim[k], r.t = t[k], r.u = u[k], r.v = v[k], r.prim = prim[k];
        r.negx = -(as_int(r.ix) < 0), r.negy = -(as_int(r.iy) < 0), r.negz = -(as_int(r.iz) < 0);
        r.okx = okx[k], r.oky = oky[k], r.okz = okz[k], r.sx = sx[k], r.sy = sy[k], r.sz = sz[k];
        r.ikx = ikx[k], r.iky = iky[k], r.ikz = ikz[k];
        // The ray's own octant (packet_init's `order` for a packet of one), but the packet's for
        // any-hit queries (the header comment says why).
        r.order = any_hit ? p->order : (r.negx & 1) | (r.negy & 2) | (r.negz & 4);
        uint ref = start;
        int sp = 0;
        while (step_one(&r, &ref, &sp, stack, entry, nodes, leaves, any_hit, count)) {
        }
        tmin[k] = r.tmin, tlim[k] = r.tlim, t[k] = r.t, u[k] = r.u, v[k] = r.v, prim[k] = r.prim;
    }
    p->tmin = vload16(0, tmin), p->tlim = vload16(0, tlim), p->t = vload16(0, t);
    p->u = vload16(0, u), p->v = vload16(0, v), p->prim = vload16(0, prim);
#ifdef BOUNCE_COUNT
    p->n_nodes += count[0], p->n_prims += count[1];
#endif
}

#endif  // BOUNCE_LEAF_VERTICES

#endif
