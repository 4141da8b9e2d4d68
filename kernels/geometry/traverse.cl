// The traversal of the 4-wide BVH by a packet: node by node in the packet's visit order, each
// leaf's primitives tested with the primitive files' packet tests, planes beside the tree.
#ifndef BOUNCE_GEOMETRY_TRAVERSE_CL
#define BOUNCE_GEOMETRY_TRAVERSE_CL

#include "geometry/plane.cl"
#include "geometry/slab.cl"
#include "geometry/sphere.cl"
#include "geometry/triangle.cl"
#include "shared/bvh_layout.h"

// Starts fetching what a node's child reference names: its first two cache lines and its last
// (a node's two; a leaf block whole up to 3 lines, its size guessed from a strip's n + 2 distinct
// vertices; an empty slot fetches the first block's line, which costs nothing). Without loops or
// branches: it runs for every child of every node entered. On the 2M-triangle mesh most of the
// traversal's time was the wait for these lines (perf annotate: the first load of a leaf and of
// a node).
BOUNCE_INLINE void prefetch_child(__global const float* nodes, __global const float* records,
                                  uint ref) {
    const int leaf = (ref & BOUNCE_LEAF_BIT) != 0;
    const uint n = (ref >> BOUNCE_LEAF_SHIFT) & BOUNCE_LEAF_COUNT_MASK;
#ifdef BOUNCE_LEAF_VERTICES
    const uint lf = 4 * (ref & BOUNCE_LEAF_FIRST_MASK), lw = 5 * n + 7;
#else
    const uint lf = BOUNCE_RECORD * (ref & BOUNCE_LEAF_FIRST_MASK), lw = BOUNCE_RECORD * n + 1;
#endif
    __global const float* b =
        leaf ? records + lf : nodes + BOUNCE_BVH4_NODE_FLOATS * (leaf ? 0u : ref);
    const uint last = leaf ? lw - 1 : 31;
    BOUNCE_PREFETCH(b);
    BOUNCE_PREFETCH(b + 16);
    BOUNCE_PREFETCH(b + last);
}

#include "geometry/single.cl"

// ---- traversal ---------------------------------------------------------------------------------
// Packets fall back to single rays (Benthin et al. 2012): with `single` (1 only in triangle-only
// programs), a subtree that at most BOUNCE_SINGLE_BELOW of the packet's live lanes enter is traced
// by those rays one by one (geometry/single.cl), and the packet goes on with the next subtree on
// its stack. Measured on AVX2 (1M rays, bunny and sponza): random rays 1.4-1.8x, diffuse bounces
// of camera rays in pixel order 1.1-1.4x; a camera's packets, which share their origin, keep the
// packet traversal alone (with the fallback's bookkeeping they were 9% slower).
#define BOUNCE_SINGLE_BELOW 4

// The lanes set in a mask (a tree of adds, whatever builtins the compiler has).
BOUNCE_INLINE int count_lanes(vi m) {
    const vi x = m & 1;
    const int8 a = x.lo + x.hi;
    const int4 b = a.lo + a.hi;
    const int2 c = b.lo + b.hi;
    return c.x + c.y;
}

