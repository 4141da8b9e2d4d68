#include "bounce/geometry/bvh.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cfloat>
#include <chrono>
#include <cmath>
#include <future>
#include <limits>
#include <string>
#include <system_error>
#include <thread>

#ifdef __SSE2__
#include <emmintrin.h>
#endif

#include "bounce/core/error.hpp"

namespace bounce {

namespace {

constexpr int kMaxBins = 64;
// Subtrees of at least this many primitives are built on their own thread (down to kSpawnDepth
// levels: 2^kSpawnDepth threads at most).
constexpr std::size_t kSpawnPrims = 32 * 1024;
constexpr std::size_t kSpawnDepth = 4;
// Ranges of at least this many primitives are binned in up to kMaxBinChunks parallel chunks (one
// a hardware thread): the top levels, where one range holds most primitives, would otherwise run
// on one core.
constexpr std::size_t kParallelBinPrims = 256 * 1024;
constexpr std::size_t kMaxBinChunks = 8;

struct Aabb {
    float lo[3] = {INFINITY, INFINITY, INFINITY};
    float hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    void grow(const float p[3]) {
        for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], p[a]), hi[a] = std::max(hi[a], p[a]);
    }
    void grow(const Box3f& b) {
        for (int a = 0; a < 3; ++a)
            lo[a] = std::min(lo[a], b.lo[a]), hi[a] = std::max(hi[a], b.hi[a]);
    }
    void grow(const Aabb& b) {
        for (int a = 0; a < 3; ++a)
            lo[a] = std::min(lo[a], b.lo[a]), hi[a] = std::max(hi[a], b.hi[a]);
    }
    // Half the surface area, in double (the SAH only compares ratios); 0 for an empty box.
    double half_area() const {
        if (lo[0] > hi[0]) return 0;
        const double x = double(hi[0]) - lo[0], y = double(hi[1]) - lo[1],
                     z = double(hi[2]) - lo[2];
        return x * y + y * z + z * x;
    }
    Box3f box() const { return {{lo[0], lo[1], lo[2]}, {hi[0], hi[1], hi[2]}}; }
};

// The box of an SAH bin. With SSE2 two 4-lane vectors (lane 3 unused): a primitive's box grows
// it by one min and one max. Min and max keep the box they grow on ties (the scalar
// std::min(acc, x) order), so the bounds are those of the scalar code, zeros' signs included.
#ifdef __SSE2__
struct BinBox {
    __m128 lo = _mm_set1_ps(INFINITY), hi = _mm_set1_ps(-INFINITY);
    void grow(const BinBox& b) {
        lo = _mm_min_ps(b.lo, lo);
        hi = _mm_max_ps(b.hi, hi);
    }
    void grow(const Box3f& b) {
        // lo xyz (and hi x); then lo z, hi xyz, moved to lanes 0..2: every load inside b.
        lo = _mm_min_ps(_mm_loadu_ps(b.lo), lo);
        const __m128 h = _mm_loadu_ps(&b.lo[2]);
        hi = _mm_max_ps(_mm_shuffle_ps(h, h, _MM_SHUFFLE(3, 3, 2, 1)), hi);
    }
    Aabb aabb() const {
        alignas(16) float l[4], h[4];
        _mm_store_ps(l, lo);
        _mm_store_ps(h, hi);
        Aabb a;
        for (int k = 0; k < 3; ++k) a.lo[k] = l[k], a.hi[k] = h[k];
        return a;
    }
};
#else
struct BinBox {
    Aabb box;
    void grow(const BinBox& b) { box.grow(b.box); }
    void grow(const Box3f& b) { box.grow(b); }
    Aabb aabb() const { return box; }
};
#endif

// An SAH bin: the union of the boxes whose centroid falls in it, and their count. The children of
// a split are unions of bins, so their boxes come from the bins without another pass over the
// primitives (min and max are exact, in any order).
struct Bin {
    BinBox box;
    std::size_t count = 0;
    void grow(const Bin& b) {
        box.grow(b.box);
        count += b.count;
    }
};
using AxisBins = std::array<std::array<Bin, kMaxBins>, 3>;

