#include "bounce/accuracy/accuracy.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>

namespace bounce::accuracy {

namespace {

using L = long double;
constexpr L kUL = 0x1p-24L;
constexpr L kUdL = 0x1p-53L;
// Magnitudes evaluated in long double carry a rounding of 2^-64 per operation; raising them by
// 2^-50 before taking their ulp keeps ulp(M) an upper bound at a binade edge (docs/ACCURACY.md §1).
constexpr L kPad = 1 + 0x1p-50L;
constexpr L kInf = std::numeric_limits<L>::infinity();
constexpr L kPi = 3.14159265358979323846264338327950288L;
// |x| >= kOverflow rounds to Inf in float: FLT_MAX plus half its ulp.
constexpr L kOverflow = 0x1p128L - 0x1p103L;
constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

V3l wide(V3f v) { return static_cast<V3l>(v); }
L dotl(V3l a, V3l b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
L norml(V3l v) { return std::sqrt(dotl(v, v)); }
V3l absl(V3l v) { return {std::fabs(v.x), std::fabs(v.y), std::fabs(v.z)}; }
L get(V3l v, int i) { return i == 0 ? v.x : i == 1 ? v.y : v.z; }
float& at(V3f& v, int i) { return i == 0 ? v.x : i == 1 ? v.y : v.z; }
float get(V3f v, int i) { return i == 0 ? v.x : i == 1 ? v.y : v.z; }
bool is_zero(V3f v) { return v.x == 0 && v.y == 0 && v.z == 0; }
float max_abs(V3f v) {
    return std::fmax(std::fmax(std::fabs(v.x), std::fabs(v.y)), std::fabs(v.z));
}

L half_ulp(L x) { return 0.5L * ref::ulp_f32(x * kPad); }

// §3: bound on |dot_f32(a, b) - a.b| when |a_i| <= A_i and |b_i| <= B_i. The fixed order rounds
// three times (x*x, then y and z fused in), each by at most half an ulp of a bound on the value
// rounded.
L dot_error_f32(V3l A, V3l B) {
    const L a1 = A.x * B.x;
    const L a2 = A.y * B.y + a1 + half_ulp(a1);
    const L a3 = A.z * B.z + a2 + half_ulp(a2);
    return half_ulp(a1) + half_ulp(a2) + half_ulp(a3);
}

// §3: componentwise bound on |reflect_f32(d, n) - R| below the guard, where |d_i| = A_i, |n_i| <=
// nmag_i and |R_i| <= rmag_i (R the exact formula for the n the kernel uses): the final rounding of
// each fma, half an ulp of |x_i| <= |R_i| + 2|n_i| E, plus the dot product's error carried by
// 2|n_i|.
std::array<L, 3> f32_arith(V3l A, V3l nmag, std::array<L, 3> rmag) {
    const L e = dot_error_f32(A, nmag);
    std::array<L, 3> b{};
    for (int i = 0; i < 3; ++i) {
        const L t = 2 * get(nmag, i) * e;
        b[i] = half_ulp(rmag[i] + t) + t;
    }
    return b;
}

// The scale the kernel's range guard applies to D (§7): 1/4 at and above kGuardThreshold.
L guard_scale(V3f d) { return max_abs(d) >= kGuardThreshold ? 0.25L : 1.0L; }

// §5: the power of two ref::normalize and normalize_f32_v scale N by before |N|^2.
int normalize_exponent(V3f n) {
    const float m = max_abs(n);
    int e = 0;
    if (std::isfinite(m)) std::frexp(m, &e);
    if (m < std::numeric_limits<float>::min()) e = -126;
    return std::clamp(1 - e, -126, 127);
}

// §5: sigma, the bound on the relative error common to all components of the computed n^ (|N|^2
// with relative error theta, then the correctly rounded sqrt and divide).
L normalize_sigma(V3f n) {
    const int k = normalize_exponent(n);
    const V3l s = {std::ldexp(L(n.x), k), std::ldexp(L(n.y), k), std::ldexp(L(n.z), k)};
    const L theta = dot_error_f32(absl(s), absl(s)) * kPad / dotl(s, s);
    const L hi = (1 + kUL) / ((1 - kUL) * std::sqrt(1 - theta)) - 1;
    const L lo = 1 - (1 - kUL) / ((1 + kUL) * std::sqrt(1 + theta));
    return std::max(hi, lo) * kPad;
}

std::array<L, 3> finish(std::array<L, 3> b, L ulp_d) {
    for (auto& x : b) x = x * (1 + L(kSlack)) + L(kSlack) * ulp_d;
    return b;
}

}  // namespace

std::optional<Model> model_for(std::string_view variant) {
    if (variant == "f32") return Model::f32;
    if (variant == "f32-normalize") return Model::f32_normalize;
    if (variant == "f64") return Model::f64;
    if (variant == "f16") return Model::f16;
    if (variant == "oct32") return Model::oct32;
    if (variant == "oct32-precise") return Model::oct32_precise;
    return std::nullopt;
}

long double ulp_f16(long double x) {
    x = std::fabs(x);
    if (!(x >= 0x1p-14L)) return 0x1p-24L;  // half's subnormal spacing (and zero, NaN)
    int e = 0;
    std::frexp(x, &e);  // x = f 2^e, f in [0.5, 1): the binade starts at 2^(e-1), 11 bits
    return std::ldexp(1.0L, e - 1 - 10);
}

V3f half_round_trip(V3f v) {
    const auto rt = [](float x) { return ref::half_to_float(ref::float_to_half(x)); };
    return {rt(v.x), rt(v.y), rt(v.z)};
}

namespace {


// f16 (§13): the float API's round trip; with `policy`, the kernel's NaN for a non-finite half
// input.
V3f f16_round_trip(V3f d, V3f n, bool policy) {
    const V3f hd = half_round_trip(d), hn = half_round_trip(n);
    if (policy && (!ref::finite(hd) || !ref::finite(hn))) return {kNaN, kNaN, kNaN};
    return half_round_trip(ref::reflect<float>(hd, hn));
}

// oct32 (§14): the kernel's word for the stored D and N; oct32-precise encodes R to the nearest
// corner of its cell.
std::uint32_t oct32_kernel_word(Model model, std::uint32_t ed, std::uint32_t en) {
    const V3f r = ref::reflect_unnormalized(ref::oct_decode(ed), ref::oct_decode(en));
    return model == Model::oct32_precise ? ref::oct_encode_corner(r) : ref::oct_encode(r);
}

}  // namespace

V3f oct_unit(std::uint32_t e) {
    const V3f v = ref::oct_decode(e);
    const float inv = 1.0f / std::sqrt(ref::dot(v, v));
    return {v.x * inv, v.y * inv, v.z * inv};
}

V3f oct_round_trip(V3f v) { return oct_unit(ref::oct_encode_precise(v)); }

bool in_contract(Model, V3f, V3f) { return true; }

V3l exact_reflect(Model model, V3f d, V3f n) {
    V3l D = wide(d);
    V3l N = wide(n);
    if (model == Model::f32_normalize || is_oct(model)) {
        const L len = norml(N);
        if (len == 0) return {NAN, NAN, NAN};
        N = {N.x / len, N.y / len, N.z / len};
    }
    if (is_oct(model)) {  // directions only: the mirror of D/|D|
        const L len = norml(D);
        if (len == 0) return {NAN, NAN, NAN};
        D = {D.x / len, D.y / len, D.z / len};
    }
    const L c = dotl(D, N);
    return {D.x - 2 * c * N.x, D.y - 2 * c * N.y, D.z - 2 * c * N.z};
}

V3f scalar_reference(Model model, V3f d, V3f n) {
    switch (model) {
        case Model::f32:
            return ref::reflect<float>(d, n);
        case Model::f32_normalize:
            return ref::reflect<float>(d, ref::normalize<float>(n));
        case Model::f64:
            return static_cast<V3f>(ref::reflect<double>(V3d(d), V3d(n)));
        case Model::f16:
            return f16_round_trip(d, n, false);
        case Model::oct32:
        case Model::oct32_precise:
            return oct_unit(oct32_kernel_word(model, ref::oct_encode_precise(d),
                                              ref::oct_encode_precise(n)));
    }
    return {};
}

V3f kernel_model(Model model, V3f d, V3f n) {
    if (model == Model::f16) return f16_round_trip(d, n, true);         // §13
    if (is_oct(model)) {  // §14: the host's policy, no guard
        if (!ref::oct_has_direction(d) || !ref::oct_has_direction(n)) return {kNaN, kNaN, kNaN};
        return scalar_reference(model, d, n);
    }
    if (!ref::finite(d) || !ref::finite(n)) return {kNaN, kNaN, kNaN};  // §10
    if (model == Model::f64) return scalar_reference(model, d, n);      // double needs no guard
    const V3f nn = model == Model::f32_normalize ? ref::normalize<float>(n) : n;
    if (max_abs(d) >= kGuardThreshold) return 4.0f * ref::reflect<float>(0.25f * d, nn);  // §7
    return ref::reflect<float>(d, nn);
}

std::array<std::uint16_t, 3> f16_kernel_halves(const std::array<std::uint16_t, 3>& d,
                                               const std::array<std::uint16_t, 3>& n) {
    const V3f hd{ref::half_to_float(d[0]), ref::half_to_float(d[1]), ref::half_to_float(d[2])};
    const V3f hn{ref::half_to_float(n[0]), ref::half_to_float(n[1]), ref::half_to_float(n[2])};
    if (!ref::finite(hd) || !ref::finite(hn)) return {0x7e00, 0x7e00, 0x7e00};
    const V3f r = ref::reflect<float>(hd, hn);
    return {ref::float_to_half(r.x), ref::float_to_half(r.y), ref::float_to_half(r.z)};
}

std::uint32_t oct32_kernel(std::uint32_t d, std::uint32_t n) {
    return oct32_kernel_word(Model::oct32, d, n);
}
std::uint32_t oct32_precise_kernel(std::uint32_t d, std::uint32_t n) {
    return oct32_kernel_word(Model::oct32_precise, d, n);
}
std::uint32_t oct_kernel(Model model, std::uint32_t d, std::uint32_t n) {
    return oct32_kernel_word(model, d, n);
}

bool same_bits(float a, float b) {
    return std::bit_cast<std::uint32_t>(a) == std::bit_cast<std::uint32_t>(b) ||
           (std::isnan(a) && std::isnan(b));
}
bool same_bits(V3f a, V3f b) {
    return same_bits(a.x, b.x) && same_bits(a.y, b.y) && same_bits(a.z, b.z);
}

namespace {

// |v| in long double. For float components the squares are exact and the sum and root round three
// times by 2^-64: as accurate as ref::length (whose fmal is slow on x87) for every use here.
L length_of(V3f v) { return norml(wide(v)); }

// ref::angle_deg's formula, atan2(|a x b|, a.b), in plain long double: its error, about 2^-62
// rad, is far below every angle bound.
L angle_of(V3l a, V3l b) {
    const V3l c = {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
    return std::atan2(norml(c), dotl(a, b)) * (180 / kPi);
}

RayBound bound_of(Model model, V3f d, V3f n, L ulp_d);

}  // namespace

RayBound ray_bound(Model model, V3f d, V3f n) {
    return bound_of(model, d, n, ref::ulp_f32(length_of(d)));
}

namespace {

RayBound unbounded() {
    RayBound out;
    out.component = {kInf, kInf, kInf};
    out.vector = out.along_normal = kInf;
    out.angle_deg = 180;
    return out;
}

// The angle bound from the vector bound: a vector within V of R makes at most asin(V/|R|) with it.
L angle_from_vector(L vector, V3l exact) {
    const L rlen = norml(exact);
    return vector < rlen ? std::asin(vector / rlen) * (180 / kPi) * (1 + L(kSlack)) + 1e-15L : 180;
}

L l1(V3l v) { return std::fabs(v.x) + std::fabs(v.y) + std::fabs(v.z); }
L norm3(std::array<L, 3> a) { return std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }

// §13 f16. d = D + dD, n = N + dN (the halves) with |dD_j| <= qD_j = ulp_h(D_j)/2, |dN_j| <= qN_j.
// Exactly, R(d, n) - R(D, N) = dD - 2(d.n) dN - 2(dD.n + D.dN) N; then the float arithmetic on d
// and n (§3) and the final rounding to half.
RayBound bound_f16(V3f d, V3f n, L ulp_d) {
    if (!ref::finite(half_round_trip(d)) || !ref::finite(half_round_trip(n))) return unbounded();
    RayBound out;
    const V3l D = wide(d), N = wide(n);
    std::array<L, 3> qd{}, qn{}, q{}, h{}, b{};
    V3l dmag{}, nmag{};  // bounds on |d_j|, |n_j|
    for (int i = 0; i < 3; ++i) {
        qd[i] = 0.5L * ulp_f16(std::fabs(get(D, i)) * kPad);
        qn[i] = 0.5L * ulp_f16(std::fabs(get(N, i)) * kPad);
    }
    dmag = {std::fabs(D.x) + qd[0], std::fabs(D.y) + qd[1], std::fabs(D.z) + qd[2]};
    nmag = {std::fabs(N.x) + qn[0], std::fabs(N.y) + qn[1], std::fabs(N.z) + qn[2]};
    const L sd = (qd[0] * nmag.x + qd[1] * nmag.y + qd[2] * nmag.z) * kPad;  // >= |dD.n|
    const L sn = (std::fabs(D.x) * qn[0] + std::fabs(D.y) * qn[1] + std::fabs(D.z) * qn[2]) *
                 kPad;                                      // >= |D.dN|
    const L cn = (std::fabs(dotl(D, N)) + sd + sn) * kPad;  // >= |d.n|
    const V3l R = exact_reflect(Model::f16, d, n);
    std::array<L, 3> rmag{};
    for (int i = 0; i < 3; ++i) {
        q[i] = (qd[i] + 2 * cn * qn[i] + 2 * (sd + sn) * std::fabs(get(N, i))) * kPad;
        rmag[i] = std::fabs(get(R, i)) + q[i];
    }
    const auto f = f32_arith(dmag, nmag, rmag);
    for (int i = 0; i < 3; ++i) {
        h[i] = 0.5L * ulp_f16((rmag[i] + f[i]) * kPad);
        b[i] = h[i] + f[i] + q[i];
    }
    out.component = finish(b, ulp_d);
    // The vector: dD - 2(dD.n)N = H dD - 2(dD.dN)N with ||H|| = max(1, |1 - 2|N|^2|).
    const L nlen = norml(N), qdl = norm3(qd), qnl = norm3(qn);
    const L hn = std::max(L(1), std::fabs(1 - 2 * nlen * nlen));
    const L qv = (hn * qdl + 2 * qdl * qnl * nlen + 2 * cn * qnl + 2 * sn * nlen) * kPad;
    const L v1 = (norm3(h) + norm3(f) + qv) * kPad * (1 + L(kSlack)) + L(kSlack) * ulp_d;
    out.vector = std::min(v1, norm3(out.component) * kPad);
    const V3l m = nlen > 0 ? V3l{N.x / nlen, N.y / nlen, N.z / nlen} : V3l{0, 0, 1};
    const auto& c = out.component;
    out.along_normal = std::min(
        out.vector, (c[0] * std::fabs(m.x) + c[1] * std::fabs(m.y) + c[2] * std::fabs(m.z)) * kPad);
    out.angle_deg = angle_from_vector(out.vector, R);
    return out;
}

// §14 oct32: angle(r, R) <= theta_D + 2 theta_N + theta_arith + theta_R + theta_norm, each
// encoding's angle at most asin(dist |P|_1 / S) for a vector of 1-norm |P|_1 over unit length;
// oct32-precise's R at most asin((A |P|_1 + B max(|P_x|, |P_y|)) / S) (kOctCornerA, kOctCornerB).
RayBound bound_oct32(Model model, V3f d, V3f n) {
    if (!ref::oct_has_direction(d) || !ref::oct_has_direction(n)) return unbounded();
    RayBound out;
    const V3l D = wide(d), N = wide(n);
    const L th_d = std::asin(std::min(L(1), kOctPreciseDist * l1(D) / norml(D) * kPad / kOctS)) +
                   L(kOctSelectRad);
    const L th_n = std::asin(std::min(L(1), kOctPreciseDist * l1(N) / norml(N) * kPad / kOctS)) +
                   L(kOctSelectRad);
    const L th_in = (th_d + 2 * th_n + L(kOctArithRad)) * kPad;  // angle(kernel's R', R)
    const V3l R = exact_reflect(model, d, n);
    // The 1-norm of R' / |R'|: within sqrt(3) |R'/|R'| - R| <= sqrt(3) th_in of R's; its x and y
    // within th_in of R's.
    const L l1r = std::min(L(kSqrt3), (l1(R) + L(kSqrt3) * th_in) * kPad);
    const L mxr = std::min(L(1), (std::max(std::fabs(R.x), std::fabs(R.y)) + th_in) * kPad);
    const L dist_r = model == Model::oct32_precise
                         ? L(kOctCornerA) * l1r + L(kOctCornerB) * mxr
                         : L(kOctNearestDist) * l1r;
    const L th_r = std::asin(std::min(L(1), dist_r * kPad / kOctS));
    const L th = (th_in + th_r + L(kOctNormalizeRad)) * kPad;
    const L v = th + L(kOct32LengthAbs);  // |r - R| <= |r - v^| + |v^ - R|, v^ = v/|v|
    out.component = finish({v, v, v}, L(kUlpOne));
    out.vector = out.along_normal = out.component[0];
    out.angle_deg = th * (180 / kPi) * (1 + L(kSlack));
    return out;
}

RayBound bound_of(Model model, V3f d, V3f n, L ulp_d) {
    if (model == Model::f16) return bound_f16(d, n, ulp_d);
    if (is_oct(model)) return bound_oct32(model, d, n);
    RayBound out;
    if (!ref::finite(d) || !ref::finite(n) || (model == Model::f32_normalize && is_zero(n)))
        return unbounded();
    const V3l D = wide(d), N = wide(n);
    const L nlen = norml(N);
    const V3l m = nlen > 0 ? V3l{N.x / nlen, N.y / nlen, N.z / nlen} : V3l{0, 0, 1};
    const V3l R = exact_reflect(model, d, n);
    std::array<L, 3> b{};
    switch (model) {
        case Model::f32: {  // §3, with the guard's exact scaling (§7)
            const L g = guard_scale(d);
            const auto a = f32_arith(absl(g * D), absl(N),
                                     {std::fabs(R.x) * g, std::fabs(R.y) * g, std::fabs(R.z) * g});
            for (int i = 0; i < 3; ++i) b[i] = a[i] / g;
            break;
        }
        case Model::f32_normalize: {  // §5: f32 about n^ plus the error of n^ itself
            const L sigma = normalize_sigma(n);
            const L cm = std::fabs(dotl(D, m));
            const L sm = dotl(absl(D), absl(m));
            const L common = (2 * sigma + sigma * sigma) * cm +
                             (1 + sigma) * (1 + sigma) * kUL * (sm * (1 + kUL) + cm);
            const V3l nb = {std::fabs(m.x) * (1 + sigma) * (1 + kUL) * kPad,
                            std::fabs(m.y) * (1 + sigma) * (1 + kUL) * kPad,
                            std::fabs(m.z) * (1 + sigma) * (1 + kUL) * kPad};
            std::array<L, 3> norm{}, rmag{};
            const L g = guard_scale(d);
            for (int i = 0; i < 3; ++i) {
                norm[i] = 2 * std::fabs(get(m, i)) * common * kPad;
                rmag[i] = (std::fabs(get(R, i)) + norm[i]) * g;
            }
            const auto a = f32_arith(absl(g * D), nb, rmag);
            for (int i = 0; i < 3; ++i) b[i] = a[i] / g + norm[i];
            break;
        }
        case Model::f64: {  // §4
            const L edd = L(gamma(3, kUd)) * dotl(absl(D), absl(N)) * kPad;
            for (int i = 0; i < 3; ++i) {
                const L t = 2 * std::fabs(get(N, i)) * edd;
                const L ed = kUdL * (std::fabs(get(R, i)) + t) * (1 + kUdL) + t + 0x1p-1000L;
                b[i] = half_ulp(std::fabs(get(R, i)) + ed) + ed;
            }
            break;
        }
        case Model::f16:
        case Model::oct32:
        case Model::oct32_precise:
            break;  // above
    }
    out.component = finish(b, ulp_d);
    const auto& c = out.component;
    out.vector = std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) * kPad;
    out.along_normal =
        (c[0] * std::fabs(m.x) + c[1] * std::fabs(m.y) + c[2] * std::fabs(m.z)) * kPad;
    out.angle_deg = angle_from_vector(out.vector, R);
    return out;
}

}  // namespace

long double unit_size(Model model, V3f d) {
    const L dlen = length_of(d);
    switch (model) {
        case Model::oct32:
        case Model::oct32_precise:
            return kUlpOne;
        case Model::f16:
            return std::isfinite(dlen) ? ulp_f16(dlen) : 0x1p-24L;
        default:
            return ref::ulp_f32(dlen);
    }
}

Truth truth(Model model, V3f d, V3f n) {
    Truth t;
    t.model = model;
    t.d = d;
    t.n = n;
    t.model_r = kernel_model(model, d, n);
    t.exact = exact_reflect(model, d, n);
    t.in_contract = in_contract(model, d, n);
    const L dlen = length_of(d);
    t.ulp_d = unit_size(model, d);
    if (is_oct(model)) {  // §14: the direction D/|D| is what is reflected
        t.d_ref = dlen > 0 && std::isfinite(dlen) ? V3l{d.x / dlen, d.y / dlen, d.z / dlen}
                                                  : V3l{NAN, NAN, NAN};
        t.len_d = 1;
    } else {
        t.d_ref = wide(d);
        t.len_d = dlen;
    }
    t.bound = bound_of(model, d, n, t.ulp_d);
    t.angle_bound_deg = t.bound.angle_deg;
    if (!t.in_contract) {  // §14: no defined encoding, nothing expected
        t.expect = Expect::either;
        return t;
    }
    bool nan_input = false;
    switch (model) {
        case Model::f16:  // §13: a component beyond half's range is Inf in storage
            nan_input = !ref::finite(half_round_trip(d)) || !ref::finite(half_round_trip(n));
            break;
        case Model::oct32:  // §14: the host's policy, no direction in D or N
        case Model::oct32_precise:
            nan_input = !ref::oct_has_direction(d) || !ref::oct_has_direction(n);
            break;
        default:
            nan_input =
                !ref::finite(d) || !ref::finite(n) || (model == Model::f32_normalize && is_zero(n));
    }
    if (nan_input) {
        t.expect = Expect::non_finite;
        t.all_nan = true;
        t.angle_bound_deg = 180;
        return t;
    }
    // §7, §13: the result overflows where the exact one is beyond the storage's range by more than
    // its bound; an intermediate (2 D.N) may overflow for a non-unit N so large that the guard
    // cannot help.
    bool must = false, may = false;
    if (!is_oct(model)) {
        const L limit = model == Model::f16 ? L(kHalfOverflow) : kOverflow;
        for (int i = 0; i < 3; ++i) {
            const L r = std::fabs(get(t.exact, i)), b = t.bound.component[i];
            must = must || r - b >= limit;
            may = may || r + b >= limit;
        }
    }
    if (model == Model::f32 || model == Model::f32_normalize) {
        // |s| <= 2 g sum |D_i N_i| (1 + gamma_3); |n^| <= 1 + sigma + u
        const L dn = model == Model::f32 ? dotl(absl(wide(d)), absl(wide(n))) : t.len_d;
        may = may || 2 * guard_scale(d) * dn * (1 + 8 * kUL) >= kOverflow;
    }
    t.expect = must ? Expect::non_finite : may ? Expect::either : Expect::finite;

    const V3l N = wide(n);
    const L nlen = norml(N);
    const bool unit_n = std::fabs(nlen - 1) <= L(kUnitNormalDelta);
    switch (model) {
        case Model::f32:
        case Model::f64:
            t.headline = unit_n;
            break;
        case Model::f16:
            t.headline = unit_n && t.len_d >= L(kF16MinD) && t.len_d <= L(kF16MaxD);
            break;
        case Model::f32_normalize:
        case Model::oct32:
        case Model::oct32_precise:
            t.headline = true;
            break;
    }
    t.headline = t.headline && t.expect == Expect::finite;
    t.headline_angle = t.headline && t.len_d >= std::numeric_limits<float>::min();
    if (nlen > 0) {
        const V3l m = {N.x / nlen, N.y / nlen, N.z / nlen};
        t.exact_along = dotl(t.exact, m);
        t.d_along = dotl(t.d_ref, m);
        t.grazing_safe = std::fabs(t.exact_along) > t.bound.along_normal;
        // R_exact.m = (D.m)(1 - 2|N|^2) for the formula, -(D.m) for the mirror. The long double sum
        // of three exact products errs by at most 2^-62 of their magnitudes: a smaller D.N has no
        // sure sign.
        const V3l D = wide(d);
        const L dn = dotl(D, N), k = is_formula(model) ? 1 - 2 * nlen * nlen : -1;
        if (std::fabs(dn) > 0x1p-60L * dotl(absl(D), absl(N)) && std::fabs(k) > 0x1p-50L)
            t.side = (dn > 0) == (k > 0) ? 1 : -1;
    }
    return t;
}

RayResult compare(const Truth& t, V3f r) {
    RayResult res;
    res.non_finite = !ref::finite(r);
    if (!t.in_contract) {  // §14: nothing defined, nothing compared
        res.bit_exact = res.expectation_met = true;
        return res;
    }
    res.bit_exact = same_bits(r, t.model_r);
    const bool all_nan = std::isnan(r.x) && std::isnan(r.y) && std::isnan(r.z);
    switch (t.expect) {
        case Expect::finite:
            res.expectation_met = !res.non_finite;
            break;
        case Expect::non_finite:
            res.expectation_met = res.non_finite && (!t.all_nan || all_nan);
            break;
        case Expect::either:
            res.expectation_met = true;
            break;
    }
    if (t.expect != Expect::finite || res.non_finite) return res;

    res.measured = true;
    res.within_bound = true;
    const V3l R = wide(r);
    L err = 0, bmax = 0, ratio = 0;
    for (int i = 0; i < 3; ++i) {
        const L e = std::fabs(get(R, i) - get(t.exact, i));
        const L b = t.bound.component[i];
        res.within_bound = res.within_bound && e <= b;
        err = std::max(err, e);
        bmax = std::max(bmax, b);
        ratio = std::max(ratio, e / b);
    }
    res.err_ulp = double(err / t.ulp_d);
    res.bound_ulp = double(bmax / t.ulp_d);
    res.ratio = double(ratio);
    const L angle = angle_of(R, t.exact);
    res.angle_deg = double(angle);
    res.angle_ok = angle <= t.angle_bound_deg;
    res.angle_ratio = double(angle / t.angle_bound_deg);

    // §8: the side of the surface r lands on, against the side of R_exact; an r.N too small for its
    // sign to be certain counts as wrong (on the surface).
    if (t.side != 0) {
        const V3l N = wide(t.n);
        const L rn = dotl(R, N);
        const bool certain = std::fabs(rn) > 0x1p-60L * dotl(absl(R), absl(N));
        res.grazing_checked = true;
        res.wrong_side = !(certain && (rn > 0) == (t.side > 0));
    }
    return res;
}

bool Properties::ok() const {
    for (int i = 0; i < count; ++i)
        if (!(value[i] <= bound[i])) return false;
    return true;
}

Properties properties(const Truth& t, V3f r, V3f r2) {
    Properties p;
    const V3l D = t.d_ref, N = wide(t.n), R = wide(r), R2 = wide(r2);
    const L nlen = norml(N);
    const V3l m = nlen > 0 ? V3l{N.x / nlen, N.y / nlen, N.z / nlen} : V3l{0, 0, 1};
    const L u = t.ulp_d, slack = L(kSlack) * u;
    const auto put = [&](int i, L value, L bound) {
        p.value[i] = double(value / u);
        p.bound[i] = double((bound + slack) / u);
    };
    // Tangential part: T(R) - T(D) = T(R - D) with T(v) = v - (v.m)m; exactly 0 for R_exact (both
    // models), so it is at most |r - R_exact|.
    const V3l v = {R.x - D.x, R.y - D.y, R.z - D.z};
    const L vm = dotl(v, m);
    put(Properties::tangential, norml({v.x - vm * m.x, v.y - vm * m.y, v.z - vm * m.z}),
        t.bound.vector);
    // Normal part flips: r.m + D.m, at most the error along m plus the formula's own 2(D.m)(1 -
    // |N|^2).
    put(Properties::normal_flip, std::fabs(dotl(R, m) + t.d_along),
        t.bound.along_normal + std::fabs(t.exact_along + t.d_along));
    // Length: ||r| - |D||, at most |r - R_exact| plus ||R_exact| - |D|| (4 delta cos^2 |D| for
    // f32/f64/f16). oct32: ||r| - 1|, the host's normalization of the decoded R (§14).
    if (is_oct(t.model))
        put(Properties::length, std::fabs(norml(R) - 1), L(kOct32LengthAbs) * (1 + L(kSlack)));
    else
        put(Properties::length, std::fabs(norml(R) - t.len_d),
            t.bound.vector + std::fabs(norml(t.exact) - t.len_d));
    // Twice: r2 - D = (r2 - F(r)) + F(r - R) + (F(F(D)) - D), F the exact map of the model: the
    // mirror (orthogonal, F(F(D)) = D) or H = I - 2NN^T (norm max(1, |1 - 2|N|^2|), F(F(D)) - D =
    // 4c(|N|^2-1)N). oct32 reflects r/|r| the second time: ||r| - 1| more.
    const Truth back = truth(t.model, r, t.n);
    if (back.expect != Expect::finite) return p;
    p.twice_applies = true;
    const L second = back.bound.vector;
    L h = 1, dev = 0;
    if (is_formula(t.model)) {
        h = std::max(L(1), std::fabs(1 - 2 * nlen * nlen));
        dev = std::fabs(4 * dotl(D, N) * (nlen * nlen - 1)) * nlen;
    }
    if (is_oct(t.model)) dev = L(kOct32LengthAbs);
    put(Properties::twice, norml({R2.x - D.x, R2.y - D.y, R2.z - D.z}),
        second + h * t.bound.vector + dev);
    return p;
}

std::string hex(V3f v) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "(%a, %a, %a) = (%.9g, %.9g, %.9g)", double(v.x), double(v.y),
                  double(v.z), double(v.x), double(v.y), double(v.z));
    return buf;
}

