// The accuracy model of the reflect kernels: the bounds derived in docs/ACCURACY.md as named
// values, the exact reference each variant is measured against, a bit-exact model of each kernel,
// the measurement of one ray against both, and the seeded ray generator with its hard-case
// families. Used by tests/test_reflect.cpp and by `bounce check` (src/bounce/accuracy/check.hpp).
//
// Units: "ulp" is ulp(|D|) = ref::ulp_f32(|D|), |D| the length of the float input D taken in long
// double (docs/ACCURACY.md §1); for f16 it is the half ulp ulp_h(|D|) (§13), for oct32 ulp(1) =
// 2^-23 of the unit vector D/|D| (§14). Per-ray bounds are absolute values; divide by
// Truth::ulp_d for the model's unit (error_unit()).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "bounce/reference/reference.hpp"

namespace bounce::accuracy {

using V3f = ref::Vec3<float>;
using V3d = ref::Vec3<double>;
using V3l = ref::Vec3<long double>;

// Which error analysis of docs/ACCURACY.md a reflect variant follows.
enum class Model { f32, f32_normalize, f64, f16, oct32, oct32_precise };
// The octahedral models (§14): oct32 rounds R's coordinates in the kernel, oct32-precise takes the
// nearest corner of R's cell; D and N are encoded alike on the host.
constexpr bool is_oct(Model model) {
    return model == Model::oct32 || model == Model::oct32_precise;
}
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
inline constexpr double kRadToDeg = 57.295779513082320876798154814105;
inline constexpr double kSqrt3 = 1.7320508075688772935, kSqrt6 = 2.4494897427831780982;
// asin(x) <= x / (1 - x^2) for 0 <= x < 1 (every coefficient of asin's series is below 1): an upper
// bound that can be evaluated at compile time.
constexpr double asin_up(double x) { return x / (1 - x * x); }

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

// §13 f16: IEEE half storage, float arithmetic. Unit: ulp_h(|D|), the spacing of halves in the
// binade of |D| (2^-24 below 2^-14). u_h = 2^-11 is half's unit roundoff: rounding to half errs by
// at most ulp_h(x)/2 <= u_h |x| (2^-25 absolute in half's subnormal range).
inline constexpr double kUh = 0x1p-11;
// |x| >= 65520 (65504 plus half its ulp) rounds to half Inf; the kernel then returns NaN (§13).
inline constexpr float kHalfOverflow = 65520.0f;
// The headline constants hold for unit N and kF16MinD <= |D| <= kF16MaxD: above 2^-4 a component of
// D below half's normal range (error 2^-25 = u_h 2^-14) costs at most kF16Tiny relative to u_h|D|,
// and below 2^15 no result overflows half.
inline constexpr double kF16MinD = 0x1p-4, kF16MaxD = 0x1p15;
namespace detail {
// Every (1 + small) factor of the f16 headline derivation: sqrt(3) 2^-10 for subnormal-half
// components, u_h and delta cross terms; all below 2^-8.
inline constexpr double kF16Tiny = 0x1p-8;
}  // namespace detail
// §13 per component: input quantization Q_i <= u_h|D| [1 + 6|N_i|(1 + tiny)] (D: 1; N through
// 2(d.n)dN_i and 2(D.dN)N_i: 2 + 2; D through 2(dD.n)N_i: 2), float arithmetic <= 8u|D|, the final
// rounding to half <= u_h|R| (1 + 8 u_h): 8.03 ulp_h(|D|).
inline constexpr double kF16ComponentUlp =
    detail::slack(1 + 6 * (1 + detail::kD) * (1 + detail::kF16Tiny) + 8 * kU / kUh +
                  (1 + 4 * detail::kD) * (1 + 8 * kUh));
// §13 vector: |H dD| + 2|d.n||dN| + 2|D.dN||N| + cross term <= u_h|D| (1 + 2 + 2)(1 + tiny), plus
// the final rounding u_h|R|(1 + 8u_h) and the float arithmetic 8u|D|: 6.03 ulp_h(|D|).
inline constexpr double kF16VectorUlp =
    detail::slack(5 * (1 + detail::kF16Tiny) + 8 * kU / kUh + (1 + 4 * detail::kD) * (1 + 8 * kUh));
// §13 angle, degrees: asin(V / |R|), |R| >= |D|(1 - 4 delta), V <= kF16VectorUlp u_h |D|.
inline constexpr double kF16AngleDeg =
    asin_up(kF16VectorUlp * kUh * (1 + 8 * detail::kD)) * kRadToDeg * (1 + 4 * kSlack);
// §13 grazing: |(r - R).m| <= V, and |R.m| >= |c_m| (1 - 4 delta).
inline constexpr double kF16GrazingUlp = kF16VectorUlp * (1 + 16 * detail::kD);

// §14 oct32: octahedral words. The lattice is the integer points of |x| + |y| + |z| = S = 32767;
// a quantization cell is a rhombus of two equilateral triangles of side sqrt(2).
inline constexpr double kOctS = 32767;
// Farthest a point of a cell lies from its nearest corner: the triangles' circumradius sqrt(2/3).
inline constexpr double kOctPreciseDist = 0.81649658092772603273;
// |computed - exact| of ref::oct_project's coordinates (the precise and corner encoders), in lattice
// units: relative 4u from |x|+|y|+|z|, the divide and the product, times |u| <= S, plus 2^-10 for the
// fold's S - |v|.
inline constexpr double kOctProjectionErr = 4 * kU * (1 + 4 * kU) * kOctS + 0x1p-10;
// The oct32 kernel's round-to-nearest encoder folds before it scales, sign(x) (|x| + max(-z, 0))
// S / |r|_1, and rounds the product once, inside an fma: relative 4u (the 1-norm's two additions,
// the divide, the fold's addition) times |u| <= S, with no S - |v| to round.
inline constexpr double kOctNearestProjErr = 4 * kU * (1 + 4 * kU) * kOctS;
// Round to nearest moves the point by (a, b, -(+-a +- b)), |a|, |b| <= 1/2 + projection error.
inline constexpr double kOctNearestDist = kSqrt6 * (0.5 + kOctNearestProjErr);
// The precise encoder compares cosines in double (relative error below 8 u_d): it may prefer a
// corner up to this many radians worse than the best.
inline constexpr double kOctSelectRad = 1e-10;
// Angles, radians, each at the worst point (the face centre, |P| = S/sqrt(3)): the precise encoding
// of D and of N, the round-to-nearest encoding of R, the kernel's float arithmetic (relative 3
// gamma_3 + 2u of (n.n)|d|) and the host's normalization of the decoded R (relative u).
inline constexpr double kOctPreciseRad = asin_up(kOctPreciseDist * kSqrt3 / kOctS) + kOctSelectRad;
inline constexpr double kOctNearestRad = asin_up(kOctNearestDist * kSqrt3 / kOctS);
inline constexpr double kOctArithRad =
    asin_up((3 * gamma(3) + kU * (1 + gamma(3))) * (1 + kU) + kU);
inline constexpr double kOctNormalizeRad = asin_up(kU * (1 + kU));
// ||r| - 1| for the host's r = v * (1/sqrt(v.v)), v the decoded integer vector: the sigma of §5 and
// one rounding.
inline constexpr double kOct32LengthAbs = detail::kSigma + kU * (1 + detail::kSigma);
// §14 the round trip: angle(r, R) <= theta_D + 2 theta_N + theta_arith + theta_R + theta_norm.
inline constexpr double kOct32AngleRad =
    3 * kOctPreciseRad + kOctArithRad + kOctNearestRad + kOctNormalizeRad;
inline constexpr double kOct32AngleDeg = kOct32AngleRad * kRadToDeg * (1 + 4 * kSlack);
// The target for oct32, degrees; the derived worst case (kOct32AngleDeg) is above it,
// oct32-precise's (kOct32PreciseAngleDeg) below.
inline constexpr double kOct32TargetDeg = 0.01;
// §14 oct32-precise: R encoded to the nearest corner of its cell. The corner chosen from the
// computed point's barycentric weights (each within 2^-22) is within the circumradius plus
// kOctCornerSel of it; the computed point lies within sqrt(6) eps of the exact one, eps <= 4u(1 +
// 4u) S max(|x|, |y|)/|x|_1 + 2^-10 for the unit direction (x, y, z). With |P| = S/|x|_1 the angle
// is at most asin((A |x|_1 + B max(|x|, |y|)) / S) <= asin(|(A + B, A, A)| / S) (Cauchy-Schwarz),
// A = sqrt(2/3) + kOctCornerSel + sqrt(6) 2^-10, B = sqrt(6) 4u(1 + 4u) S.
inline constexpr double kOctCornerSel = 1e-6;
inline constexpr double kOctCornerA = kOctPreciseDist + kOctCornerSel + kSqrt6 * 0x1p-10;
inline constexpr double kOctCornerB = kSqrt6 * 4 * kU * (1 + 4 * kU) * kOctS;
// sqrt((A + B)^2 + 2 A^2), evaluated with a constexpr Newton square root from above.
constexpr double sqrt_up(double x) {
    double r = x > 1 ? x : 1;
    for (int i = 0; i < 64; ++i) r = 0.5 * (r + x / r);
    return r * (1 + 0x1p-50);
}
inline constexpr double kOctCornerRad = asin_up(
    sqrt_up((kOctCornerA + kOctCornerB) * (kOctCornerA + kOctCornerB) +
            2 * kOctCornerA * kOctCornerA) /
    kOctS);
inline constexpr double kOct32PreciseAngleRad =
    3 * kOctPreciseRad + kOctArithRad + kOctCornerRad + kOctNormalizeRad;
inline constexpr double kOct32PreciseAngleDeg =
    kOct32PreciseAngleRad * kRadToDeg * (1 + 4 * kSlack);
static_assert(kOct32PreciseAngleDeg < kOct32TargetDeg, "oct32-precise meets the 0.01 deg target");
// §14 in ulp(1) = 2^-23, the unit of oct32's component errors: |r - R| <= chord + ||r| - 1|.
inline constexpr double kUlpOne = 0x1p-23;
inline constexpr double kOct32VectorUlp =
    detail::slack((kOct32AngleRad + kOct32LengthAbs) / kUlpOne);
inline constexpr double kOct32ComponentUlp = kOct32VectorUlp;
inline constexpr double kOct32LengthUlp = detail::slack(kOct32LengthAbs / kUlpOne);
// §14 grazing: |D.N| / |D||N| above this many ulp(1) puts r on the far side.
inline constexpr double kOct32GrazingUlp = kOct32VectorUlp;
inline constexpr double kOct32PreciseVectorUlp =
    detail::slack((kOct32PreciseAngleRad + kOct32LengthAbs) / kUlpOne);
inline constexpr double kOct32PreciseComponentUlp = kOct32PreciseVectorUlp;
inline constexpr double kOct32PreciseGrazingUlp = kOct32PreciseVectorUlp;

// The headline constants of one model, in the units of error_unit (the angle in degrees).
struct HeadlineBounds {
    double component_ulp, vector_ulp, angle_deg, grazing_ulp;
};
constexpr HeadlineBounds headline_bounds(Model model) {
    switch (model) {
        case Model::f32:
            return {kF32ComponentUlp, kF32VectorUlp, kF32AngleDeg, kF32GrazingUlp};
        case Model::f32_normalize:
            return {kF32NormalizeComponentUlp, kF32NormalizeVectorUlp, kF32NormalizeAngleDeg,
                    kF32NormalizeGrazingUlp};
        case Model::f64:
            return {kF64ComponentUlp, kF64VectorUlp, kF64AngleDeg, kF64GrazingUlp};
        case Model::f16:
            return {kF16ComponentUlp, kF16VectorUlp, kF16AngleDeg, kF16GrazingUlp};
        case Model::oct32:
            return {kOct32ComponentUlp, kOct32VectorUlp, kOct32AngleDeg, kOct32GrazingUlp};
        case Model::oct32_precise:
            return {kOct32PreciseComponentUlp, kOct32PreciseVectorUlp, kOct32PreciseAngleDeg,
                    kOct32PreciseGrazingUlp};
    }
    return {0, 0, 0, 0};
}
constexpr double component_bound_ulp(Model model) { return headline_bounds(model).component_ulp; }
constexpr double vector_bound_ulp(Model model) { return headline_bounds(model).vector_ulp; }
constexpr double angle_bound_deg(Model model) { return headline_bounds(model).angle_deg; }
constexpr double grazing_threshold_ulp(Model model) { return headline_bounds(model).grazing_ulp; }
// The unit of a model's component errors and bounds (Truth::ulp_d), for tables.
constexpr const char* error_unit(Model model) {
    return model == Model::f16 ? "ulp_h(|D|)" : is_oct(model) ? "ulp(1)" : "ulp(|D|)";
}
// The relative size of that unit: ulp(x) >= this times |x| in the unit's normal range (u, u_h; for
// oct32 the unit is absolute and |R| = 1).
constexpr double unit_roundoff(Model model) {
    return model == Model::f16 ? kUh : is_oct(model) ? kUlpOne : kU;
}
// oct32 stores directions: its measure is the angle, and its components are measured only in
// ulp(1).
constexpr bool angle_is_primary(Model model) { return is_oct(model); }
// The kernel reproduces the formula D - 2(D.N)N with N as given (f32, f64, f16) rather than the
// mirror about N/|N| (f32-normalize, oct32).
constexpr bool is_formula(Model model) {
    return model == Model::f32 || model == Model::f64 || model == Model::f16;
}
// A ray with an Inf or NaN input gives NaN in all three components (§10, §13); so does an oct32
// ray whose D or N is zero (the host's policy, §14).
constexpr bool has_nan_policy(Model) { return true; }

// §6 the seed's properties, headline bounds in the model's unit for normals with ||N| - 1| <= delta
// (delta <= kUnitNormalDelta; any nonzero N for f32-normalize and oct32): the vector bound V plus,
// for the formula (f32, f64, f16), its own term from |N| != 1; the mirror (f32-normalize, oct32)
// has none. For oct32, D is D/|D| (§14).
constexpr double formula_term(Model model, double v) { return is_formula(model) ? v : 0; }
// |T(r) - T(D)| <= V.
constexpr double tangential_bound_ulp(Model model) { return vector_bound_ulp(model); }
// |r.m + D.m| <= V + 2 |D.m| ||N|^2 - 1| <= V + 2 (2 delta + delta^2) / u.
constexpr double normal_flip_bound_ulp(Model model, double delta) {
    return vector_bound_ulp(model) +
           formula_term(model, 2 * (2 * delta + delta * delta) / unit_roundoff(model));
}
// ||r| - |D|| <= V + 4 c^2 ||N|^2 - 1| / (|R| + |D|) <= V + 4 (1 + delta)^2 (2 delta + delta^2) /
// ((2 - 5 delta) u). oct32: ||r| - 1|, the host's normalization alone (kOct32LengthUlp).
constexpr double length_bound_ulp(Model model, double delta) {
    if (is_oct(model)) return kOct32LengthUlp;
    return vector_bound_ulp(model) +
           formula_term(model, 4 * (1 + delta) * (1 + delta) * (2 * delta + delta * delta) /
                                   ((2 - 5 * delta) * unit_roundoff(model)));
}
// |r2 - D| <= V(r) + ||H|| V(D) + 4 |c| |N| ||N|^2 - 1|, with V(r) <= V (1 + 4 delta + V u) and
// ||H|| <= 1 + 4 delta + 2 delta^2 (1 for the mirror). oct32: V(r) + V(D) + ||r| - 1| (the second
// reflection is measured against the mirror of r/|r|).
constexpr double twice_bound_ulp(Model model, double delta) {
    const double v = vector_bound_ulp(model);
    if (is_oct(model)) return 2 * v + kOct32LengthUlp;
    const double h = is_formula(model) ? 1 + 4 * delta + 2 * delta * delta : 1;
    return v * (1 + 4 * delta + v * unit_roundoff(model)) + h * v +
           formula_term(model, 4 * (1 + delta) * (1 + delta) * (2 * delta + delta * delta) /
                                   unit_roundoff(model));
}

// ---------------------------------------------------------------------------------------------------
// Per ray.

// §2: the exact result a model is measured against, in long double from the same float inputs: the
// formula D - 2(D.N)N with N as given (f32, f64, f16: the error includes rounding D and N to
// half), the mirror about N/|N| (f32-normalize; NaN for N = 0), the mirror about N/|N| of D/|D|
// (oct32, which stores directions only: the unit mirror direction, §14).
V3l exact_reflect(Model model, V3f d, V3f n);

// §9: what the kernel computes, bit for bit: the scalar reference of reference.hpp in the same
// precision and operation order (ref::reflect<float>, with ref::normalize<float> for f32-normalize,
// and (float)ref::reflect<double> for f64), plus the kernel's range guard (§7) and non-finite
// policy (§10). Without a non-finite input and below the guard it *is* the scalar reference.
// For the compact variants it is the whole float-API round trip of Reflector::reflect(floats):
// f16 (§13) rounds D and N to half, reflects in float, rounds R to half and widens it (NaN in all
// components for a non-finite half input); oct32 (§14) encodes D and N with
// ref::oct_encode_precise, computes ref::reflect_unnormalized of the decoded points, encodes that
// with ref::oct_encode (oct32-precise: ref::oct_encode_corner), decodes and normalizes as
// decode_vectors() does; a ray whose D or N has no direction (zero, Inf or NaN: the host's policy,
// ref::oct_has_direction) is NaN in all three components.
V3f kernel_model(Model model, V3f d, V3f n);
// The scalar reference alone, as reference.hpp writes it (no guard, no policy).
V3f scalar_reference(Model model, V3f d, V3f n);
// §14: whether (d, n) lies in the variant's contract. Every ray does since the oct32 host encoder
// has a policy for every input (zero and non-finite vectors give NaN rays, any other length is
// prescaled); kept for callers that skip rays outside a contract.
bool in_contract(Model model, V3f d, V3f n);
// The size of the model's error unit for input D (Truth::ulp_d): ulp(|D|), ulp_h(|D|) for f16,
// ulp(1) = 2^-23 for oct32.
long double unit_size(Model model, V3f d);
// The spacing of halves in the binade of |x|: 2^(e-11) for |x| in [2^(e-1), 2^e), 2^-24 below
// 2^-14 (half's subnormals). The unit of f16's errors (§13).
long double ulp_f16(long double x);
// f16: each component rounded to half and widened back to float (the host codec, ref::float_to_half
// and ref::half_to_float).
V3f half_round_trip(V3f v);
// oct32: the unit vector the host decodes a word to (ref::oct_decode, then times 1/sqrt(v.v) in
// float, as decode_vectors() does), and the stored direction of v (the precise encoding, decoded).
V3f oct_unit(std::uint32_t e);
V3f oct_round_trip(V3f v);
// The kernels on stored data (Reflector's uint16_t and uint32_t overloads), from the scalar
// definitions of reference.hpp: f16 packed half3 in and out (0x7e00 in all three for a non-finite
// input), oct32 one word in and out.
std::array<std::uint16_t, 3> f16_kernel_halves(const std::array<std::uint16_t, 3>& d,
                                               const std::array<std::uint16_t, 3>& n);
std::uint32_t oct32_kernel(std::uint32_t d, std::uint32_t n);
std::uint32_t oct32_precise_kernel(std::uint32_t d, std::uint32_t n);
// The stored-word kernel of an octahedral model (is_oct()).
std::uint32_t oct_kernel(Model model, std::uint32_t d, std::uint32_t n);
// True when the two floats have the same bits, or are both NaN (OpenCL does not fix NaN payloads).
bool same_bits(float a, float b);
bool same_bits(V3f a, V3f b);

// §3-§6, §8, §13, §14: absolute bounds for one ray (d, n): per component, on the vector error |r -
// R|, on its component along m = N/|N|, and on the angle between r and R (degrees; 180 where
// nothing is known). Infinite where no bound applies (non-finite input, zero N normalized, a ray
// outside oct32's contract).
struct RayBound {
    std::array<long double, 3> component{};
    long double vector = 0;
    long double along_normal = 0;
    long double angle_deg = 180;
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
    V3f model_r;  // kernel_model(model, d, n)
    V3l exact;    // exact_reflect(model, d, n)
    // The D the model reflects: D itself, D/|D| for oct32.
    V3l d_ref;
    long double ulp_d = 0;  // the model's unit (error_unit()): ulp(|D|), ulp_h(|D|), ulp(1)
    long double len_d = 0;  // |d_ref|: |D|, 1 for oct32
    RayBound bound;
    long double angle_bound_deg = 0;
    long double exact_along = 0;  // R_exact . m
    long double d_along = 0;      // d_ref . m
    // The side of the surface R_exact lies on: the sign r.N must have, +1 or -1; 0 where D.N or R.N
    // is zero or too close to it for its sign to be certain. -sign(D.N) for every N with |N|^2 >
    // 1/2 (§8).
    int side = 0;
    bool grazing_safe = false;  // |R_exact . m| > bound.along_normal: r must land on that side
    // The headline constants apply: a finite result is expected and N is a unit normal (any nonzero
    // N for f32-normalize and oct32), and for f16 kF16MinD <= |D| <= kF16MaxD; for the angle, D is
    // also in float's normal range.
    bool headline = false, headline_angle = false;
    Expect expect = Expect::finite;
    bool all_nan = false;  // non-finite expected as NaN in all three components
    // in_contract(): false for oct32 rays its encoder does not define. Such a ray expects either,
    // has no bound, and its bits are not compared.
    bool in_contract = true;
};
Truth truth(Model model, V3f d, V3f n);

// One kernel output r against its Truth.
struct RayResult {
    bool bit_exact = false;        // r == kernel_model bit for bit
    bool non_finite = false;       // r has an Inf or NaN component
    bool expectation_met = false;  // finite / non-finite as Truth::expect says
    bool measured = false;  // finite r where a finite result was expected: the fields below hold
    bool within_bound = false;  // |r_i - R_i| <= bound for every i
    double err_ulp = 0;         // max_i |r_i - R_i| / Truth::ulp_d
    double bound_ulp = 0;       // max_i bound_i / Truth::ulp_d
    double ratio = 0;           // max_i |r_i - R_i| / bound_i
    double angle_deg = 0;
    double angle_ratio = 0;  // angle / Truth::angle_bound_deg
    bool angle_ok = false;
    bool grazing_checked = false;  // Truth::side is known: the next field holds
    bool wrong_side = false;       // sign(r.N) != Truth::side, r.N = 0 included
};
RayResult compare(const Truth& t, V3f r);

// §6: the seed's properties for one ray, measured in the model's unit against their per-ray bounds
// (for oct32 D is D/|D|, and "|R| = |D|" is ||r| - 1|, §14). r2 is the kernel applied to (r, N).
// For rays with Truth::expect == finite and a finite r. "Reflect twice" applies where the second
// reflection is expected finite too (not for R ~ 1e19 about |N| = 1e10, which overflows); elsewhere
// its value and bound are 0 and `twice_applies` is false.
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
    double max_angle_deg = 0, max_angle_bound_deg = 0, sum_angle_deg = 0;
    double max_angle_ratio = 0;  // largest angle / per-ray angle bound
    std::size_t worst_angle_ratio = npos;
    // Over the rays where the headline constants apply (Truth::headline): their largest error and
    // angle, and the rays beyond the headline constant (a derivation error if nonzero).
    std::size_t headline_rays = 0;
    double headline_max_err_ulp = 0, headline_sum_err_ulp = 0, headline_max_angle_deg = 0;
    double headline_sum_angle_deg = 0;
    std::size_t headline_angle_rays = 0;
    std::size_t worst_angle = npos;  // the headline ray with the largest angle
    std::size_t worst = npos;        // the headline ray with the largest err_ulp
    std::size_t headline_exceeded = 0, first_headline_exceeded = npos;
    std::size_t non_finite = 0;           // rays whose output has an Inf or NaN
    std::size_t expected_non_finite = 0;  // rays that must be non-finite
    std::size_t either = 0;               // rays that may be either
    std::size_t unexpected = 0, first_unexpected = npos;
    std::size_t outside_contract = 0;  // rays the variant does not define (Truth::in_contract)
    std::size_t grazing_rays = 0;      // rays below their wrong-side threshold
    std::size_t wrong_side = 0;        // of those, landing on the wrong side
    std::size_t wrong_side_safe = 0,
                first_wrong_side_safe = npos;  // above the threshold: must be 0

    void add(std::size_t index, const Truth& t, const RayResult& r);
    double mean_err_ulp() const { return measured ? sum_err_ulp / double(measured) : 0; }
    double headline_mean_err_ulp() const {
        return headline_rays ? headline_sum_err_ulp / double(headline_rays) : 0;
    }
    double mean_angle_deg() const { return measured ? sum_angle_deg / double(measured) : 0; }
    double headline_mean_angle_deg() const {
        return headline_angle_rays ? headline_sum_angle_deg / double(headline_angle_rays) : 0;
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
// The levels that show a model's wrong-side transition (§8, §13, §14): those of grazing_levels()
// for the float models, 1e-1 ... 1e-5 for f16 (threshold near 3e-3), 1e-2 ... 1e-6 for oct32
// (near 2e-4).
std::vector<double> grazing_levels(Model model);
std::string grazing_family_name(double cos_theta);

}  // namespace bounce::accuracy