struct Builder {
    std::span<const Box3f> boxes;
    std::vector<float> centroid;  // 3 per primitive, and one float of padding
    std::vector<std::uint32_t>& order;
    std::vector<BvhNode>& nodes;
    std::atomic<std::uint32_t> next_node{0};
    BvhOptions opt;
    std::size_t threads = 1;  // opt.threads resolved

    struct Result {
        std::uint32_t ref = 0;
        std::size_t depth = 0, leaves = 0, max_leaf = 0;
        double cost = 0;  // SAH cost of the subtree, times its box's half area
    };
    // A node's two halves: order[begin, mid) and order[mid, end), and their boxes.
    struct Halves {
        std::size_t mid = 0;
        int axis = 0;
        Aabb box[2];
    };

    int bin_of(float c, float lo, float scale) const {
        const int b = int((c - lo) * scale);
        return std::clamp(b, 0, opt.bins - 1);
    }

    Result leaf(std::size_t begin, std::size_t end, const Aabb& bounds) const {
        Result r;
        r.ref = bvh_leaf_ref(std::uint32_t(begin), std::uint32_t(end - begin));
        r.leaves = 1;
        r.max_leaf = end - begin;
        r.cost = double(end - begin) * bounds.half_area();
        return r;
    }

    // Builds the subtree over order[begin, end), whose boxes' union is `bounds`.
    Result build(std::size_t begin, std::size_t end, const Aabb& bounds, std::size_t depth) {
        const std::size_t n = end - begin;
        if (n <= opt.leaf_size) return leaf(begin, end, bounds);

        Aabb cb;  // centroid bounds
        for (std::size_t i = begin; i < end; ++i) cb.grow(&centroid[3 * order[i]]);
        Halves h;
        {
            float extent = 0;
            for (int a = 0; a < 3; ++a)
                if (cb.hi[a] - cb.lo[a] > extent) extent = cb.hi[a] - cb.lo[a], h.axis = a;
            const bool binnable = extent > 0 && std::isfinite(extent) && depth < kBvhMedianDepth;
            if (!(binnable && sah_split(begin, end, cb, h))) median_split(begin, end, h);
        }

        const std::uint32_t index = next_node.fetch_add(1);
        Result l, r;
        std::future<Result> left;
        if (threads > 1 && n >= kSpawnPrims && depth < kSpawnDepth) {
            try {
                left = std::async(std::launch::async,
                                  [&] { return build(begin, h.mid, h.box[0], depth + 1); });
            } catch (const std::system_error&) {
                // No thread to be had (a limit on processes or address space): built here.
            }
        }
        if (left.valid()) {
            r = build(h.mid, end, h.box[1], depth + 1);
            l = left.get();
        } else {
            l = build(begin, h.mid, h.box[0], depth + 1);
            r = build(h.mid, end, h.box[1], depth + 1);
        }
        BvhNode& node = nodes[index];
        node.child_box[0] = h.box[0].box();
        node.child_box[1] = h.box[1].box();
        node.child[0] = l.ref;
        node.child[1] = r.ref;
        node.axis = std::uint32_t(h.axis);
        node.pad = 0;

        Result out;
        out.ref = index;
        out.depth = 1 + std::max(l.depth, r.depth);
        out.leaves = l.leaves + r.leaves;
        out.max_leaf = std::max(l.max_leaf, r.max_leaf);
        out.cost = opt.traversal_cost * bounds.half_area() + l.cost + r.cost;
        return out;
    }

    // Object median along h.axis (or by index when every centroid is the same): always two
    // non-empty halves, so the depth stays logarithmic.
    void median_split(std::size_t begin, std::size_t end, Halves& h) {
        h.mid = begin + (end - begin) / 2;
        const int axis = h.axis;
        std::nth_element(order.begin() + begin, order.begin() + h.mid, order.begin() + end,
                         [&](std::uint32_t a, std::uint32_t b) {
                             return centroid[3 * a + axis] < centroid[3 * b + axis];
                         });
        for (std::size_t i = begin; i < h.mid; ++i) h.box[0].grow(boxes[order[i]]);
        for (std::size_t i = h.mid; i < end; ++i) h.box[1].grow(boxes[order[i]]);
    }