std::string describe(const Truth& t, V3f r) {
    const RayResult res = compare(t, r);
    char buf[512];
    std::string s;
    s += "D       = " + hex(t.d) + "\n";
    s += "N       = " + hex(t.n) + "\n";
    if (t.model == Model::f16) {
        const auto halves = [](V3f v) {
            char b[64];
            std::snprintf(b, sizeof b, "(0x%04x, 0x%04x, 0x%04x)", ref::float_to_half(v.x),
                          ref::float_to_half(v.y), ref::float_to_half(v.z));
            return std::string(b);
        };
        s += "stored  D = " + halves(t.d) + ", N = " + halves(t.n) + ", kernel R = " + halves(r) +
             ", model R = " + halves(t.model_r) + "\n";
    } else if (is_oct(t.model) && ref::oct_has_direction(t.d) && ref::oct_has_direction(t.n)) {
        const std::uint32_t ed = ref::oct_encode_precise(t.d), en = ref::oct_encode_precise(t.n);
        const V3f pd = ref::oct_decode(ed), pn = ref::oct_decode(en);
        std::snprintf(buf, sizeof buf,
                      "stored  D = 0x%08x (%g, %g, %g), N = 0x%08x (%g, %g, %g), model R = "
                      "0x%08x\n",
                      ed, double(pd.x), double(pd.y), double(pd.z), en, double(pn.x), double(pn.y),
                      double(pn.z), oct32_kernel_word(t.model, ed, en));
        s += buf;
    } else if (!t.in_contract) {
        s += "outside the variant's contract (accuracy::in_contract): not compared\n";
    }
    s += "kernel  = " + hex(r) + "\n";
    s += "model   = " + hex(t.model_r) + (res.bit_exact ? "  (same bits)" : "  (BITS DIFFER)") +
         "\n";
    std::snprintf(
        buf, sizeof buf,
        "exact   = (%.21Lg, %.21Lg, %.21Lg)\n"
        "%s = %La; error %.4g %s, bound %.4g %s (ratio %.4g); angle %.4g deg, bound %.4Lg deg",
        t.exact.x, t.exact.y, t.exact.z, error_unit(t.model), t.ulp_d, res.err_ulp,
        error_unit(t.model), res.bound_ulp, error_unit(t.model), res.ratio, res.angle_deg,
        t.angle_bound_deg);
    s += buf;
    return s;
}

