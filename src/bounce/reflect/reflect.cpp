#include "bounce/reflect/reflect.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "bounce/core/aligned.hpp"
#include "bounce/core/error.hpp"
#include "bounce/core/kernel_args.hpp"
#include "bounce/core/launch.hpp"
#include "bounce/core/stream.hpp"
#include "bounce/reference/reference.hpp"
#include "shared/types.h"

namespace bounce {

namespace {

// rays_per_item: BOUNCE_LANES for the 16-lane kernels of kernels/reflect.cl, 1 for f64.
constexpr std::size_t kLanes = BOUNCE_LANES;
constexpr std::array<ReflectVariant, 6> kVariants{{
    {"f32", "reflect_f32", false, false, "float32, the formula with fixed fma order",
     Storage::f32, true, kLanes},
    {"f32-normalize", "reflect_f32_normalize", false, true,
     "float32, normalizes N first (for normals that are not unit length)", Storage::f32, true, kLanes},
    {"f64", "reflect_f64", true, false,
     "double arithmetic on float storage: the on-device reference"},
    {"f16", "reflect_f16", false, false, "IEEE half storage in and out, float arithmetic: 18 bytes a ray",
     Storage::f16, true, kLanes},
    {"oct32", "reflect_oct32", false, true,
     "32-bit octahedral unit vectors in and out (unit D): 12 bytes a ray", Storage::oct32, false, kLanes},
    {"oct32-precise", "reflect_oct32_precise", false, true,
     "as oct32, R encoded to the nearest corner of its cell: within 0.01 deg", Storage::oct32,
     false, kLanes},
}};

// Rays of one chunk whose stored result is not finite.
std::size_t count_non_finite(Storage storage, Layout layout, const std::vector<std::byte*>& out,
                             std::size_t first, std::size_t count) {
    std::size_t bad = 0;
    if (storage == Storage::oct32) return 0;  // every octahedral word is a finite direction
    // (the float API marks rays without a direction NaN after decoding: reflect_floats)
    const std::size_t per_ray = layout == Layout::aos ? 3 : 1;
    if (storage == Storage::f32) {
        auto at = [&](std::size_t plane) { return reinterpret_cast<const float*>(out[plane]) + per_ray * first; };
        if (layout == Layout::aos) {
            const float* r = at(0);
            for (std::size_t i = 0; i < count; ++i)
                bad += !(std::isfinite(r[3 * i]) && std::isfinite(r[3 * i + 1]) && std::isfinite(r[3 * i + 2]));
        } else {
            const float *x = at(0), *y = at(1), *z = at(2);
            for (std::size_t i = 0; i < count; ++i)
                bad += !(std::isfinite(x[i]) && std::isfinite(y[i]) && std::isfinite(z[i]));
        }
        return bad;
    }
    // f16: a half is not finite when its exponent bits are all ones.
    auto at = [&](std::size_t plane) { return reinterpret_cast<const std::uint16_t*>(out[plane]) + per_ray * first; };
    auto nf = [](std::uint16_t h) { return (h & 0x7c00u) == 0x7c00u; };
    if (layout == Layout::aos) {
        const std::uint16_t* r = at(0);
        for (std::size_t i = 0; i < count; ++i) bad += nf(r[3 * i]) || nf(r[3 * i + 1]) || nf(r[3 * i + 2]);
    } else {
        const std::uint16_t *x = at(0), *y = at(1), *z = at(2);
        for (std::size_t i = 0; i < count; ++i) bad += nf(x[i]) || nf(y[i]) || nf(z[i]);
    }
    return bad;
}

bool same_or_disjoint(const void* a, std::size_t a_bytes, const void* b, std::size_t b_bytes) {
    const auto* a0 = static_cast<const char*>(a);
    const auto* b0 = static_cast<const char*>(b);
    const auto *a1 = a0 + a_bytes, *b1 = b0 + b_bytes;
    return (a0 == b0 && a1 == b1) || a1 <= b0 || b1 <= a0;
}

// Rays a host block holds when a compact variant encodes float input: a bounded staging footprint.
constexpr std::size_t kHostBlockRays = std::size_t(1) << 20;

}  // namespace

std::string_view layout_name(Layout layout) { return layout == Layout::aos ? "aos" : "soa"; }

std::size_t storage_bytes(Storage storage) {
    switch (storage) {
        case Storage::f32: return 12;
        case Storage::f16: return 6;
        case Storage::oct32: return 4;
    }
    return 12;
}

std::span<const ReflectVariant> reflect_variants() { return kVariants; }

bool supports(const ReflectVariant& variant, Layout layout) { return layout == Layout::aos || variant.has_soa; }

const ReflectVariant& find_reflect_variant(std::string_view name) {
    for (const auto& v : kVariants)
        if (v.name == name) return v;
    std::string names;
    for (const auto& v : kVariants) names += (names.empty() ? "" : ", ") + std::string(v.name);
    bad_input("unknown reflect variant '" + std::string(name) + "'; expected one of: " + names);
}

namespace {

// The host codecs, value by value (f16) or triple by triple (oct32), over both cores: they are the
// float API's cost for the compact variants (docs/BENCHMARKS.md). Static schedules: every item
// costs the same.
void encode_into(const ReflectVariant& variant, std::span<const float> values, std::byte* out) {
    const auto n =
        std::ptrdiff_t(variant.storage == Storage::oct32 ? values.size() / 3 : values.size());
    const float* in = values.data();
    switch (variant.storage) {
        case Storage::f32:
            std::memcpy(out, in, values.size_bytes());
            return;
        case Storage::f16: {
            auto* h = reinterpret_cast<std::uint16_t*>(out);
#pragma omp parallel for schedule(static) if (n > 65536)
            for (std::ptrdiff_t i = 0; i < n; ++i) h[i] = ref::float_to_half(in[i]);
            return;
        }
        case Storage::oct32: {
            auto* e = reinterpret_cast<std::uint32_t*>(out);
#pragma omp parallel for schedule(static) if (n > 16384)
            for (std::ptrdiff_t i = 0; i < n; ++i)
                e[i] = ref::oct_encode_precise({in[3 * i], in[3 * i + 1], in[3 * i + 2]});
            return;
        }
    }
}

}  // namespace

std::vector<std::byte> encode_vectors(const ReflectVariant& variant,
                                      std::span<const float> values) {
    if (variant.storage == Storage::oct32 && values.size() % 3)
        bad_input("oct32 encoding takes xyz triples");
    const std::size_t bytes = variant.storage == Storage::oct32 ? values.size() / 3 * 4
                              : variant.storage == Storage::f16  ? values.size() * 2
                                                                 : values.size_bytes();
    std::vector<std::byte> out(bytes);
    encode_into(variant, values, out.data());
    return out;
}

void decode_vectors(const ReflectVariant& variant, std::span<const std::byte> stored, std::span<float> values) {
    switch (variant.storage) {
        case Storage::f32:
            std::memcpy(values.data(), stored.data(), std::min(stored.size(), values.size_bytes()));
            return;
        case Storage::f16: {
            const auto* h = reinterpret_cast<const std::uint16_t*>(stored.data());
            const auto n = std::ptrdiff_t(values.size());
            float* v = values.data();
#pragma omp parallel for schedule(static) if (n > 65536)
            for (std::ptrdiff_t i = 0; i < n; ++i) v[i] = ref::half_to_float(h[i]);
            return;
        }
        case Storage::oct32: {
            const auto* e = reinterpret_cast<const std::uint32_t*>(stored.data());
            const auto n = std::ptrdiff_t(values.size() / 3);
            float* out = values.data();
#pragma omp parallel for schedule(static) if (n > 16384)
            for (std::ptrdiff_t i = 0; i < n; ++i) {
                // Decoded and normalized: R keeps D's length only for unit D, the oct32 contract.
                const auto v = ref::oct_decode(e[i]);
                const float inv = 1.0f / std::sqrt(ref::dot(v, v));
                out[3 * i] = v.x * inv, out[3 * i + 1] = v.y * inv, out[3 * i + 2] = v.z * inv;
            }
            return;
        }
    }
}

Reflector::Reflector(std::shared_ptr<Runtime> runtime, std::string_view variant,
                     ReflectOptions options)
    : runtime_(std::move(runtime)), variant_(&find_reflect_variant(variant)), options_(options) {
    if (options_.chunk_rays == 0 || options_.local_size == 0)
        bad_input("reflect: chunk size and work-group size must be positive");
    if (variant_->needs_fp64 && !runtime_->info().fp64)
        throw Error(Exit::device_fault, "variant " + std::string(variant_->name) +
                                            " needs double precision (cl_khr_fp64), which " +
                                            runtime_->info().name + " does not support");
    // Bound the chunk by what one allocation may hold (the widest plane), and keep it a whole number
    // of work-items so that only a batch's last chunk has a tail.
    const std::size_t max_chunk =
        std::size_t(runtime_->info().max_alloc_bytes / storage_bytes(variant_->storage));
    const std::size_t step = variant_->rays_per_item;
    options_.chunk_rays = std::min(options_.chunk_rays, max_chunk);
    options_.chunk_rays = std::max(step, options_.chunk_rays / step * step);
    program_ = runtime_->program("reflect");
}

Reflector::Kernels Reflector::make_kernels(Layout layout) {
    const std::string name = std::string(variant_->kernel) + "_" + std::string(layout_name(layout));
    Kernels k;
    k.main = cl::Kernel(program_, name.c_str());
    if (variant_->rays_per_item > 1) k.tail = cl::Kernel(program_, (name + "_tail").c_str());
    return k;
}

std::vector<cl::Event> Reflector::launch(cl::CommandQueue& q, Kernels& k,
                                         const std::vector<cl::Buffer>& buffers, std::size_t rays) {
    // An exact launch with no bounds test in the kernel: whole work-items of rays_per_item rays.
    const std::size_t per_item = variant_->rays_per_item;
    const std::size_t items = rays / per_item;
    bind_args(k.main, buffers);
    std::vector<cl::Event> events = enqueue_items(
        q, k.main, items, std::max<std::size_t>(1, options_.local_size / per_item), Bounds::exact);
    // Several rays a work-item: the last rays % per_item go to the tail kernel, one work-item.
    if (const std::size_t rest = rays - items * per_item) {
        bind_args(k.tail, buffers, cl_uint(items * per_item), cl_uint(rest));
        for (cl::Event& e : enqueue_items(q, k.tail, 1, 1, Bounds::exact)) events.push_back(e);
    }
    return events;
}

double Reflector::run_resident(Layout layout, const std::vector<cl::Buffer>& buffers,
                               std::size_t rays) {
    if (!supports(*variant_, layout))
        bad_input("variant " + std::string(variant_->name) + " has no " + std::string(layout_name(layout)) +
                  " layout");
    const std::size_t want = layout == Layout::aos ? 3 : 9;
    if (buffers.size() != want) bad_input("run_resident: wrong number of buffers for the layout");
    if (rays == 0) return 0;
    try {
        Kernels k = make_kernels(layout);
        auto& q = runtime_->queue(0);
        auto events = launch(q, k, buffers, rays);
        q.finish();
        double t = 0;
        for (auto& e : events) t += event_seconds(e);
        return t;
    } catch (const cl::Error& e) {
        throw_cl_error(e, "running " + std::string(variant_->kernel));
    }
}

ReflectStats Reflector::reflect(std::span<const float> dirs, std::span<const float> normals,
                                std::span<float> out) {
    if (dirs.size() % 3 != 0)
        bad_input("reflect: the direction buffer holds " + std::to_string(dirs.size()) +
                  " floats, not a multiple of 3");
    if (normals.size() != dirs.size() || out.size() != dirs.size())
        bad_input(
            "reflect: directions, normals and output must hold the same number of floats (" +
            std::to_string(dirs.size()) + ", " + std::to_string(normals.size()) + ", " +
            std::to_string(out.size()) + ")");
    if (!same_or_disjoint(dirs.data(), dirs.size_bytes(), out.data(), out.size_bytes()) ||
        !same_or_disjoint(normals.data(), normals.size_bytes(), out.data(), out.size_bytes()))
        bad_input("reflect: the output overlaps an input only in part");
    return reflect_floats(Layout::aos, {dirs.data(), normals.data()}, {out.data()}, dirs.size() / 3);
}

ReflectStats Reflector::reflect(const ConstPlanes& d, const ConstPlanes& n, const Planes& r) {
    const std::size_t rays = d.x.size();
    for (std::size_t size : {d.y.size(), d.z.size(), n.x.size(), n.y.size(), n.z.size(), r.x.size(),
                             r.y.size(), r.z.size()})
        if (size != rays) bad_input("reflect: all nine planes must hold the same number of rays");
    for (auto o : {r.x, r.y, r.z})
        for (auto i : {d.x, d.y, d.z, n.x, n.y, n.z})
            if (!same_or_disjoint(i.data(), i.size_bytes(), o.data(), o.size_bytes()))
                bad_input("reflect: an output plane overlaps an input in part");
    return reflect_floats(Layout::soa, {d.x.data(), d.y.data(), d.z.data(), n.x.data(), n.y.data(), n.z.data()},
                          {r.x.data(), r.y.data(), r.z.data()}, rays);
}

ReflectStats Reflector::reflect_floats(Layout layout, const std::vector<const float*>& in,
                                       const std::vector<float*>& out, std::size_t rays) {
    if (!supports(*variant_, layout))
        bad_input("variant " + std::string(variant_->name) + " has no " + std::string(layout_name(layout)) +
                  " layout; use packed xyz (aos)");
    const std::size_t floats_per_ray = layout == Layout::aos ? 3 : 1;  // a plane's floats a ray
    if (variant_->storage == Storage::f32) {
        Stream s;
        for (auto* p : in) s.in.push_back(reinterpret_cast<const std::byte*>(p));
        for (auto* p : out) s.out.push_back(reinterpret_cast<std::byte*>(p));
        s.width = floats_per_ray * sizeof(float);
        return stream(layout, s, rays, 0, rays);
    }
    // Compact storage from float input: encode a block, reflect it, decode it, in bounded staging.
    const auto t0 = std::chrono::steady_clock::now();
    const std::size_t width = storage_bytes(variant_->storage) / (layout == Layout::aos ? 1 : 3);
    const std::size_t block = std::min(rays, kHostBlockRays);
    std::vector<aligned_vector<std::byte>> sin(in.size(), aligned_vector<std::byte>(block * width));
    std::vector<aligned_vector<std::byte>> sout(out.size(), aligned_vector<std::byte>(block * width));
    ReflectStats total;
    total.rays = rays;
    for (std::size_t first = 0; first < rays; first += block) {
        const std::size_t count = std::min(block, rays - first);
        Stream s;
        for (std::size_t p = 0; p < in.size(); ++p) {
            encode_into(*variant_, {in[p] + first * floats_per_ray, count * floats_per_ray},
                        sin[p].data());
            s.in.push_back(sin[p].data());
        }
        for (auto& o : sout) s.out.push_back(o.data());
        s.width = width;
        const ReflectStats part = stream(layout, s, count, first, rays);
        for (std::size_t p = 0; p < out.size(); ++p)
            decode_vectors(*variant_, {sout[p].data(), count * width}, {out[p] + first * floats_per_ray, count * floats_per_ray});
        total.chunks += part.chunks;
        total.retries += part.retries;
        total.chunk_rays = part.chunk_rays;
        total.kernel_seconds += part.kernel_seconds;
        total.zero_copy = part.zero_copy;
    }
    // oct32's policy (docs/ACCURACY.md §14): a ray whose D or N has no direction (zero, Inf or
    // NaN; encoded as the word 0) comes out NaN, as a non-finite input does on the float path.
    const auto n = std::ptrdiff_t(rays);
    if (variant_->storage == Storage::oct32) {
        const float *d = in[0], *nn = in[1];
        float* r = out[0];
        const float nan = std::numeric_limits<float>::quiet_NaN();
#pragma omp parallel for schedule(static) if (n > 16384)
        for (std::ptrdiff_t i = 0; i < n; ++i)
            if (!ref::oct_has_direction({d[3 * i], d[3 * i + 1], d[3 * i + 2]}) ||
                !ref::oct_has_direction({nn[3 * i], nn[3 * i + 1], nn[3 * i + 2]}))
                r[3 * i] = r[3 * i + 1] = r[3 * i + 2] = nan;
    }
    // Count on the decoded floats: the same rule as for float storage.
    std::size_t bad = 0;
#pragma omp parallel for schedule(static) reduction(+ : bad) if (n > 65536)
    for (std::ptrdiff_t i = 0; i < n; ++i) {
        bool finite = true;
        for (std::size_t p = 0; p < out.size(); ++p)
            for (std::size_t c = 0; c < floats_per_ray; ++c)
                finite &= std::isfinite(out[p][std::size_t(i) * floats_per_ray + c]);
        bad += !finite;
    }
    total.non_finite = bad;
    total.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return total;
}

ReflectStats Reflector::reflect_stored(const void* d, const void* n, void* r, std::size_t rays) {
    const std::size_t width = storage_bytes(variant_->storage);
    if (!same_or_disjoint(d, rays * width, r, rays * width) || !same_or_disjoint(n, rays * width, r, rays * width))
        bad_input("reflect: the output overlaps an input only in part");
    Stream s{{static_cast<const std::byte*>(d), static_cast<const std::byte*>(n)}, {static_cast<std::byte*>(r)}, width};
    return stream(Layout::aos, s, rays, 0, rays);
}

ReflectStats Reflector::reflect(std::span<const std::uint16_t> dirs, std::span<const std::uint16_t> normals,
                                std::span<std::uint16_t> out) {
    if (variant_->storage != Storage::f16)
        bad_input("reflect: half storage goes with the f16 variant, not " + std::string(variant_->name));
    if (dirs.size() % 3 != 0 || normals.size() != dirs.size() || out.size() != dirs.size())
        bad_input("reflect: directions, normals and output must hold 3 halves a ray, as many each (" +
                  std::to_string(dirs.size()) + ", " + std::to_string(normals.size()) + ", " +
                  std::to_string(out.size()) + ")");
    return reflect_stored(dirs.data(), normals.data(), out.data(), dirs.size() / 3);
}

ReflectStats Reflector::reflect(std::span<const std::uint32_t> dirs, std::span<const std::uint32_t> normals,
                                std::span<std::uint32_t> out) {
    if (variant_->storage != Storage::oct32)
        bad_input("reflect: octahedral words go with the oct32 variant, not " + std::string(variant_->name));
    if (normals.size() != dirs.size() || out.size() != dirs.size())
        bad_input("reflect: directions, normals and output must hold one word a ray, as many each (" +
                  std::to_string(dirs.size()) + ", " + std::to_string(normals.size()) + ", " +
                  std::to_string(out.size()) + ")");
    return reflect_stored(dirs.data(), normals.data(), out.data(), dirs.size());
}

ReflectStats Reflector::stream(Layout layout, const Stream& s, std::size_t rays, std::size_t base,
                               std::size_t total) {
    const auto t0 = std::chrono::steady_clock::now();
    ReflectStats stats;
    stats.rays = rays;
    if (rays == 0) return stats;
    StreamPlanes planes;
    for (auto* p : s.in) planes.in.emplace_back(p, s.width);
    for (auto* p : s.out) planes.out.emplace_back(p, s.width);
    StreamOptions so;
    // No plane's chunk larger than the device allocates in one buffer.
    const std::size_t max_alloc_rays =
        std::max<std::size_t>(1, std::size_t(runtime_->info().max_alloc_bytes / s.width));
    so.chunk_rays = std::min(options_.chunk_rays, max_alloc_rays);
    so.min_chunk_rays = options_.min_chunk_rays;
    so.zero_copy = options_.zero_copy;
    StreamCalls calls;
    calls.launch = [&](cl::CommandQueue& q, const std::vector<cl::Buffer>& buffers,
                       std::size_t count) {
        Kernels k = make_kernels(layout);
        return launch(q, k, buffers, count);
    };
    calls.retired = [&](std::size_t first, std::size_t count) {
        stats.non_finite += count_non_finite(variant_->storage, layout, s.out, first, count);
        if (options_.progress) options_.progress(base + first + count, total);
    };
    calls.describe = [&](std::size_t chunk, bool out_of_memory) {
        std::ostringstream what;
        what << "reflecting " << rays << " rays with " << variant_->kernel << "_"
             << layout_name(layout) << " in chunks of " << chunk;
        if (out_of_memory)
            what << " rays (" << s.in.size() + s.out.size() << " buffers of " << chunk * s.width
                 << " bytes a chunk, two chunks in flight)";
        return what.str();
    };
    record_stream(stream_batch(*runtime_, planes, rays, so, calls), t0, stats);
    return stats;
}

}  // namespace bounce