    // Bins order[begin, end) on all three axes into `bins` (empty on entry): the innermost loop
    // of the build. With SSE2 a primitive's three bin indices are one vector computation (the
    // same arithmetic as bin_of).
    void bin_range(std::size_t begin, std::size_t end, const Aabb& cb, const float scale[3],
                   AxisBins& bins) const {
#ifdef __SSE2__
        const int nb = opt.bins;
        const __m128 cb_lo = _mm_setr_ps(cb.lo[0], cb.lo[1], cb.lo[2], 0),
                     sc = _mm_setr_ps(scale[0], scale[1], scale[2], 0);
        alignas(16) std::int32_t k[4];
        for (std::size_t i = begin; i < end; ++i) {
            const std::uint32_t p = order[i];
            // centroid is padded by one float, so the fourth lane of the last one is readable.
            const __m128 c = _mm_loadu_ps(&centroid[3 * p]);
            _mm_store_si128(reinterpret_cast<__m128i*>(k),
                            _mm_cvttps_epi32(_mm_mul_ps(_mm_sub_ps(c, cb_lo), sc)));
            for (int a = 0; a < 3; ++a) {
                Bin& b = bins[std::size_t(a)][std::size_t(std::clamp(k[a], 0, nb - 1))];
                b.box.grow(boxes[p]);
                ++b.count;
            }
        }
#else
        for (std::size_t i = begin; i < end; ++i) {
            const std::uint32_t p = order[i];
            for (int a = 0; a < 3; ++a) {
                Bin& b = bins[a][std::size_t(bin_of(centroid[3 * p + a], cb.lo[a], scale[a]))];
                b.box.grow(boxes[p]);
                ++b.count;
            }
        }
#endif
    }

