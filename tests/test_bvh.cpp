// The host BVH (src/bounce/geometry/bvh.hpp): structural invariants on random, degenerate and tiny
// inputs. The traversal over it is checked against brute force in tests/test_intersect.cpp.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "bounce/core/error.hpp"
#include "bounce/geometry/bvh.hpp"
#include "support.hpp"

using namespace bounce;

namespace {

bool contains(const Box3f& outer, const Box3f& inner) {
    for (int a = 0; a < 3; ++a)
        if (!(outer.lo[a] <= inner.lo[a] && inner.hi[a] <= outer.hi[a])) return false;
    return true;
}

std::string box_str(const Box3f& b) {
    std::ostringstream s;
    s << "[" << b.lo[0] << "," << b.lo[1] << "," << b.lo[2] << "]-[" << b.hi[0] << "," << b.hi[1]
      << "," << b.hi[2] << "]";
    return s.str();
}

bool same_box(const Box3f& a, const Box3f& b) {
    return std::memcmp(&a, &b, sizeof(Box3f)) == 0;  // the kernel must see the very same floats
}

// One leaf or interior subtree as the binary tree has it: the reference's box and, for the
// comparison with the 4-wide tree, the leaves below in the binary tree's child order.
struct LeafSeq {
    std::vector<std::uint32_t> refs;
    std::vector<Box3f> boxes;
};

void binary_leaves(const Bvh& bvh, std::uint32_t ref, const Box3f& box, LeafSeq& out) {
    if (bvh_is_leaf(ref)) {
        out.refs.push_back(ref), out.boxes.push_back(box);
        return;
    }
    const BvhNode& n = bvh.nodes[ref];
    for (int c = 0; c < 2; ++c) binary_leaves(bvh, n.child[c], n.child_box[c], out);
}

// The 4-wide tree's leaves in child order 0..3, skipping unused slots, with the checks of its
// own invariants: forward references, each node once, unused slots last, empty and refused, each
// octant's visit order a permutation of the slots, depth within the kernel's stack bound.
void wide_leaves(const Bvh4& w, std::uint32_t ref, const Box3f& box, std::int64_t parent,
                 std::size_t depth, std::vector<int>& seen, LeafSeq& out) {
    if (bvh_is_leaf(ref)) {
        out.refs.push_back(ref), out.boxes.push_back(box);
        return;
    }
    INFO("wide node " << ref << " parent " << parent << " depth " << depth);
    REQUIRE(ref < w.nodes.size());
    REQUIRE(std::int64_t(ref) > parent);
    REQUIRE(seen[ref]++ == 0);
    REQUIRE(3 * depth + 4 <= kBvh4MaxStack);  // the pushes of this node fit the kernel's stack
    const Bvh4Node& n = w.nodes[ref];
    for (unsigned o = 0; o < 8; ++o) {
        unsigned mask = 0;
        for (unsigned k = 0; k < 4; ++k) mask |= 1u << bvh4_visit_slot(n, o, k);
        INFO("octant " << o);
        REQUIRE(mask == 15u);
    }
    int used = 0;
    for (int c = 0; c < 4; ++c) {
        if (n.child[c] == kBvh4Empty) {
            INFO("unused slot " << c << " box " << box_str(n.child_box[c]));
            for (int a = 0; a < 3; ++a) REQUIRE(n.child_box[c].lo[a] > n.child_box[c].hi[a]);
            continue;
        }
        REQUIRE(used++ == c);  // the used slots come first
        INFO("slot " << c << " box " << box_str(n.child_box[c]) << " in " << box_str(box));
        REQUIRE(contains(box, n.child_box[c]));
        wide_leaves(w, n.child[c], n.child_box[c], std::int64_t(ref), depth + 1, seen, out);
    }
    REQUIRE(used >= 2);
}

// The leaves in the order a packet of direction octant `o` visits them (bit a: it travels towards
// -a): the binary tree near child first (child 0 holds the smaller centroids along the split
// axis), the wide tree in its nodes' visit orders, skipping unused slots.
void binary_visit(const Bvh& bvh, std::uint32_t ref, unsigned o, std::vector<std::uint32_t>& out) {
    if (bvh_is_leaf(ref)) {
        out.push_back(ref);
        return;
    }
    const BvhNode& n = bvh.nodes[ref];
    const int first = (o >> n.axis) & 1;
    binary_visit(bvh, n.child[first], o, out);
    binary_visit(bvh, n.child[1 - first], o, out);
}
void wide_visit(const Bvh4& w, std::uint32_t ref, unsigned o, std::vector<std::uint32_t>& out) {
    if (bvh_is_leaf(ref)) {
        if (ref != kBvh4Empty) out.push_back(ref);
        return;
    }
    const Bvh4Node& n = w.nodes[ref];
    for (unsigned k = 0; k < 4; ++k) wide_visit(w, n.child[bvh4_visit_slot(n, o, k)], o, out);
}

double half_area(const Box3f& b) {
    const double x = double(b.hi[0]) - b.lo[0], y = double(b.hi[1]) - b.lo[1],
                 z = double(b.hi[2]) - b.lo[2];
    return x * y + y * z + z * x;
}

// The sum of the wide nodes' areas (each node's box as its parent holds it), which the collapse
// minimises over the ways to cut the binary tree into treelets of at most 4 slots.
double wide_cost(const Bvh4& w, std::uint32_t ref, const Box3f& box) {
    if (bvh_is_leaf(ref)) return 0;
    double c = half_area(box);
    for (int s = 0; s < 4; ++s) c += wide_cost(w, w.nodes[ref].child[s], w.nodes[ref].child_box[s]);
    return c;
}
// The same sum for one such cut: the fixed two-level collapse (a wide node takes its binary
// node's children, or their children where those are interior).
double two_level_cost(const Bvh& bvh, std::uint32_t ref, const Box3f& box) {
    if (bvh_is_leaf(ref)) return 0;
    double c = half_area(box);
    const BvhNode& n = bvh.nodes[ref];
    for (int k = 0; k < 2; ++k) {
        if (bvh_is_leaf(n.child[k])) continue;
        const BvhNode& g = bvh.nodes[n.child[k]];
        for (int j = 0; j < 2; ++j) c += two_level_cost(bvh, g.child[j], g.child_box[j]);
    }
    return c;
}
// Both sums add at most 2^20 positive terms in double, in different orders: each is within
// n eps < 2^20 2^-53 < 1e-9 of its exact value, relatively (Higham, Accuracy and Stability of
// Numerical Algorithms, 2nd ed., §4.2).
constexpr double kSumRel = 1e-9;

// The collapse keeps the binary tree's leaves, their boxes bit for bit and their order: the
// kernel then tests the same boxes and primitives, and for every direction octant visits the
// leaves in the binary tree's near-child-first order. Its sum of node areas is at most the
// fixed two-level collapse's.
void check_bvh4(const Bvh& bvh) {
    const Bvh4 w = collapse_bvh4(bvh);
    LeafSeq b, c;
    binary_leaves(bvh, bvh.root, bvh.bounds, b);
    std::vector<int> seen(w.nodes.size(), 0);
    REQUIRE(w.root == bvh.root);  // the binary root is node 0 or a leaf; so is the wide one
    wide_leaves(w, w.root, bvh.bounds, -1, 0, seen, c);
    REQUIRE(b.refs == c.refs);
    REQUIRE(b.boxes.size() == c.boxes.size());
    for (std::size_t i = 0; i < b.boxes.size(); ++i) {
        INFO("leaf " << i << " binary box " << box_str(b.boxes[i]) << " wide box "
                     << box_str(c.boxes[i]));
        REQUIRE(same_box(b.boxes[i], c.boxes[i]));
    }
    for (std::size_t i = 0; i < seen.size(); ++i) {
        INFO("wide node " << i << " unreachable");
        REQUIRE(seen[i] == 1);
    }
    for (unsigned o = 0; o < 8; ++o) {
        std::vector<std::uint32_t> vb, vw;
        binary_visit(bvh, bvh.root, o, vb);
        wide_visit(w, w.root, o, vw);
        INFO("octant " << o);
        REQUIRE(vb == vw);
    }
    if (!bvh_is_leaf(bvh.root)) {
        CHECK(w.nodes.size() <= bvh.nodes.size());
        const double dp = wide_cost(w, w.root, bvh.bounds);
        const double two = two_level_cost(bvh, bvh.root, bvh.bounds);
        INFO("sum of wide node areas " << dp << ", two-level collapse " << two);
        CHECK(dp <= two * (1 + 2 * kSumRel));
    }
}

// Walks the tree from the root and checks every invariant the kernel relies on: each primitive in
// exactly one leaf, the leaves' slot ranges tiling [0, n), every child box containing its subtree
// and its primitives' boxes, leaf sizes within the limit, references only to later nodes (a tree:
// the traversal terminates), depth within the kernel's stack.
void check_bvh(const Bvh& bvh, std::span<const Box3f> boxes, std::size_t leaf_size) {
    const std::size_t n = boxes.size();
    REQUIRE(bvh.order.size() == n);
    std::vector<int> seen_prim(n, 0), seen_slot(n, 0), seen_node(bvh.nodes.size(), 0);
    std::size_t leaves = 0, max_depth = 0;

    struct Item {
        std::uint32_t ref;
        Box3f box;  // the box the parent holds for it (the root: the BVH's bounds)
        std::size_t depth;
        std::int64_t parent;
    };
    std::vector<Item> todo{{bvh.root, bvh.bounds, 0, -1}};
    while (!todo.empty()) {
        const Item it = todo.back();
        todo.pop_back();
        if (bvh_is_leaf(it.ref)) {
            const std::uint32_t first = bvh_leaf_first(it.ref), count = bvh_leaf_count(it.ref);
            INFO("leaf ref " << it.ref << " first " << first << " count " << count);
            REQUIRE(count <= leaf_size);
            REQUIRE((count > 0 || n == 0));
            REQUIRE(std::size_t(first) + count <= n);
            ++leaves;
            max_depth = std::max(max_depth, it.depth);
            for (std::uint32_t k = first; k < first + count; ++k) {
                ++seen_slot[k];
                const std::uint32_t prim = bvh.order[k];
                REQUIRE(prim < n);
                ++seen_prim[prim];
                INFO("slot " << k << " prim " << prim << " box " << box_str(boxes[prim]) << " in "
                             << box_str(it.box));
                REQUIRE(contains(it.box, boxes[prim]));
            }
            continue;
        }
        INFO("node " << it.ref << " parent " << it.parent);
        REQUIRE(it.ref < bvh.nodes.size());
        REQUIRE(std::int64_t(it.ref) > it.parent);  // references point forward: no cycles
        REQUIRE(seen_node[it.ref]++ == 0);
        const BvhNode& node = bvh.nodes[it.ref];
        REQUIRE(node.axis < 3);
        for (int c = 0; c < 2; ++c) {
            INFO("child " << c << " box " << box_str(node.child_box[c]) << " parent box "
                          << box_str(it.box));
            REQUIRE(contains(it.box, node.child_box[c]));
            todo.push_back({node.child[c], node.child_box[c], it.depth + 1, std::int64_t(it.ref)});
        }
    }
    for (std::size_t i = 0; i < n; ++i) {
        INFO("primitive / slot " << i);
        REQUIRE(seen_prim[i] == 1);
        REQUIRE(seen_slot[i] == 1);
    }
    for (std::size_t i = 0; i < bvh.nodes.size(); ++i) {
        INFO("node " << i << " unreachable");
        REQUIRE(seen_node[i] == 1);
    }
    CHECK(leaves == bvh.stats.leaves);
    CHECK(bvh.stats.nodes == bvh.nodes.size());
    if (n > 0) CHECK(bvh.nodes.size() + 1 == leaves);  // a full binary tree
    CHECK(max_depth == bvh.stats.max_depth);
    CHECK(max_depth <= kBvhMaxDepth);
    CHECK(bvh.stats.max_leaf_size <= leaf_size);
    check_bvh4(bvh);
}

Box3f random_box(std::mt19937_64& rng, float scale) {
    std::uniform_real_distribution<float> pos(-scale, scale), size(0, scale * 0.01f);
    Box3f b;
    for (int a = 0; a < 3; ++a) {
        b.lo[a] = pos(rng);
        b.hi[a] = b.lo[a] + size(rng);
    }
    return b;
}

}  // namespace