void Summary::add(std::size_t index, const Truth& t, const RayResult& r) {
    ++rays;
    auto first = [index](std::size_t& f) {
        if (f == npos) f = index;
    };
    if (!r.bit_exact) ++mismatches, first(first_mismatch);
    if (t.expect == Expect::non_finite) ++expected_non_finite;
    if (t.expect == Expect::either) ++either;
    if (r.non_finite) ++non_finite;
    if (!r.expectation_met) ++unexpected, first(first_unexpected);
    if (!t.in_contract) ++outside_contract;
    if (!r.measured) return;
    ++measured;
    if (!r.within_bound) ++bound_violations, first(first_violation);
    if (!r.angle_ok) ++angle_violations, first(first_angle_violation);
    sum_err_ulp += r.err_ulp;
    max_err_ulp = std::max(max_err_ulp, r.err_ulp);
    if (r.ratio > max_ratio || worst_ratio == npos) max_ratio = r.ratio, worst_ratio = index;
    max_bound_ulp = std::max(max_bound_ulp, r.bound_ulp);
    max_angle_deg = std::max(max_angle_deg, r.angle_deg);
    max_angle_bound_deg = std::max(max_angle_bound_deg, double(t.angle_bound_deg));
    sum_angle_deg += r.angle_deg;
    if (r.angle_ratio > max_angle_ratio || worst_angle_ratio == npos)
        max_angle_ratio = r.angle_ratio, worst_angle_ratio = index;
    if (t.headline) {
        ++headline_rays;
        headline_sum_err_ulp += r.err_ulp;
        if (r.err_ulp > headline_max_err_ulp || worst == npos)
            headline_max_err_ulp = r.err_ulp, worst = index;
        bool exceeded =
            r.err_ulp > component_bound_ulp(t.model) || r.bound_ulp > component_bound_ulp(t.model);
        if (t.headline_angle) {
            ++headline_angle_rays;
            headline_sum_angle_deg += r.angle_deg;
            if (r.angle_deg > headline_max_angle_deg || worst_angle == npos) worst_angle = index;
            headline_max_angle_deg = std::max(headline_max_angle_deg, r.angle_deg);
            exceeded = exceeded || r.angle_deg > angle_bound_deg(t.model);
        }
        if (exceeded) ++headline_exceeded, first(first_headline_exceeded);
    }
    if (r.grazing_checked) {
        if (!t.grazing_safe) {
            ++grazing_rays;
            wrong_side += r.wrong_side;
        } else if (r.wrong_side) {
            ++wrong_side_safe, first(first_wrong_side_safe);
        }
    }
}