    // Binned SAH over all three axes (Wald 2007). On success partitions order[begin, end) into
    // h's halves; returns false when every candidate leaves one side empty. A large range is
    // binned in parallel chunks whose bins are then merged (the same bins: unions and counts).
    bool sah_split(std::size_t begin, std::size_t end, const Aabb& cb, Halves& h) {
        const int nb = opt.bins;
        float scale[3];
        for (int a = 0; a < 3; ++a) {
            // An extent so thin that nb / e overflows bins nothing apart: no candidate, as a
            // zero extent (and no float-to-int conversion of an infinity).
            const float e = cb.hi[a] - cb.lo[a];
            scale[a] = e > 0 && std::isfinite(float(nb) / e) ? float(nb) / e : 0;
        }
        const std::size_t n = end - begin;
        const std::size_t chunks =
            n >= kParallelBinPrims ? std::min<std::size_t>(kMaxBinChunks, threads) : 1;
        AxisBins serial;
        std::vector<AxisBins> part(chunks > 1 ? chunks : 0);
        if (chunks == 1) {
            bin_range(begin, end, cb, scale, serial);
        } else {
            auto chunk = [&, n, chunks](std::size_t c) {
                bin_range(begin + n * c / chunks, begin + n * (c + 1) / chunks, cb, scale, part[c]);
            };
            std::vector<std::future<void>> jobs;
            jobs.reserve(chunks);
            std::size_t c = 1;
            try {
                for (; c < chunks; ++c) jobs.push_back(std::async(std::launch::async, chunk, c));
            } catch (const std::system_error&) {
                // No thread to be had: the chunks not started are binned here.
            }
            for (std::size_t k = c; k < chunks; ++k) chunk(k);
            chunk(0);
            for (auto& j : jobs) j.get();
            for (std::size_t c = 1; c < chunks; ++c)
                for (int a = 0; a < 3; ++a)
                    for (int k = 0; k < nb; ++k) part[0][a][k].grow(part[c][a][k]);
        }
        const AxisBins& bins = chunks == 1 ? serial : part[0];

        double best = std::numeric_limits<double>::infinity();
        int best_axis = -1, best_bin = 0;
        for (int a = 0; a < 3; ++a) {
            if (scale[a] == 0) continue;
            double right_area[kMaxBins];
            std::size_t right_count[kMaxBins];
            BinBox acc;
            std::size_t cnt = 0;
            for (int k = nb - 1; k > 0; --k) {
                acc.grow(bins[a][k].box);
                cnt += bins[a][k].count;
                right_area[k] = acc.aabb().half_area();
                right_count[k] = cnt;
            }
            acc = BinBox();
            cnt = 0;
            for (int k = 1; k < nb; ++k) {  // split between bins k-1 and k
                acc.grow(bins[a][k - 1].box);
                cnt += bins[a][k - 1].count;
                if (cnt == 0 || right_count[k] == 0) continue;
                const double c =
                    acc.aabb().half_area() * double(cnt) + right_area[k] * double(right_count[k]);
                if (c < best) best = c, best_axis = a, best_bin = k;
            }
        }
        if (best_axis < 0) return false;
        // n > leaf_size here, so a leaf is not an option: the best split is always taken.
        const int axis = best_axis;
        const float lo = cb.lo[axis], s = scale[axis];
        auto it = std::partition(order.begin() + begin, order.begin() + end, [&](std::uint32_t p) {
            return bin_of(centroid[3 * p + axis], lo, s) < best_bin;
        });
        h.mid = std::size_t(it - order.begin());
        if (!(h.mid > begin && h.mid < end)) return false;
        h.axis = axis;
        Bin side[2];
        for (int k = 0; k < nb; ++k) side[k < best_bin ? 0 : 1].grow(bins[axis][k]);
        for (int k = 0; k < 2; ++k) h.box[k] = side[k].box.aabb();
        return true;
    }
};

}  // namespace

namespace {

double box_half_area(const Box3f& b) {
    if (b.lo[0] > b.hi[0]) return 0;
    const double x = double(b.hi[0]) - b.lo[0], y = double(b.hi[1]) - b.lo[1],
                 z = double(b.hi[2]) - b.lo[2];
    return x * y + y * z + z * x;
}

// Appends to `order` the slots below binary reference `ref` in the visit order of `octant`: a
// slot's reference ends the descent, an opened node visits first the child on the side the
// packet comes from (child 0 holds the smaller centroids along the split axis).
void visit_order(const Bvh& bvh, std::uint32_t ref, const std::uint32_t slot_ref[4], int slots,
                 unsigned octant, std::vector<std::uint32_t>& order) {
    for (int s = 0; s < slots; ++s)
        if (slot_ref[s] == ref) {
            order.push_back(std::uint32_t(s));
            return;
        }
    const BvhNode& n = bvh.nodes[ref];
    const int first = (octant >> n.axis) & 1;
    visit_order(bvh, n.child[first], slot_ref, slots, octant, order);
    visit_order(bvh, n.child[1 - first], slot_ref, slots, octant, order);
}

// Appends the slots of binary node `node`, opened inside a treelet and giving it j >= 2 slots
// (split[node][j] of them from child 0), left to right.
void treelet_slots(const Bvh& bvh, const std::vector<std::array<std::uint8_t, 5>>& split,
                   std::uint32_t node, int j, std::uint32_t ref[4], Box3f box[4], int& slots) {
    const BvhNode& b = bvh.nodes[node];
    const int j0 = split[node][std::size_t(j)];
    for (int k = 0; k < 2; ++k) {
        const int jk = k == 0 ? j0 : j - j0;
        if (jk == 1) {
            ref[slots] = b.child[k], box[slots++] = b.child_box[k];
        } else {
            treelet_slots(bvh, split, b.child[k], jk, ref, box, slots);
        }
    }
}

}  // namespace

