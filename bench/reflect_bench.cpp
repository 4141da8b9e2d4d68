#include "reflect_bench.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <memory>
#include <tuple>

#include "bounce/core/aligned.hpp"
#include "bounce/accuracy/check.hpp"
#include "bounce/core/error.hpp"
#include "bounce/reflect/unit_vectors.hpp"
#include "numpy_peer.hpp"

namespace bounce::bench {

// ---------------------------------------------------------------------------------------------------
// The variant's storage.

// Bytes a stored vector in the variant's storage; the byte counts, buffer sizes and encoding
// follow.
std::size_t stored_vector_bytes(const ReflectVariant& variant) {
    return storage_bytes(variant.storage);
}

std::size_t bytes_per_ray(const ReflectVariant& variant) {
    return 3 * stored_vector_bytes(variant);
}

std::string layout_unsupported(const ReflectVariant& variant, Layout layout) {
    return supports(variant, layout)
               ? ""
               : "no " + std::string(layout_name(layout)) + " form of this storage";
}

std::vector<std::size_t> resident_buffer_bytes(const ReflectVariant& variant, Layout layout,
                                               std::size_t rays) {
    const std::size_t vector = rays * stored_vector_bytes(variant);
    if (layout == Layout::aos) return std::vector<std::size_t>(3, vector);
    return std::vector<std::size_t>(9, vector / 3);  // SoA: a plane holds one value of three
}

std::vector<std::byte> stored_vectors(const ReflectVariant& variant, std::span<const float> xyz) {
    if (stored_vector_bytes(variant) == 3 * sizeof(float)) {
        std::vector<std::byte> bytes(xyz.size_bytes());
        std::memcpy(bytes.data(), xyz.data(), bytes.size());
        return bytes;
    }
    return encode_vectors(variant, xyz);  // the library's host encoder (oct32: the precise one)
}

// ---------------------------------------------------------------------------------------------------

std::vector<std::size_t> default_sizes() {
    return {1'000, 10'000, 100'000, 1'000'000, 10'000'000, std::size_t(1) << 24};
}

namespace {

// Ray i's components at v[3i + k] (AoS) or v[k plane + i] (SoA).
void fill_unit(aligned_vector<float>& v, std::size_t n, Layout layout, std::size_t plane,
               std::uint64_t seed) {
    if (layout == Layout::aos)
        fill_unit_vectors(v, n, 3, 1, seed);
    else
        fill_unit_vectors(v, n, 1, plane, seed);
}

std::string gb(double bytes) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.1f GB", bytes * 1e-9);
    return buf;
}

std::string case_name(const ReflectVariant& v, Layout layout) {
    return std::string(v.name) + " " + std::string(layout_name(layout));
}

// Bytes the host holds for one size: D, N and R as float arrays, the stored D and N, and the
// resident buffers where device memory is host memory.
double host_bytes_for(const DeviceInfo& info, const ReflectVariant& v, Layout layout,
                      std::size_t rays) {
    const auto bufs = resident_buffer_bytes(v, layout, rays);
    double resident = 0;
    for (auto b : bufs) resident += double(b);
    const double floats = 3.0 * 3 * sizeof(float) * double(rays);
    return floats + resident * 2 / 3 + (info.host_unified_memory ? resident : 0);
}

// NumPy's footprint for one size, generously: D, N, R and the expression form's two (n, 3)
// temporaries of float32, plus c and 2c.
double numpy_bytes_for(std::size_t rays) { return 6 * 12.0 * double(rays); }

}  // namespace

std::uint64_t available_host_memory() {
    std::ifstream f("/proc/meminfo");
    std::string key;
    std::uint64_t value = 0;
    std::string unit;
    while (f >> key >> value) {
        std::getline(f, unit);
        if (key == "MemAvailable:") return value * 1024;
    }
    return 0;
}

std::string size_problem(const DeviceInfo& info, std::span<const ReflectVariant* const> variants,
                         std::span<const Layout> layouts, std::size_t rays,
                         std::uint64_t host_bytes) {
    for (const ReflectVariant* v : variants) {
        for (Layout layout : layouts) {
            if (!layout_unsupported(*v, layout).empty()) continue;
            const auto bufs = resident_buffer_bytes(*v, layout, rays);
            double total = 0, largest = 0;
            for (auto b : bufs) total += double(b), largest = std::max(largest, double(b));
            const std::string who = case_name(*v, layout) + " needs ";
            if (largest > double(info.max_alloc_bytes))
                return who + "a buffer of " + gb(largest) +
                       ", above CL_DEVICE_MAX_MEM_ALLOC_SIZE (" + gb(double(info.max_alloc_bytes)) +
                       ")";
            if (total > double(info.global_mem_bytes))
                return who + gb(total) + " of resident buffers, above CL_DEVICE_GLOBAL_MEM_SIZE (" +
                       gb(double(info.global_mem_bytes)) + ")";
            const double host = host_bytes_for(info, *v, layout, rays);
            // A tenth kept free for everything else on a shared machine.
            if (host_bytes > 0 && host > 0.9 * double(host_bytes))
                return who + gb(host) + " of host memory, and " + gb(double(host_bytes)) +
                       " is available";
        }
    }
    return "";
}

const ErrorStats* ReflectBenchReport::error_of(std::string_view variant,
                                               std::string_view layout) const {
    for (const auto& e : errors)
        if (e.variant == variant && e.layout == layout) return &e.error;
    return nullptr;
}

const ReflectBenchResult* ReflectBenchReport::result(std::string_view variant,
                                                     std::string_view layout,
                                                     std::size_t rays) const {
    for (const auto& r : results)
        if (r.variant == variant && r.layout == layout && r.rays == rays) return &r;
    return nullptr;
}

const PeerResult* ReflectBenchReport::peer(std::string_view name, std::size_t rays) const {
    for (const auto& p : peers)
        if (p.name == name && p.rays == rays) return &p;
    return nullptr;
}

std::size_t ReflectBenchReport::plot_rays() const {
    std::size_t largest = 0;
    for (const auto& r : results) {
        if (r.rays == (std::size_t(1) << 24)) return r.rays;
        largest = std::max(largest, r.rays);
    }
    return largest;
}

namespace {

// One variant in one layout, as the bench runs it.
struct Case {
    const ReflectVariant* v;
    Layout layout;
    bool failed = false;
};

// One case at one size being timed: its Reflector and resident buffers, and its result so far.
struct Slot {
    Case* c;
    std::string name;
    std::unique_ptr<Reflector> reflector;
    std::vector<cl::Buffer> bufs;
    ReflectBenchResult r;
};

// Plane k of a SoA array whose planes are `stride` floats apart.
std::span<float> plane_of(aligned_vector<float>& v, std::size_t k, std::size_t stride,
                          std::size_t rays) {
    return std::span<float>(v.data() + k * stride, rays);
}

// run_reflect_bench's stages, in the order run() calls them, over the report they fill.
class ReflectBenchRun {
  public:
    ReflectBenchRun(Runtime& rt, const ReflectBenchOptions& opt, std::ostream& log)
        : rt_(rt), opt_(opt), log_(log), info_(rt.info()) {}

