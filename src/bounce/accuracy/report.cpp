// Comparing a kernel's result with the truth of its ray, its properties, and the summary of a
// batch of rays.
#include "bounce/accuracy/accuracy.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "bounce/accuracy/internal.hpp"

namespace bounce::accuracy {

using namespace internal;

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
                      double(pn.z), oct_kernel(t.model, ed, en));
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

}  // namespace bounce::accuracy
