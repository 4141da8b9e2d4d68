// The bounding volume hierarchy of kernels/intersect.cl: built on the host with the binned surface
// area heuristic over the finite primitives (spheres and triangles; infinite planes stay outside)
// and flattened into the arrays the kernel reads.
//
// Layout: a binary tree whose nodes hold the boxes of their two children (one 64-byte node fetch
// tests both), children named by 32-bit references: an interior node's index, or a leaf
// (kLeafBit | count << kLeafCountShift | first) naming `count` consecutive primitive slots of the
// leaf order. The root is a reference too, so that a scene of a few primitives is one leaf.
// The kernel reads the binary tree collapsed into a 4-wide one (Bvh4 below): the same boxes and
// leaves, half the levels.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace bounce {

// An axis-aligned box in float. Empty: lo > hi.
struct Box3f {
    float lo[3], hi[3];
};

struct BvhNode {
    Box3f child_box[2];
    std::uint32_t child[2];  // references (see above)
    std::uint32_t axis;      // the split axis: child 0 holds the smaller centroids along it
    std::uint32_t pad;
};
static_assert(sizeof(BvhNode) == 64, "the kernel reads a node as 16 floats");

inline constexpr std::uint32_t kLeafBit = 0x8000'0000u;
inline constexpr int kLeafCountShift = 27;
inline constexpr std::uint32_t kLeafFirstMask = (1u << kLeafCountShift) - 1;
inline constexpr std::size_t kBvhMaxLeafSize = 15;  // 4 bits of count
// The kernel's traversal stack: a binary tree needs at most one entry per level.
inline constexpr std::size_t kBvhMaxDepth = 64;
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

// The kernel's layout: the binary tree collapsed into a 4-wide one (each node takes its binary
// node's children, or their children where those are interior), which halves the depth and so the
// dependent node fetches and stack operations of a traversal. Children come in pairs: slots 0, 1
// from the binary left child (or the left child itself in slot 0 when it is a leaf) and 2, 3 from
// the right one; axis[0] is the binary node's split axis, axis[1], axis[2] the pairs' (so that a
// packet visits the children in the binary tree's direction order). An unused slot has the
// reference kBvh4Empty and an empty box (lo = FLT_MAX, hi = -FLT_MAX) that every slab test refuses.
// The boxes are the binary tree's, unchanged: the same boxes, so the same hits.
struct Bvh4Node {
    Box3f child_box[4];
    std::uint32_t child[4];
    std::uint32_t axis[3];
    std::uint32_t pad;
};
static_assert(sizeof(Bvh4Node) == 128, "the kernel reads a 4-wide node as 32 floats");
inline constexpr std::uint32_t kBvh4Empty = kLeafBit;  // a leaf of 0 primitives
// A 4-wide traversal pushes at most 3 children a level over at most ceil(kBvhMaxDepth / 2) levels.
inline constexpr std::size_t kBvh4MaxStack = 3 * ((kBvhMaxDepth + 1) / 2) + 1;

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