    ReflectBenchReport run() {
        static_cast<RunInfo&>(rep_) = run_info(info_);
        rep_.options = opt_;
        const CpuSample cpu0 = cpu_sample();
        choose_cases();
        choose_sizes();
        measure_errors();
        measure_speed();
        sort_results();
        measure_roofline();
        run_numpy_peer_stage();
        summarize_small_batches(rep_);
        rep_.other_cpu_fraction = other_cpu_fraction(cpu0, cpu_sample());
        return std::move(rep_);
    }

  private:
    // The cases: variant x layout, less those that cannot run here.
    void choose_cases() {
        for (const auto& v : reflect_variants()) {
            bool wanted = opt_.variants.empty();
            for (const auto& w : opt_.variants) wanted |= (w == v.name);
            if (!wanted) continue;
            if (v.needs_fp64 && !info_.fp64) {
                rep_.skips.push_back({std::string(v.name), 0,
                                      "needs double precision (cl_khr_fp64), which " + info_.name +
                                          " does not support"});
                log_ << "skip " << v.name << ": " << rep_.skips.back().reason << "\n";
                continue;
            }
            variants_.push_back(&v);
        }
        for (Layout layout : opt_.layouts)
            for (const ReflectVariant* v : variants_) {
                if (auto why = layout_unsupported(*v, layout); !why.empty()) {
                    rep_.skips.push_back({case_name(*v, layout), 0, why});
                    continue;
                }
                cases_.push_back({v, layout});
            }
    }

    // The sizes, in order, less those that do not fit this device or the host's memory.
    void choose_sizes() {
        std::vector<std::size_t> sizes = opt_.sizes;
        std::sort(sizes.begin(), sizes.end());
        sizes.erase(std::unique(sizes.begin(), sizes.end()), sizes.end());
        host_ = opt_.host_memory_bytes ? opt_.host_memory_bytes : available_host_memory();
        for (std::size_t rays : sizes) {
            if (rays == 0) continue;
            if (auto why = size_problem(info_, variants_, opt_.layouts, rays, host_);
                !why.empty()) {
                rep_.skips.push_back({"size", rays, why});
                log_ << "skip " << rays << " rays: " << why << "\n";
                continue;
            }
            rep_.sizes_run.push_back(rays);
        }
    }

    // Errors: once per variant and layout, not per size.
    void measure_errors() {
        if (opt_.accuracy_rays > 0) {
            log_ << "error: " << opt_.accuracy_rays << " random unit rays + " << opt_.grazing_rays
                 << " grazing rays at each of " << opt_.grazing_levels.size() << " levels\n";
            inputs_ =
                error_inputs(opt_.accuracy_rays, opt_.grazing_rays, opt_.grazing_levels, opt_.seed);
            for (auto& c : cases_) {
                log_ << "error " << case_name(*c.v, c.layout) << "\n";
                try {
                    Reflector reflector(shared_, c.v->name);
                    std::vector<float> out;
                    reflect_batch(reflector, c.layout, inputs_.rays.d, inputs_.rays.n, out);
                    rep_.errors.push_back({std::string(c.v->name),
                                           std::string(layout_name(c.layout)),
                                           measure_error(inputs_, out, reference_for(*c.v))});
                } catch (const Error& e) {
                    c.failed = true;
                    rep_.skips.push_back({case_name(*c.v, c.layout), 0, e.what()});
                    log_ << "skip " << case_name(*c.v, c.layout) << ": " << e.what() << "\n";
                }
            }
            if (opt_.peers) {
                std::vector<float> out(inputs_.rays.d.size());
                cpp_reflect_batch(inputs_.rays.d, inputs_.rays.n, out);
                rep_.cpp_error = measure_error(inputs_, out, formula_reference());
            }
        }
    }

