// The accuracy model of the reflect kernels: the bounds derived in docs/ACCURACY.md as named
// values, the exact reference each variant is measured against, a bit-exact model of each kernel,
// the measurement of one ray against both, and the seeded ray generator with its hard-case
// families. Used by tests/test_reflect.cpp and by `bounce check` (src/bounce/check.hpp).
//
// Units: "ulp" is ulp(|D|) = ref::ulp_f32(|D|), |D| the length of the float input D taken in long
// double (docs/ACCURACY.md §1). Per-ray bounds are absolute values; divide by Truth::ulp_d for
// ulp(|D|).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "bounce/reference.hpp"

namespace bounce::accuracy {

using V3f = ref::Vec3<float>;
using V3d = ref::Vec3<double>;
using V3l = ref::Vec3<long double>;

// Which error analysis of docs/ACCURACY.md a reflect variant follows.
enum class Model { f32, f32_normalize, f64 };
// The model of the variant named `variant` (a row of reflect_variants()); nullopt for a variant
// whose bounds have not been derived (`bounce check` reports it as skipped).
std::optional<Model> model_for(std::string_view variant);

// ---------------------------------------------------------------------------------------------------
// Named bounds. Each headline constant is the supremum of the per-ray bound (ray_bound) over the
// inputs its section names; tests assert the per-ray bound, which is tighter, and that it never
// exceeds these.

// §1 Notation: unit roundoff of float and of double, and gamma_n = n u / (1 - n u).
inline constexpr double kU = 0x1p-24;
inline constexpr double kUd = 0x1p-53;
constexpr double gamma(int n, double u = kU) { return n * u / (1 - n * u); }
// §1: a "unit" normal is one with ||N| - 1| <= kUnitNormalDelta: a unit vector rounded to float
// (|N| - 1 is then within about 1.5u).
inline constexpr double kUnitNormalDelta = 0x1p-21;
// §1: every evaluated bound is multiplied by (1 + kSlack) and gets kSlack ulp(|D|) added: this
// covers the second-order terms the derivation drops (each below 100 u^2 relative), the error of
// evaluating the reference in long double (below 2^-36 ulp(|D|)) and underflow in exact scalings
// (below 2^-90 ulp(|D|)).
inline constexpr double kSlack = 0x1p-20;
// §7: BOUNCE_REFLECT_GUARD in kernels/reflect.cl. At and above it (largest |D_i|), D is scaled by
// 1/4.
inline constexpr float kGuardThreshold = 0x1p125f;

namespace detail {
inline constexpr double kD = kUnitNormalDelta;
// Four times the per-ray slack: a headline constant stays above every per-ray bound it summarizes.
constexpr double slack(double b) { return b * (1 + 4 * kSlack) + 4 * kSlack; }
// §5: sigma, the common relative error of the normalized normal: (1 + gamma_3)^(1/2) from |N|^2,
// the sqrt and the divide, bounded generously to first order plus a second-order margin.
inline constexpr double kSigma = 3.5 * kU * (1 + 8 * kU);
}  // namespace detail

// §3 f32, unit N: |r_i - R_i| <= 0.5 ulp(M_i) + 2|N_i| E_dot <= u|D| (1 + 4 delta) + 6 u |D| (1 +
// delta)^2 ... < 7 ulp(|D|) to first order (u|D| < ulp(|D|)).
inline constexpr double kF32ComponentUlp =
    detail::slack(1 + 4 * detail::kD + 6 * (1 + detail::kD) * (1 + detail::kD) * (1 + 4 * kU));
// §5 f32-normalize, any nonzero finite N: the f32 bound about the computed n^ (|n^| <= 1 + sigma +
// u) plus the normalization's own error 2 [(2 sigma + sigma^2) |D.m| + u (1 + sigma)^2 (S_m +
// |D.m|)] <= 18 u|D|.
inline constexpr double kF32NormalizeComponentUlp = detail::slack(
    1 + 18 * kU + 6 * (1 + detail::kSigma + kU) * (1 + detail::kSigma + kU) * (1 + 4 * kU) +
    2 *
        ((2 * detail::kSigma + detail::kSigma * detail::kSigma) +
         2 * kU * (1 + detail::kSigma) * (1 + detail::kSigma) * (1 + kU)) /
        kU);
// §4 f64, unit N: one rounding of the double result to float, 0.5 ulp(M_i) <= u |R| (1 + 4 delta),
// plus the double arithmetic, 7 u_d |D| (1 + O(delta)) = 7 * 2^-29 u |D| at most.
inline constexpr double kF64ComponentUlp = detail::slack((1 + 4 * detail::kD) * (1 + 8 * kUd / kU));

// §6 vector error |r - R| / ulp(|D|), the bound of the tangential-part property: the same numbers
// as above in relative form (sqrt(sum (0.5 ulp(M_i))^2) <= u|M|), so the component constants cover
// it.
inline constexpr double kF32VectorUlp = kF32ComponentUlp;
inline constexpr double kF32NormalizeVectorUlp = kF32NormalizeComponentUlp;
inline constexpr double kF64VectorUlp = kF64ComponentUlp;

// §6 angle between r and R, degrees, D in float's normal range: asin(|r - R| / |R|) with
// |r - R| <= (k u) |D| and |R| >= |D| (1 - 4 delta): k = 7, 25 and 1 + 2^-26.
inline constexpr double kRadToDeg = 57.295779513082320876798154814105;
inline constexpr double kF32AngleDeg = 7 * kU * (1 + 64 * kU) * kRadToDeg * (1 + 4 * kSlack);
inline constexpr double kF32NormalizeAngleDeg =
    25 * kU * (1 + 64 * kU) * kRadToDeg * (1 + 4 * kSlack);
inline constexpr double kF64AngleDeg =
    (1 + 8 * kUd / kU) * kU * (1 + 64 * kU) * kRadToDeg * (1 + 4 * kSlack);

// §8 grazing: when |D.m| (m = N/|N|, so |D.N| for unit N) exceeds this many ulp(|D|), the reflected
// ray is strictly on the other side of the surface: sign(r.N) = -sign(D.N). Below it, it may not
// be.
inline constexpr double kF32GrazingUlp = 7 * (1 + 16 * detail::kD) * (1 + 4 * kSlack) + 4 * kSlack;
inline constexpr double kF32NormalizeGrazingUlp = 9 * (1 + 64 * kU) * (1 + 4 * kSlack) + 4 * kSlack;
inline constexpr double kF64GrazingUlp =
    (1 + 8 * kUd / kU) * (1 + 16 * detail::kD) * (1 + 4 * kSlack) + 4 * kSlack;

// The headline constants by model.
constexpr double component_bound_ulp(Model model) {
    return model == Model::f32             ? kF32ComponentUlp
           : model == Model::f32_normalize ? kF32NormalizeComponentUlp
                                           : kF64ComponentUlp;
}
constexpr double vector_bound_ulp(Model model) {
    return model == Model::f32             ? kF32VectorUlp
           : model == Model::f32_normalize ? kF32NormalizeVectorUlp
                                           : kF64VectorUlp;
}
constexpr double angle_bound_deg(Model model) {
    return model == Model::f32             ? kF32AngleDeg
           : model == Model::f32_normalize ? kF32NormalizeAngleDeg
                                           : kF64AngleDeg;
}
constexpr double grazing_threshold_ulp(Model model) {
    return model == Model::f32             ? kF32GrazingUlp
           : model == Model::f32_normalize ? kF32NormalizeGrazingUlp
                                           : kF64GrazingUlp;
}

// §6 the seed's properties, headline bounds in ulp(|D|) for normals with ||N| - 1| <= delta
// (delta <= kUnitNormalDelta; any nonzero N for f32-normalize): the vector bound V plus, for the
// formula (f32, f64), its own term from |N| != 1; the mirror (f32-normalize) has none.
constexpr double formula_term(Model model, double v) {
    return model == Model::f32_normalize ? 0 : v;
}
// |T(r) - T(D)| <= V.
constexpr double tangential_bound_ulp(Model model) { return vector_bound_ulp(model); }
// |r.m + D.m| <= V + 2 |D.m| ||N|^2 - 1| <= V + 2 (2 delta + delta^2) / u.
constexpr double normal_flip_bound_ulp(Model model, double delta) {
    return vector_bound_ulp(model) + formula_term(model, 2 * (2 * delta + delta * delta) / kU);
}
// ||r| - |D|| <= V + 4 c^2 ||N|^2 - 1| / (|R| + |D|) <= V + 4 (1 + delta)^2 (2 delta + delta^2) /
// ((2 - 5 delta) u).
constexpr double length_bound_ulp(Model model, double delta) {
    return vector_bound_ulp(model) +
           formula_term(model, 4 * (1 + delta) * (1 + delta) * (2 * delta + delta * delta) /
                                   ((2 - 5 * delta) * kU));
}
// |r2 - D| <= V(r) + ||H|| V(D) + 4 |c| |N| ||N|^2 - 1|, with V(r) <= V (1 + 4 delta + V u) and
// ||H|| <= 1 + 4 delta + 2 delta^2 (1 for the mirror).
constexpr double twice_bound_ulp(Model model, double delta) {
    const double v = vector_bound_ulp(model);
    const double h = model == Model::f32_normalize ? 1 : 1 + 4 * delta + 2 * delta * delta;
    return v * (1 + 4 * delta + v * kU) + h * v +
           formula_term(model, 4 * (1 + delta) * (1 + delta) * (2 * delta + delta * delta) / kU);
}

// ---------------------------------------------------------------------------------------------------
// Per ray.

// §2: the exact result a model is measured against, in long double from the same float inputs: the
// formula D - 2(D.N)N with N as given (f32, f64), the mirror about N/|N| (f32-normalize; NaN for N
// = 0).
V3l exact_reflect(Model model, V3f d, V3f n);

// §9: what the kernel computes, bit for bit: the scalar reference of reference.hpp in the same
// precision and operation order (ref::reflect<float>, with ref::normalize<float> for f32-normalize,
// and (float)ref::reflect<double> for f64), plus the kernel's range guard (§7) and non-finite
// policy (§10). Without a non-finite input and below the guard it *is* the scalar reference.
V3f kernel_model(Model model, V3f d, V3f n);
// The scalar reference alone, as reference.hpp writes it (no guard, no policy).
V3f scalar_reference(Model model, V3f d, V3f n);
// True when the two floats have the same bits, or are both NaN (OpenCL does not fix NaN payloads).
bool same_bits(float a, float b);
bool same_bits(V3f a, V3f b);

// §3-§6, §8: absolute bounds for one ray (d, n): per component, on the vector error |r - R| and on
// its component along m = N/|N|. Infinite where no bound applies (non-finite input, zero N
// normalized).
struct RayBound {
    std::array<long double, 3> component{};
    long double vector = 0;
    long double along_normal = 0;
};
RayBound ray_bound(Model model, V3f d, V3f n);

// What the kernel's output must look like (§10, §7): finite, non-finite (all three components NaN
// when `all_nan`), or either (the exact result lies within its bound of float's overflow threshold,
// or an intermediate may overflow for a huge non-unit N).
enum class Expect { finite, non_finite, either };

// Everything about one ray that does not depend on the kernel's output.
struct Truth {
    Model model{};
    V3f d, n;
    V3f model_r;            // kernel_model(model, d, n)
    V3l exact;              // exact_reflect(model, d, n)
    long double ulp_d = 0;  // ulp(|D|)
    long double len_d = 0;  // |D|
    RayBound bound;
    long double angle_bound_deg = 0;
    long double exact_along = 0;  // R_exact . m
    long double d_along = 0;      // D . m
    // The side of the surface R_exact lies on: the sign r.N must have, +1 or -1; 0 where D.N or R.N
    // is zero or too close to it for its sign to be certain. -sign(D.N) for every N with |N|^2 >
    // 1/2 (§8).
    int side = 0;
    bool grazing_safe = false;  // |R_exact . m| > bound.along_normal: r must land on that side
    // The headline constants apply: a finite result is expected and N is a unit normal (any nonzero
    // N for f32-normalize); for the angle, D is also in float's normal range.
    bool headline = false, headline_angle = false;
    Expect expect = Expect::finite;
    bool all_nan = false;  // non-finite expected as NaN in all three components
};
Truth truth(Model model, V3f d, V3f n);

// One kernel output r against its Truth.
struct RayResult {
    bool bit_exact = false;        // r == kernel_model bit for bit
    bool non_finite = false;       // r has an Inf or NaN component
    bool expectation_met = false;  // finite / non-finite as Truth::expect says
    bool measured = false;  // finite r where a finite result was expected: the fields below hold
    bool within_bound = false;  // |r_i - R_i| <= bound for every i
    double err_ulp = 0;         // max_i |r_i - R_i| / ulp(|D|)
    double bound_ulp = 0;       // max_i bound_i / ulp(|D|)
    double ratio = 0;           // max_i |r_i - R_i| / bound_i
    double angle_deg = 0;
    bool angle_ok = false;
    bool grazing_checked = false;  // Truth::side is known: the next field holds
    bool wrong_side = false;       // sign(r.N) != Truth::side, r.N = 0 included
};
RayResult compare(const Truth& t, V3f r);

// §6: the seed's properties for one ray, measured in ulp(|D|) against their per-ray bounds. r2 is
// the kernel applied to (r, N). For rays with Truth::expect == finite and a finite r. "Reflect
// twice" applies where the second reflection is expected finite too (not for R ~ 1e19 about |N| =
// 1e10, which overflows); elsewhere its value and bound are 0 and `twice_applies` is false.
struct Properties {
    enum Index { tangential, normal_flip, length, twice, count };
    static constexpr const char* kNames[count] = {"tangential part unchanged", "R.m = -(D.m)",
                                                  "|R| = |D|", "reflect twice = D"};
    std::array<double, count> value{}, bound{};
    bool twice_applies = false;
    bool ok() const;
};
Properties properties(const Truth& t, V3f r, V3f r2);

// A ray and its outputs for a failure message: inputs and outputs as hex floats (%a) and decimals.
std::string describe(const Truth& t, V3f r);
std::string hex(V3f v);

// Accumulates RayResults over a batch.
struct Summary {
    static constexpr std::size_t npos = std::size_t(-1);
    std::size_t rays = 0;
    std::size_t mismatches = 0, first_mismatch = npos;
    std::size_t measured = 0;
    std::size_t bound_violations = 0, first_violation = npos;
    std::size_t angle_violations = 0, first_angle_violation = npos;
    double max_err_ulp = 0, sum_err_ulp = 0, max_bound_ulp = 0;
    double max_ratio = 0;  // largest error / per-ray bound: the margin, at most 1 when passing
    std::size_t worst_ratio = npos;
    double max_angle_deg = 0, max_angle_bound_deg = 0;
    // Over the rays where the headline constants apply (Truth::headline): their largest error and
    // angle, and the rays beyond the headline constant (a derivation error if nonzero).
    std::size_t headline_rays = 0;
    double headline_max_err_ulp = 0, headline_sum_err_ulp = 0, headline_max_angle_deg = 0;
    std::size_t worst = npos;  // the headline ray with the largest err_ulp
    std::size_t headline_exceeded = 0, first_headline_exceeded = npos;
    std::size_t non_finite = 0;           // rays whose output has an Inf or NaN
    std::size_t expected_non_finite = 0;  // rays that must be non-finite
    std::size_t either = 0;               // rays that may be either
    std::size_t unexpected = 0, first_unexpected = npos;
    std::size_t grazing_rays = 0;  // rays below their wrong-side threshold
    std::size_t wrong_side = 0;    // of those, landing on the wrong side
    std::size_t wrong_side_safe = 0,
                first_wrong_side_safe = npos;  // above the threshold: must be 0