BOUNCE_INLINE void traverse(Packet* p, __global const float* nodes, __global const float* records,
                            uint root, int any_hit, int single, vf inv_a, vf sqrt_a) {
    (void)inv_a, (void)sqrt_a, (void)single;
    uint stack[BOUNCE_STACK];
    vf entry[BOUNCE_STACK];  // per lane, where the ray enters the pushed subtree's box
    int sp = 0;
    uint ref = root;
    vf cur = (vf)-INFINITY;  // where the lanes enter the subtree at ref (the root: all of them)
    (void)cur;
    // Terminates: the nodes form a tree whose every reference points to a later node, each node is
    // entered at most once, and the stack is bounded (BOUNCE_STACK: 3 entries a wide level).
    for (;;) {
#ifdef BOUNCE_LEAF_VERTICES
        // The lanes that enter the subtree no farther than their best (the pop test's rule).
        const vi act = (cur <= p->tlim * (1.0f + 2.0f * BOUNCE_GAMMA(3))) & (cur < INFINITY) &
                       (p->tmin <= p->tlim);
        if (single && count_lanes(act) <= BOUNCE_SINGLE_BELOW) {
            trace_lanes(p, nodes, records, ref, act, any_hit);
        } else
#endif
            if (ref & BOUNCE_LEAF_BIT) {
            const uint first = ref & BOUNCE_LEAF_FIRST_MASK,
                       end = first + (ref >> BOUNCE_LEAF_SHIFT & BOUNCE_LEAF_COUNT_MASK);
#ifdef BOUNCE_COUNT
            p->n_prims += end - first;
#endif
#ifdef BOUNCE_LEAF_VERTICES
            leaf_triangles(p, records + 4 * first, end - first, any_hit);
#else
            for (uint k = first; k < end; ++k) {
                __global const float* r = records + BOUNCE_RECORD * k;
#if defined(BOUNCE_HAS_SPHERES) && defined(BOUNCE_HAS_TRIANGLES)
                if (BOUNCE_IS_SPHERE(r))
                    sphere_test(p, r, inv_a, sqrt_a, any_hit);
                else
                    triangle_test(p, r, any_hit);
#elif defined(BOUNCE_HAS_SPHERES)
                sphere_test(p, r, inv_a, sqrt_a, any_hit);
#elif defined(BOUNCE_HAS_TRIANGLES)
                triangle_test(p, r, any_hit);
#else
                (void)r;
#endif
            }
#endif
            if (any_hit && !any_v(p->tmin <= p->tlim)) break;
        } else {
            // A 4-wide node (kernels/shared/bvh_layout.h): child boxes at 6 c, references at
            // 24 + c, the visit orders at 28 and 29. All four boxes are tested (an unused slot's
            // box is empty), then the children hit are pushed in reverse visit order, and the
            // first is popped.
            __global const float* nd = nodes + BOUNCE_BVH4_NODE_FLOATS * ref;
#ifdef BOUNCE_COUNT
            p->n_nodes++;
#endif
            // Every child is prefetched before the box tests, hit or not: the loads of the one
            // visited next follow at once, and the tests hide part of their wait (measured: 3-6%
            // on the triangle scenes over prefetching only the children pushed, after the tests).
            for (int c = 0; c < 4; ++c)
                prefetch_child(nodes, records, as_uint(nd[BOUNCE_BVH4_CHILD + c]));
            vf e0, e1, e2, e3;
            int h0, h1, h2, h3;
            if (p->shared_origin) {
                // The planes' b - o for all four boxes in two vector subtractions; the slab
                // tests then read them as broadcast operands (3-9% on camera rays).
                float d[24];
                vstore16(vload16(0, nd) - p->o16, 0, d);
                vstore8(vload8(0, nd + 16) - p->o8, 0, d + 16);
                h0 = any_v(slab_shared(p, d, &e0)), h1 = any_v(slab_shared(p, d + 6, &e1));
                h2 = any_v(slab_shared(p, d + 12, &e2)), h3 = any_v(slab_shared(p, d + 18, &e3));
            } else {
                h0 = any_v(slab(p, nd, &e0)), h1 = any_v(slab(p, nd + 6, &e1));
                h2 = any_v(slab(p, nd + 12, &e2)), h3 = any_v(slab(p, nd + 18, &e3));
            }
            if (h0 | h1 | h2 | h3) {
                // The slots in the order the binary tree visits them for this packet's direction
                // octant (bounce_bvh4_node.visit: two bits a slot, the first visited lowest),
                // pushed last first. The stack holds 3 entries a level at most (BOUNCE_STACK):
                // never full here.
                const uint perm =
                    (as_uint(nd[BOUNCE_BVH4_VISIT + (p->order >> 2)]) >> (8 * (p->order & 3))) &
                    0xffu;
#define BOUNCE_PUSH(K)                                                  \
    {                                                                   \
        const uint c = (perm >> (2 * (K))) & 3u;                        \
        const int h = c == 0 ? h0 : c == 1 ? h1 : c == 2 ? h2 : h3;     \
        if (h) {                                                        \
            const uint r = as_uint(nd[BOUNCE_BVH4_CHILD + c]);          \
            stack[sp] = r;                                              \
            entry[sp++] = c == 0 ? e0 : c == 1 ? e1 : c == 2 ? e2 : e3; \
        }                                                               \
    }
                BOUNCE_PUSH(3)
                BOUNCE_PUSH(2)
                BOUNCE_PUSH(1)
                BOUNCE_PUSH(0)
#undef BOUNCE_PUSH
                ref = stack[--sp];
                cur = entry[sp];
                continue;
            }
        }
        // Pop the nearest pushed subtree that some lane can still reach: entered no farther than
        // its current best (with the slab test's enlargement, so that nothing the test would accept
        // is skipped).
        int found = 0;
        while (sp > 0) {
            --sp;
            if (any_v(entry[sp] <= p->tlim * (1.0f + 2.0f * BOUNCE_GAMMA(3)))) {
                found = 1;
                break;
            }
        }
        if (!found) break;
        ref = stack[sp];
        cur = entry[sp];
    }
}

BOUNCE_INLINE void trace_packet(Packet* p, __global const float* nodes,
                                __global const float* records, uint root,
                                __global const float* planes, uint plane_count, int any_hit) {
#ifdef BOUNCE_HAS_PLANES
    for (uint k = 0; k < plane_count; ++k) plane_test(p, planes + BOUNCE_PLANE_FLOATS * k, any_hit);
#else
    (void)planes, (void)plane_count;
#endif
#ifdef BOUNCE_COUNT
    p->n_nodes = 0, p->n_prims = 0;
#endif
#ifdef BOUNCE_HAS_SPHERES
#ifdef cl_khr_fp64
    {
        const vd ex = __builtin_convertvector(p->dx, vd), ey = __builtin_convertvector(p->dy, vd),
                 ez = __builtin_convertvector(p->dz, vd);
        p->inv_a = 1.0 / fma(ez, ez, fma(ey, ey, ex * ex));
    }
#endif
    const vf a = dot3_vf(p->dx, p->dy, p->dz, p->dx, p->dy, p->dz);
    traverse(p, nodes, records, root, any_hit, 0, 1.0f / a, sqrt(a));
#elif defined(BOUNCE_LEAF_VERTICES)
    // Two instances of the loop: the one without the fallback has none of its bookkeeping.
    if (p->shared_origin)
        traverse(p, nodes, records, root, any_hit, 0, (vf)0.0f, (vf)0.0f);
    else
        traverse(p, nodes, records, root, any_hit, 1, (vf)0.0f, (vf)0.0f);
#else
    traverse(p, nodes, records, root, any_hit, 0, (vf)0.0f, (vf)0.0f);
#endif
}

#endif