    // Speed: every size, the peers first, then every case.
    void measure_speed() {
        total_ = rep_.sizes_run.size() * cases_.size();
        for (std::size_t rays : rep_.sizes_run) {
            if (opt_.peers) time_peers(rays);
            for (Layout layout : opt_.layouts) time_layout(layout, rays);
        }
    }

    // The cases of one layout at one size, on one set of host arrays.
    void time_layout(Layout layout, std::size_t rays) {
        // SoA planes start on page boundaries, as separately allocated aligned planes would, so
        // that Reflector runs in place in both layouts (ReflectOptions::zero_copy).
        const std::size_t stride = layout == Layout::aos ? rays : (rays + 1023) / 1024 * 1024;
        aligned_vector<float> d(3 * stride), n(3 * stride), out(3 * stride);
        fill_unit(d, rays, layout, stride, 1);
        fill_unit(n, rays, layout, stride, 2);
        // The cases of this layout in groups whose resident buffers fit in memory together (at the
        // common sizes, all of them): each group's kernels are timed in turn (measure_interleaved),
        // so that their ratios see the same machine.
        std::vector<Case*> todo;
        for (auto& c : cases_)
            if (c.layout == layout && !c.failed) todo.push_back(&c);
        const double budget = std::min(0.5 * double(host_ ? host_ : std::uint64_t(1) << 34),
                                       0.9 * double(info_.global_mem_bytes));
        std::size_t next = 0;
        while (next < todo.size()) {
            std::vector<Case*> group;
            double bytes = 0;
            for (; next < todo.size(); ++next) {
                double b = 0;
                for (auto x : resident_buffer_bytes(*todo[next]->v, layout, rays)) b += double(x);
                if (!group.empty() && bytes + b > budget) break;
                group.push_back(todo[next]);
                bytes += b;
            }
            time_group(group, layout, rays, d, n, out, stride);
        }
    }

    // The peers at one size: the stream triads (the bytes of a float32 reflect) and the C++ loop
    // in each layout.
    void time_peers(std::size_t rays) {
        log_ << "peer stream-triad, " << rays << " rays' worth of bytes\n";
        // Three arrays of 3 floats a ray: the bytes of a float32 reflect (D, N in; R out).
        auto triad = stream_triad(3 * rays, opt_.timing);
        triad.rays = rays;
        rep_.peers.push_back(triad);
        if (have_streaming_triad()) {
            log_ << "peer stream-triad-nt, " << rays << " rays' worth of bytes\n";
            auto nt = stream_triad(3 * rays, opt_.timing, true);
            nt.rays = rays;
            rep_.peers.push_back(nt);
        }
        for (Layout layout : opt_.layouts) {
            log_ << "peer cpp-openmp-" << layout_name(layout) << ", " << rays << " rays\n";
            rep_.peers.push_back(cpp_reflect(rays, layout == Layout::soa, opt_.timing));
        }
    }

    // One group of cases of a layout at one size: each one's resident buffers in its storage, the
    // kernels timed in turn; then each one end to end, one streamed call from (page-aligned) host
    // memory. A case that fails is skipped with its reason.
    void time_group(const std::vector<Case*>& group, Layout layout, std::size_t rays,
                    aligned_vector<float>& d, aligned_vector<float>& n, aligned_vector<float>& out,
                    std::size_t stride) {
        std::vector<Slot> slots = upload(group, layout, rays, d, n, stride);
        const std::vector<bool> ok = time_kernels(slots, layout, rays);
        time_end_to_end(slots, ok, layout, rays, d, n, out, stride);
    }

    void skip(const std::string& name, std::size_t rays, const std::string& why) {
        rep_.skips.push_back({name, rays, why});
        log_ << "skip " << name << ", " << rays << " rays: " << why << "\n";
    }

    // Each case's Reflector and resident buffers, D and N uploaded in its storage.
    std::vector<Slot> upload(const std::vector<Case*>& group, Layout layout, std::size_t rays,
                             aligned_vector<float>& d, aligned_vector<float>& n,
                             std::size_t stride) {
        auto& q = rt_.queue(0);
        std::vector<Slot> slots;
        for (Case* c : group) {
            Slot sl{c, case_name(*c->v, layout), nullptr, {}, {}};
            try {
                sl.reflector = std::make_unique<Reflector>(shared_, c->v->name);
                const auto sizes_b = resident_buffer_bytes(*c->v, layout, rays);
                const std::size_t planes = layout == Layout::aos ? 1 : 3;
                for (auto* src : {&d, &n}) {
                    for (std::size_t p = 0; p < planes; ++p) {
                        const std::span<const float> values = planes == 1
                                                                  ? std::span<const float>(*src)
                                                                  : plane_of(*src, p, stride, rays);
                        const auto stored = stored_vectors(*c->v, values);
                        const std::size_t bytes = sizes_b[sl.bufs.size()];
                        if (stored.size() != bytes)
                            throw Error(Exit::device_fault,
                                        "stored data of " + std::to_string(stored.size()) +
                                            " bytes for a buffer of " + std::to_string(bytes));
                        sl.bufs.emplace_back(rt_.context(), CL_MEM_READ_WRITE, bytes);
                        q.enqueueWriteBuffer(sl.bufs.back(), CL_TRUE, 0, bytes, stored.data());
                    }
                }
                while (sl.bufs.size() < sizes_b.size())
                    sl.bufs.emplace_back(rt_.context(), CL_MEM_READ_WRITE, sizes_b[sl.bufs.size()]);
                sl.r.variant = std::string(c->v->name);
                sl.r.layout = std::string(layout_name(layout));
                sl.r.rays = rays;
                sl.r.bytes_per_ray = bytes_per_ray(*c->v);
                sl.r.bytes = double(sl.r.bytes_per_ray) * double(rays);
                slots.push_back(std::move(sl));
            } catch (const Error& e) {
                skip(sl.name, rays, e.what());
            } catch (const cl::Error& e) {
                skip(sl.name, rays, opencl_failure(e));
            }
        }
        return slots;
    }