bool Summary::pass() const { return first_failure() == npos; }

std::size_t Summary::first_failure() const {
    for (std::size_t f : {first_mismatch, first_violation, first_unexpected, first_wrong_side_safe,
                          first_angle_violation, first_headline_exceeded})
        if (f != npos) return f;
    return npos;
}

const char* Summary::first_failure_kind() const {
    if (first_mismatch != npos) return "bits differ from the scalar model";
    if (first_violation != npos) return "error above its derived bound";
    if (first_unexpected != npos) return "finite/non-finite not as expected";
    if (first_wrong_side_safe != npos) return "wrong side above the grazing threshold";
    if (first_angle_violation != npos) return "angle above its derived bound";
    if (first_headline_exceeded != npos) return "beyond the headline constant";
    return "";
}

// ---------------------------------------------------------------------------------------------------
// Generators.

void RayBatch::push(V3f dv, V3f nv) {
    d.insert(d.end(), {dv.x, dv.y, dv.z});
    n.insert(n.end(), {nv.x, nv.y, nv.z});
}

void RayBatch::append(const RayBatch& other) {
    d.insert(d.end(), other.d.begin(), other.d.end());
    n.insert(n.end(), other.n.begin(), other.n.end());
}

namespace {

std::uint64_t mix(std::uint64_t seed, std::uint64_t stream) {  // splitmix64 of seed and stream
    std::uint64_t z = seed + 0x9e3779b97f4a7c15ULL * (stream + 1);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

class Rng {
  public:
    explicit Rng(std::uint64_t seed) : g_(seed) {}
    double uniform() { return double(g_() >> 11) * 0x1p-53; }  // [0, 1)
    V3d unit() {  // uniform on the sphere (Archimedes: z uniform in [-1, 1])
        const double z = 2 * uniform() - 1, phi = 2 * 3.141592653589793 * uniform();
        const double s = std::sqrt(std::max(0.0, 1 - z * z));
        return {s * std::cos(phi), s * std::sin(phi), z};
    }
    int below(int k) { return int(g_() % std::uint64_t(k)); }

  private:
    std::mt19937_64 g_;
};

V3f to_float(V3d v) { return static_cast<V3f>(v); }
V3d scale(double s, V3d v) { return {s * v.x, s * v.y, s * v.z}; }
V3d unit_of(V3d v) { return scale(1 / std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z), v); }
V3f neg(V3f v) { return {-v.x, -v.y, -v.z}; }
// Scales d so that its largest component is +-edge (its sign kept), the others in proportion
// (rounded from double); returns that component's index.
int scale_largest_to(V3f& d, float edge) {
    int j = 0;
    for (int k = 1; k < 3; ++k)
        if (std::fabs(get(d, k)) > std::fabs(get(d, j))) j = k;
    for (int k = 0; k < 3; ++k)
        if (k != j) at(d, k) = float(double(get(d, k)) / std::fabs(get(d, j)) * edge);
    at(d, j) = std::copysign(edge, get(d, j));
    return j;
}
V3f axis(int i, float s) {
    V3f v{0, 0, 0};
    at(v, i) = s;
    return v;
}
L dot_exact(V3f a, V3f b) { return dotl(wide(a), wide(b)); }

}  // namespace

