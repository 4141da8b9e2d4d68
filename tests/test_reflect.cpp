// The reflect kernels (kernels/reflect.cl through Reflector), every variant in both layouts: bit
// for bit against the scalar formula in the same precision and order, and against the exact
// reflection within the bounds derived in docs/ACCURACY.md (src/bounce/accuracy.hpp), on seeded
// random rays and on the hard-case families. Every failure prints the seed, the ray and its inputs
// as hex floats.
#include <algorithm>
#include <array>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "bounce/accuracy.hpp"
#include "bounce/check.hpp"
#include "bounce/error.hpp"
#include "bounce/reflect.hpp"
#include "support.hpp"

using namespace bounce;
using namespace bounce::accuracy;

namespace {

// Rays of the bit-exact, accuracy and property batches; of each random hard-case family; of each
// grazing level.
constexpr std::size_t kRandomRays = std::size_t(1) << 20;
constexpr std::size_t kFamilyRays = 4096;
constexpr std::size_t kGrazingRays = std::size_t(1) << 16;
constexpr std::size_t npos = Summary::npos;

std::vector<std::string> variant_names() {
    std::vector<std::string> names;
    for (const auto& v : reflect_variants()) names.emplace_back(v.name);
    return names;
}

std::string seed_text() {
    char buf[128];
    std::snprintf(buf, sizeof buf,
                  "seed 0x%016" PRIx64 " (replay: BOUNCE_TEST_SEED=0x%016" PRIx64 ")", test::seed(),
                  test::seed());
    return buf;
}

const RayBatch& random_batch() {
    static const RayBatch batch = random_rays(kRandomRays, test::seed());
    return batch;
}

const RayBatch& family(const std::string& name) {
    static const std::vector<HardCase> cases = hard_cases(test::seed(), kFamilyRays);
    for (const auto& c : cases)
        if (c.name == name) return c.rays;
    FAIL("no hard-case family named '" << name << "'");
    static const RayBatch none;
    return none;
}

// The grazing batch of level li (|D.N| = grazing_levels()[li]), generated once for all variants.
const RayBatch& grazing_batch(std::size_t li) {
    static std::vector<RayBatch> batches = [] {
        std::vector<RayBatch> v;
        const auto levels = grazing_levels();
        for (std::size_t i = 0; i < levels.size(); ++i)
            v.push_back(grazing_rays(kGrazingRays, test::seed() + 1000 + i, levels[i]));
        return v;
    }();
    return batches.at(li);
}

V3f at(const std::vector<float>& v, std::size_t i) {
    return {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
}

// A Reflector for the variant, or the reason the device cannot run it. A variant without an
// accuracy model fails: its bounds have to be derived before it ships.
struct Setup {
    std::unique_ptr<Reflector> reflector;
    Model model{};
    std::string skip;
};

Setup setup(const std::string& name, ReflectOptions options = {}) {
    Setup s;
    const auto model = model_for(name);
    INFO("variant " << name);
    REQUIRE(model.has_value());
    s.model = *model;
    auto rt = test::runtime();
    if (find_reflect_variant(name).needs_fp64 && !rt->info().fp64) {
        s.skip = "variant " + name + " needs cl_khr_fp64, which " + rt->info().name + " lacks";
        return s;
    }
    s.reflector = std::make_unique<Reflector>(rt, name, options);
    return s;
}

std::vector<float> run(Reflector& r, Layout layout, const RayBatch& b,
                       ReflectStats* stats = nullptr) {
    std::vector<float> out;
    const ReflectStats st = reflect_batch(r, layout, b.d, b.n, out);
    if (stats) *stats = st;
    return out;
}

std::string ray_text(const std::string& what, std::size_t i, const Truth& t, V3f r) {
    std::ostringstream s;
    s << what << ": ray " << i << "\n" << describe(t, r);
    return s.str();
}

// One hard-case family through the kernel, measured ray by ray.
struct FamilyRun {
    std::vector<float> r;
    ReflectStats stats;
    Summary summary;
    std::vector<Truth> truths;
};

FamilyRun run_family(Setup& s, Layout layout, const RayBatch& b) {
    FamilyRun fr;
    fr.r = run(*s.reflector, layout, b, &fr.stats);
    fr.truths.reserve(b.size());
    for (std::size_t i = 0; i < b.size(); ++i) {
        fr.truths.push_back(truth(s.model, b.dir(i), b.normal(i)));
        fr.summary.add(i, fr.truths.back(), compare(fr.truths.back(), at(fr.r, i)));
    }
    return fr;
}

// What every family must satisfy: bit for bit the kernel model, within every per-ray bound, finite
// or not as derived, and ReflectStats counting the non-finite rays.
void check_family(const std::string& name, const FamilyRun& fr) {
    const Summary& s = fr.summary;
    const std::size_t f = s.first_failure();
    INFO(name << ": " << s.rays << " rays, " << seed_text());
    INFO((f == npos ? std::string("no failing ray")
                    : ray_text(std::string("first failure (") + s.first_failure_kind() + ")", f,
                               fr.truths[f], at(fr.r, f))));
    CHECK(s.mismatches == 0);
    CHECK(s.bound_violations == 0);
    CHECK(s.angle_violations == 0);
    CHECK(s.unexpected == 0);
    CHECK(s.wrong_side_safe == 0);
    CHECK(s.headline_exceeded == 0);
    CHECK(fr.stats.non_finite == s.non_finite);
    CHECK(fr.stats.rays == s.rays);
}

const char* layout_text(Layout l) { return l == Layout::aos ? "aos" : "soa"; }

}  // namespace

TEST_CASE("reflect kernels equal the scalar formula bit for bit", "[reflect][kernel][bitexact]") {
    const std::string name = GENERATE(from_range(variant_names()));
    const Layout layout = GENERATE(Layout::aos, Layout::soa);
    Setup s = setup(name);
    if (!s.reflector) {
        WARN("skipped: " << s.skip);
        return;
    }
    const RayBatch& b = random_batch();
    const auto r = run(*s.reflector, layout, b);
    // The reference as reference.hpp writes it: ref::reflect<float>, after ref::normalize<float>
    // for f32-normalize, (float)ref::reflect<double> for f64. Unit D keeps the range guard
    // inactive.
    std::size_t mismatches = 0, first = npos;
    for (std::size_t i = 0; i < b.size(); ++i) {
        if (!same_bits(at(r, i), scalar_reference(s.model, b.dir(i), b.normal(i)))) {
            ++mismatches;
            if (first == npos) first = i;
        }
    }
    INFO(name << " " << layout_text(layout) << ", " << b.size() << " random rays, " << seed_text());
    INFO((first == npos ? std::string("all rays equal")
                        : ray_text("first mismatch", first,
                                   truth(s.model, b.dir(first), b.normal(first)), at(r, first)) +
                              "\nscalar reference = " +
                              hex(scalar_reference(s.model, b.dir(first), b.normal(first)))));
    CHECK(mismatches == 0);
}

TEST_CASE("reflect kernels stay within the derived error bounds", "[reflect][kernel][accuracy]") {
    const std::string name = GENERATE(from_range(variant_names()));
    const Layout layout = GENERATE(Layout::aos, Layout::soa);
    Setup s = setup(name);
    if (!s.reflector) {
        WARN("skipped: " << s.skip);
        return;
    }
    const RayBatch& b = random_batch();
    const auto r = run(*s.reflector, layout, b);
    Summary sum;
    for (std::size_t i = 0; i < b.size(); ++i) {
        const Truth t = truth(s.model, b.dir(i), b.normal(i));
        sum.add(i, t, compare(t, at(r, i)));
    }
    const double bound = component_bound_ulp(s.model), angle_bound = angle_bound_deg(s.model);
    WARN(name << " " << layout_text(layout) << ": max error " << sum.max_err_ulp
              << " ulp(|D|) (bound " << bound << "), mean " << sum.mean_err_ulp()
              << "; largest error / per-ray bound " << sum.max_ratio << "; max angle "
              << sum.max_angle_deg << " deg (bound " << angle_bound << ")");
    const std::size_t f = sum.first_failure();
    INFO(b.size() << " random rays, " << seed_text());
    INFO((f == npos ? std::string("no failing ray")
                    : ray_text(std::string("first failure (") + sum.first_failure_kind() + ")", f,
                               truth(s.model, b.dir(f), b.normal(f)), at(r, f))));
    // Every ray is finite with a unit normal: the headline constants apply to all of them.
    CHECK(sum.measured == b.size());
    CHECK(sum.headline_rays == b.size());
    CHECK(sum.bound_violations == 0);
    CHECK(sum.angle_violations == 0);
    CHECK(sum.headline_exceeded == 0);
    CHECK(sum.max_err_ulp <= bound);
    CHECK(sum.max_angle_deg <= angle_bound);
    CHECK(sum.wrong_side_safe == 0);
    // The per-ray bound is tight (docs/ACCURACY.md §12): on a million rays some ray comes within a
    // factor of two of it. A bound this test could not approach would be a defect of the
    // derivation.
    CHECK(sum.max_ratio > 0.5);
}

TEST_CASE("reflected rays keep the seed's properties", "[reflect][kernel][properties]") {
    const std::string name = GENERATE(from_range(variant_names()));
    const Layout layout = GENERATE(Layout::aos, Layout::soa);
    Setup s = setup(name);
    if (!s.reflector) {
        WARN("skipped: " << s.skip);
        return;
    }
    const RayBatch& b = random_batch();
    const auto r = run(*s.reflector, layout, b);
    RayBatch back;
    back.d = r;
    back.n = b.n;
    const auto r2 = run(*s.reflector, layout, back);  // reflect twice

    std::array<double, Properties::count> max_value{}, max_bound{}, max_ratio{};
    std::array<std::size_t, Properties::count> failures{}, first{};
    std::size_t twice_skipped = 0;
    first.fill(npos);
    for (std::size_t i = 0; i < b.size(); ++i) {
        const Truth t = truth(s.model, b.dir(i), b.normal(i));
        const Properties p = properties(t, at(r, i), at(r2, i));
        twice_skipped += !p.twice_applies;
        for (int k = 0; k < Properties::count; ++k) {
            max_value[k] = std::max(max_value[k], p.value[k]);
            max_bound[k] = std::max(max_bound[k], p.bound[k]);
            max_ratio[k] = std::max(max_ratio[k], p.value[k] / p.bound[k]);
            if (!(p.value[k] <= p.bound[k])) {
                ++failures[k];
                if (first[k] == npos) first[k] = i;
            }
        }
    }
    std::ostringstream table;
    table << name << " " << layout_text(layout)
          << ": property, max measured / max per-ray bound in "
          << "ulp(|D|), largest measured/bound";
    for (int k = 0; k < Properties::count; ++k)
        table << "\n  " << Properties::kNames[k] << ": " << max_value[k] << " / " << max_bound[k]
              << ", " << max_ratio[k];
    WARN(table.str());
    INFO(b.size() << " random rays, " << seed_text());
    for (int k = 0; k < Properties::count; ++k) {
        const std::size_t i = first[k];
        INFO(Properties::kNames[k]
             << ": "
             << (i == npos ? std::string("holds for every ray")
                           : ray_text("first failure", i, truth(s.model, b.dir(i), b.normal(i)),
                                      at(r, i)) +
                                 "\nreflected twice = " + hex(at(r2, i))));
        CHECK(failures[k] == 0);
    }
    // The headline property bounds (docs/ACCURACY.md §6) for the batch's own ||N| - 1|.
    double delta = 0;
    for (std::size_t i = 0; i < b.size(); ++i) {
        const V3l n = static_cast<V3l>(b.normal(i));
        delta =
            std::max(delta, double(std::fabs(std::sqrt(n.x * n.x + n.y * n.y + n.z * n.z) - 1)));
    }
    INFO("||N| - 1| <= " << delta << " = " << delta / kU << " u");
    REQUIRE(delta <= kUnitNormalDelta);
    CHECK(max_value[Properties::tangential] <= tangential_bound_ulp(s.model));
    CHECK(max_value[Properties::normal_flip] <= normal_flip_bound_ulp(s.model, delta));
    CHECK(max_value[Properties::length] <= length_bound_ulp(s.model, delta));
    CHECK(max_value[Properties::twice] <= twice_bound_ulp(s.model, delta));
    CHECK(twice_skipped == 0);
}

TEST_CASE("reflect kernels on the hard cases", "[reflect][kernel][hard]") {
    const std::string name = GENERATE(from_range(variant_names()));
    const Layout layout = GENERATE(Layout::aos, Layout::soa);
    Setup s = setup(name);
    if (!s.reflector) {
        WARN("skipped: " << s.skip);
        return;
    }
    INFO(name << " " << layout_text(layout));
    const bool f32_family = s.model != Model::f64;

    SECTION("grazing incidence: no wrong side above the derived threshold") {
        const double k = grazing_threshold_ulp(s.model);
        std::ostringstream table;
        table << name << " " << layout_text(layout) << ", " << kGrazingRays
              << " rays a level, unit N.\nwrong side: sign(R.N) == sign(D.N) or R.N = 0; "
              << "threshold |D.N| > " << k << " ulp(|D|)\n"
              << "level  measured |D.N|        below per-ray   wrong side      max |D.N|/ulp\n"
              << "                             threshold                       when wrong";
        const auto levels = grazing_levels();
        for (std::size_t li = 0; li < levels.size(); ++li) {
            const double g = levels[li];
            const RayBatch& b = grazing_batch(li);
            const FamilyRun fr = run_family(s, layout, b);
            check_family(grazing_family_name(g), fr);
            // Above the headline threshold, literally as docs/ACCURACY.md §8 states it:
            // sign(r.N) = -sign(D.N).
            std::size_t literal = 0, first_literal = npos, inconsistent = 0;
            double lo = 1, hi = 0, worst_wrong = 0;
            for (std::size_t i = 0; i < b.size(); ++i) {
                const Truth& t = fr.truths[i];
                const V3l D = static_cast<V3l>(t.d), N = static_cast<V3l>(t.n),
                          R = static_cast<V3l>(at(fr.r, i));
                const long double dn = D.x * N.x + D.y * N.y + D.z * N.z;
                const long double rn = R.x * N.x + R.y * N.y + R.z * N.z;
                lo = std::min(lo, double(std::fabs(dn)));
                hi = std::max(hi, double(std::fabs(dn)));
                if (!((rn > 0 && dn < 0) || (rn < 0 && dn > 0)))
                    worst_wrong = std::max(worst_wrong, double(std::fabs(t.d_along) / t.ulp_d));
                if (std::fabs(t.d_along) > k * t.ulp_d) {
                    inconsistent +=
                        !t.grazing_safe;  // the per-ray threshold never exceeds the headline
                    if (!((rn > 0 && dn < 0) || (rn < 0 && dn > 0))) {
                        ++literal;
                        if (first_literal == npos) first_literal = i;
                    }
                }
            }
            INFO(grazing_family_name(g) << ", " << seed_text());
            INFO((first_literal == npos
                      ? std::string("none on the wrong side above the threshold")
                      : ray_text("wrong side above the threshold", first_literal,
                                 fr.truths[first_literal], at(fr.r, first_literal))));
            CHECK(literal == 0);
            CHECK(inconsistent == 0);
            // Well above the threshold (1e-6 > 9 ulp(|D|) for |D| ~ 1) every ray is safe.
            if (g >= 1e-6) CHECK(fr.summary.grazing_rays == 0);
            char row[200];
            std::snprintf(
                row, sizeof row, "\n%5.0e  [%.2e, %.2e]  %5zu %6.2f%%  %5zu %7.3f%%  %.3f", g, lo,
                hi, fr.summary.grazing_rays,
                100.0 * double(fr.summary.grazing_rays) / double(b.size()), fr.summary.wrong_side,
                100.0 * double(fr.summary.wrong_side) / double(b.size()), worst_wrong);
            table << row;
        }
        WARN(table.str());
    }

    SECTION("normal incidence: R = -D") {
        for (const std::string fam : {"normal incidence D = -N", "D = +N"}) {
            const RayBatch& b = family(fam);
            const FamilyRun fr = run_family(s, layout, b);
            check_family(fam, fr);
            // |r + D| <= |r - R_exact| + |R_exact + D|, the second term the formula's 2(|N|^2 -
            // 1)(D.N)N.
            std::size_t bad = 0, first = npos, axis_bad = 0;
            for (std::size_t i = 0; i < b.size(); ++i) {
                const Truth& t = fr.truths[i];
                const V3l R = static_cast<V3l>(at(fr.r, i)), D = static_cast<V3l>(t.d);
                const V3l sum = {R.x + D.x, R.y + D.y, R.z + D.z},
                          ex = {t.exact.x + D.x, t.exact.y + D.y, t.exact.z + D.z};
                const long double value = std::sqrt(sum.x * sum.x + sum.y * sum.y + sum.z * sum.z);
                const long double allowed = t.bound.vector +
                                            std::sqrt(ex.x * ex.x + ex.y * ex.y + ex.z * ex.z) +
                                            kSlack * t.ulp_d;
                if (!(value <= allowed) && first == npos) first = i;
                bad += !(value <= allowed);
                // Axis normals are exact: R = -D (in value: a zero component of D comes back +0,
                // 6*0 + 0 in round to nearest, where -D has -0).
                const V3f n = t.n, rv = at(fr.r, i);
                const bool axis =
                    (n.x == 0) + (n.y == 0) + (n.z == 0) == 2 && std::fabs(n.x + n.y + n.z) == 1.0f;
                if (axis) axis_bad += !(rv.x == -t.d.x && rv.y == -t.d.y && rv.z == -t.d.z);
            }
            INFO(fam << ", " << seed_text());
            INFO((first == npos ? std::string("R = -D within bound for every ray")
                                : ray_text("R != -D", first, fr.truths[first], at(fr.r, first))));
            CHECK(bad == 0);
            CHECK(axis_bad == 0);
        }
    }

    SECTION("axis-aligned and nearly axis-aligned normals") {
        const RayBatch& b = family("axis-aligned N");
        const FamilyRun fr = run_family(s, layout, b);
        check_family("axis-aligned N", fr);
        // With N = +-e_k every operation is exact: R is D with component k negated, error 0.
        CHECK(fr.summary.max_err_ulp == 0);
        check_family("nearly axis-aligned N",
                     run_family(s, layout, family("nearly axis-aligned N")));
    }

    SECTION("tiny and subnormal D: denormals are kept") {
        for (const std::string fam :
             {"tiny D |D| = 1e-30", "subnormal D |D| = 1e-40", "subnormal D |D| = 1e-44"})
            check_family(fam, run_family(s, layout, family(fam)));
        // An axis normal makes R exact: a device that flushed denormals would return zeros here.
        const std::string fam = "subnormal D, axis-aligned N";
        const RayBatch& b = family(fam);
        const FamilyRun fr = run_family(s, layout, b);
        check_family(fam, fr);
        CHECK(fr.summary.max_err_ulp == 0);
        std::size_t subnormal_out = 0;
        for (float x : fr.r) subnormal_out += std::fpclassify(x) == FP_SUBNORMAL;
        CHECK(subnormal_out > b.size());
    }

    SECTION("huge D, near FLT_MAX and the range guard") {
        for (const std::string fam : {"huge D |D| = 1e30", "range guard edge"})
            check_family(fam, run_family(s, layout, family(fam)));
        // Near FLT_MAX, 2(D.N) overflows float for |cos| > 1/2: the unguarded formula returns Inf
        // or NaN, the kernel (f32 variants: the guard; f64: double range) a finite R within its
        // bound.
        const std::string fam = "near FLT_MAX |D| = 0.999 FLT_MAX";
        const RayBatch& b = family(fam);
        const FamilyRun fr = run_family(s, layout, b);
        check_family(fam, fr);
        CHECK(fr.summary.non_finite == 0);
        std::size_t unguarded_overflow = 0;
        for (std::size_t i = 0; i < b.size(); ++i)
            unguarded_overflow += !ref::finite(scalar_reference(s.model, b.dir(i), b.normal(i)));
        if (f32_family)
            CHECK(unguarded_overflow > b.size() / 4);
        else
            CHECK(unguarded_overflow == 0);
        // Huge D with subnormal components: the guard's 1/4 drops their last bits, so the kernel
        // differs from the unguarded formula there, by less than 2^-146 (ulp(|D|) > 2^100).
        const std::string sub = "huge D with subnormal components";
        const RayBatch& hb = family(sub);
        const FamilyRun hr = run_family(s, layout, hb);
        check_family(sub, hr);
        std::size_t differs = 0;
        for (std::size_t i = 0; i < hb.size(); ++i)
            differs += !same_bits(at(hr.r, i), scalar_reference(s.model, hb.dir(i), hb.normal(i)));
        if (f32_family)
            CHECK(differs > 0);
        else
            CHECK(differs == 0);
    }

    SECTION("non-unit normals") {
        const std::string fam = "non-unit N";
        const RayBatch& b = family(fam);
        const FamilyRun fr = run_family(s, layout, b);
        check_family(fam, fr);  // f32, f64: the formula bit for bit; f32-normalize: the true mirror
        RayBatch back;
        back.d = fr.r;
        back.n = b.n;
        const auto r2 = run(*s.reflector, layout, back);
        std::size_t bad = 0, first = npos, far_from_mirror = 0, strongly_non_unit = 0;
        for (std::size_t i = 0; i < b.size(); ++i) {
            const Truth& t = fr.truths[i];
            if (t.expect != Expect::finite)
                continue;  // |N| = 3e38: the formula overflows (f32, f64)
            const Properties p = properties(t, at(fr.r, i), at(r2, i));
            if (!p.ok() && first == npos) first = i;
            bad += !p.ok();
            // The formula's wrong scaling, reproduced: for |N| = 2 or 1/2 it differs from the
            // mirror about N/|N| by 2|D.m| ||N|^2 - 1| >= 0.15 |D| when |D.m| > 0.1 |D|.
            const V3l N = static_cast<V3l>(t.n);
            const long double len = std::sqrt(N.x * N.x + N.y * N.y + N.z * N.z);
            if ((std::fabs(len - 2) < 1e-3L || std::fabs(len - 0.5L) < 1e-3L) &&
                std::fabs(t.d_along) > 0.1L * t.len_d) {
                ++strongly_non_unit;
                const V3l mirror = exact_reflect(Model::f32_normalize, t.d, t.n);
                const V3l r = static_cast<V3l>(at(fr.r, i));
                const V3l e = {r.x - mirror.x, r.y - mirror.y, r.z - mirror.z};
                far_from_mirror += std::sqrt(e.x * e.x + e.y * e.y + e.z * e.z) > 0.01L * t.len_d;
            }
        }
        INFO(fam << ", " << seed_text());
        INFO((first == npos
                  ? std::string("properties hold")
                  : ray_text("a property fails", first, fr.truths[first], at(fr.r, first))));
        CHECK(bad == 0);
        REQUIRE(strongly_non_unit > 0);
        if (s.model == Model::f32_normalize)
            CHECK(far_from_mirror == 0);
        else
            CHECK(far_from_mirror == strongly_non_unit);
    }

    SECTION("zero normal") {
        const std::string fam = "zero N";
        const RayBatch& b = family(fam);
        const FamilyRun fr = run_family(s, layout, b);
        check_family(fam, fr);
        if (s.model == Model::f32_normalize) {
            // No mirror without a normal: 0 * Inf = NaN in every component, counted as non-finite.
            CHECK(fr.stats.non_finite == b.size());
            for (std::size_t i = 0; i < b.size(); ++i) {
                const V3f r = at(fr.r, i);
                CHECK((std::isnan(r.x) && std::isnan(r.y) && std::isnan(r.z)));
            }
        } else {
            // The formula with N = 0 is D, bit for bit.
            std::size_t differ = 0;
            for (std::size_t i = 0; i < b.size(); ++i) differ += !same_bits(at(fr.r, i), b.dir(i));
            CHECK(differ == 0);
            CHECK(fr.stats.non_finite == 0);
        }
    }

    SECTION("zero direction") {
        const FamilyRun fr = run_family(s, layout, family("zero D"));
        check_family("zero D", fr);
        CHECK(fr.summary.max_err_ulp == 0);
    }

    SECTION("result beyond FLT_MAX overflows") {
        const std::string fam = "overflowing R";
        const FamilyRun fr = run_family(s, layout, family(fam));
        check_family(fam, fr);
        CHECK(fr.summary.expected_non_finite == fr.summary.rays);
        CHECK(fr.stats.non_finite == fr.summary.rays);
    }

    SECTION("NaN and Inf inputs give NaN in every component") {
        const std::string fam = "non-finite input";
        const RayBatch& b = family(fam);
        const FamilyRun fr = run_family(s, layout, b);
        check_family(fam, fr);
        CHECK(fr.stats.non_finite == b.size());
        std::size_t not_nan = 0;
        for (float x : fr.r) not_nan += !std::isnan(x);
        CHECK(not_nan == 0);
    }
}

TEST_CASE("chunked streaming gives the bits of one launch", "[reflect][chunking]") {
    const std::string name = GENERATE(from_range(variant_names()));
    const Layout layout = GENERATE(Layout::aos, Layout::soa);
    constexpr std::size_t chunk = 1000;
    Setup one = setup(name);
    if (!one.reflector) {
        WARN("skipped: " << one.skip);
        return;
    }
    // 3 chunks and 5 rays, every 97th ray with a NaN input so that non-finite counting crosses
    // chunks.
    RayBatch b;
    const RayBatch& src = random_batch();
    for (std::size_t i = 0; i < 3 * chunk + 5; ++i) {
        V3f d = src.dir(i);
        if (i % 97 == 13) d.y = std::numeric_limits<float>::quiet_NaN();
        b.push(d, src.normal(i));
    }
    ReflectStats whole_stats;
    const auto whole = run(*one.reflector, layout, b, &whole_stats);
    REQUIRE(whole_stats.chunks == 1);
    for (std::size_t i = 0; i < b.size(); ++i)
        REQUIRE(same_bits(at(whole, i), kernel_model(one.model, b.dir(i), b.normal(i))));

    const auto prefix = [&](std::size_t n) {
        RayBatch p;
        p.d.assign(b.d.begin(), b.d.begin() + std::ptrdiff_t(3 * n));
        p.n.assign(b.n.begin(), b.n.begin() + std::ptrdiff_t(3 * n));
        return p;
    };
    const auto same_prefix = [&](const std::vector<float>& r, std::size_t n) {
        std::size_t differ = 0;
        for (std::size_t i = 0; i < n; ++i) differ += !same_bits(at(r, i), at(whole, i));
        return differ;
    };
    const auto nan_rays = [&](std::size_t n) {
        std::size_t c = 0;
        for (std::size_t i = 0; i < n; ++i) c += i % 97 == 13;
        return c;
    };
    Setup chunked = setup(name, ReflectOptions{chunk, 256});
    for (std::size_t n : {std::size_t(0), std::size_t(1), std::size_t(7), chunk - 1, chunk,
                          chunk + 1, 3 * chunk + 5}) {
        INFO(name << " " << layout_text(layout) << ", " << n << " rays in chunks of " << chunk);
        ReflectStats st;
        const auto r = run(*chunked.reflector, layout, prefix(n), &st);
        CHECK(st.rays == n);
        CHECK(st.chunks == (n + chunk - 1) / chunk);
        CHECK(st.non_finite == nan_rays(n));
        CHECK(same_prefix(r, n) == 0);
    }
    // Work-group sizes that do not divide the chunk or the batch: the remainder runs as a tail
    // launch. And chunks copied through device buffers whatever the alignment of the caller's.
    for (ReflectOptions o : {ReflectOptions{chunk, 96}, ReflectOptions{chunk, 7},
                             ReflectOptions{std::size_t(1) << 20, 100}, ReflectOptions{333, 64},
                             ReflectOptions{chunk, 256, false}}) {
        INFO(name << " " << layout_text(layout) << ", chunks of " << o.chunk_rays
                  << ", work-groups of " << o.local_size << (o.zero_copy ? "" : ", copied"));
        Setup odd = setup(name, o);
        ReflectStats st;
        const auto r = run(*odd.reflector, layout, b, &st);
        CHECK(st.non_finite == nan_rays(b.size()));
        CHECK(same_prefix(r, b.size()) == 0);
    }
}

TEST_CASE("reflect rejects misuse of the C++ API with bad_input", "[reflect][api]") {
    const auto exit_of = [](auto&& f) {
        try {
            f();
        } catch (const Error& e) {
            return e.code();
        }
        return Exit::ok;
    };
    auto rt = test::runtime();
    Reflector r(rt, "f32");
    std::vector<float> d(9, 0.5f), n(9, 0.0f), o(9), n6(6), o12(12), d10(10), n10(10), o10(10);
    CHECK(exit_of([&] { r.reflect(d, n6, o); }) == Exit::bad_input);       // normals shorter
    CHECK(exit_of([&] { r.reflect(d, n, o12); }) == Exit::bad_input);      // output longer
    CHECK(exit_of([&] { r.reflect(d10, n10, o10); }) == Exit::bad_input);  // not a multiple of 3
    std::vector<float> buf(12);
    CHECK(exit_of([&] {
              r.reflect(std::span<const float>(buf.data(), 9), n,
                        std::span<float>(buf.data() + 3, 9));
          }) == Exit::bad_input);  // output overlaps the input in part

    std::vector<float> p3(3), p4(4);
    const ConstPlanes in3{p3, p3, p3}, in_mixed{p3, p4, p3};
    CHECK(exit_of([&] { r.reflect(in_mixed, in3, Planes{p3, p3, p3}); }) == Exit::bad_input);
    CHECK(exit_of([&] { r.reflect(in3, in3, Planes{p3, p4, p3}); }) == Exit::bad_input);

    CHECK(exit_of([&] { Reflector(rt, "no-such-variant"); }) == Exit::bad_input);
    CHECK(exit_of([&] { Reflector(rt, "f32", ReflectOptions{0, 256}); }) == Exit::bad_input);
    CHECK(exit_of([&] { Reflector(rt, "f32", ReflectOptions{1000, 0}); }) == Exit::bad_input);
    std::vector<float> out;
    CHECK(exit_of([&] { reflect_batch(r, Layout::soa, d10, n10, out); }) == Exit::bad_input);

    // In place (out is the very span of dirs) is allowed and gives the formula's bits.
    for (int i = 0; i < 3; ++i) n[3 * i + i] = 1;
    std::vector<float> inplace = d;
    CHECK(exit_of([&] { r.reflect(inplace, n, inplace); }) == Exit::ok);
    for (std::size_t i = 0; i < 3; ++i)
        CHECK(same_bits(V3f{inplace[3 * i], inplace[3 * i + 1], inplace[3 * i + 2]},
                        scalar_reference(Model::f32, V3f{d[3 * i], d[3 * i + 1], d[3 * i + 2]},
                                         V3f{n[3 * i], n[3 * i + 1], n[3 * i + 2]})));
}

TEST_CASE("bounce check passes and reports every variant and layout", "[reflect][check]") {
    CheckOptions o;
    o.rays = 1 << 14;
    o.rays_per_family = 256;
    o.seed = test::seed();
    const CheckReport report = run_check(*test::runtime(), o);
    std::ostringstream table;
    print_check_report(table, report);
    WARN(table.str());
    CHECK(report.rows.size() == 2 * reflect_variants().size());
    for (const auto& row : report.rows) {
        INFO(row.variant << " " << layout_text(row.layout)
                         << (row.skipped ? " skipped: " + row.skip_reason : ""));
        if (row.skipped) continue;
        CHECK(row.pass);
        CHECK(row.rays == report.random_rays + report.hard_rays);
        CHECK(row.summary.expected_non_finite > 0);
        CHECK(row.non_finite_ok);
    }
    CHECK(report.pass());
}