Bvh4 collapse_bvh4(const Bvh& bvh) {
    Bvh4 out;
    out.root = bvh.root;
    if (bvh_is_leaf(bvh.root)) return out;
    const std::size_t nn = bvh.nodes.size();
    // Which binary nodes become wide nodes, by dynamic programming over the binary tree (children
    // have larger indices than their parent). A traversal pays each wide node it enters with four
    // box tests, whatever its fill, and a ray enters a node in proportion to its surface area
    // (the SAH's argument): so the collapse minimises the sum of the wide nodes' areas over the
    // ways to cut the binary tree into treelets of at most 4 slots. cost[n][j], j = 2..4: the
    // least cost of n's subtree when n is opened inside a treelet and its subtree gives that
    // treelet j slots; cost[n][1]: n as a slot, i.e. a wide node of its own: its area plus the best
    // of cost[n][2..4] (a leaf as a slot costs 0, and gives no more than 1 slot).
    constexpr double kInf = std::numeric_limits<double>::infinity();
    std::vector<double> area(nn, 0);
    area[0] = box_half_area(bvh.bounds);
    for (std::size_t n = 0; n < nn; ++n)
        for (int k = 0; k < 2; ++k)
            if (!bvh_is_leaf(bvh.nodes[n].child[k]))
                area[bvh.nodes[n].child[k]] = box_half_area(bvh.nodes[n].child_box[k]);
    std::vector<std::array<double, 5>> cost(nn);
    std::vector<std::array<std::uint8_t, 5>> split(nn);  // j >= 2: slots from child 0; [1]: best j
    auto sub = [&](std::uint32_t ref, int j) {
        if (bvh_is_leaf(ref)) return j == 1 ? 0.0 : kInf;
        return cost[ref][std::size_t(j)];
    };
    for (std::size_t n = nn; n-- > 0;) {
        const BvhNode& b = bvh.nodes[n];
        for (int j = 2; j <= 4; ++j) {
            double best = kInf;
            int arg = 1;
            for (int j0 = 1; j0 < j; ++j0) {
                const double c = sub(b.child[0], j0) + sub(b.child[1], j - j0);
                if (c < best) best = c, arg = j0;
            }
            cost[n][std::size_t(j)] = best, split[n][std::size_t(j)] = std::uint8_t(arg);
        }
        int bj = 2;
        for (int j = 3; j <= 4; ++j)
            if (cost[n][std::size_t(j)] <= cost[n][std::size_t(bj)]) bj = j;  // ties: more slots
        cost[n][1] = area[n] + cost[n][std::size_t(bj)];
        split[n][1] = std::uint8_t(bj);
    }

    out.nodes.reserve(nn / 3 + 2);
    const Box3f empty{{FLT_MAX, FLT_MAX, FLT_MAX}, {-FLT_MAX, -FLT_MAX, -FLT_MAX}};
    // Pre-order, iteratively: each wide node is written before its children, so references point
    // to later nodes as in the binary tree; siblings get consecutive indices.
    struct Todo {
        std::uint32_t binary;  // the binary node this wide node collapses
        std::uint32_t wide;    // its index in out.nodes
    };
    std::vector<Todo> todo;
    std::vector<std::uint32_t> order;
    out.nodes.push_back({});
    todo.push_back({bvh.root, 0});
    while (!todo.empty()) {
        const Todo t = todo.back();
        todo.pop_back();
        // The treelet's slots, left to right.
        std::uint32_t ref[4];
        Box3f box[4];
        int slots = 0;
        treelet_slots(bvh, split, t.binary, split[t.binary][1], ref, box, slots);
        Bvh4Node w{};
        for (unsigned o = 0; o < 8; ++o) {
            order.clear();
            visit_order(bvh, t.binary, ref, slots, o, order);
            for (int s = slots; s < 4; ++s) order.push_back(std::uint32_t(s));
            std::uint32_t byte = 0;
            for (unsigned k = 0; k < 4; ++k) byte |= order[k] << (2 * k);
            w.visit[o / 4] |= byte << (8 * (o % 4));
        }
        for (int s = 0; s < 4; ++s) {
            w.child_box[s] = s < slots ? box[s] : empty;
            if (s >= slots) {
                w.child[s] = kBvh4Empty;
            } else if (bvh_is_leaf(ref[s])) {
                w.child[s] = ref[s];
            } else {
                w.child[s] = std::uint32_t(out.nodes.size());
                out.nodes.push_back({});
            }
        }
        // Children in reverse, so that slot 0's subtree is written next (depth first).
        for (int s = slots - 1; s >= 0; --s)
            if (!bvh_is_leaf(ref[s])) todo.push_back({ref[s], w.child[s]});
        out.nodes[t.wide] = w;
    }
    return out;
}