RayBatch random_rays(std::size_t count, std::uint64_t seed, double d_scale) {
    Rng rng(seed);
    RayBatch b;
    b.d.reserve(3 * count);
    b.n.reserve(3 * count);
    for (std::size_t i = 0; i < count; ++i) {
        const V3d d = rng.unit();
        const V3d n = rng.unit();
        b.push(to_float(scale(d_scale, d)), to_float(n));
    }
    return b;
}

RayBatch grazing_rays(std::size_t count, std::uint64_t seed, double cos_theta) {
    Rng rng(seed);
    RayBatch b;
    const L tol = L(cos_theta) * 0x1p-5L;
    int tries = 0;  // redraws of the current ray
    while (b.size() < count) {
        const V3f nf = to_float(rng.unit());
        const V3d nd = static_cast<V3d>(nf);
        const L target = (rng.uniform() < 0.5 ? -1 : 1) * L(cos_theta);
        V3d v = rng.unit();
        const double vn = v.x * nd.x + v.y * nd.y + v.z * nd.z;
        v = unit_of({v.x - vn * nd.x, v.y - vn * nd.y, v.z - vn * nd.z});
        const double ts = std::sqrt(1 - cos_theta * cos_theta), ns = double(target);
        V3f df = to_float({ts * v.x + ns * nd.x, ts * v.y + ns * nd.y, ts * v.z + ns * nd.z});
        // Solve D.N = target for the component along N's largest axis j: one rounding leaves a
        // residual below ulp(d_j)|n_j| / 2. Then walk the other component a with the larger step
        // ulp(d_a)|n_a|, m ulps at a time with m ulp(d_a)|n_a| near 0.618 ulp(d_j)|n_j|, so that
        // the residuals spread evenly (golden ratio), until D.N is within tol of the target.
        int j = 0;
        for (int i = 1; i < 3; ++i)
            if (std::fabs(get(nf, i)) > std::fabs(get(nf, j))) j = i;
        const auto step_of = [&](V3f dv, int i) {
            return ref::ulp_f32(get(dv, i)) * std::fabs(get(nf, i));
        };
        int a = (j + 1) % 3, c = (j + 2) % 3;
        if (step_of(df, c) > step_of(df, a)) std::swap(a, c);
        const auto solve = [&](V3f& dv) {
            const L rest = L(get(dv, a)) * get(nf, a) + L(get(dv, c)) * get(nf, c);
            at(dv, j) = float((target - rest) / get(nf, j));
            return std::fabs(dot_exact(dv, nf) - target);
        };
        V3f best = df;
        L best_res = solve(best);
        const L q = step_of(df, a) / step_of(df, j);
        const L m = q < 0.618L ? std::min(std::round(0.618L / q), 64.0L) : 1;
        for (int step = 0; step < 4096 && best_res > tol; ++step) {
            at(df, a) = float(get(df, a) + m * ref::ulp_f32(get(df, a)));
            const L res = solve(df);
            if (res < best_res) best_res = res, best = df;
        }
        // A ray the walk cannot bring within tol (about 2% at 1e-9) is drawn again, 16 times at
        // most.
        if (best_res > tol && ++tries < 16) continue;
        b.push(best, nf);
        tries = 0;
    }
    return b;
}

