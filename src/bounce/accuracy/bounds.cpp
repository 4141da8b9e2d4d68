// The per-ray error bounds of docs/ACCURACY.md (§3-§7, §13, §14) and the truth of one ray: what
// the kernel must give for it and within what bound.
#include "bounce/accuracy/accuracy.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "bounce/accuracy/internal.hpp"

namespace bounce::accuracy {

using namespace internal;

namespace {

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

}  // namespace bounce::accuracy
