// The 4-wide BVH as kernels/intersect.cl reads it; built by src/bounce/geometry/bvh.cpp (the
// layout's description: src/bounce/geometry/bvh.hpp, Bvh4Node).
#ifndef BOUNCE_SHARED_BVH_LAYOUT_H
#define BOUNCE_SHARED_BVH_LAYOUT_H

#include "shared/types.h"

// A child reference: an interior node's index, or a leaf
// BOUNCE_LEAF_BIT | count << BOUNCE_LEAF_SHIFT | first, naming `count` consecutive slots.
#define BOUNCE_LEAF_BIT 0x80000000u
#define BOUNCE_LEAF_SHIFT 27
#define BOUNCE_LEAF_FIRST_MASK 0x07ffffffu
#define BOUNCE_LEAF_COUNT_MASK 15u
#define BOUNCE_BVH_MAX_LEAF_SIZE 15  // the 4 bits of count
// The depth of the binary tree (checked by the builder), which bounds the 4-wide tree's.
#define BOUNCE_BVH_MAX_DEPTH 64
// The traversal stack: a 4-wide traversal pushes at most 3 children a level.
#define BOUNCE_STACK (3 * BOUNCE_BVH_MAX_DEPTH + 1)

// An axis-aligned box in float. Empty: lo > hi.
typedef struct bounce_box3f {
    bounce_f32 lo[3], hi[3];
} bounce_box3f;

// A 4-wide node: child boxes 0..3, child references 0..3, the visit orders of the 8 direction
// octants (two bits a slot, the first visited lowest: visit[o / 4] byte o % 4), 2 words of 0.
typedef struct bounce_bvh4_node {
    bounce_box3f child_box[4];
    bounce_u32 child[4];
    bounce_u32 visit[2];
    bounce_u32 pad[2];
} bounce_bvh4_node;

// The node as the kernel indexes it, in floats: child c's box (lo xyz, hi xyz) at
// BOUNCE_BVH4_BOX_FLOATS c, its reference at BOUNCE_BVH4_CHILD + c, the visit orders at
// BOUNCE_BVH4_VISIT and BOUNCE_BVH4_VISIT + 1.
#define BOUNCE_BVH4_NODE_FLOATS 32
#define BOUNCE_BVH4_BOX_FLOATS 6
#define BOUNCE_BVH4_CHILD 24
#define BOUNCE_BVH4_VISIT 28

#endif