Box3f outward_box(const double lo[3], const double hi[3]) {
    Box3f b;
    for (int a = 0; a < 3; ++a) {
        float l = float(lo[a]), h = float(hi[a]);
        if (double(l) > lo[a]) l = std::nextafter(l, -INFINITY);
        if (double(h) < hi[a]) h = std::nextafter(h, INFINITY);
        b.lo[a] = l, b.hi[a] = h;
    }
    return b;
}

Bvh build_bvh(std::span<const Box3f> boxes, const BvhOptions& options) {
    const auto t0 = std::chrono::steady_clock::now();
    if (options.leaf_size < 1 || options.leaf_size > kBvhMaxLeafSize)
        bad_input("BVH leaf size must be in 1.." + std::to_string(kBvhMaxLeafSize) + ", got " +
                  std::to_string(options.leaf_size));
    if (options.bins < 2 || options.bins > kMaxBins)
        bad_input("BVH bins must be in 2.." + std::to_string(kMaxBins));
    if (boxes.size() > kLeafFirstMask)
        bad_input("BVH: " + std::to_string(boxes.size()) + " primitives, more than the " +
                  std::to_string(kLeafFirstMask) + " a leaf reference can name");
    Bvh bvh;
    const std::size_t n = boxes.size();
    bvh.stats.primitives = n;
    bvh.order.resize(n);
    for (std::size_t i = 0; i < n; ++i) bvh.order[i] = std::uint32_t(i);
    if (n == 0) return bvh;

    // One float more than the centroids: bin_range loads each as four lanes.
    Builder b{boxes, std::vector<float>(3 * n + 1), bvh.order, bvh.nodes, {}, options};
    Aabb all;
    for (std::size_t i = 0; i < n; ++i) {
        const Box3f& x = boxes[i];
        for (int a = 0; a < 3; ++a) {
            if (!(std::isfinite(x.lo[a]) && std::isfinite(x.hi[a]) && x.lo[a] <= x.hi[a]))
                bad_input("BVH: primitive " + std::to_string(i) +
                          " has an empty or non-finite box");
            // The midpoint, halved first so that it cannot overflow.
            b.centroid[3 * i + a] = 0.5f * x.lo[a] + 0.5f * x.hi[a];
        }
        all.grow(x);
    }
    bvh.nodes.resize(std::max<std::size_t>(1, n - 1));  // a binary tree over n leaves or fewer
    b.threads = options.threads ? options.threads
                                : std::max<std::size_t>(1, std::thread::hardware_concurrency());
    const auto r = b.build(0, n, all, 0);
    bvh.nodes.resize(b.next_node.load());
    bvh.nodes.shrink_to_fit();
    bvh.root = r.ref;
    bvh.bounds = all.box();
    bvh.stats.nodes = bvh.nodes.size();
    bvh.stats.leaves = r.leaves;
    bvh.stats.max_depth = r.depth;
    bvh.stats.max_leaf_size = r.max_leaf;
    bvh.stats.sah_cost = all.half_area() > 0 ? r.cost / all.half_area() : double(n);
    if (r.depth > kBvhMaxDepth)
        throw Error(Exit::bad_input,
                    "BVH depth " + std::to_string(r.depth) + " exceeds the kernel's stack");
    bvh.stats.build_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return bvh;
}

}  // namespace bounce
