#include "bounce/geometry/ray_order.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <initializer_list>
#include <system_error>
#include <thread>

#include "bounce/core/error.hpp"

namespace bounce {

namespace {

constexpr int kCoords = 5;
constexpr std::size_t kMaxKeyBits = 29;  // below the 3 octant bits of a 32-bit key
// Batches smaller than this run on one thread (a thread's start costs more than its share).
constexpr std::size_t kParallelRays = std::size_t(1) << 15;

unsigned thread_count(unsigned threads, std::size_t n) {
    if (n < kParallelRays) return 1;
    if (threads == 0) threads = std::max(1u, std::thread::hardware_concurrency());
    return std::min<unsigned>(threads, 16);
}

// f(part, begin, end) over `parts` contiguous parts of [0, n), part 0 on the calling thread.
template <class F>
void parallel_parts(std::size_t n, unsigned parts, F f) {
    std::vector<std::thread> pool;
    pool.reserve(parts);
    unsigned k = 1;
    try {
        for (; k < parts; ++k)
            pool.emplace_back([&f, n, parts, k] { f(k, n * k / parts, n * (k + 1) / parts); });
    } catch (const std::system_error&) {
        // No thread to be had (a limit on processes or address space): the rest run here.
    }
    for (unsigned j = k; j < parts; ++j) f(j, n * j / parts, n * (j + 1) / parts);
    f(0u, std::size_t(0), n / parts);
    for (auto& t : pool) t.join();
}

// A coordinate in [lo, lo + 1 / scale] quantized to `levels` cells; out-of-range and NaN values
// go to the nearest end (NaN to 0).
std::uint32_t quantize(float x, float lo, float scale, std::uint32_t levels) {
    const float c = (x - lo) * scale * float(levels);
    if (!(c > 0)) return 0;
    return c >= float(levels) ? levels - 1 : std::uint32_t(c);
}

struct KeyTables {
    std::array<int, kCoords> bits{};                     // bits of each coordinate
    std::array<std::vector<std::uint32_t>, kCoords> at;  // quantized value -> its key bits
    int total = 0;
};

KeyTables key_tables(const RayKeySpec& spec) {
    if (spec.bits.size() > kMaxKeyBits) bad_input("ray order: a key has at most 29 bits");
    KeyTables t;
    t.total = int(spec.bits.size());
    for (KeyCoord c : spec.bits) ++t.bits[std::size_t(c)];
    for (int c = 0; c < kCoords; ++c) {
        const std::uint32_t levels = 1u << t.bits[std::size_t(c)];
        auto& table = t.at[std::size_t(c)];
        table.assign(levels, 0);
        for (std::uint32_t q = 0; q < levels; ++q) {
            int k = 0;  // the occurrence: bit (bits - 1 - k) of q
            for (std::size_t pos = 0; pos < spec.bits.size(); ++pos) {
                if (int(spec.bits[pos]) != c) continue;
                if ((q >> (t.bits[std::size_t(c)] - 1 - k)) & 1u)
                    table[q] |= 1u << (spec.bits.size() - 1 - pos);
                ++k;
            }
        }
    }
    return t;
}

struct OriginBox {
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    void add(const float o[3]) {
        for (int a = 0; a < 3; ++a)
            if (std::isfinite(o[a])) lo[a] = std::min(lo[a], o[a]), hi[a] = std::max(hi[a], o[a]);
    }
    void add(const OriginBox& b) {
        for (int a = 0; a < 3; ++a)
            lo[a] = std::min(lo[a], b.lo[a]), hi[a] = std::max(hi[a], b.hi[a]);
    }
    // 1 / extent on each axis (0 for an empty or flat axis: every origin in cell 0).
    void scales(float s[3]) const {
        for (int a = 0; a < 3; ++a) {
            const float e = hi[a] - lo[a];
            s[a] = e > 0 && std::isfinite(e) ? 1.0f / e : 0.0f;
        }
    }
};

std::uint32_t ray_key(const Ray& r, const KeyTables& t, const OriginBox& box,
                      const float scale[3]) {
    const float ax = std::fabs(r.dir[0]), ay = std::fabs(r.dir[1]), az = std::fabs(r.dir[2]);
    const std::uint32_t octant = std::uint32_t(std::signbit(r.dir[0])) |
                                 std::uint32_t(std::signbit(r.dir[1])) << 1 |
                                 std::uint32_t(std::signbit(r.dir[2])) << 2;
    const float l1 = ax + ay + az;
    const float inv = l1 > 0 && std::isfinite(l1) ? 1.0f / l1 : 0.0f;
    std::uint32_t key = octant << t.total;
    for (int a = 0; a < 3; ++a)
        key |= t.at[std::size_t(a)]
                   [quantize(r.org[a], box.lo[a], scale[a], 1u << t.bits[std::size_t(a)])];
    key |= t.at[3][quantize(ax, 0, inv, 1u << t.bits[3])];
    key |= t.at[4][quantize(ay, 0, inv, 1u << t.bits[4])];
    return key;
}

// LSD radix sort of `a` (key << 32 | index) by the key's top `bits` bits, in passes of up to 11
// bits, through `b` (resized to a's size), each pass's histogram and scatter split over `parts`
// threads (stable: part k's elements go after part k - 1's within a bucket).
void radix_sort(std::vector<std::uint64_t>& a, std::vector<std::uint64_t>& b, int bits,
                unsigned parts) {
    const std::size_t n = a.size();
    b.resize(n);
    const int passes = (bits + 10) / 11;
    if (passes == 0) return;
    const int width = (bits + passes - 1) / passes;
    const std::size_t buckets = std::size_t(1) << width;
    std::vector<std::size_t> count(parts * buckets);
    for (int pass = 0; pass < passes; ++pass) {
        const int shift = 64 - bits + pass * width;
        const std::uint64_t mask = buckets - 1;
        std::fill(count.begin(), count.end(), 0);
        parallel_parts(n, parts, [&](unsigned k, std::size_t begin, std::size_t end) {
            std::size_t* c = &count[k * buckets];
            for (std::size_t i = begin; i < end; ++i) ++c[(a[i] >> shift) & mask];
        });
        std::size_t sum = 0;
        for (std::size_t d = 0; d < buckets; ++d)
            for (unsigned k = 0; k < parts; ++k) {
                const std::size_t c = count[k * buckets + d];
                count[k * buckets + d] = sum;
                sum += c;
            }
        parallel_parts(n, parts, [&](unsigned k, std::size_t begin, std::size_t end) {
            std::size_t* c = &count[k * buckets];
            for (std::size_t i = begin; i < end; ++i) b[c[(a[i] >> shift) & mask]++] = a[i];
        });
        a.swap(b);
    }
}

}  // namespace

namespace {
// `group` appended `times` times to `spec`.
void repeat(RayKeySpec& spec, std::initializer_list<KeyCoord> group, int times) {
    for (int k = 0; k < times; ++k)
        for (KeyCoord c : group) spec.bits.push_back(c);
}
}  // namespace

RayKeySpec origin_ray_key() {
    RayKeySpec s;
    repeat(s, {KeyCoord::ox, KeyCoord::oy, KeyCoord::oz}, 9);
    return s;
}
RayKeySpec direction_then_origin_ray_key() {
    RayKeySpec s;
    repeat(s, {KeyCoord::da, KeyCoord::db}, 2);
    repeat(s, {KeyCoord::ox, KeyCoord::oy, KeyCoord::oz}, 7);
    return s;
}
RayKeySpec interleaved_ray_key() {
    RayKeySpec s;
    repeat(s, {KeyCoord::ox, KeyCoord::oy, KeyCoord::oz, KeyCoord::da, KeyCoord::db}, 5);
    return s;
}
RayKeySpec default_ray_key() {
    RayKeySpec s;
    repeat(s, {KeyCoord::da, KeyCoord::db}, 1);
    repeat(s, {KeyCoord::ox, KeyCoord::oy, KeyCoord::oz}, 9);
    return s;
}

void CoherentOrder::sort(std::span<const Ray> rays, const RayKeySpec& spec, unsigned threads) {
    const std::size_t n = rays.size();
    if (n > 0xffff'ffffu) bad_input("ray order: at most 2^32 - 1 rays a batch");
    threads_ = thread_count(threads, n);
    const KeyTables tables = key_tables(spec);
    OriginBox box;
    const std::size_t sample = std::min<std::size_t>(n, 4096);
    for (std::size_t s = 0; s < sample; ++s) box.add(rays[s * n / sample].org);
    float scale[3];
    box.scales(scale);
    pairs_.resize(n);
    parallel_parts(n, threads_, [&](unsigned, std::size_t begin, std::size_t end) {
        for (std::size_t i = begin; i < end; ++i)
            pairs_[i] = std::uint64_t(ray_key(rays[i], tables, box, scale))
                            << (32 - 3 - tables.total) << 32 |
                        i;
    });
    // Enough bits for about 4 cells a ray, in whole passes of up to 11 bits (n - 1: a full
    // segment of 2^20 rays takes the 2 passes of 22 bits, not 3).
    const int wanted = std::bit_width(n > 0 ? n - 1 : 0) + 2;
    const int bits = std::min(3 + tables.total, (wanted + 10) / 11 * 11);
    radix_sort(pairs_, temp_, bits, threads_);
}

// Random accesses a gather or scatter prefetches ahead of its loop.
constexpr std::size_t kPrefetchAhead = 16;

void CoherentOrder::gather(std::span<const Ray> in, std::span<Ray> out) const {
    parallel_parts(pairs_.size(), threads_, [&](unsigned, std::size_t begin, std::size_t end) {
        for (std::size_t i = begin; i < end; ++i) {
            if (i + kPrefetchAhead < end) __builtin_prefetch(&in[index(i + kPrefetchAhead)]);
            out[i] = in[index(i)];
        }
    });
}

template <class T>
void CoherentOrder::scatter(std::span<const T> in, std::span<T> out) const {
    parallel_parts(pairs_.size(), threads_, [&](unsigned, std::size_t begin, std::size_t end) {
        for (std::size_t i = begin; i < end; ++i) {
            if (i + kPrefetchAhead < end) __builtin_prefetch(&out[index(i + kPrefetchAhead)], 1);
            out[index(i)] = in[i];
        }
    });
}
template void CoherentOrder::scatter<Hit>(std::span<const Hit>, std::span<Hit>) const;
template void CoherentOrder::scatter<std::uint8_t>(std::span<const std::uint8_t>,
                                                   std::span<std::uint8_t>) const;

bool packets_coherent(std::span<const Ray> rays) {
    constexpr std::size_t kGroup = 16, kSample = 1024;
    const std::size_t groups = rays.size() / kGroup;
    if (groups == 0) return true;
    const std::size_t sample = std::min(groups, kSample);
    // Empty rays (a spawned ray of a miss) are dead lanes: they cost a packet nothing.
    auto live = [](const Ray& r) { return r.tmin <= r.tmax; };
    auto group_of = [&](std::size_t s) {
        return rays.subspan(s * groups / sample * kGroup, kGroup);
    };
    // The origin box of the sampled rays.
    OriginBox box;
    for (std::size_t s = 0; s < sample; ++s)
        for (const Ray& r : group_of(s))
            if (live(r)) box.add(r.org);
    float limit[3];
    for (int a = 0; a < 3; ++a) limit[a] = (box.hi[a] - box.lo[a]) / 16;
    std::size_t coherent = 0;
    for (std::size_t s = 0; s < sample; ++s) {
        // Origins only: packets of nearby origins in any directions (the diffuse bounces of camera
        // tiles) trace well enough as given with the kernels' single-ray fallback, and sorting
        // them measured 0.55-0.9x end to end on all seven bench scenes (docs/BENCHMARKS.md).
        OriginBox gb;
        for (const Ray& r : group_of(s))
            if (live(r)) gb.add(r.org);
        bool same = true;
        for (int a = 0; a < 3; ++a) same = same && !(gb.hi[a] - gb.lo[a] > limit[a]);
        coherent += same;
    }
    return 2 * coherent >= sample;
}

}  // namespace bounce