    // The kernels alone, in turn; should that fail, each alone, so that only the failing case is
    // lost. Which slots were timed.
    std::vector<bool> time_kernels(std::vector<Slot>& slots, Layout layout, std::size_t rays) {
        std::vector<std::function<double()>> runs;
        for (auto& sl : slots)
            runs.push_back(
                [&sl, layout, rays] { return sl.reflector->run_resident(layout, sl.bufs, rays); });
        std::vector<bool> ok(slots.size(), true);
        try {
            log_ << "kernels of " << slots.size() << " case" << (slots.size() == 1 ? "" : "s")
                 << " in turn, " << rays << " rays\n";
            // target_s for each case, as when they were timed one after another.
            TimingOptions each = opt_.timing;
            each.target_s *= double(runs.size());
            const auto t = measure_interleaved(runs, each);
            for (std::size_t i = 0; i < slots.size(); ++i)
                slots[i].r.kernel_s = t[i].median_s, slots[i].r.repeats = t[i].repeats;
        } catch (const std::exception&) {
            for (std::size_t i = 0; i < slots.size(); ++i) {
                try {
                    const Timing t = measure(runs[i], opt_.timing);
                    slots[i].r.kernel_s = t.median_s, slots[i].r.repeats = t.repeats;
                } catch (const Error& e) {
                    ok[i] = false, skip(slots[i].name, rays, e.what());
                } catch (const cl::Error& e) {
                    ok[i] = false, skip(slots[i].name, rays, opencl_failure(e));
                }
            }
        }
        return ok;
    }

    // Each timed case end to end: Reflector::reflect on the layout's host arrays, its wall time;
    // the result goes to the report.
    void time_end_to_end(std::vector<Slot>& slots, const std::vector<bool>& ok, Layout layout,
                         std::size_t rays, aligned_vector<float>& d, aligned_vector<float>& n,
                         aligned_vector<float>& out, std::size_t stride) {
        auto plane = [&](aligned_vector<float>& v, std::size_t k) {
            return plane_of(v, k, stride, rays);
        };
        for (std::size_t i = 0; i < slots.size(); ++i) {
            if (!ok[i]) continue;
            Slot& sl = slots[i];
            sl.bufs.clear();  // the end-to-end call streams from host memory
            log_ << "[" << ++done_ << "/" << total_ << "] " << sl.name << ", " << rays << " rays";
            try {
                ReflectBenchResult& r = sl.r;
                Reflector& reflector = *sl.reflector;
                TimingOptions e2e = opt_.timing;
                e2e.min_repeats = 3;
                // One Reflector::reflect call on the layout's arrays, its wall time.
                auto call = [&](auto&& din, auto&& nin, auto&& rout) {
                    return measure(
                        [&] {
                            const auto s = reflector.reflect(din, nin, rout);
                            r.e2e_in_place = s.zero_copy;
                            return s.wall_seconds;
                        },
                        e2e);
                };
                const Timing t = layout == Layout::aos
                                     ? call(d, n, out)
                                     : call(ConstPlanes{plane(d, 0), plane(d, 1), plane(d, 2)},
                                            ConstPlanes{plane(n, 0), plane(n, 1), plane(n, 2)},
                                            Planes{plane(out, 0), plane(out, 1), plane(out, 2)});
                r.end_to_end_s = t.median_s;
                r.e2e_repeats = t.repeats;
                char line[96];
                std::snprintf(line, sizeof line, ": %.1f Mrays/s kernel, %.1f end to end\n",
                              r.kernel_mrays_per_s(), r.e2e_mrays_per_s());
                log_ << line;
                rep_.results.push_back(r);
            } catch (const Error& e) {
                rep_.skips.push_back({sl.name, rays, e.what()});
                log_ << ": skipped: " << e.what() << "\n";
            } catch (const cl::Error& e) {
                rep_.skips.push_back({sl.name, rays, opencl_failure(e)});
                log_ << ": skipped: " << rep_.skips.back().reason << "\n";
            }
        }
    }

    // Results in table order: size, then variant and layout as in the tables of variants.
    void sort_results() {
        auto rank = [&](const ReflectBenchResult& r) {
            std::size_t v = 0, l = 0;
            for (std::size_t i = 0; i < variants_.size(); ++i)
                if (variants_[i]->name == r.variant) v = i;
            for (std::size_t i = 0; i < opt_.layouts.size(); ++i)
                if (layout_name(opt_.layouts[i]) == r.layout) l = i;
            return std::tuple(r.rays, v, l);
        };
        std::stable_sort(rep_.results.begin(), rep_.results.end(),
                         [&](const auto& a, const auto& b) { return rank(a) < rank(b); });
    }

