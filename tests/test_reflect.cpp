// The reflect kernels (kernels/reflect.cl through Reflector), every variant in every layout it
// supports: bit for bit against the scalar formula in the same precision and order (for the compact
// variants f16 and oct32, the whole float-API round trip: encode, kernel, decode), and against the
// exact reflection within the bounds derived in docs/ACCURACY.md (src/bounce/accuracy/accuracy.hpp), on
// seeded random rays and on the hard-case families; the compact codecs and the stored-data
// overloads against their scalar definitions. Every failure prints the seed, the ray and its
// inputs as hex floats.
#include <algorithm>
#include <array>
#include <bit>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "bounce/accuracy/accuracy.hpp"
#include "bounce/accuracy/check.hpp"
#include "bounce/core/error.hpp"
#include "bounce/reflect/reflect.hpp"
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

// Every (variant, layout) pair that exists: oct32 has no SoA form (reflect.hpp's supports()).
struct Case {
    std::string name;
    Layout layout;
};
std::vector<Case> cases() {
    std::vector<Case> out;
    for (const auto& v : reflect_variants())
        for (Layout l : {Layout::aos, Layout::soa})
            if (supports(v, l)) out.push_back({std::string(v.name), l});
    return out;
}

using bounce::test::seed_text;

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

// The grazing batch of level |D.N| = g, generated once for all variants: seed + 1000 + the level's
// index in grazing_levels() followed by the compact variants' further levels.
const RayBatch& grazing_batch(double g) {
    static std::map<double, RayBatch> batches;
    static const std::vector<double> all = [] {
        std::vector<double> v = grazing_levels();
        for (Model m : {Model::f16, Model::oct32})
            for (double x : grazing_levels(m))
                if (std::find(v.begin(), v.end(), x) == v.end()) v.push_back(x);
        return v;
    }();
    auto it = batches.find(g);
    if (it == batches.end()) {
        const auto k = std::size_t(std::find(all.begin(), all.end(), g) - all.begin());
        it = batches.emplace(g, grazing_rays(kGrazingRays, test::seed() + 1000 + k, g)).first;
    }
    return it->second;
}

