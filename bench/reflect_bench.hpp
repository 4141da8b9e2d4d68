// `bounce bench reflect`: every reflect variant and layout over a sweep of batch sizes, timed on
// resident device buffers (profiling events) and end to end (Reflector::reflect, transfers
// included), each beside the peers measured in the same run (STREAM triad as the roofline, the C++
// OpenMP loop, NumPy), with the error of each variant against the exact reflection in long double.
// docs/BENCHMARKS.md describes every figure.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <ostream>
#include <span>
#include <string>
#include <vector>

#include "bounce/reflect/reflect.hpp"
#include "bounce/core/runtime.hpp"
#include "error_stats.hpp"
#include "peers.hpp"
#include "report.hpp"
#include "timing.hpp"

namespace bounce::bench {

// ---------------------------------------------------------------------------------------------------
// The variant's storage: the one place the bench learns how many bytes a variant moves and what its
// resident buffers hold.

// Bytes of one stored vector (D, N or R) in the variant's storage: 12 for float32 xyz, 6 for f16,
// 4 for oct32.
std::size_t stored_vector_bytes(const ReflectVariant& variant);
// Bytes one ray moves through memory, counted as STREAM counts: D and N read, R written, each in
// the variant's storage.
std::size_t bytes_per_ray(const ReflectVariant& variant);
// Why the variant has no kernel for `layout`, or "" when it has.
std::string layout_unsupported(const ReflectVariant& variant, Layout layout);
// The sizes of the resident buffers Reflector::run_resident takes for `rays` rays: D, N, R for AoS
// (3), or three planes of each for SoA (9).
std::vector<std::size_t> resident_buffer_bytes(const ReflectVariant& variant, Layout layout,
                                               std::size_t rays);
// Packed float xyz in the variant's storage, as the resident input buffers hold it: a plain copy
// for float32 storage; compact storage goes through the library's encoder (the single call site).
std::vector<std::byte> stored_vectors(const ReflectVariant& variant, std::span<const float> xyz);

// ---------------------------------------------------------------------------------------------------

// 1e3, 1e4, 1e5, 1e6, 1e7 and 2^24 rays; 1e8 is opt-in (--sizes).
std::vector<std::size_t> default_sizes();

struct ReflectBenchOptions {
    std::vector<std::size_t> sizes = default_sizes();
    std::vector<std::string> variants;  // empty: every variant
    std::vector<Layout> layouts{Layout::aos, Layout::soa};
    TimingOptions timing{0.3};
    bool peers = true;  // STREAM triad and the C++ loop at every size (needed for the roofline)
    bool numpy = true;  // the NumPy peer, when a Python with numpy is there
    // The error inputs, once per variant and layout: seeded random unit rays, and grazing rays at
    // each |D.N| level (accuracy::grazing_rays). 0 random rays: no error measurement.
    std::size_t accuracy_rays = std::size_t(1) << 20;
    std::size_t grazing_rays = std::size_t(1) << 14;  // per level
    std::vector<double> grazing_levels{1e-7, 1e-8};
    std::uint64_t seed = 0x5eed'b0a1'ce00'0001ULL;
    // Host memory the run may use; 0: MemAvailable from /proc/meminfo.
    std::uint64_t host_memory_bytes = 0;
};

struct ReflectBenchResult {
    std::string variant, layout;
    std::size_t rays = 0;
    double kernel_s = 0;      // median kernel time from profiling events, resident buffers
    double end_to_end_s = 0;  // median wall time of one Reflector::reflect call from host memory
    std::size_t repeats = 0, e2e_repeats = 0;
    std::size_t bytes_per_ray = 0;  // bytes_per_ray(variant)
    double bytes = 0;               // bytes the kernel reads and writes per launch
    bool e2e_in_place = false;      // the e2e calls ran on the host memory without copies

