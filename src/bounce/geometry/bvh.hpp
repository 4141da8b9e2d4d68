// The bounding volume hierarchy of kernels/intersect.cl: built on the host with the binned surface
// area heuristic over the finite primitives (spheres and triangles; infinite planes stay outside)
// and flattened into the arrays the kernel reads.
//
// Layout: a binary tree whose nodes hold the boxes of their two children (one 64-byte node fetch
// tests both), children named by 32-bit references: an interior node's index, or a leaf
// (kLeafBit | count << kLeafCountShift | first) naming `count` consecutive primitive slots of the
// leaf order. The root is a reference too, so that a scene of a few primitives is one leaf.
// The kernel reads the binary tree collapsed into a 4-wide one (Bvh4 below): the same boxes and
// leaves, fewer levels.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include "shared/bvh_layout.h"

namespace bounce {

// An axis-aligned box in float. Empty: lo > hi.
using Box3f = ::bounce_box3f;
static_assert(sizeof(Box3f) == BOUNCE_BVH4_BOX_FLOATS * 4);

struct BvhNode {
    Box3f child_box[2];
    std::uint32_t child[2];  // references (see above)
    std::uint32_t axis;      // the split axis: child 0 holds the smaller centroids along it
    std::uint32_t pad;
};
static_assert(sizeof(BvhNode) == 64);

// The references and bounds the kernel shares (kernels/shared/bvh_layout.h).
inline constexpr std::uint32_t kLeafBit = BOUNCE_LEAF_BIT;
inline constexpr int kLeafCountShift = BOUNCE_LEAF_SHIFT;
inline constexpr std::uint32_t kLeafFirstMask = BOUNCE_LEAF_FIRST_MASK;
static_assert(kLeafFirstMask == (1u << kLeafCountShift) - 1);
static_assert(kLeafBit >> kLeafCountShift == BOUNCE_LEAF_COUNT_MASK + 1);
inline constexpr std::size_t kBvhMaxLeafSize = BOUNCE_BVH_MAX_LEAF_SIZE;  // 4 bits of count
static_assert(kBvhMaxLeafSize == BOUNCE_LEAF_COUNT_MASK);
// The depth the builder allows, which bounds the kernel's traversal stack.
inline constexpr std::size_t kBvhMaxDepth = BOUNCE_BVH_MAX_DEPTH;
// Beyond this depth the builder splits at the object median, which bounds the depth by
// kBvhMedianDepth + log2(primitives) whatever the input (all centroids equal, say).
inline constexpr std::size_t kBvhMedianDepth = 32;

inline bool bvh_is_leaf(std::uint32_t ref) { return ref & kLeafBit; }
inline std::uint32_t bvh_leaf_first(std::uint32_t ref) { return ref & kLeafFirstMask; }
inline std::uint32_t bvh_leaf_count(std::uint32_t ref) { return (ref >> kLeafCountShift) & 15u; }
inline std::uint32_t bvh_leaf_ref(std::uint32_t first, std::uint32_t count) {
    return kLeafBit | (count << kLeafCountShift) | first;
}

struct BvhOptions {
    std::size_t leaf_size = 4;  // most primitives per leaf, 1..kBvhMaxLeafSize
    int bins = 32;              // SAH bins per axis over the centroid bounds
    float traversal_cost = 1;   // SAH cost of one node visit, in primitive tests
    // Threads of the build: 0 for one a hardware thread, 1 for none besides the caller's. The
    // tree is the same whatever the count (the same splits; collapse_bvh4 numbers the nodes).
    std::size_t threads = 0;
};

struct BvhStats {
    std::size_t primitives = 0;
    std::size_t nodes = 0;  // interior nodes
    std::size_t leaves = 0;
    std::size_t max_depth = 0;  // levels of interior nodes above the deepest leaf
    std::size_t max_leaf_size = 0;
    double sah_cost = 0;  // expected cost, in primitive tests, of a ray through the root box
    double build_seconds = 0;
};

struct Bvh {
    std::vector<BvhNode> nodes;
    std::uint32_t root = bvh_leaf_ref(0, 0);  // an empty leaf when there are no primitives
    Box3f bounds{{1, 1, 1}, {0, 0, 0}};
    // Leaf order: slot k of the leaves holds input primitive order[k].
    std::vector<std::uint32_t> order;
    BvhStats stats;
};

// The kernel's layout: the binary tree collapsed into a 4-wide one. The binary tree is cut into
// treelets of at most 4 slots (leaves or binary nodes that start a wide node of their own); each
// treelet is a wide node whose children are its slots, in the binary tree's left-to-right order.
// The cut minimises the sum of the wide nodes' surface areas (collapse_bvh4), the expected number
// of wide nodes a ray enters: a traversal tests all four boxes of each node it enters, so a node
// of 2 children costs as much as one of 4, and the fixed two-level collapse (each binary node with
// its children's children) left half the nodes of the bench meshes with 2 children (every binary
// node over two leaves); this cut has a fourth as many such nodes, and 20-27% fewer nodes. The
// opened binary nodes of a treelet keep their split axes, which give, for each of the 8 octants of
// a packet's direction (bit a: it travels towards -a), the order in which to visit the slots: the
// binary tree's near-child-first order. visit[o / 4] holds octant o's order in its byte o % 4: two
// bits a slot, the first visited lowest. An unused slot has the reference kBvh4Empty and an empty
// box (lo = FLT_MAX, hi = -FLT_MAX) that every slab test refuses; unused slots come last. The boxes
// are the binary tree's, unchanged: the same boxes, so the same hits.
using Bvh4Node = ::bounce_bvh4_node;  // child_box[4], child[4], visit[2], pad[2]
static_assert(sizeof(Bvh4Node) == BOUNCE_BVH4_NODE_FLOATS * 4);
static_assert(offsetof(Bvh4Node, child_box[1]) == BOUNCE_BVH4_BOX_FLOATS * 4);
static_assert(offsetof(Bvh4Node, child) == BOUNCE_BVH4_CHILD * 4);
static_assert(offsetof(Bvh4Node, visit) == BOUNCE_BVH4_VISIT * 4);
inline constexpr std::uint32_t kBvh4Empty = kLeafBit;  // a leaf of 0 primitives
// Slot visited k-th (k = 0..3) by a packet of direction octant `octant` (0..7).
inline std::uint32_t bvh4_visit_slot(const Bvh4Node& n, unsigned octant, unsigned k) {
    return (n.visit[octant / 4] >> (8 * (octant % 4) + 2 * k)) & 3u;
}
// A 4-wide traversal pushes at most 3 children a level; every wide level descends at least one
// binary level (a slot left unopened is one level down), so at most kBvhMaxDepth levels.
inline constexpr std::size_t kBvh4MaxStack = BOUNCE_STACK;
static_assert(kBvh4MaxStack == 3 * kBvhMaxDepth + 1);

struct Bvh4 {
    std::vector<Bvh4Node> nodes;
    std::uint32_t root = bvh_leaf_ref(0, 0);  // a leaf reference when the binary root is a leaf
};

// Collapses `bvh` (as build_bvh returns it) into the 4-wide layout; leaf references unchanged.
Bvh4 collapse_bvh4(const Bvh& bvh);

// Builds the hierarchy over `boxes` (one per primitive, each non-empty and finite). Throws
// Error(Exit::bad_input) for a leaf size outside 1..kBvhMaxLeafSize, more than kLeafFirstMask
// primitives, or a non-finite box.
Bvh build_bvh(std::span<const Box3f> boxes, const BvhOptions& options = {});

// Float box of a double interval, rounded outward so that it contains [lo, hi].
Box3f outward_box(const double lo[3], const double hi[3]);

}  // namespace bounce