TEST_CASE("BVH over random boxes keeps every invariant", "[bvh]") {
    const auto seed = test::seed();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    const std::size_t leaf = GENERATE(std::size_t(1), std::size_t(4), std::size_t(15));
    const std::size_t n =
        GENERATE(std::size_t(2), std::size_t(17), std::size_t(1000), std::size_t(100'000));
    INFO("n " << n << " leaf size " << leaf);
    std::vector<Box3f> boxes(n);
    for (auto& b : boxes) b = random_box(rng, 100);
    BvhOptions o;
    o.leaf_size = leaf;
    const Bvh bvh = build_bvh(boxes, o);
    check_bvh(bvh, boxes, leaf);
    // A SAH tree over uniformly scattered small boxes is shallow: far from the median fallback.
    CHECK(bvh.stats.max_depth < kBvhMedianDepth);
}

TEST_CASE("BVH: the same tree whatever the number of build threads", "[bvh]") {
    // 300,000 boxes: above the size from which a range is binned in parallel chunks and subtrees
    // get threads of their own. One in four is snapped to a grid with zeros in it, so that bins
    // and halves hold equal bounds (and zeros) whose merge order could show. Every 12,500th is
    // long, the extreme of its bins: where the chunks of the first split meet (for 2, 3 or 8
    // chunks), a box lost or counted twice at a seam changes the tree.
    const auto seed = test::seed();
    INFO(test::seed_text());
    std::mt19937_64 rng(seed);
    std::vector<Box3f> boxes(300'000);
    for (std::size_t i = 0; i < boxes.size(); ++i) {
        boxes[i] = random_box(rng, 100);
        if (i % 4 == 0)
            for (int a = 0; a < 3; ++a) {
                boxes[i].lo[a] = std::floor(boxes[i].lo[a] / 25) * 25;
                boxes[i].hi[a] = std::max(boxes[i].hi[a], boxes[i].lo[a]);
            }
        if (i % 12'500 == 0) boxes[i].lo[i / 12'500 % 3] -= 150;
    }
    BvhOptions o;
    o.leaf_size = 8;
    o.threads = 1;
    const Bvh serial = build_bvh(boxes, o);
    const Bvh4 serial4 = collapse_bvh4(serial);
    for (std::size_t threads : {std::size_t(2), std::size_t(3), std::size_t(8), std::size_t(0)}) {
        INFO("threads " << threads);
        o.threads = threads;
        const Bvh par = build_bvh(boxes, o);
        check_bvh(par, boxes, 8);
        const Bvh4 par4 = collapse_bvh4(par);
        CHECK(par.order == serial.order);
        CHECK(par.stats.sah_cost == serial.stats.sah_cost);
        CHECK(par.stats.max_depth == serial.stats.max_depth);
        REQUIRE(par4.nodes.size() == serial4.nodes.size());
        CHECK(par4.root == serial4.root);
        CHECK(std::memcmp(par4.nodes.data(), serial4.nodes.data(),
                          par4.nodes.size() * sizeof(Bvh4Node)) == 0);
    }
}

TEST_CASE("BVH when every centroid is the same", "[bvh]") {
    // Identical boxes: no binning can separate them, the object median must, and the depth stays
    // logarithmic (kBvhMedianDepth + log2 n at worst).
    const std::size_t n = 10'000;
    std::vector<Box3f> boxes(n, Box3f{{1, 2, 3}, {1.5f, 2.5f, 3.5f}});
    const Bvh bvh = build_bvh(boxes);
    check_bvh(bvh, boxes, 4);
    CHECK(bvh.stats.max_depth <= std::size_t(std::ceil(std::log2(double(n)))));
    // Nested boxes of one centre: the same, with different sizes.
    for (std::size_t i = 0; i < n; ++i) {
        const float r = 1 + float(i);
        boxes[i] = Box3f{{-r, -r, -r}, {r, r, r}};
    }
    check_bvh(build_bvh(boxes), boxes, 4);
}

TEST_CASE("BVH of one primitive, of none, and of points", "[bvh]") {
    std::vector<Box3f> one{Box3f{{0, 0, 0}, {1, 1, 1}}};
    const Bvh b1 = build_bvh(one);
    check_bvh(b1, one, 4);
    CHECK(b1.nodes.empty());
    CHECK(b1.root == bvh_leaf_ref(0, 1));

    const Bvh b0 = build_bvh(std::span<const Box3f>());
    CHECK(b0.nodes.empty());
    CHECK(bvh_is_leaf(b0.root));
    CHECK(bvh_leaf_count(b0.root) == 0);

    // Zero-area triangles and points: boxes flat in one, two or three axes.
    const auto seed = test::seed();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    std::vector<Box3f> flat(5000);
    for (std::size_t i = 0; i < flat.size(); ++i) {
        flat[i] = random_box(rng, 10);
        for (int a = 0; a < int(i % 4); ++a) flat[i].hi[a] = flat[i].lo[a];
    }
    check_bvh(build_bvh(flat), flat, 4);
    // All on one plane (a flat height field seen edge-on: zero extent in y everywhere).
    for (auto& b : flat) b.lo[1] = b.hi[1] = 0.5f;
    check_bvh(build_bvh(flat), flat, 4);
}

TEST_CASE("BVH rejects options and boxes it cannot hold", "[bvh]") {
    std::vector<Box3f> boxes{Box3f{{0, 0, 0}, {1, 1, 1}}, Box3f{{2, 0, 0}, {3, 1, 1}}};
    BvhOptions o;
    for (std::size_t leaf : {std::size_t(0), kBvhMaxLeafSize + 1}) {
        o.leaf_size = leaf;
        INFO("leaf size " << leaf);
        REQUIRE_THROWS_AS(build_bvh(boxes, o), Error);
    }
    o.leaf_size = 1;
    boxes[1].hi[2] = NAN;
    REQUIRE_THROWS_AS(build_bvh(boxes, o), Error);
    boxes[1].hi[2] = INFINITY;
    REQUIRE_THROWS_AS(build_bvh(boxes, o), Error);
    boxes[1].hi[2] = -1;  // empty: lo > hi
    try {
        build_bvh(boxes, o);
        FAIL("an empty box was accepted");
    } catch (const Error& e) {
        CHECK(e.code() == Exit::bad_input);
        CHECK(std::string(e.what()).find("primitive 1") != std::string::npos);
    }
}

TEST_CASE("outward_box contains its double interval and is the tightest float box", "[bvh]") {
    const auto seed = test::seed();
    INFO("seed " << seed);
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> u(-1e4, 1e4);
    for (int i = 0; i < 100'000; ++i) {
        double lo[3], hi[3];
        for (int a = 0; a < 3; ++a) {
            lo[a] = u(rng);
            hi[a] = lo[a] + std::abs(u(rng)) * 1e-3;
        }
        const Box3f b = outward_box(lo, hi);
        for (int a = 0; a < 3; ++a) {
            INFO("i " << i << " axis " << a << " lo " << lo[a] << " hi " << hi[a]);
            REQUIRE(double(b.lo[a]) <= lo[a]);
            REQUIRE(double(b.hi[a]) >= hi[a]);
            REQUIRE(double(std::nextafter(b.lo[a], INFINITY)) > lo[a]);
            REQUIRE(double(std::nextafter(b.hi[a], -INFINITY)) < hi[a]);
        }
    }
}