    // The roofline: the triad at the largest size run, measured before its kernels and again after
    // them; the faster of the two, since another load on a shared machine only ever slows it.
    void measure_roofline() {
        if (opt_.peers && !rep_.sizes_run.empty()) {
            const std::size_t rays = rep_.sizes_run.back();
            log_ << "peer "
                 << (have_streaming_triad() ? "stream-triad-nt-after" : "stream-triad-after")
                 << ", " << rays << " rays' worth of bytes\n";
            // Both triads (plain and streaming stores, where built): the faster of each pair, and
            // the faster kind is the roofline.
            const bool nt = have_streaming_triad();
            auto after = stream_triad(3 * rays, opt_.timing, nt);
            after.name = nt ? "stream-triad-nt-after" : "stream-triad-after";
            after.rays = rays;
            rep_.peers.push_back(after);
            const PeerResult* before = rep_.peer(nt ? "stream-triad-nt" : "stream-triad", rays);
            const PeerResult* plain = rep_.peer("stream-triad", rays);
            const double b = before ? before->bytes / before->seconds : 0;
            const double a = after.bytes / after.seconds;
            const double p = plain ? plain->bytes / plain->seconds : 0;
            rep_.roofline_bytes_per_s = std::max({a, b, p});
            rep_.roofline_rays = rays;
            rep_.roofline_drift = b > 0 ? std::fabs(a - b) / std::max(a, b) : 0;
        }
    }

    // NumPy's forms at every size that fits the host's memory, and its error on the error inputs.
    void run_numpy_peer_stage() {
        if (opt_.peers && opt_.numpy && !rep_.sizes_run.empty()) {
            std::vector<std::size_t> numpy_sizes;
            for (std::size_t rays : rep_.sizes_run) {
                if (host_ > 0 && numpy_bytes_for(rays) > 0.9 * double(host_))
                    rep_.skips.push_back({"numpy", rays,
                                          "needs about " + gb(numpy_bytes_for(rays)) +
                                              " of host_ memory, and " + gb(double(host_)) +
                                              " is available"});
                else
                    numpy_sizes.push_back(rays);
            }
            NumpyPeer np =
                run_numpy_peer(numpy_sizes, opt_.timing, inputs_.rays.d, inputs_.rays.n, log_);
            if (!np.skip_reason.empty()) {
                rep_.skips.push_back({"numpy", 0, np.skip_reason});
                log_ << "skip numpy: " << np.skip_reason << "\n";
            } else {
                rep_.numpy_info = np.interpreter + ": Python " + np.python_version + ", NumPy " +
                                  np.numpy_version + ", one thread; forms timed: " + np.forms;
                for (auto& p : np.results) rep_.peers.push_back(p);
                if (!np.accuracy_out.empty())
                    rep_.numpy_error = measure_error(inputs_, np.accuracy_out, formula_reference());
            }
        } else if (opt_.peers && !opt_.numpy) {
            rep_.skips.push_back({"numpy", 0, "not asked for (--no-numpy)"});
        }
    }

