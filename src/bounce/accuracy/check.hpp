// `bounce check`: every reflect variant, in every layout it supports, run through Reflector on
// seeded random rays and the hard-case families, and measured against the bounds of
// docs/ACCURACY.md (src/bounce/accuracy/accuracy.hpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <iosfwd>
#include <span>
#include <string>
#include <vector>

#include "bounce/accuracy/accuracy.hpp"
#include "bounce/reflect/reflect.hpp"
#include "bounce/core/runtime.hpp"

namespace bounce {

struct CheckOptions {
    std::size_t rays = std::size_t(1) << 20;  // seeded uniform random rays
    std::uint64_t seed = 0x5eed'b0a1'ce00'0001ULL;
    bool hard_cases = true;              // add accuracy::hard_cases()
    std::size_t rays_per_family = 4096;  // size of each random hard-case family
    ReflectOptions reflect{};            // chunking and work-group size of the runs
    std::vector<std::string> variants;   // the variants to check; empty: every one
};

// The ray that set a row's verdict: the first failing one, else the one with the largest error.
struct WorstRay {
    bool present = false;
    std::string family;     // "random" or the hard-case family's name
    std::size_t index = 0;  // within the family
    std::string why;        // what it shows: "largest error", "bits differ", "above its bound", ...
    accuracy::V3f d, n, r, model;
    accuracy::V3l exact;
    double err_ulp = 0, bound_ulp = 0;
    std::string detail;  // accuracy::describe(): every number, with hex floats
};

struct CheckRow {
    std::string variant;
    Layout layout = Layout::aos;
    bool skipped = false;
    std::string skip_reason;
    std::size_t rays = 0;
    accuracy::Summary summary;  // bit-exactness, errors, angles, non-finite, grazing, over all rays
    // The primary measure: the component error in `unit` (accuracy::error_unit), or the angle in
    // degrees for oct32 (accuracy::angle_is_primary), whose components are in ulp(1).
    bool angle_primary = false;
    std::string unit;
    double bound_ulp = 0;        // headline component bound (accuracy::component_bound_ulp)
    double angle_bound_deg = 0;  // headline angle bound
    double grazing_threshold_ulp = 0;
    std::size_t stats_non_finite = 0;  // ReflectStats::non_finite of the runs
    bool non_finite_ok = false;        // stats agree with the output, and every ray as expected
    double kernel_seconds = 0;
    bool pass = false;
    WorstRay worst;
};

struct CheckReport {
    std::string device, build_options;
    std::uint64_t seed = 0;
    std::size_t random_rays = 0, hard_rays = 0;
    std::vector<CheckRow> rows;
    // True when no row failed (skipped rows do not fail).
    bool pass() const;
};

// Runs every variant of reflect_variants() (or those CheckOptions::variants names; an unknown name
// throws bad_input) in every layout it supports (reflect.hpp's supports()). Variants without fp64
// on the device, or without an accuracy model, are reported as skipped with the reason. Throws
// bounce::Error on OpenCL failures only: a broken bound is a failed row, not an exception.
CheckReport run_check(Runtime& runtime, const CheckOptions& options = {});

// The aligned table (variant, layout, rays, the primary measure's max, mean, bound and unit, max
// angle deg, mismatches, verdict), then the failing ray of each failed row; with `worst_rays`, the
// worst ray of every row.
void print_check_report(std::ostream& out, const CheckReport& report, bool worst_rays = false);

// One run of `reflector` over a batch in `layout` (SoA planes are split and merged here); `out`
// gets the results packed like the batch (3 floats a ray).
ReflectStats reflect_batch(Reflector& reflector, Layout layout, std::span<const float> dirs,
                           std::span<const float> normals, std::vector<float>& out);

}  // namespace bounce
