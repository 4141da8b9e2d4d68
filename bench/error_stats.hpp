// The error columns of `bounce bench reflect`: a reflected batch of float rays measured against the
// exact reflection of the same float inputs in long double. Speed is measured per size; error once
// per variant and layout, on seeded random unit rays plus grazing rays (docs/BENCHMARKS.md).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "bounce/accuracy/accuracy.hpp"
#include "bounce/reflect/reflect.hpp"

namespace bounce::bench {

// What R_exact is. A variant with an accuracy model (accuracy::model_for) is measured against that
// model's exact reference (accuracy::exact_reflect: the formula with N as given for f32 and f64,
// the mirror about N/|N| for f32-normalize). A variant without one is measured against the exact
// mirror (exact_mirror below). The C++ and NumPy peers compute the formula, so they are measured
// against the formula's exact value (the f32 model's reference).
struct ErrorReference {
    std::optional<accuracy::Model> model;  // nullopt: the exact mirror
    std::string model_name;                // the variant whose model it is
    std::string name() const;              // "model f32", ..., "exact mirror"
};
ErrorReference reference_for(const ReflectVariant& variant);
ErrorReference formula_reference();

// The fallback for a variant with no accuracy model: the exact mirror about the unit normal,
// R_exact = D - 2 (D.m) m with m = N/|N|, every step in long double from the float inputs D and N.
// It is what a compact variant (which stores a quantized direction) approximates.
accuracy::V3l exact_mirror(accuracy::V3f d, accuracy::V3f n);
accuracy::V3l exact_for(const ErrorReference& reference, accuracy::V3f d, accuracy::V3f n);

// The inputs the error is measured on: `random` seeded random unit rays (accuracy::random_rays),
// then one family of accuracy::grazing_rays per |D.N| level, in that order, in one packed batch.
struct ErrorInputs {
    accuracy::RayBatch rays;
    std::size_t random = 0;
    struct Level {
        double cos_theta = 0;
        std::size_t first = 0, count = 0;
    };
    std::vector<Level> grazing;
};
ErrorInputs error_inputs(std::size_t random_rays, std::size_t grazing_rays_per_level,
                         std::span<const double> grazing_levels, std::uint64_t seed);

struct GrazingCount {
    double cos_theta = 0;
    std::size_t rays = 0;
    std::size_t wrong_side = 0;  // sign(r.N) != sign(R_exact.N) = -sign(D.N); r.N = 0 counts
};

struct ErrorStats {
    bool measured = false;
    std::string reference;       // ErrorReference::name()
    std::size_t rays = 0;        // random rays measured (finite outputs)
    std::size_t non_finite = 0;  // random rays whose output has an Inf or NaN (not measured)
    // Over the random rays: |r_i - R_i| largest over the components, in ulp(|D|) (as `bounce
    // check`), and the angle between r and R_exact in degrees.
    double max_ulp = 0, mean_ulp = 0;
    double max_angle_deg = 0, mean_angle_deg = 0;
    std::vector<GrazingCount> grazing;  // one per level
};

// `out` holds the reflected rays of `in.rays`, packed like them (3 floats a ray).
ErrorStats measure_error(const ErrorInputs& in, std::span<const float> out,
                         const ErrorReference& reference);

}  // namespace bounce::bench