    void add(std::size_t index, const Truth& t, const RayResult& r);
    double mean_err_ulp() const { return measured ? sum_err_ulp / double(measured) : 0; }
    double headline_mean_err_ulp() const {
        return headline_rays ? headline_sum_err_ulp / double(headline_rays) : 0;
    }
    // The first failing ray, or npos: bits, bound, expectation, side, angle, headline, in that
    // order.
    std::size_t first_failure() const;
    const char* first_failure_kind() const;
    // Every ray bit-exact, within its bounds, finite as expected, none on the wrong side above
    // threshold.
    bool pass() const;
};

// ---------------------------------------------------------------------------------------------------
// Ray batches.

// Packed float3 (AoS): ray i's direction is d[3i..3i+2], its normal n[3i..3i+2].
struct RayBatch {
    std::vector<float> d, n;
    std::size_t size() const { return d.size() / 3; }
    V3f dir(std::size_t i) const { return {d[3 * i], d[3 * i + 1], d[3 * i + 2]}; }
    V3f normal(std::size_t i) const { return {n[3 * i], n[3 * i + 1], n[3 * i + 2]}; }
    void push(V3f dv, V3f nv);
    void append(const RayBatch& other);
};

// Seeded generators (std::mt19937_64, whose sequence the standard fixes; the same seed gives the
// same rays). D and N uniform on the unit sphere, computed in double and rounded to float, D then
// scaled by d_scale (in double, then rounded).
RayBatch random_rays(std::size_t count, std::uint64_t seed, double d_scale = 1.0);
// Unit N, |D| ~ 1 and D.N = +-cos_theta to within 2^-5 relative (D adjusted in its last bits; §8).
RayBatch grazing_rays(std::size_t count, std::uint64_t seed, double cos_theta);

// The named hard-case families (docs/ACCURACY.md §11). `rays_per_family` sizes the random ones.
struct HardCase {
    std::string name;
    RayBatch rays;
};
std::vector<HardCase> hard_cases(std::uint64_t seed, std::size_t rays_per_family = 4096);
// The grazing levels of the hard cases: |D.N| = 1e-3 ... 1e-9.
std::vector<double> grazing_levels();
std::string grazing_family_name(double cos_theta);

}  // namespace bounce::accuracy