    double kernel_mrays_per_s() const { return double(rays) / kernel_s * 1e-6; }
    double gb_per_s() const { return bytes / kernel_s * 1e-9; }
    double e2e_mrays_per_s() const { return double(rays) / end_to_end_s * 1e-6; }
};

// A case that could not run: a whole size (variant and layout "*"), a variant ("*" layout), a
// variant's layout at every size (rays 0), a peer, or one case.
struct BenchSkip {
    std::string what;  // "f32 soa", "f64", "size", "numpy", ...
    std::size_t rays = 0;
    std::string reason;
};

struct VariantErrors {
    std::string variant, layout;
    ErrorStats error;
};

// Small batches, per variant and layout.
struct SmallBatch {
    std::string variant, layout;
    struct Latency {
        std::size_t rays = 0;
        double e2e_us = 0, kernel_us = 0;
    };
    std::vector<Latency> latency;  // at the sweep's sizes <= 1e4 rays
    // The smallest size of the sweep where the kernel's (end to end: the whole call's) Mrays/s is
    // at least the C++ loop's in the same layout at that size; and, after it, the first size where
    // it is behind again (noise or cache effects at the crossover), if any.
    std::optional<std::size_t> kernel_overtakes_at, kernel_behind_again_at;
    std::optional<std::size_t> e2e_overtakes_at, e2e_behind_again_at;
};

// Where and when it ran (RunInfo: device, build options, peers' build, date, other load), and
// every figure.
struct ReflectBenchReport : RunInfo {
    ReflectBenchOptions options;
    std::vector<std::size_t> sizes_run;  // the sizes that fit, ascending
    // STREAM triad at the largest size run, same run: the faster of a run before that size's
    // kernels and one after them ("stream-triad-after"); drift: how far apart the two are,
    // relative.
    double roofline_bytes_per_s = 0;
    std::size_t roofline_rays = 0;
    double roofline_drift = 0;
    std::vector<ReflectBenchResult> results;
    std::vector<VariantErrors> errors;  // one per variant and layout that ran
    ErrorStats cpp_error, numpy_error;  // the peers' errors on the same inputs (formula reference)
    std::vector<PeerResult> peers;
    std::string numpy_info;  // interpreter, versions, forms; or empty
    std::vector<BenchSkip> skips;
    std::vector<SmallBatch> small_batches;

    const ErrorStats* error_of(std::string_view variant, std::string_view layout) const;
    const ReflectBenchResult* result(std::string_view variant, std::string_view layout,
                                     std::size_t rays) const;
    const PeerResult* peer(std::string_view name, std::size_t rays) const;
    // The size the plot shows: 2^24 rays when it ran, else the largest size run (0: none).
    std::size_t plot_rays() const;
};

// Why `rays` rays cannot be benchmarked with `variants` on this device within `host_bytes` of host
// memory (one resident buffer above CL_DEVICE_MAX_MEM_ALLOC_SIZE, all of them above the global
// memory, or the host arrays above host_bytes), or "" when they fit.
std::string size_problem(const DeviceInfo& info, std::span<const ReflectVariant* const> variants,
                         std::span<const Layout> layouts, std::size_t rays,
                         std::uint64_t host_bytes);
// MemAvailable from /proc/meminfo, or 0 when it cannot be read.
std::uint64_t available_host_memory();

ReflectBenchReport run_reflect_bench(Runtime& rt, const ReflectBenchOptions& opt,
                                     std::ostream& log);
// Fills report.small_batches from the results and peers (run_reflect_bench calls it).
void summarize_small_batches(ReflectBenchReport& report);

// The aligned tables (speed per size beside the peers, error per variant) and the small-batch
// summary.
void print_reflect_bench(std::ostream& out, const ReflectBenchReport& report);
// Every figure, with the device, the build options and the date (docs/BENCHMARKS.md lists the
// keys).
nlohmann::ordered_json reflect_bench_json(const ReflectBenchReport& report);
// Written atomically (bounce::AtomicFile); throws Error(Exit::io).
void write_reflect_bench_json(const std::filesystem::path& path, const ReflectBenchReport& report);

}  // namespace bounce::bench