    Runtime& rt_;
    const ReflectBenchOptions& opt_;
    std::ostream& log_;
    const DeviceInfo& info_;
    // Reflector shares ownership of its runtime; this one is the caller's, alive for the call.
    const std::shared_ptr<Runtime> shared_{std::shared_ptr<Runtime>(), &rt_};
    ReflectBenchReport rep_;
    std::vector<const ReflectVariant*> variants_;
    std::vector<Case> cases_;
    std::uint64_t host_ = 0;  // host memory available (0: unknown)
    ErrorInputs inputs_;
    std::size_t done_ = 0, total_ = 0;  // cases timed end to end, of all
};

}  // namespace

ReflectBenchReport run_reflect_bench(Runtime& rt, const ReflectBenchOptions& opt,
                                     std::ostream& log) {
    return ReflectBenchRun(rt, opt, log).run();
}

void summarize_small_batches(ReflectBenchReport& rep) {
    rep.small_batches.clear();
    std::vector<std::pair<std::string, std::string>> seen;
    for (const auto& r : rep.results) {
        const std::pair key{r.variant, r.layout};
        if (std::find(seen.begin(), seen.end(), key) != seen.end()) continue;
        seen.push_back(key);
        SmallBatch s;
        s.variant = r.variant;
        s.layout = r.layout;
        bool kernel_ahead = false, e2e_ahead = false;
        for (std::size_t rays : rep.sizes_run) {
            const ReflectBenchResult* x = rep.result(r.variant, r.layout, rays);
            if (!x) continue;
            if (rays <= 10'000)
                s.latency.push_back({rays, x->end_to_end_s * 1e6, x->kernel_s * 1e6});
            const PeerResult* cpp = rep.peer("cpp-openmp-" + r.layout, rays);
            if (!cpp) continue;
            const double cpp_mrays = double(cpp->rays) / cpp->seconds * 1e-6;
            auto track = [&](double mrays, bool& ahead, std::optional<std::size_t>& at,
                             std::optional<std::size_t>& behind) {
                const bool now = mrays >= cpp_mrays;
                if (now && !at) at = rays;
                if (!now && at && !behind) behind = rays;
                ahead = now;
            };
            track(x->kernel_mrays_per_s(), kernel_ahead, s.kernel_overtakes_at,
                  s.kernel_behind_again_at);
            track(x->e2e_mrays_per_s(), e2e_ahead, s.e2e_overtakes_at, s.e2e_behind_again_at);
        }
        rep.small_batches.push_back(s);
    }
}

// ---------------------------------------------------------------------------------------------------
// Output.

void print_reflect_bench(std::ostream& out, const ReflectBenchReport& rep) {
    char line[512];
    print_run_header(out, "reflect", rep);
    out << "peers built:   " << rep.peer_build << ", " << rep.threads << " OpenMP threads\n"
        << "date:          " << rep.date << "\n";
    if (rep.roofline_bytes_per_s > 0)
        out << "roofline:      " << fmt("%.1f", rep.roofline_bytes_per_s * 1e-9)
            << " GB/s (STREAM triad, all cores, at " << rep.roofline_rays
            << " rays' worth of bytes: the faster of a run before and one after its kernels)\n";
    else
        out << "roofline:      not measured (--no-peers)\n";
    print_other_load(out, rep,
                     "they slow the OpenMP peers most (one late thread holds up a static loop); "
                     "run again on an idle machine");
    if (rep.roofline_drift > 0.1)
        out << "warning:       the triad before and after the largest size's kernels differs by "
            << fmt("%.0f", 100 * rep.roofline_drift)
            << "%: the machine was busy during the run; compare ratios only, or run again\n";
    out << "timing:        median of repeats after a warm-up, repeats calibrated to "
        << fmt("%g", rep.options.timing.target_s)
        << " s a case; kernel: profiling events on resident buffers, the cases of a size and "
           "layout in turn, one repeat each a round; end to end: wall time of one "
           "Reflector::reflect call\n\n";

    std::snprintf(line, sizeof line, "%-34s%-34s%s\n", "", "kernel, resident buffers",
                  "end to end, Reflector::reflect");
    out << line;
    std::snprintf(line, sizeof line, "%-15s %-6s %9s  %9s %7s %7s %6s  %9s %10s %4s  %6s\n",
                  "variant", "layout", "rays", "Mrays/s", "GB/s", "%roof", "reps", "Mrays/s", "us",
                  "path", "x C++");
    out << line;
    auto peer_line = [&](const PeerResult& p) {
        const double bw = p.bytes / p.seconds;
        const std::string name = p.name + (p.note.empty() ? "" : " (" + p.note + ")");
        std::snprintf(line, sizeof line, "  %-20s %9zu  %9.1f %7.1f %6.1f%% %6zu  peer, %d %s\n",
                      name.c_str(), p.rays, double(p.rays) / p.seconds * 1e-6, bw * 1e-9,
                      rep.roofline_bytes_per_s > 0 ? 100 * bw / rep.roofline_bytes_per_s : 0.0,
                      p.repeats, p.threads, p.threads == 1 ? "thread" : "threads");
        out << line;
    };
    for (std::size_t rays : rep.sizes_run) {
        for (const auto& r : rep.results) {
            if (r.rays != rays) continue;
            const PeerResult* cpp = rep.peer("cpp-openmp-" + r.layout, rays);
            const double bw = r.bytes / r.kernel_s;
            std::snprintf(
                line, sizeof line,
                "%-15s %-6s %9zu  %9.1f %7.1f %6.1f%% %6zu  %9.1f %10.1f %4s  %6s\n",
                r.variant.c_str(), r.layout.c_str(), r.rays, r.kernel_mrays_per_s(), bw * 1e-9,
                rep.roofline_bytes_per_s > 0 ? 100 * bw / rep.roofline_bytes_per_s : 0.0, r.repeats,
                r.e2e_mrays_per_s(), r.end_to_end_s * 1e6, r.e2e_in_place ? "inpl" : "copy",
                cpp ? fmt("%.2f",
                          r.kernel_mrays_per_s() / (double(cpp->rays) / cpp->seconds * 1e-6))
                          .c_str()
                    : "-");
            out << line;
        }
        for (const auto& p : rep.peers)
            if (p.rays == rays) peer_line(p);
        for (const auto& s : rep.skips)
            if (s.rays == rays) out << "  skipped " << s.what << ": " << s.reason << "\n";
        out << "\n";
    }
    out << "  %roof: GB/s over the roofline; GB/s counts "
        << "D, N read and R written in the "
        << "variant's storage (STREAM's way); path: e2e ran in place on host memory (inpl) or "
           "copied chunks (copy);\n  x C++: kernel Mrays/s over the C++ OpenMP loop's in the "
           "same layout at the same size.\n\n";

    // Errors, once per variant and layout.
    if (!rep.errors.empty()) {
        const auto& o = rep.options;
        out << "error against the exact reflection in long double (" << o.accuracy_rays
            << " seeded random unit rays; wrong side: of " << o.grazing_rays
            << " grazing rays at each |D.N|)\n";
        std::string head = fmt("%-15s", "variant") + " " + fmt("%-6s", "layout") + " ";
        std::snprintf(line, sizeof line, "%-19s %9s %9s %13s %13s", "reference", "max ulp",
                      "mean ulp", "max angle deg", "mean deg");
        head += line;
        for (double g : o.grazing_levels) head += fmt("  %13s", fmt("wrong@%.0e", g));
        out << head << "\n";
        auto row = [&](const std::string& v, const std::string& l, const ErrorStats& e,
                       const std::string& reference) {
            std::snprintf(line, sizeof line, "%-15s %-6s %-19s %9.3f %9.3f %13.3e %13.3e",
                          v.c_str(), l.c_str(), reference.c_str(), e.max_ulp, e.mean_ulp,
                          e.max_angle_deg, e.mean_angle_deg);
            out << line;
            for (const auto& g : e.grazing) {
                const std::string count =
                    std::to_string(g.wrong_side) + "/" + std::to_string(g.rays);
                std::snprintf(line, sizeof line, "  %13s", count.c_str());
                out << line;
            }
            if (e.non_finite) out << "  (" << e.non_finite << " non-finite)";
            out << "\n";
        };
        for (const auto& ve : rep.errors) row(ve.variant, ve.layout, ve.error, ve.error.reference);
        if (rep.cpp_error.measured)
            row("cpp-openmp", "peer", rep.cpp_error, rep.cpp_error.reference + " (formula)");
        if (rep.numpy_error.measured)
            row("numpy", "peer", rep.numpy_error, rep.numpy_error.reference + " (formula)");
        out << "  ulp: largest |r_i - R_i| over the components, in ulp(|D|); angle between r and "
               "R_exact; wrong@x: grazing rays with |D.N| = x whose r lies on D's side of the "
               "surface\n  (or on it). Reference: the variant's accuracy model "
               "(accuracy::exact_reflect), or the exact mirror D - 2(D.m)m, m = N/|N|, for a "
               "variant with none.\n\n";
    }

    // Small batches.
    if (!rep.small_batches.empty()) {
        std::vector<std::size_t> small;
        for (const auto& sb : rep.small_batches)
            for (const auto& x : sb.latency)
                if (std::find(small.begin(), small.end(), x.rays) == small.end())
                    small.push_back(x.rays);
        std::sort(small.begin(), small.end());
        out << "small batches: latency floor in us (e2e: one Reflector::reflect call, launch and "
               "transfers included; kernel: its profiling time),\n"
               "and the crossover: the smallest size where the Mrays/s are at least the C++ "
               "OpenMP loop's in the same layout at that size\n";
        std::string head = fmt("%-15s", "variant") + " " + fmt("%-6s", "layout");
        for (std::size_t n : small)
            head += fmt(" %12s", "e2e@" + std::to_string(n)) +
                    fmt(" %12s", "kernel@" + std::to_string(n));
        out << head << "   " << fmt("%-36s", "kernel >= C++ from") << "  e2e >= C++ from\n";
        auto cross = [](const std::optional<std::size_t>& at,
                        const std::optional<std::size_t>& behind) {
            std::string c = at ? std::to_string(*at) + " rays" : "never in this sweep";
            if (behind) c += " (behind at " + std::to_string(*behind) + ")";
            return c;
        };
        for (const auto& sb : rep.small_batches) {
            std::string l = fmt("%-15s", sb.variant) + " " + fmt("%-6s", sb.layout);
            for (std::size_t n : small) {
                const SmallBatch::Latency* x = nullptr;
                for (const auto& y : sb.latency)
                    if (y.rays == n) x = &y;
                l += x ? fmt(" %12.1f", x->e2e_us) + fmt(" %12.1f", x->kernel_us)
                       : fmt(" %12s", "-") + fmt(" %12s", "-");
            }
            out << l << "   "
                << fmt("%-36s", cross(sb.kernel_overtakes_at, sb.kernel_behind_again_at)) << "  "
                << cross(sb.e2e_overtakes_at, sb.e2e_behind_again_at) << "\n";
        }
        if (small.empty()) out << "  (no size <= 10000 rays in the sweep: no latency floor)\n";
        out << "\n";
    }

    bool header = false;
    for (const auto& s : rep.skips) {
        if (s.rays != 0 && s.what != "numpy") continue;  // printed beside their size
        if (!header) out << "skipped:\n", header = true;
        out << "  " << s.what << (s.rays ? " at " + std::to_string(s.rays) + " rays" : "") << ": "
            << s.reason << "\n";
    }
    if (!rep.numpy_info.empty()) out << "numpy peer: " << rep.numpy_info << "\n";
}

namespace {

nlohmann::ordered_json error_json(const ErrorStats& e) {
    nlohmann::ordered_json j{{"reference", e.reference},
                             {"rays", e.rays},
                             {"non_finite", e.non_finite},
                             {"max_ulp", e.max_ulp},
                             {"mean_ulp", e.mean_ulp},
                             {"max_angle_deg", e.max_angle_deg},
                             {"mean_angle_deg", e.mean_angle_deg},
                             {"grazing", nlohmann::ordered_json::array()}};
    for (const auto& g : e.grazing)
        j["grazing"].push_back(
            {{"cos_theta", g.cos_theta}, {"rays", g.rays}, {"wrong_side", g.wrong_side}});
    return j;
}

nlohmann::ordered_json optional_json(const std::optional<std::size_t>& n) {
    return n ? nlohmann::ordered_json(*n) : nlohmann::ordered_json(nullptr);
}

}  // namespace

nlohmann::ordered_json reflect_bench_json(const ReflectBenchReport& rep) {
    using json = nlohmann::ordered_json;
    const auto& o = rep.options;
    json j = run_json("reflect", rep);
    j["threads"] = rep.threads;
    j["date"] = rep.date;
    json layouts = json::array();
    for (Layout l : o.layouts) layouts.push_back(std::string(layout_name(l)));
    j["options"] = {{"sizes", o.sizes},
                    {"variants", o.variants},
                    {"layouts", layouts},
                    {"target_time_s", o.timing.target_s},
                    {"min_repeats", o.timing.min_repeats},
                    {"max_repeats", o.timing.max_repeats},
                    {"peers", o.peers},
                    {"numpy", o.numpy},
                    {"accuracy_rays", o.accuracy_rays},
                    {"grazing_rays", o.grazing_rays},
                    {"grazing_levels", o.grazing_levels},
                    {"seed", o.seed}};
    j["sizes_run"] = rep.sizes_run;
    j["roofline_gb_per_s"] = rep.roofline_bytes_per_s * 1e-9;
    j["roofline_rays"] = rep.roofline_rays;
    j["roofline_drift"] = rep.roofline_drift;
    j["other_cpu_fraction"] = other_cpu_json(rep);
    j["plot_rays"] = rep.plot_rays();
    j["results"] = json::array();
    for (const auto& r : rep.results) {
        const double bw = r.bytes / r.kernel_s;
        json x{{"variant", r.variant},
               {"layout", r.layout},
               {"rays", r.rays},
               {"bytes_per_ray", r.bytes_per_ray},
               {"kernel_s", r.kernel_s},
               {"kernel_mrays_per_s", r.kernel_mrays_per_s()},
               {"gb_per_s", r.gb_per_s()},
               {"roofline_percent", rep.roofline_bytes_per_s > 0
                                        ? json(100 * bw / rep.roofline_bytes_per_s)
                                        : json(nullptr)},
               {"repeats", r.repeats},
               {"end_to_end_s", r.end_to_end_s},
               {"end_to_end_us", r.end_to_end_s * 1e6},
               {"end_to_end_mrays_per_s", r.e2e_mrays_per_s()},
               {"end_to_end_repeats", r.e2e_repeats},
               {"end_to_end_in_place", r.e2e_in_place}};
        if (const PeerResult* cpp = rep.peer("cpp-openmp-" + r.layout, r.rays))
            x["vs_cpp"] = r.kernel_mrays_per_s() / (double(cpp->rays) / cpp->seconds * 1e-6);
        if (const ErrorStats* e = rep.error_of(r.variant, r.layout)) {
            x["error_reference"] = e->reference;
            x["max_ulp"] = e->max_ulp;
            x["mean_ulp"] = e->mean_ulp;
            x["max_angle_deg"] = e->max_angle_deg;
            x["mean_angle_deg"] = e->mean_angle_deg;
            x["wrong_side"] = error_json(*e)["grazing"];
        }
        j["results"].push_back(x);
    }
    j["errors"] = json::array();
    for (const auto& e : rep.errors) {
        json x = error_json(e.error);
        x["variant"] = e.variant;
        x["layout"] = e.layout;
        j["errors"].push_back(x);
    }
    j["peers"] = json::array();
    for (const auto& p : rep.peers) {
        json x{{"name", p.name},
               {"rays", p.rays},
               {"seconds", p.seconds},
               {"mrays_per_s", double(p.rays) / p.seconds * 1e-6},
               {"gb_per_s", p.bytes / p.seconds * 1e-9},
               {"repeats", p.repeats},
               {"threads", p.threads}};
        if (!p.note.empty()) x["form"] = p.note;
        const ErrorStats* e = p.name.starts_with("cpp-openmp") ? &rep.cpp_error
                              : p.name == "numpy"              ? &rep.numpy_error
                                                               : nullptr;
        if (e && e->measured) {
            x["max_ulp"] = e->max_ulp;
            x["max_angle_deg"] = e->max_angle_deg;
            x["mean_angle_deg"] = e->mean_angle_deg;
        }
        j["peers"].push_back(x);
    }
    j["peer_errors"] = json::object();
    if (rep.cpp_error.measured) j["peer_errors"]["cpp-openmp"] = error_json(rep.cpp_error);
    if (rep.numpy_error.measured) j["peer_errors"]["numpy"] = error_json(rep.numpy_error);
    if (!rep.numpy_info.empty()) j["numpy"] = rep.numpy_info;
    j["small_batches"] = json::array();
    for (const auto& s : rep.small_batches) {
        json lat = json::array();
        for (const auto& l : s.latency)
            lat.push_back(
                {{"rays", l.rays}, {"end_to_end_us", l.e2e_us}, {"kernel_us", l.kernel_us}});
        j["small_batches"].push_back(
            {{"variant", s.variant},
             {"layout", s.layout},
             {"latency", lat},
             {"kernel_overtakes_cpp_at", optional_json(s.kernel_overtakes_at)},
             {"kernel_behind_cpp_again_at", optional_json(s.kernel_behind_again_at)},
             {"end_to_end_overtakes_cpp_at", optional_json(s.e2e_overtakes_at)},
             {"end_to_end_behind_cpp_again_at", optional_json(s.e2e_behind_again_at)}});
    }
    j["skipped"] = json::array();
    for (const auto& s : rep.skips)
        j["skipped"].push_back({{"what", s.what}, {"rays", s.rays}, {"reason", s.reason}});
    return j;
}

void write_reflect_bench_json(const std::filesystem::path& path, const ReflectBenchReport& rep) {
    write_json_file(path, reflect_bench_json(rep));
}

}  // namespace bounce::bench