V3f at(const std::vector<float>& v, std::size_t i) {
    return {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
}

// D as the variant stores it, read back: itself, rounded to half (f16), or the unit vector of its
// octahedral word (oct32).
V3f stored(Model model, V3f d) {
    return model == Model::f16 ? half_round_trip(d) : is_oct(model) ? oct_round_trip(d) : d;
}
bool compact(Model model) { return model == Model::f16 || is_oct(model); }

// Rays of an axis-normal batch (N = +-e_k) whose R is not D as stored with component k negated, in
// value: with an axis normal every operation is exact (a zero component of D may come back +0,
// -s*0 + -0 = +0 in round to nearest); the first such ray in `first`.
std::size_t not_negated_stored(Model model, const RayBatch& b, const std::vector<float>& r,
                               std::size_t& first) {
    std::size_t differ = 0;
    first = npos;
    for (std::size_t i = 0; i < b.size(); ++i) {
        V3f want = stored(model, b.dir(i));
        const int k = b.normal(i).x != 0 ? 0 : b.normal(i).y != 0 ? 1 : 2;
        (k == 0 ? want.x : k == 1 ? want.y : want.z) *= -1;
        const V3f got = at(r, i);
        if (!(got.x == want.x && got.y == want.y && got.z == want.z)) {
            ++differ;
            if (first == npos) first = i;
        }
    }
    return differ;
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

// Variant c.name in layout c.layout on the shared random batch; nothing (after a WARN with the
// reason) where the device cannot build the variant (f64 without cl_khr_fp64).
struct RandomRun {
    Setup s;
    std::vector<float> r;
};
std::optional<RandomRun> run_random(const Case& c) {
    RandomRun ran{setup(c.name), {}};
    if (!ran.s.reflector) {
        WARN("skipped: " << ran.s.skip);
        return std::nullopt;
    }
    ran.r = run(*ran.s.reflector, c.layout, random_batch());
    return ran;
}

}  // namespace

TEST_CASE("reflect kernels equal the scalar formula bit for bit", "[reflect][kernel][bitexact]") {
    const Case c = GENERATE(from_range(cases()));
    auto ran = run_random(c);
    if (!ran) return;
    const std::string& name = c.name;
    const Layout layout = c.layout;
    Setup& s = ran->s;
    const RayBatch& b = random_batch();
    const std::vector<float>& r = ran->r;
    // The reference as reference.hpp writes it: ref::reflect<float>, after ref::normalize<float>
    // for f32-normalize, (float)ref::reflect<double> for f64; for f16 and oct32 the float API's
    // round trip through the host codecs and the kernel's arithmetic (docs/ACCURACY.md §13, §14).
    // Unit D keeps the range guard inactive.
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
    const Case c = GENERATE(from_range(cases()));
    auto ran = run_random(c);
    if (!ran) return;
    const std::string& name = c.name;
    const Layout layout = c.layout;
    Setup& s = ran->s;
    const RayBatch& b = random_batch();
    const std::vector<float>& r = ran->r;
    Summary sum;
    for (std::size_t i = 0; i < b.size(); ++i) {
        const Truth t = truth(s.model, b.dir(i), b.normal(i));
        sum.add(i, t, compare(t, at(r, i)));
    }
    const double bound = component_bound_ulp(s.model), angle_bound = angle_bound_deg(s.model);
    WARN(name << " " << layout_text(layout) << ": max error " << sum.max_err_ulp << " "
              << error_unit(s.model) << " (bound " << bound << "), mean " << sum.mean_err_ulp()
              << "; largest error / per-ray bound " << sum.max_ratio << "; max angle "
              << sum.max_angle_deg << " deg (bound " << angle_bound << "), mean "
              << sum.mean_angle_deg() << ", largest angle / per-ray bound " << sum.max_angle_ratio
              << (s.model == Model::oct32 ? "; the issue's target is 0.01 deg, which the derived "
                                            "worst case exceeds (docs/ACCURACY.md §14)"
                  : s.model == Model::oct32_precise
                      ? "; the issue's target is 0.01 deg, which the derived worst case meets "
                        "(docs/ACCURACY.md §14)"
                      : ""));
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
    // derivation. oct32 is bounded by its angle (its component bound is the angle's chord, which
    // an error along one axis alone reaches); the compact variants' angle bounds are tight too.
    if (!is_oct(s.model)) CHECK(sum.max_ratio > 0.5);
    if (compact(s.model)) CHECK(sum.max_angle_ratio > 0.5);
}

TEST_CASE("reflected rays keep the seed's properties", "[reflect][kernel][properties]") {
    const Case c = GENERATE(from_range(cases()));
    auto ran = run_random(c);
    if (!ran) return;
    const std::string& name = c.name;
    const Layout layout = c.layout;
    Setup& s = ran->s;
    const RayBatch& b = random_batch();
    const std::vector<float>& r = ran->r;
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
          << ": property, max measured / max per-ray bound in " << error_unit(s.model)
          << ", largest measured/bound";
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
    const Case c = GENERATE(from_range(cases()));
    const std::string& name = c.name;
    const Layout layout = c.layout;
    Setup s = setup(name);
    if (!s.reflector) {
        WARN("skipped: " << s.skip);
        return;
    }
    INFO(name << " " << layout_text(layout));
    const bool float_storage = !compact(s.model);
    const bool f32_family = float_storage && s.model != Model::f64;
    const bool f16 = s.model == Model::f16, oct32 = is_oct(s.model);
    // Every ray is in every variant's contract: oct32's host encoder has a policy for any input
    // (docs/ACCURACY.md §14).
    const auto inside_all = [&](const FamilyRun& fr) { CHECK(fr.summary.outside_contract == 0); };
    // Every ray NaN in all three components and counted (f16: a component beyond half's range is
    // Inf in storage, §13).
    const auto all_nan = [&](const FamilyRun& fr) {
        CHECK(fr.stats.non_finite == fr.summary.rays);
        std::size_t not_nan = 0;
        for (float x : fr.r) not_nan += !std::isnan(x);
        CHECK(not_nan == 0);
    };

    SECTION("grazing incidence: no wrong side above the derived threshold") {
        const double k = grazing_threshold_ulp(s.model);
        std::ostringstream table;
        table << name << " " << layout_text(layout) << ", " << kGrazingRays
              << " rays a level, unit N.\nwrong side: sign(R.N) == sign(D.N) or R.N = 0; "
              << "threshold |D.N| > " << k << " " << error_unit(s.model) << "\n"
              << "level  measured |D.N|        below per-ray   wrong side      max |D.N|/unit\n"
              << "                             threshold                       when wrong";
        // The unit at |D| ~ 1 (the grazing rays' D, within 2^-20 of unit length): ulp(1), ulp_h(1).
        const double unit_at_one = f16 ? 0x1p-10 : 0x1p-23;
        for (const double g : grazing_levels(s.model)) {
            const RayBatch& b = grazing_batch(g);
            const FamilyRun fr = run_family(s, layout, b);
            check_family(grazing_family_name(g), fr);
            inside_all(fr);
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
            // Well above the threshold every ray is safe: for the float variants 1e-6 > 9 ulp(|D|)
            // at |D| ~ 1; for the compact ones a level whose smallest |D.N| (2^-5 below it) clears
            // the headline threshold at |D| ~ 1.
            const bool above = float_storage ? g >= 1e-6 : g * (1 - 0x1p-5) > k * unit_at_one;
            if (above) CHECK(fr.summary.grazing_rays == 0);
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
            inside_all(fr);
            // |r + D| <= |r - R_exact| + |R_exact + D|, the second term the formula's 2(|N|^2 -
            // 1)(D.N)N (D/|D| for oct32, whose R_exact is -D/|D| here).
            std::size_t bad = 0, first = npos, axis_bad = 0;
            for (std::size_t i = 0; i < b.size(); ++i) {
                const Truth& t = fr.truths[i];
                if (t.expect != Expect::finite) continue;  // f16: 2^60 D is beyond half's range
                const V3l R = static_cast<V3l>(at(fr.r, i)), D = t.d_ref;
                const V3l sum = {R.x + D.x, R.y + D.y, R.z + D.z},
                          ex = {t.exact.x + D.x, t.exact.y + D.y, t.exact.z + D.z};
                const long double value = std::sqrt(sum.x * sum.x + sum.y * sum.y + sum.z * sum.z);
                const long double allowed = t.bound.vector +
                                            std::sqrt(ex.x * ex.x + ex.y * ex.y + ex.z * ex.z) +
                                            kSlack * t.ulp_d;
                if (!(value <= allowed) && first == npos) first = i;
                bad += !(value <= allowed);
                // Axis normals are exact: R = -D as stored (in value: a zero component of D comes
                // back +0, 6*0 + 0 in round to nearest, where -D has -0).
                const V3f n = t.n, rv = at(fr.r, i), ds = stored(s.model, t.d);
                const bool axis =
                    (n.x == 0) + (n.y == 0) + (n.z == 0) == 2 && std::fabs(n.x + n.y + n.z) == 1.0f;
                if (axis) axis_bad += !(rv.x == -ds.x && rv.y == -ds.y && rv.z == -ds.z);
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
        inside_all(fr);
        // With N = +-e_k every operation is exact: R is D as stored with component k negated (error
        // 0 for float storage; for f16 and oct32 the error is D's quantization alone).
        std::size_t first = npos;
        const std::size_t differ = not_negated_stored(s.model, b, fr.r, first);
        INFO((first == npos ? std::string("R = D with one component negated, every ray")
                            : ray_text("R is not D with one component negated", first,
                                       fr.truths[first], at(fr.r, first))));
        CHECK(differ == 0);
        if (float_storage) CHECK(fr.summary.max_err_ulp == 0);
        const FamilyRun near = run_family(s, layout, family("nearly axis-aligned N"));
        check_family("nearly axis-aligned N", near);
        inside_all(near);
    }

    SECTION("tiny and subnormal D: denormals are kept") {
        for (const std::string fam :
             {"tiny D |D| = 1e-30", "subnormal D |D| = 1e-40", "subnormal D |D| = 1e-44"}) {
            const FamilyRun fr = run_family(s, layout, family(fam));
            check_family(fam, fr);
            if (f16) {  // below half's smallest subnormal (6e-8): D and R are zero in storage
                std::size_t nonzero = 0;
                for (float x : fr.r) nonzero += x != 0;
                CHECK(nonzero == 0);
            }
            // oct32 prescales any finite nonzero vector: a direction like any other (§14).
            inside_all(fr);
            if (oct32) CHECK(fr.stats.non_finite == 0);
        }
        // An axis normal makes R exact: a device that flushed denormals would return zeros here.
        // Float storage with float subnormals, f16 with half subnormals (|D| = 2e-5 < 6.1e-5).
        for (const std::string fam : {"subnormal D, axis-aligned N", "half-subnormal D |D| = 2e-5",
                                      "half-subnormal D, axis-aligned N"}) {
            const RayBatch& b = family(fam);
            const FamilyRun fr = run_family(s, layout, b);
            check_family(fam, fr);
            inside_all(fr);
            if (oct32) CHECK(fr.stats.non_finite == 0);
            const bool exact = (fam == "subnormal D, axis-aligned N" && float_storage) ||
                               (fam == "half-subnormal D, axis-aligned N" && !oct32);
            if (!exact) continue;
            std::size_t first = npos;
            CHECK(not_negated_stored(s.model, b, fr.r, first) == 0);
            if (float_storage) CHECK(fr.summary.max_err_ulp == 0);
            // Float subnormals from float storage, half subnormals (below 2^-14) from f16.
            const bool half_family = fam != "subnormal D, axis-aligned N";
            if (half_family && !f16) continue;
            std::size_t subnormal_out = 0;
            for (float x : fr.r)
                subnormal_out += half_family ? (x != 0 && std::fabs(x) < 0x1p-14f)
                                             : std::fpclassify(x) == FP_SUBNORMAL;
            CHECK(subnormal_out > b.size());
        }
    }

    SECTION("huge D, near FLT_MAX and the range guard") {
        for (const std::string fam : {"huge D |D| = 1e30", "range guard edge"}) {
            const FamilyRun fr = run_family(s, layout, family(fam));
            check_family(fam, fr);
            if (f16) all_nan(fr);
            inside_all(fr);
            if (oct32) CHECK(fr.stats.non_finite == 0);
        }
        // Near FLT_MAX, 2(D.N) overflows float for |cos| > 1/2: the unguarded formula returns Inf
        // or NaN, the kernel (f32 variants: the guard; f64: double range) a finite R within its
        // bound. f16: beyond half's range, NaN. oct32: a direction like any other (prescaled, so
        // that its 1-norm does not overflow float).
        const std::string fam = "near FLT_MAX |D| = 0.999 FLT_MAX";
        const RayBatch& b = family(fam);
        const FamilyRun fr = run_family(s, layout, b);
        check_family(fam, fr);
        if (f16) all_nan(fr);
        if (!f16) CHECK(fr.summary.non_finite == 0);
        inside_all(fr);
        std::size_t unguarded_overflow = 0;
        for (std::size_t i = 0; i < b.size(); ++i)
            unguarded_overflow += !ref::finite(scalar_reference(s.model, b.dir(i), b.normal(i)));
        if (f32_family)
            CHECK(unguarded_overflow > b.size() / 4);
        else if (s.model == Model::f64)
            CHECK(unguarded_overflow == 0);
        // Huge D with subnormal components: the guard's 1/4 drops their last bits, so the kernel
        // differs from the unguarded formula there, by less than 2^-146 (ulp(|D|) > 2^100).
        const std::string sub = "huge D with subnormal components";
        const RayBatch& hb = family(sub);
        const FamilyRun hr = run_family(s, layout, hb);
        check_family(sub, hr);
        if (f16) all_nan(hr);
        if (oct32) inside_all(hr);
        std::size_t differs = 0;
        for (std::size_t i = 0; i < hb.size(); ++i)
            differs += !same_bits(at(hr.r, i), scalar_reference(s.model, hb.dir(i), hb.normal(i)));
        if (f32_family)
            CHECK(differs > 0);
        else if (!f16)
            CHECK(differs == 0);
    }

    SECTION("half's range: overflow to Inf, NaN beyond it") {
        const FamilyRun edge = run_family(s, layout, family("half range edge"));
        check_family("half range edge", edge);
        inside_all(edge);
        // Every |D_i| < 65504 but |D| > 1.1 * 65520: in f16 the component of R along the axis is
        // Inf, the others finite. For the other variants an ordinary ray.
        const std::string fam = "overflowing half R";
        const FamilyRun fr = run_family(s, layout, family(fam));
        check_family(fam, fr);
        inside_all(fr);
        if (f16) {
            CHECK(fr.summary.expected_non_finite == fr.summary.rays);
            CHECK(fr.stats.non_finite == fr.summary.rays);
            std::size_t none_finite = 0;
            for (std::size_t i = 0; i < fr.summary.rays; ++i) {
                const V3f r = at(fr.r, i);
                none_finite += !(std::isfinite(r.x) || std::isfinite(r.y) || std::isfinite(r.z));
            }
            CHECK(none_finite == 0);
            // At the edge: 65504 and the largest float below 65520 are finite in half, 65520 is
            // Inf (NaN out).
            CHECK(edge.summary.expected_non_finite > 0);
            CHECK(edge.summary.expected_non_finite < edge.summary.rays);
        } else {
            CHECK(fr.summary.non_finite == 0);
        }
    }

    SECTION("octahedral face centres and seams") {
        for (const std::string fam : {"octahedron face centres", "octahedral seams"}) {
            const FamilyRun fr = run_family(s, layout, family(fam));
            check_family(fam, fr);
            inside_all(fr);
            WARN(name << " " << layout_text(layout) << ", " << fam << ": max angle "
                      << fr.summary.max_angle_deg << " deg, largest angle / per-ray bound "
                      << fr.summary.max_angle_ratio);
        }
    }

    SECTION("non-unit normals") {
        const std::string fam = "non-unit N";
        const RayBatch& b = family(fam);
        const FamilyRun fr = run_family(s, layout, b);
        // f32, f64, f16: the formula bit for bit; f32-normalize, oct32: the true mirror
        check_family(fam, fr);
        RayBatch back;
        back.d = fr.r;
        back.n = b.n;
        const auto r2 = run(*s.reflector, layout, back);
        std::size_t bad = 0, first = npos, far_from_mirror = 0, strongly_non_unit = 0;
        for (std::size_t i = 0; i < b.size(); ++i) {
            const Truth& t = fr.truths[i];
            // |N| = 3e38: the formula overflows (f32, f64); f16: |N| >= 65520 is NaN; oct32: any
            // length is a direction (prescaled, §14).
            if (t.expect != Expect::finite) continue;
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
        if (is_formula(s.model))
            CHECK(far_from_mirror == strongly_non_unit);
        else
            CHECK(far_from_mirror == 0);
        inside_all(fr);
        if (oct32) CHECK(fr.stats.non_finite == 0);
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
        } else if (oct32) {
            all_nan(fr);  // a zero vector has no direction: the host's policy gives NaN (§14)
        } else {
            // The formula with N = 0 is D (as stored), bit for bit.
            std::size_t differ = 0;
            for (std::size_t i = 0; i < b.size(); ++i)
                differ += !same_bits(at(fr.r, i), stored(s.model, b.dir(i)));
            CHECK(differ == 0);
            CHECK(fr.stats.non_finite == 0);
        }
    }

    SECTION("zero direction") {
        const FamilyRun fr = run_family(s, layout, family("zero D"));
        check_family("zero D", fr);
        if (oct32)
            all_nan(fr);  // no direction (§14)
        else
            CHECK(fr.summary.max_err_ulp == 0);
    }

    SECTION("result beyond FLT_MAX overflows") {
        const std::string fam = "overflowing R";
        const FamilyRun fr = run_family(s, layout, family(fam));
        check_family(fam, fr);
        if (oct32) {  // directions: |x| + |y| + |z| > FLT_MAX is prescaled (§14)
            inside_all(fr);
            CHECK(fr.stats.non_finite == 0);
        } else {
            CHECK(fr.summary.expected_non_finite == fr.summary.rays);
            CHECK(fr.stats.non_finite == fr.summary.rays);
        }
        if (f16) all_nan(fr);  // |D_i| ~ 1e38 is Inf in half: NaN, not just an overflowing R
    }

    SECTION("NaN and Inf inputs give NaN in every component") {
        const std::string fam = "non-finite input";
        const RayBatch& b = family(fam);
        const FamilyRun fr = run_family(s, layout, b);
        check_family(fam, fr);
        all_nan(fr);  // oct32: the host's policy (§14)
    }
}

TEST_CASE("chunked streaming gives the bits of one launch", "[reflect][chunking]") {
    const Case c = GENERATE(from_range(cases()));
    const std::string& name = c.name;
    const Layout layout = c.layout;
    Setup one = setup(name);
    if (!one.reflector) {
        WARN("skipped: " << one.skip);
        return;
    }
    // 3 chunks and 5 rays, every 97th ray with a NaN input so that non-finite counting crosses
    // chunks.
    Setup chunked = setup(name, ReflectOptions{1000, 256});
    // The chunk Reflector uses: a whole number of work-items (992 for 16 rays a work-item).
    const std::size_t chunk = chunked.reflector->options().chunk_rays;
    const bool nan_rays_in = has_nan_policy(one.model);
    const auto is_nan_ray = [&](std::size_t i) { return nan_rays_in && i % 97 == 13; };
    RayBatch b;
    const RayBatch& src = random_batch();
    for (std::size_t i = 0; i < 3 * chunk + 5; ++i) {
        V3f d = src.dir(i);
        if (is_nan_ray(i)) d.y = std::numeric_limits<float>::quiet_NaN();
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
        std::size_t k = 0;
        for (std::size_t i = 0; i < n; ++i) k += is_nan_ray(i);
        return k;
    };
    // Tails of the 16-ray work-items (15, 17, 31, 33, ...) and chunk edges.
    for (std::size_t n : {std::size_t(0), std::size_t(1), std::size_t(7), std::size_t(15),
                          std::size_t(16), std::size_t(17), std::size_t(31), std::size_t(33),
                          chunk - 1, chunk, chunk + 1, 3 * chunk + 5}) {
        INFO(name << " " << layout_text(layout) << ", " << n << " rays in chunks of " << chunk);
        ReflectStats st;
        const auto r = run(*chunked.reflector, layout, prefix(n), &st);
        CHECK(st.rays == n);
        CHECK(st.chunks == (n + chunk - 1) / chunk);
        CHECK(st.non_finite == nan_rays(n));
        CHECK(same_prefix(r, n) == 0);
    }
    // Work-group sizes that do not divide the chunk or the batch: the remainder runs as a tail
    // launch. Chunks of a few work-items (48: three of 16 rays). And chunks copied through device
    // buffers whatever the alignment of the caller's.
    for (ReflectOptions o : {ReflectOptions{1000, 96}, ReflectOptions{1000, 7},
                             ReflectOptions{std::size_t(1) << 20, 100}, ReflectOptions{333, 64},
                             ReflectOptions{48, 64}, ReflectOptions{1000, 256, false}}) {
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

    // The compact variants: oct32 has no SoA form; stored data goes with its own variant, in whole
    // rays.
    Reflector oct(rt, "oct32"), half(rt, "f16");
    CHECK(!supports(oct.variant(), Layout::soa));
    CHECK(exit_of([&] { oct.reflect(in3, in3, Planes{p3, p3, p3}); }) == Exit::bad_input);
    std::vector<std::uint16_t> h9(9), h8(8), h6(6);
    std::vector<std::uint32_t> w3(3), w2(2);
    CHECK(exit_of([&] { r.reflect(h9, h9, h9); }) == Exit::bad_input);     // f32 takes no halves
    CHECK(exit_of([&] { oct.reflect(h9, h9, h9); }) == Exit::bad_input);   // nor does oct32
    CHECK(exit_of([&] { half.reflect(w3, w3, w3); }) == Exit::bad_input);  // f16 takes no words
    CHECK(exit_of([&] { half.reflect(h8, h8, h8); }) == Exit::bad_input);  // not 3 halves a ray
    CHECK(exit_of([&] { half.reflect(h9, h6, h9); }) == Exit::bad_input);  // lengths differ
    CHECK(exit_of([&] { oct.reflect(w3, w2, w3); }) == Exit::bad_input);
    CHECK(exit_of([&] { half.reflect(h9, h9, h9); }) == Exit::ok);
    CHECK(exit_of([&] { oct.reflect(w3, w3, w3); }) == Exit::ok);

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
    // One row per (variant, layout) pair the variant supports: oct32 has no SoA row.
    CHECK(report.rows.size() == cases().size());
    for (const auto& row : report.rows) {
        INFO(row.variant << " " << layout_text(row.layout)
                         << (row.skipped ? " skipped: " + row.skip_reason : ""));
        CHECK(supports(find_reflect_variant(row.variant), row.layout));
        if (row.skipped) continue;
        const Model model = *model_for(row.variant);
        CHECK(row.pass);
        CHECK(row.rays == report.random_rays + report.hard_rays);
        // The hard cases hold non-finite inputs (and, for oct32, zero vectors): NaN rays.
        CHECK(row.summary.expected_non_finite > 0);
        CHECK(row.summary.outside_contract == 0);
        CHECK(row.non_finite_ok);
        CHECK(row.angle_primary == is_oct(model));
        CHECK(row.unit == (is_oct(model) ? "deg" : error_unit(model)));
    }
    CHECK(report.pass());
    // The text says each row's unit.
    for (const char* unit : {"ulp(|D|)", "ulp_h(|D|)", "deg"})
        CHECK(table.str().find(unit) != std::string::npos);

    // --variant: the named variants only, in the layouts they support.
    o.variants = {"oct32", "f16"};
    o.hard_cases = false;
    const CheckReport some = run_check(*test::runtime(), o);
    REQUIRE(some.rows.size() == 3);
    CHECK(some.rows[0].variant == "oct32");
    CHECK(some.rows[1].variant == "f16");
    CHECK(some.pass());
    o.variants = {"no-such-variant"};
    CHECK_THROWS_AS(run_check(*test::runtime(), o), Error);
}

// ---------------------------------------------------------------------------------------------------
// The compact codecs and the stored-data overloads (docs/ACCURACY.md §13, §14).

namespace {

// Rays of random stored data (each test); the chunk of the tail runs.
constexpr std::size_t kStoredRays = std::size_t(1) << 18;
constexpr std::size_t kSmallChunk = 64;

template <class T>
ReflectStats run_stored(Reflector& r, const std::vector<T>& d, const std::vector<T>& n,
                        std::vector<T>& out) {
    out.assign(d.size(), T(0xbeef));  // not a result: rays not written show
    return r.reflect(std::span<const T>(d), std::span<const T>(n), std::span<T>(out));
}

// Rays of a stored batch whose three halves are not all finite (exponent all ones).
std::size_t non_finite_halves(const std::vector<std::uint16_t>& r) {
    std::size_t k = 0;
    for (std::size_t i = 0; i < r.size() / 3; ++i) {
        bool bad = false;
        for (int c = 0; c < 3; ++c) bad = bad || (r[3 * i + c] & 0x7c00u) == 0x7c00u;
        k += bad;
    }
    return k;
}

std::string halves_text(const std::vector<std::uint16_t>& v, std::size_t i) {
    char b[64];
    std::snprintf(b, sizeof b, "(0x%04x, 0x%04x, 0x%04x)", v[3 * i], v[3 * i + 1], v[3 * i + 2]);
    return b;
}

std::array<std::uint16_t, 3> ray3(const std::vector<std::uint16_t>& v, std::size_t i) {
    return {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
}

// f16 stored rays against f16_kernel_halves, bit for bit (NaN included: the policy's NaN is the
// quiet half 0x7e00); the first mismatch in `first`.
std::size_t f16_mismatches(const std::vector<std::uint16_t>& d, const std::vector<std::uint16_t>& n,
                           const std::vector<std::uint16_t>& r, std::size_t& first) {
    std::size_t bad = 0;
    first = npos;
    for (std::size_t i = 0; i < d.size() / 3; ++i)
        if (f16_kernel_halves(ray3(d, i), ray3(n, i)) != ray3(r, i)) {
            ++bad;
            if (first == npos) first = i;
        }
    return bad;
}

}  // namespace

TEST_CASE("the host half codec is IEEE binary16 with round to nearest even",
          "[reflect][f16][codec]") {
#if defined(__FLT16_MAX__)
    // half -> float, all 65536 patterns, against the compiler's _Float16. NaNs keep sign and
    // payload (shifted into place; a conversion may quiet a signaling NaN, ref::half_to_float
    // does not).
    std::size_t bad = 0, first = npos;
    for (std::uint32_t h = 0; h < 0x10000; ++h) {
        const float got = ref::half_to_float(std::uint16_t(h));
        const float want = float(std::bit_cast<_Float16>(std::uint16_t(h)));
        const std::uint32_t nan_bits = ((h & 0x8000u) << 16) | 0x7f800000u | ((h & 0x3ffu) << 13);
        const bool ok = std::isnan(want) ? std::bit_cast<std::uint32_t>(got) == nan_bits
                                         : std::bit_cast<std::uint32_t>(got) ==
                                               std::bit_cast<std::uint32_t>(want);
        if (!ok && first == npos) first = h;
        bad += !ok;
    }
    INFO("first wrong half 0x" << std::hex << first);
    CHECK(bad == 0);

    // float -> half: every half's value, the midpoints between neighbours (ties: to even) and the
    // floats next to them, both signs, the overflow edge 65520, and 2^24 random bit patterns (every
    // class). NaN gives the quiet NaN 0x7e00 with the sign kept.
    std::size_t fbad = 0;
    float first_float = 0;
    bool any = false;
    const auto check = [&](float x) {
        const std::uint16_t got = ref::float_to_half(x);
        const std::uint16_t want = std::isnan(x)
                                       ? std::uint16_t(0x7e00u | (std::signbit(x) ? 0x8000u : 0u))
                                       : std::bit_cast<std::uint16_t>(_Float16(x));
        if (got != want) {
            if (!any) first_float = x, any = true;
            ++fbad;
        }
    };
    constexpr float kInfF = std::numeric_limits<float>::infinity();
    for (std::uint32_t h = 0; h < 0x7c00; ++h) {
        const float v = ref::half_to_float(std::uint16_t(h));
        const float next = h + 1 < 0x7c00 ? ref::half_to_float(std::uint16_t(h + 1)) : 65536.0f;
        const float mid = (v + next) / 2;  // 12 significant bits: exact in float
        for (float x : {v, std::nextafter(v, 0.0f), std::nextafter(v, kInfF), mid,
                        std::nextafter(mid, 0.0f), std::nextafter(mid, kInfF)}) {
            check(x);
            check(-x);
        }
    }
    for (float x :
         {kHalfOverflow, std::nextafter(kHalfOverflow, 0.0f), 65536.0f, 1e10f,
          std::numeric_limits<float>::max(), kInfF, -kInfF, std::numeric_limits<float>::quiet_NaN(),
          -std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::signaling_NaN(),
          0x1p-25f, 0x1.000002p-25f, 0x1p-26f, 1e-40f, -1e-45f, 0.0f, -0.0f})
        check(x);
    std::mt19937_64 rng(test::seed());
    for (int i = 0; i < (1 << 24); ++i) check(std::bit_cast<float>(std::uint32_t(rng())));
    INFO("first wrong float " << first_float << " (" << std::hexfloat << first_float << ")");
    CHECK(fbad == 0);
#else
    WARN("skipped: this compiler has no _Float16 to compare the half codec with");
#endif
}

TEST_CASE("f16 kernels on stored halves equal the scalar definition", "[reflect][f16][stored]") {
    auto rt = test::runtime();
    Reflector r(rt, "f16");
    INFO(seed_text());
    SECTION("every half pattern through the kernel's decode and encode") {
        // Each of the 65536 halves in each of the three positions of D, the rest +0, N = 0: R = D
        // (s = +-0), so a finite nonzero half must come back unchanged, and a non-finite one makes
        // the ray NaN (0x7e00 in all three).
        std::vector<std::uint16_t> d, n, out;
        for (int c = 0; c < 3; ++c)
            for (std::uint32_t h = 0; h < 0x10000; ++h) {
                for (int k = 0; k < 3; ++k) d.push_back(k == c ? std::uint16_t(h) : 0);
                n.insert(n.end(), {0, 0, 0});
            }
        const ReflectStats st = run_stored(r, d, n, out);
        std::size_t first = npos;
        const std::size_t bad = f16_mismatches(d, n, out, first);
        INFO((first == npos ? std::string("every ray as defined")
                            : "first mismatch: ray " + std::to_string(first) + ", D " +
                                  halves_text(d, first) + ", kernel " + halves_text(out, first)));
        CHECK(bad == 0);
        std::size_t not_identity = 0, non_finite = 0;
        for (std::size_t i = 0; i < d.size() / 3; ++i) {
            const std::uint16_t h = d[3 * i + i / 0x10000], o = out[3 * i + i / 0x10000];
            if ((h & 0x7c00u) == 0x7c00u)
                ++non_finite;
            else if ((h & 0x7fffu) != 0)
                not_identity += o != h;
        }
        CHECK(not_identity == 0);
        CHECK(non_finite == 3 * 2048);
        CHECK(st.non_finite == non_finite);
        CHECK(non_finite_halves(out) == non_finite);
    }
    SECTION("random bit patterns: subnormals, Inf, NaN, and perturbed unit vectors") {
        std::mt19937_64 rng(test::seed() + 16);
        std::vector<std::uint16_t> d, n, out;
        for (std::size_t i = 0; i < kStoredRays; ++i) {
            for (int k = 0; k < 6; ++k) {
                std::uint16_t h = std::uint16_t(rng());
                // Half the rays: halves of magnitude below 2 (unit vectors' range), so that the
                // arithmetic, not the policy, decides most results.
                if (i % 2) h = std::uint16_t(h & 0xbfffu);
                (k < 3 ? d : n).push_back(h);
            }
        }
        const ReflectStats st = run_stored(r, d, n, out);
        std::size_t first = npos;
        const std::size_t bad = f16_mismatches(d, n, out, first);
        INFO((first == npos ? std::string("every ray as defined")
                            : "first mismatch: ray " + std::to_string(first) + ", D " +
                                  halves_text(d, first) + ", N " + halves_text(n, first) +
                                  ", kernel " + halves_text(out, first)));
        CHECK(bad == 0);
        CHECK(st.non_finite == non_finite_halves(out));
        CHECK(st.non_finite > 0);
        CHECK(st.non_finite < kStoredRays);
    }
    SECTION("tails and chunk edges") {
        Reflector small(rt, "f16", ReflectOptions{kSmallChunk, 256});
        const std::size_t chunk = small.options().chunk_rays;
        REQUIRE(chunk == kSmallChunk);
        std::mt19937_64 rng(test::seed() + 17);
        std::vector<std::uint16_t> d, n;
        for (std::size_t i = 0; i < 3 * (3 * chunk + 5); ++i)
            d.push_back(std::uint16_t(rng())), n.push_back(std::uint16_t(rng() & 0xbfffu));
        for (std::size_t rays :
             {std::size_t(1), std::size_t(15), std::size_t(16), std::size_t(17), std::size_t(31),
              std::size_t(33), chunk - 1, chunk, chunk + 1, 3 * chunk + 5}) {
            INFO(rays << " rays in chunks of " << chunk);
            const std::vector<std::uint16_t> dp(d.begin(), d.begin() + std::ptrdiff_t(3 * rays)),
                np(n.begin(), n.begin() + std::ptrdiff_t(3 * rays));
            std::vector<std::uint16_t> out;
            const ReflectStats st = run_stored(small, dp, np, out);
            std::size_t first = npos;
            CHECK(f16_mismatches(dp, np, out, first) == 0);
            CHECK(st.chunks == (rays + chunk - 1) / chunk);
            CHECK(st.non_finite == non_finite_halves(out));
        }
    }
}

TEST_CASE("oct32 kernels on stored words equal the scalar definition", "[reflect][oct32][stored]") {
    auto rt = test::runtime();
    const std::string name = GENERATE("oct32", "oct32-precise");
    const Model model = *model_for(name);
    Reflector r(rt, name);
    const auto oct32_kernel = [&](std::uint32_t d, std::uint32_t n) {
        return oct_kernel(model, d, n);
    };
    INFO(name << ", " << seed_text());
    // Words: uniform bits; half-words from the edges (-32768, which decodes as -32767, -32767, -1,
    // 0, 1, 32767); and (u, v) on and next to the fold |u| + |v| = 32767.
    std::mt19937_64 rng(test::seed() + 32);
    const std::int16_t edges[] = {-32768, -32767, -1, 0, 1, 32767};
    const auto word = [&](std::size_t i) -> std::uint32_t {
        const std::uint32_t bits = std::uint32_t(rng());
        switch (i % 3) {
            case 0:
                return bits;
            case 1: {
                std::int16_t u = std::int16_t(bits), v = std::int16_t(bits >> 16);
                if (bits & 0x80000000u) u = edges[(bits >> 3) % 6];
                if (bits & 0x40) v = edges[(bits >> 7) % 6];
                return ref::oct_pack(u, v);
            }
            default: {
                const int u = int(bits % 65535) - 32767, delta = int((bits >> 17) % 5) - 2;
                int v = 32767 - std::abs(u) + delta;
                v = std::clamp(v, -32768, 32767) * ((bits >> 30) & 1 ? -1 : 1);
                return ref::oct_pack(u, std::clamp(v, -32768, 32767));
            }
        }
    };
    const auto mismatches = [&](const std::vector<std::uint32_t>& d,
                                const std::vector<std::uint32_t>& n,
                                const std::vector<std::uint32_t>& out) {
        std::size_t bad = 0, first = npos;
        for (std::size_t i = 0; i < d.size(); ++i)
            if (out[i] != oct32_kernel(d[i], n[i])) {
                ++bad;
                if (first == npos) first = i;
            }
        if (first != npos) {
            char b[160];
            std::snprintf(b, sizeof b,
                          "first mismatch: ray %zu, D 0x%08x, N 0x%08x: kernel 0x%08x, "
                          "defined 0x%08x",
                          first, d[first], n[first], out[first], oct32_kernel(d[first], n[first]));
            WARN(b);
        }
        return bad;
    };
    SECTION("random and edge words") {
        std::vector<std::uint32_t> d, n, out;
        for (std::size_t i = 0; i < kStoredRays; ++i)
            d.push_back(word(i)), n.push_back(word(i + 1));
        const ReflectStats st = run_stored(r, d, n, out);
        CHECK(mismatches(d, n, out) == 0);
        CHECK(st.non_finite == 0);  // every word is a finite direction
        // -32768 is -32767: the scalar definition says so, and the kernel agrees.
        std::vector<std::uint32_t> d2 = d;
        std::size_t changed = 0;
        for (auto& w : d2) {
            if ((w & 0xffffu) == 0x8000u) w = (w & 0xffff0000u) | 0x8001u, ++changed;
            if ((w >> 16) == 0x8000u) w = (w & 0xffffu) | 0x80010000u, ++changed;
        }
        REQUIRE(changed > 100);
        std::vector<std::uint32_t> out2;
        run_stored(r, d2, n, out2);
        CHECK(out2 == out);
    }
    SECTION("the portable decoder, built without vrangeps, gives the same words") {
        // kernels/storage.cl decodes with AVX-512DQ's vrangeps where the kernel compiler targets
        // it; the portable path (for other devices) is built here with BOUNCE_NO_VRANGEPS and run
        // on the same words, so both are checked on any machine.
        std::vector<std::uint32_t> d, n;
        for (std::size_t i = 0; i < kStoredRays / 16 * 16; ++i)
            d.push_back(word(i)), n.push_back(word(i + 1));
        std::vector<std::uint32_t> out(d.size(), 0xbeefu);
        cl::Program prog = rt->program("reflect", "-DBOUNCE_NO_VRANGEPS");
        std::string kname = "reflect_" + name + "_aos";
        std::replace(kname.begin(), kname.end(), '-', '_');
        cl::Kernel k(prog, kname.c_str());
        const std::size_t bytes = d.size() * sizeof(std::uint32_t);
        cl::Buffer bd(rt->context(), CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, bytes, d.data());
        cl::Buffer bn(rt->context(), CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, bytes, n.data());
        cl::Buffer br(rt->context(), CL_MEM_WRITE_ONLY, bytes);
        k.setArg(0, bd), k.setArg(1, bn), k.setArg(2, br);
        auto& q = rt->queue(0);
        q.enqueueNDRangeKernel(k, cl::NullRange, cl::NDRange(d.size() / 16), cl::NullRange);
        q.enqueueReadBuffer(br, CL_TRUE, 0, bytes, out.data());
        CHECK(mismatches(d, n, out) == 0);
    }
    SECTION("tails and chunk edges") {
        Reflector small(rt, name, ReflectOptions{kSmallChunk, 256});
        const std::size_t chunk = small.options().chunk_rays;
        REQUIRE(chunk == kSmallChunk);
        std::vector<std::uint32_t> d, n;
        for (std::size_t i = 0; i < 3 * chunk + 5; ++i)
            d.push_back(word(i)), n.push_back(word(i + 2));
        for (std::size_t rays :
             {std::size_t(1), std::size_t(15), std::size_t(16), std::size_t(17), std::size_t(31),
              std::size_t(33), chunk - 1, chunk, chunk + 1, 3 * chunk + 5}) {
            INFO(rays << " rays in chunks of " << chunk);
            const std::vector<std::uint32_t> dp(d.begin(), d.begin() + std::ptrdiff_t(rays)),
                np(n.begin(), n.begin() + std::ptrdiff_t(rays));
            std::vector<std::uint32_t> out;
            const ReflectStats st = run_stored(small, dp, np, out);
            CHECK(mismatches(dp, np, out) == 0);
            CHECK(st.chunks == (rays + chunk - 1) / chunk);
        }
    }
}

TEST_CASE("oct32 exceeds 0.01 degrees on some rays, within its derived bound",
          "[reflect][oct32][target]") {
    // The target is at most 0.01 degrees (kOct32TargetDeg). The derived worst case (docs/ACCURACY.md §14,
    // kOct32AngleDeg) is above it, and this ray, found by a search over the bit-exact scalar model,
    // reaches 0.0105 degrees: N's and R's octahedral cells both near their worst points, the errors
    // aligned. Should this test start failing because the angle dropped below 0.01, the encoding
    // changed: update §14.
    REQUIRE(kOct32AngleDeg > kOct32TargetDeg);
    const V3f d{0x1.72fbc2p-2f, -0x1.683d0ep-2f, -0x1.b9ebbp-1f};
    const V3f n{-0x1.1c7c16p-1f, 0x1.007376p-1f, 0x1.53c5c2p-1f};
    Reflector r(test::runtime(), "oct32");
    std::vector<float> dv{d.x, d.y, d.z}, nv{n.x, n.y, n.z}, out(3);
    r.reflect(dv, nv, out);
    const Truth t = truth(Model::oct32, d, n);
    const RayResult res = compare(t, at(out, 0));
    INFO(describe(t, at(out, 0)));
    CHECK(res.bit_exact);
    CHECK(res.angle_deg > kOct32TargetDeg);
    CHECK(res.angle_ok);
    CHECK(res.within_bound);
    CHECK(t.headline);
    CHECK(res.angle_deg <= kOct32AngleDeg);
}

TEST_CASE("oct32-precise stays within 0.01 degrees on oct32's worst ray",
          "[reflect][oct32][target]") {
    // The ray of the test above, where oct32 exceeds the target: oct32-precise encodes R to the
    // nearest corner of its cell, and its derived worst case (kOct32PreciseAngleDeg, §14) is below
    // 0.01 degrees for every ray.
    static_assert(kOct32PreciseAngleDeg < kOct32TargetDeg);
    const V3f d{0x1.72fbc2p-2f, -0x1.683d0ep-2f, -0x1.b9ebbp-1f};
    const V3f n{-0x1.1c7c16p-1f, 0x1.007376p-1f, 0x1.53c5c2p-1f};
    Reflector r(test::runtime(), "oct32-precise");
    std::vector<float> dv{d.x, d.y, d.z}, nv{n.x, n.y, n.z}, out(3);
    r.reflect(dv, nv, out);
    const Truth t = truth(Model::oct32_precise, d, n);
    const RayResult res = compare(t, at(out, 0));
    INFO(describe(t, at(out, 0)));
    CHECK(res.bit_exact);
    CHECK(res.angle_ok);
    CHECK(res.within_bound);
    CHECK(t.headline);
    CHECK(res.angle_deg < kOct32TargetDeg);
    CHECK(t.angle_bound_deg <= kOct32PreciseAngleDeg);
}

TEST_CASE("the corner encoder picks the nearest corner of the cell", "[reflect][oct32][codec]") {
    // ref::oct_encode_corner (oct32-precise's R) against the definition it implements: of the four
    // corners of the cell of the computed projection (u, v), the nearest on the octahedron in
    // three dimensions, measured here in long double from the point (u, v) maps to. Within the
    // selection slack kOctCornerSel (its float barycentric weights, §14), and never farther than
    // the cells' circumradius plus that slack.
    INFO(seed_text());
    const long double S = kOctS;
    const auto point = [&](long double u, long double v) {  // ref::oct_decode on the continuum
        const long double z = S - std::fabs(u) - std::fabs(v), t = std::max(-z, 0.0L);
        return V3l{u + (u >= 0 ? -t : t), v + (v >= 0 ? -t : t), z};
    };
    const auto dist = [](V3l a, V3l b) {
        return std::sqrt((a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y) +
                         (a.z - b.z) * (a.z - b.z));
    };
    RayBatch vs = random_rays(std::size_t(1) << 18, test::seed() + 77);
    vs.append(family("octahedron face centres"));
    vs.append(family("octahedral seams"));
    std::size_t farther = 0, first = npos;
    long double worst = 0, worst_excess = 0;
    for (std::size_t i = 0; i < vs.size(); ++i) {
        for (const V3f r : {vs.dir(i), vs.normal(i)}) {
            float u, v;
            ref::oct_project(r, u, v);
            const V3l p = point(u, v);
            const std::uint32_t e = ref::oct_encode_corner(r);
            const V3f c = ref::oct_decode(e);
            const long double chosen = dist(p, static_cast<V3l>(c));
            long double best = 1e9L;
            const int u0 = int(std::floor(u)), v0 = int(std::floor(v));
            for (int du = 0; du <= 1; ++du)
                for (int dv = 0; dv <= 1; ++dv) {
                    const V3f k = ref::oct_decode(
                        ref::oct_pack(std::min(u0 + du, 32767), std::min(v0 + dv, 32767)));
                    best = std::min(best, dist(p, static_cast<V3l>(k)));
                }
            worst = std::max(worst, chosen);
            worst_excess = std::max(worst_excess, chosen - best);
            if (chosen > best + kOctCornerSel || chosen > kOctPreciseDist + kOctCornerSel) {
                ++farther;
                if (first == npos) first = i;
            }
        }
    }
    WARN("corner encoder on " << 2 * vs.size() << " vectors: farthest corner "
                              << double(worst) << " (circumradius " << kOctPreciseDist
                              << "), largest excess over the nearest " << double(worst_excess));
    INFO((first == npos ? std::string("every choice the nearest corner")
                        : "first farther choice: vector pair " + std::to_string(first) + ", D = " +
                              hex(vs.dir(first)) + ", N = " + hex(vs.normal(first))));
    CHECK(farther == 0);
    CHECK(worst > 0.8L * kOctPreciseDist);  // the circumradius is approached: a real test
}

TEST_CASE("the oct32 host encoder has a policy for every input", "[reflect][oct32][codec]") {
    // docs/ACCURACY.md §14: zero, Inf and NaN vectors encode as the word 0; any other vector as
    // its direction, whatever its length: a power-of-two scaling changes no word, also where the
    // 1-norm overflows float (components near 2^127) or the projection's scale would (near
    // 2^-126).
    INFO(seed_text());
    const float inf = std::numeric_limits<float>::infinity(),
                nan = std::numeric_limits<float>::quiet_NaN();
    for (const V3f bad : {V3f{0, 0, 0}, V3f{-0.0f, 0, -0.0f}, V3f{nan, 0, 1}, V3f{1, inf, 0},
                          V3f{-inf, -inf, -inf}, V3f{nan, nan, nan}}) {
        INFO(hex(bad));
        CHECK(!ref::oct_has_direction(bad));
        CHECK(ref::oct_encode_precise(bad) == 0u);
    }
    std::mt19937_64 rng(test::seed() + 91);
    std::uniform_real_distribution<float> mag(0.5f, 1.99f);
    std::size_t differ = 0, first = npos;
    std::vector<float> flat;
    for (std::size_t i = 0; i < 65536; ++i) {
        const V3f v{(rng() & 1 ? -1 : 1) * mag(rng), (rng() & 1 ? -1 : 1) * mag(rng),
                    (rng() & 1 ? -1 : 1) * mag(rng)};
        const std::uint32_t want = ref::oct_encode_precise(v);
        // 2^124 ... 2^127 (the 1-norm overflows), 2^-125 ... 2^-122 (components stay normal)
        const int k = rng() % 2 ? 127 - int(rng() % 4) : -125 + int(rng() % 4);
        const V3f s{std::ldexp(v.x, k), std::ldexp(v.y, k), std::ldexp(v.z, k)};
        if (ref::oct_encode_precise(s) != want) {
            ++differ;
            if (first == npos) first = i;
        }
        flat.insert(flat.end(), {s.x, s.y, s.z});
    }
    CHECK(differ == 0);
    // The library's codec (parallel) gives the scalar definition's words, one by one.
    const auto& oct = find_reflect_variant("oct32");
    const std::vector<std::byte> enc = encode_vectors(oct, flat);
    REQUIRE(enc.size() == flat.size() / 3 * 4);
    std::size_t codec_differ = 0;
    for (std::size_t i = 0; i < flat.size() / 3; ++i) {
        std::uint32_t w;
        std::memcpy(&w, enc.data() + 4 * i, 4);
        codec_differ +=
            w != ref::oct_encode_precise({flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]});
    }
    CHECK(codec_differ == 0);
    // Through the float API: rays without a direction in D or N come out NaN and are counted;
    // the others are the model's, bit for bit.
    for (const std::string name : {"oct32", "oct32-precise"}) {
        INFO(name);
        Reflector r(test::runtime(), name);
        const Model model = *model_for(name);
        RayBatch b = random_rays(1000, test::seed() + 92);
        for (std::size_t i = 0; i < b.size(); i += 7) {
            const std::size_t which = i / 7 % 4;
            float* p = which % 2 ? &b.n[3 * i] : &b.d[3 * i];
            if (which < 2) p[0] = p[1] = p[2] = 0.0f;
            if (which == 2) p[1] = nan;
            if (which == 3) p[2] = -inf;
        }
        std::vector<float> out(b.d.size());
        const ReflectStats st = r.reflect(b.d, b.n, out);
        std::size_t nan_rays = 0, wrong = 0;
        for (std::size_t i = 0; i < b.size(); ++i) {
            const V3f o = at(out, i);
            nan_rays += std::isnan(o.x) && std::isnan(o.y) && std::isnan(o.z);
            wrong += !same_bits(o, kernel_model(model, b.dir(i), b.normal(i)));
        }
        CHECK(nan_rays == (b.size() + 6) / 7);
        CHECK(st.non_finite == nan_rays);
        CHECK(wrong == 0);
    }
}