std::vector<double> grazing_levels() { return {1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9}; }

std::vector<double> grazing_levels(Model model) {
    switch (model) {
        case Model::f16:
            return {1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 1e-4, 1e-5};
        case Model::oct32:
        case Model::oct32_precise:
            return {1e-2, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6};
        default:
            return grazing_levels();
    }
}

std::string grazing_family_name(double cos_theta) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "grazing |D.N| = %.0e", cos_theta);
    return buf;
}

std::vector<HardCase> hard_cases(std::uint64_t seed, std::size_t rays_per_family) {
    std::vector<HardCase> out;
    const std::size_t n = std::max<std::size_t>(rays_per_family, 16);
    const std::size_t few = std::max<std::size_t>(n / 16, 16);
    std::uint64_t stream = 0;
    auto family = [&](std::string name) -> RayBatch& {
        out.push_back({std::move(name), {}});
        return out.back().rays;
    };
    auto rng_for = [&] { return Rng(mix(seed, ++stream)); };
    constexpr float kMax = std::numeric_limits<float>::max();
    constexpr float kInfF = std::numeric_limits<float>::infinity();

    {  // R = -D up to the formula's |N|^2 - 1; exactly for axis normals and power-of-two |D|.
        auto& b = family("normal incidence D = -N");
        Rng rng = rng_for();
        for (std::size_t i = 0; i < n; ++i) {
            const V3f nf = to_float(rng.unit());
            const int k = std::array{0, 0, -100, -60, 60, 100}[i % 6];
            b.push(neg(std::ldexp(1.0f, k) * nf), nf);
        }
        for (int i = 0; i < 3; ++i)
            for (float s : {1.0f, -1.0f}) b.push(axis(i, -s * 3), axis(i, s));
    }
    {
        auto& b = family("D = +N");
        Rng rng = rng_for();
        for (std::size_t i = 0; i < n; ++i) {
            const V3f nf = to_float(rng.unit());
            b.push(nf, nf);
        }
        for (int i = 0; i < 3; ++i)
            for (float s : {1.0f, -1.0f}) b.push(axis(i, s), axis(i, s));
    }
    {  // R = (D with one component negated), exactly.
        auto& b = family("axis-aligned N");
        Rng rng = rng_for();
        for (std::size_t i = 0; i < n; ++i)
            b.push(to_float(rng.unit()), axis(int(i % 3), i % 6 < 3 ? 1.0f : -1.0f));
    }
    {  // N = normalize(e_k + eps (a, b)): tangential components from 1e-2 down to subnormal.
        auto& b = family("nearly axis-aligned N");
        Rng rng = rng_for();
        const double eps[] = {1e-2, 1e-4, 1e-6, 1e-8, 1e-12, 1e-20, 1e-30, 1e-38, 1e-42};
        for (std::size_t i = 0; i < n; ++i) {
            const double e = eps[i % std::size(eps)];
            const int k = rng.below(3);
            V3d v = rng.unit();
            v = scale(e, v);
            (k == 0 ? v.x : k == 1 ? v.y : v.z) = rng.uniform() < 0.5 ? -1 : 1;
            b.push(to_float(rng.unit()), to_float(unit_of(v)));
        }
    }
    for (auto [name, s] :
         {std::pair{"tiny D |D| = 1e-30", 1e-30}, std::pair{"subnormal D |D| = 1e-40", 1e-40},
          std::pair{"subnormal D |D| = 1e-44", 1e-44}, std::pair{"huge D |D| = 1e30", 1e30},
          std::pair{"near FLT_MAX |D| = 0.999 FLT_MAX", 0.999 * double(kMax)}}) {
        out.push_back({name, random_rays(n, mix(seed, ++stream), s)});
    }
    {  // Denormals preserved: with an axis normal the result is D with one sign flipped, bit for
       // bit.
        auto& b = family("subnormal D, axis-aligned N");
        Rng rng = rng_for();
        for (std::size_t i = 0; i < few; ++i)
            b.push(to_float(scale(1e-40, rng.unit())), axis(int(i % 3), i % 6 < 3 ? 1.0f : -1.0f));
    }
    {  // The guard's edge: largest |D_i| just below, at and just above 2^125, and at FLT_MAX.
        auto& b = family("range guard edge");
        Rng rng = rng_for();
        const float edges[] = {std::nextafter(kGuardThreshold, 0.0f),
                               kGuardThreshold,
                               std::nextafter(kGuardThreshold, kInfF),
                               0x1p126f,
                               std::nextafter(0x1p127f, 0.0f),
                               0x1p127f,
                               kMax};
        for (std::size_t i = 0; i < n; ++i) {
            const float edge = edges[i % std::size(edges)];
            V3f d = to_float(rng.unit());
            if (i % 4 == 1) {
                // All components +-edge and N along D: |2 D.N| = 2 sqrt(3) edge, the largest there
                // is; below 2^128 for every edge under the guard, beyond it for edges above 2^126.2
                // without it.
                for (int k = 0; k < 3; ++k) at(d, k) = std::copysign(edge, get(d, k));
                const V3d dd = static_cast<V3d>(d);
                b.push(d, to_float(scale(rng.uniform() < 0.5 ? -1 : 1, unit_of(dd))));
                continue;
            }
            const int j = scale_largest_to(d, edge);
            b.push(d, i % 4 == 0 ? axis(j, 1.0f) : to_float(rng.unit()));
        }
    }
    {  // Huge D with a subnormal component: the guard's 1/4 loses that component's last bits
        // (harmless: below 2^-147 against ulp(|D|) >= 2^102).
        auto& b = family("huge D with subnormal components");
        // First, cases that always lose bits: D_z / 4 = 0.75 2^-149 rounds to 2^-149, so the kernel
        // returns 4 2^-149 where the formula gives 3 2^-149 (N = e_x leaves R_z = D_z).
        for (float sign : {1.0f, -1.0f}) {
            b.push({0x1p126f, 0, sign * 0x3p-149f}, axis(0, 1.0f));
            b.push({-0x1p125f, sign * 0x5p-149f, 0}, axis(0, -1.0f));
            b.push({0x1.8p127f, 0x1p100f, sign * 0x7p-149f}, axis(1, 1.0f));
        }
        Rng rng = rng_for();
        for (std::size_t i = 0; i < few; ++i) {
            const V3d u = rng.unit();
            V3f d = {float(0x1p126 * u.x), float(0x1p126 * u.y), 0};
            const int tiny = rng.below(3);
            at(d, tiny) = std::ldexp(float(1 + rng.below(7)), -149 + rng.below(30));
            const V3f nf = i % 2 ? to_float(rng.unit()) : axis((tiny + 1 + rng.below(2)) % 3, 1.0f);
            b.push(d, nf);
        }
    }
    {  // f32 and f64 reproduce the formula's scaling by |N|^2; f32-normalize reflects about N/|N|.
        auto& b = family("non-unit N");
        Rng rng = rng_for();
        const double s[] = {0.5, 1 + 0x1p-10, 1 - 1e-3, 2, 1e-20, 1e10, 3e38, 1e-40};
        for (std::size_t i = 0; i < n; ++i)
            b.push(to_float(rng.unit()), to_float(scale(s[i % std::size(s)], rng.unit())));
    }
    {
        auto& b = family("zero N");
        Rng rng = rng_for();
        const V3f zeros[] = {{0, 0, 0}, {-0.0f, -0.0f, -0.0f}, {0, -0.0f, 0}};
        for (std::size_t i = 0; i < few; ++i) b.push(to_float(rng.unit()), zeros[i % 3]);
    }
    {
        auto& b = family("zero D");
        Rng rng = rng_for();
        const V3f zeros[] = {{0, 0, 0}, {-0.0f, 0, -0.0f}};
        for (std::size_t i = 0; i < few; ++i) b.push(zeros[i % 2], to_float(rng.unit()));
    }
    // Every component of D finite (the largest at `largest`) but |D| above `min_length`, and N
    // chosen so that R lies along an axis: R_k = |D| overflows the storage, as correct rounding
    // demands.
    auto overflowing_family = [&](const char* name, double largest, double min_length) {
        auto& b = family(name);
        Rng rng = rng_for();
        while (b.size() < few) {
            const V3d u = rng.unit();
            const double m = std::max({std::fabs(u.x), std::fabs(u.y), std::fabs(u.z)});
            const V3f d = to_float(scale(largest / m, u));
            const V3d dd = static_cast<V3d>(d);
            const double len = std::sqrt(dd.x * dd.x + dd.y * dd.y + dd.z * dd.z);
            if (len < min_length) continue;
            const int k = rng.below(3);
            V3d nn = scale(1 / len, dd);
            (k == 0 ? nn.x : k == 1 ? nn.y : nn.z) -= 1;
            b.push(d, to_float(unit_of(nn)));
        }
    };
    overflowing_family("overflowing R", 0.9 * double(kMax), 1.1 * double(kMax));  // |D| > FLT_MAX
    // §13, §14: the compact variants' own edges. They are ordinary rays for the float variants.
    {  // Half's range: largest |D_i| at 65504 (the largest half), just below 65520 (rounds to it),
       // at 65520 (rounds to Inf) and 2^15; N along that axis (R_j = -D_j) or random.
        auto& b = family("half range edge");
        Rng rng = rng_for();
        const float edges[] = {65504.0f, std::nextafter(kHalfOverflow, 0.0f), kHalfOverflow,
                               32768.0f, 1000.0f};
        for (std::size_t i = 0; i < few; ++i) {
            const float edge = edges[i % std::size(edges)];
            V3f d = to_float(rng.unit());
            const int j = scale_largest_to(d, edge);
            b.push(d, i % 2 ? axis(j, 1.0f) : to_float(rng.unit()));
        }
    }
    // |D_i| < 65504 but |D| > 1.1 * 65520: R_k = |D| is Inf in half, the other components finite.
    overflowing_family("overflowing half R", 60000.0, 1.1 * double(kHalfOverflow));
    // |D| = 2e-5: every component below half's smallest normal (6.1e-5), so a half subnormal.
    out.push_back({"half-subnormal D |D| = 2e-5", random_rays(n, mix(seed, ++stream), 2e-5)});
    {  // With an axis normal R is D with one sign flipped: f16 returns the half-subnormal D
       // exactly.
        auto& b = family("half-subnormal D, axis-aligned N");
        Rng rng = rng_for();
        for (std::size_t i = 0; i < few; ++i)
            b.push(to_float(scale(2e-5, rng.unit())), axis(int(i % 3), i % 6 < 3 ? 1.0f : -1.0f));
    }
    {  // The worst points of the octahedral map, its face centres (+-1, +-1, +-1)/sqrt(3): D, N or
       // both within 1e-3 of one, the other random; and normal incidence there.
        auto& b = family("octahedron face centres");
        Rng rng = rng_for();
        const auto near_centre = [&](double spread) {
            const V3d c = {rng.uniform() < 0.5 ? -1.0 : 1.0, rng.uniform() < 0.5 ? -1.0 : 1.0,
                           rng.uniform() < 0.5 ? -1.0 : 1.0};
            const V3d e = scale(spread, rng.unit());
            return to_float(unit_of({c.x + e.x, c.y + e.y, c.z + e.z}));
        };
        for (std::size_t i = 0; i < n; ++i) {
            const V3f c = near_centre(1e-3);  // one draw after another: a fixed sequence
            const V3f other = i % 4 == 2 ? near_centre(1e-3) : to_float(rng.unit());
            if (i % 4 == 0) b.push(c, other);
            if (i % 4 == 1) b.push(other, c);
            if (i % 4 == 2) b.push(c, other);
            if (i % 4 == 3) {  // D = -N up to 1e-4: D and N in nearby cells
                const V3d e = scale(1e-4, rng.unit()), cd = static_cast<V3d>(c);
                b.push(neg(to_float(unit_of({cd.x + e.x, cd.y + e.y, cd.z + e.z}))), c);
            }
        }
    }
    {  // The octahedral map's seams: the equator z = 0 (the fold), the lower half's x = 0 and y =
       // 0 (where the folded coordinates jump), signed zeros there, and the vertices +-e_k.
        auto& b = family("octahedral seams");
        Rng rng = rng_for();
        const double eps[] = {0.0, 1e-9, 1e-6, 1e-4, 1e-2};
        for (std::size_t i = 0; i < n; ++i) {
            const double e = eps[i % std::size(eps)] * (rng.uniform() < 0.5 ? -1 : 1);
            V3d v = rng.unit();
            const std::size_t kind = (i / std::size(eps)) % 4;
            if (kind == 0) v.z = e;                         // equator
            if (kind == 1) v.x = e, v.z = -std::fabs(v.z);  // lower half, x = 0
            if (kind == 2) v.y = e, v.z = -std::fabs(v.z);  // lower half, y = 0
            if (kind == 3) {                                // a vertex
                v = scale(e, v);
                (i % 3 == 0 ? v.x : i % 3 == 1 ? v.y : v.z) = i % 2 ? -1 : 1;
            }
            V3f d = to_float(unit_of(v));
            if (e == 0 && i % 2 && kind < 3) at(d, kind == 0 ? 2 : kind == 1 ? 0 : 1) = -0.0f;
            b.push(i % 8 < 4 ? d : to_float(rng.unit()), i % 8 < 4 ? to_float(rng.unit()) : d);
        }
    }
    {  // Policy: any Inf or NaN among the six inputs gives NaN in all three components.
        auto& b = family("non-finite input");
        Rng rng = rng_for();
        const float bad[] = {kInfF, -kInfF, std::numeric_limits<float>::quiet_NaN()};
        for (int rep = 0; rep < 8; ++rep) {
            for (int pos = 0; pos < 6; ++pos)
                for (float v : bad) {
                    V3f d = to_float(rng.unit()), nf = to_float(rng.unit());
                    at(pos < 3 ? d : nf, pos % 3) = v;
                    b.push(d, nf);
                }
            const float q = std::numeric_limits<float>::quiet_NaN();
            b.push({q, q, q}, to_float(rng.unit()));
            b.push(to_float(rng.unit()), {kInfF, kInfF, kInfF});
            b.push({kInfF, 0, 0}, {q, 0, 1});
            b.push({0, 0, 0}, {0, 0, kInfF});
            b.push({kMax, kMax, kMax}, {kInfF, 0, 0});
        }
    }
    for (double g : grazing_levels())
        out.push_back({grazing_family_name(g), grazing_rays(n, mix(seed, ++stream), g)});
    return out;
}

}  // namespace bounce::accuracy
