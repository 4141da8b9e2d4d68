#include "bounce/reflect.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <string>

#include "bounce/error.hpp"

namespace bounce {

namespace {

constexpr std::array<ReflectVariant, 3> kVariants{{
    {"f32", "reflect_f32", false, false, "float32, the formula with fixed fma order"},
    {"f32-normalize", "reflect_f32_normalize", false, true,
     "float32, normalizes N first (for normals that are not unit length)"},
    {"f64", "reflect_f64", true, false,
     "double arithmetic on float storage: the on-device reference"},
}};

std::size_t count_non_finite(Layout layout, const std::vector<float*>& out, std::size_t first,
                             std::size_t count) {
    std::size_t bad = 0;
    if (layout == Layout::aos) {
        const float* r = out[0] + 3 * first;
        for (std::size_t i = 0; i < count; ++i)
            bad += !(std::isfinite(r[3 * i]) && std::isfinite(r[3 * i + 1]) &&
                     std::isfinite(r[3 * i + 2]));
    } else {
        const float *x = out[0] + first, *y = out[1] + first, *z = out[2] + first;
        for (std::size_t i = 0; i < count; ++i)
            bad += !(std::isfinite(x[i]) && std::isfinite(y[i]) && std::isfinite(z[i]));
    }
    return bad;
}

template <class Span>
bool same_or_disjoint(Span a, std::span<float> b) {
    const auto* a0 = reinterpret_cast<const char*>(a.data());
    const auto* b0 = reinterpret_cast<const char*>(b.data());
    const auto* a1 = a0 + a.size_bytes();
    const auto* b1 = b0 + b.size_bytes();
    return (a0 == b0 && a1 == b1) || a1 <= b0 || b1 <= a0;
}

}  // namespace

std::string_view layout_name(Layout layout) { return layout == Layout::aos ? "aos" : "soa"; }

std::span<const ReflectVariant> reflect_variants() { return kVariants; }

const ReflectVariant& find_reflect_variant(std::string_view name) {
    for (const auto& v : kVariants)
        if (v.name == name) return v;
    std::string names;
    for (const auto& v : kVariants) names += (names.empty() ? "" : ", ") + std::string(v.name);
    bad_input("unknown reflect variant '" + std::string(name) + "'; expected one of: " + names);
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
    // Bound the chunk by what one allocation may hold (12 bytes a ray in the widest plane).
    const std::size_t max_chunk = std::size_t(runtime_->info().max_alloc_bytes / 12);
    options_.chunk_rays = std::max<std::size_t>(1, std::min(options_.chunk_rays, max_chunk));
    program_ = runtime_->program("reflect");
}

std::vector<cl::Event> Reflector::launch(cl::CommandQueue& q, cl::Kernel& k, std::size_t rays) {
    // An exact launch with no bounds test in the kernel: full work-groups, then the remainder as
    // one work-group at an offset (OpenCL C 1.2 has no non-uniform work-groups).
    std::vector<cl::Event> events;
    const std::size_t local = std::min(options_.local_size, rays);
    const std::size_t main = rays / local * local;
    if (main) {
        events.emplace_back();
        q.enqueueNDRangeKernel(k, cl::NullRange, cl::NDRange(main), cl::NDRange(local), nullptr,
                               &events.back());
    }
    if (const std::size_t rest = rays - main) {
        events.emplace_back();
        q.enqueueNDRangeKernel(k, cl::NDRange(main), cl::NDRange(rest), cl::NDRange(rest), nullptr,
                               &events.back());
    }
    return events;
}

double Reflector::run_resident(Layout layout, const std::vector<cl::Buffer>& buffers,
                               std::size_t rays) {
    const std::size_t want = layout == Layout::aos ? 3 : 9;
    if (buffers.size() != want) bad_input("run_resident: wrong number of buffers for the layout");
    if (rays == 0) return 0;
    try {
        cl::Kernel k(
            program_,
            (std::string(variant_->kernel) + "_" + std::string(layout_name(layout))).c_str());
        for (std::size_t i = 0; i < buffers.size(); ++i) k.setArg(cl_uint(i), buffers[i]);
        auto& q = runtime_->queue(0);
        auto events = launch(q, k, rays);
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
        bad_input("reflect: directions, normals and output must hold the same number of floats (" +
                  std::to_string(dirs.size()) + ", " + std::to_string(normals.size()) + ", " +
                  std::to_string(out.size()) + ")");
    if (!same_or_disjoint(dirs, out) || !same_or_disjoint(normals, out))
        bad_input("reflect: the output overlaps an input only in part");
    Stream s{{dirs.data(), normals.data()}, {out.data()}, {3, 3}, {3}};
    return stream(Layout::aos, s, dirs.size() / 3);
}

ReflectStats Reflector::reflect(const ConstPlanes& d, const ConstPlanes& n, const Planes& r) {
    const std::size_t rays = d.x.size();
    for (std::size_t size : {d.y.size(), d.z.size(), n.x.size(), n.y.size(), n.z.size(), r.x.size(),
                             r.y.size(), r.z.size()})
        if (size != rays) bad_input("reflect: all nine planes must hold the same number of rays");
    for (auto o : {r.x, r.y, r.z})
        for (auto i : {d.x, d.y, d.z, n.x, n.y, n.z})
            if (!same_or_disjoint(i, o))
                bad_input("reflect: an output plane overlaps an input in part");
    Stream s{{d.x.data(), d.y.data(), d.z.data(), n.x.data(), n.y.data(), n.z.data()},
             {r.x.data(), r.y.data(), r.z.data()},
             {1, 1, 1, 1, 1, 1},
             {1, 1, 1}};
    return stream(Layout::soa, s, rays);
}

bool Reflector::can_run_in_place(const Stream& s, std::size_t rays, std::size_t chunk) const {
    const auto& info = runtime_->info();
    if (!options_.zero_copy || !info.host_unified_memory) return false;
    const std::size_t align = info.base_align_bytes;
    // Every chunk's first ray must be aligned in every plane: the base, and the chunk stride when
    // there is more than one chunk.
    auto aligned = [&](const void* p, std::size_t width) {
        return reinterpret_cast<std::uintptr_t>(p) % align == 0 &&
               (rays <= chunk || chunk * width * sizeof(float) % align == 0);
    };
    for (std::size_t i = 0; i < s.in.size(); ++i)
        if (!aligned(s.in[i], s.in_width[i])) return false;
    for (std::size_t i = 0; i < s.out.size(); ++i)
        if (!aligned(s.out[i], s.out_width[i])) return false;
    return true;
}

ReflectStats Reflector::stream(Layout layout, const Stream& s, std::size_t rays) {
    const auto t0 = std::chrono::steady_clock::now();
    ReflectStats stats;
    stats.rays = rays;
    if (rays == 0) return stats;
    const std::size_t chunk = std::min(options_.chunk_rays, rays);
    const std::string kernel_name =
        std::string(variant_->kernel) + "_" + std::string(layout_name(layout));

    // Two slots, each with its own queue, buffers and kernel object: while one slot's chunk
    // computes, the other's is being written or read back.
    struct Slot {
        std::vector<cl::Buffer> in, out;
        cl::Kernel kernel;
        std::vector<cl::Event> kernel_events;
        cl::Event done;
        std::size_t first = 0, count = 0;
        bool busy = false;
    };
    std::array<Slot, 2> slots;
    const bool in_place = can_run_in_place(s, rays, chunk);
    stats.zero_copy = in_place;
    try {
        const std::size_t nslots = rays > chunk ? 2 : 1;
        for (std::size_t si = 0; si < nslots && !in_place; ++si) {
            Slot& slot = slots[si];
            slot.kernel = cl::Kernel(program_, kernel_name.c_str());
            cl_uint arg = 0;
            for (std::size_t w : s.in_width) {
                slot.in.emplace_back(runtime_->context(), CL_MEM_READ_ONLY,
                                     chunk * w * sizeof(float));
                slot.kernel.setArg(arg++, slot.in.back());
            }
            for (std::size_t w : s.out_width) {
                slot.out.emplace_back(runtime_->context(), CL_MEM_WRITE_ONLY,
                                      chunk * w * sizeof(float));
                slot.kernel.setArg(arg++, slot.out.back());
            }
        }
        auto retire = [&](Slot& slot) {
            if (!slot.busy) return;
            slot.done.wait();
            for (auto& e : slot.kernel_events) stats.kernel_seconds += event_seconds(e);
            stats.non_finite += count_non_finite(layout, s.out, slot.first, slot.count);
            slot.busy = false;
        };
        for (std::size_t first = 0, c = 0; first < rays; first += chunk, ++c) {
            Slot& slot = slots[c % (rays > chunk ? 2 : 1)];
            // In place there is no transfer to overlap: one queue, so that kernels do not split the
            // cores between them (and their profiled times do not overlap).
            auto& q = runtime_->queue(in_place ? 0 : int(c % 2));
            retire(slot);
            slot.first = first;
            slot.count = std::min(chunk, rays - first);
            if (in_place) {
                // The caller's memory wrapped as buffers: no copies; mapping the outputs afterwards
                // is the synchronisation point OpenCL requires before the host reads them.
                slot.kernel = cl::Kernel(program_, kernel_name.c_str());
                slot.in.clear();
                slot.out.clear();
                cl_uint arg = 0;
                for (std::size_t i = 0; i < s.in.size(); ++i) {
                    slot.in.emplace_back(runtime_->context(),
                                         CL_MEM_READ_ONLY | CL_MEM_USE_HOST_PTR,
                                         slot.count * s.in_width[i] * sizeof(float),
                                         const_cast<float*>(s.in[i] + first * s.in_width[i]));
                    slot.kernel.setArg(arg++, slot.in.back());
                }
                for (std::size_t i = 0; i < s.out.size(); ++i) {
                    slot.out.emplace_back(runtime_->context(),
                                          CL_MEM_WRITE_ONLY | CL_MEM_USE_HOST_PTR,
                                          slot.count * s.out_width[i] * sizeof(float),
                                          s.out[i] + first * s.out_width[i]);
                    slot.kernel.setArg(arg++, slot.out.back());
                }
                slot.kernel_events = launch(q, slot.kernel, slot.count);
                for (std::size_t i = 0; i < s.out.size(); ++i) {
                    const std::size_t bytes = slot.count * s.out_width[i] * sizeof(float);
                    void* p = q.enqueueMapBuffer(slot.out[i], CL_FALSE, CL_MAP_READ, 0, bytes);
                    const bool last = i + 1 == s.out.size();
                    q.enqueueUnmapMemObject(slot.out[i], p, nullptr, last ? &slot.done : nullptr);
                }
                q.flush();
                slot.busy = true;
                ++stats.chunks;
                continue;
            }
            for (std::size_t i = 0; i < s.in.size(); ++i)
                q.enqueueWriteBuffer(slot.in[i], CL_FALSE, 0,
                                     slot.count * s.in_width[i] * sizeof(float),
                                     s.in[i] + first * s.in_width[i]);
            slot.kernel_events = launch(q, slot.kernel, slot.count);
            for (std::size_t i = 0; i < s.out.size(); ++i) {
                const bool last = i + 1 == s.out.size();
                q.enqueueReadBuffer(
                    slot.out[i], CL_FALSE, 0, slot.count * s.out_width[i] * sizeof(float),
                    s.out[i] + first * s.out_width[i], nullptr, last ? &slot.done : nullptr);
            }
            q.flush();
            slot.busy = true;
            ++stats.chunks;
        }
        for (auto& slot : slots) retire(slot);
    } catch (const cl::Error& e) {
        for (int i = 0; i < 2; ++i) {
            try {
                runtime_->queue(i)
                    .finish();  // no transfer may still write into the caller's memory
            } catch (const cl::Error&) {
            }
        }
        std::ostringstream what;
        what << "reflecting " << rays << " rays with " << kernel_name << " in chunks of " << chunk;
        throw_cl_error(e, what.str());
    }
    stats.wall_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return stats;
}

}  // namespace bounce
