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
//                                             and primitive tests (with those its rays made
//                                             alone: geometry/single.cl), e.g. with
//                                             BOUNCE_CL_OPTIONS=-DBOUNCE_COUNT
//
// Traversal is by packets: one work-item traces 16 consecutive rays held in float16 vectors (the
// caller orders coherent rays so that 16 neighbours are consecutive, e.g. 4x4 pixel tiles). One
// node fetch then serves 16 rays, and every box and primitive test is a handful of AVX-512
// instructions (lib/lanes.cl says why the vectors are explicit); a dead lane (missed, finished, or
// invalid) has tmax < tmin and fails every test.
//
// This file holds the entry kernels; the code by concept, which kernels/render.cl includes too:
//   geometry/packet.cl    the packet of 16 rays, its setup and hit bookkeeping
//   geometry/slab.cl      the box test;  geometry/traverse.cl  the BVH traversal
//   geometry/single.cl    single-ray traversal, for the subtrees few of a packet's rays enter
//   geometry/sphere.cl, triangle.cl, plane.cl   each primitive's packet test, (u, v), surface point
//   geometry/surface.cl   the surface points of 16 hits and the offset origins of secondary rays
//   lib/                  16-lane helpers, AoS <-> SoA shuffles, gathers, the f32 reflection
//   shared/               the layouts and constants the host shares (intersect_layout.h, bvh_layout.h)
//
// Data (all float arrays; ints stored as their bits):
//   nodes     32 floats a 4-wide node: child boxes 0..3 (lo xyz, hi xyz each), child refs 0..3,
//             the visit orders of the 8 direction octants (2 words), 0, 0 (shared/bvh_layout.h
//             bounce_bvh4_node; src/bounce/geometry/bvh.hpp Bvh4Node describes the tree)
//   records   BOUNCE_RECORD floats a BVH primitive slot, in leaf order (shared/intersect_layout.h):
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
#include "geometry/surface.cl"
#include "geometry/traverse.cl"
#include "lib/reflect16.cl"

// A packet's hits to private arrays, lane by lane.
BOUNCE_INLINE void spill_hits16(vf t, vi prim, vf u, vf v, float* ta, int* pa, float* ua,
                                float* va) {
    vstore16(t, 0, ta);
    vstore16(u, 0, ua);
    vstore16(v, 0, va);
    vstore16(prim, 0, pa);
}

// Stores a packet's hits; the (u, v) of sphere and plane hits are computed here, for the winners
// only (sphere_uv, plane_uv).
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
        spill_hits16(t, prim, u, v, ta, pa, ua, va);
        for (uint k = 0; k < min(count, 16u); ++k) {
            if (pa[k] < 0) continue;
            const uint i = first + k;
            const float ox = rays[8 * i], oy = rays[8 * i + 1], oz = rays[8 * i + 2];
            const float dx = rays[8 * i + 4], dy = rays[8 * i + 5], dz = rays[8 * i + 6];
            const float px = ox + ta[k] * dx, py = oy + ta[k] * dy, pz = oz + ta[k] * dz;
            const uint slot = slots[pa[k]];
#ifdef BOUNCE_HAS_PLANES
            if (slot & BOUNCE_PLANE_BIT)
                plane_uv(planes + BOUNCE_PLANE_FLOATS * (slot & ~BOUNCE_PLANE_BIT), px, py, pz,
                         &ua[k], &va[k]);
#endif
#ifdef BOUNCE_HAS_SPHERES
            if (!(slot & BOUNCE_PLANE_BIT)) {
                __global const float* r = records + BOUNCE_RECORD * slot;
                if (BOUNCE_IS_SPHERE(r)) sphere_uv(r, px, py, pz, &ua[k], &va[k]);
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
    spill_hits16(t, prim, u, v, ta, pa, ua, va);
    for (uint k = 0; k < count; ++k) {
        const uint i = first + k;
        hits[4 * i] = ta[k], hits[4 * i + 1] = as_float(pa[k]), hits[4 * i + 2] = ua[k],
                 hits[4 * i + 3] = va[k];
    }
}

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
