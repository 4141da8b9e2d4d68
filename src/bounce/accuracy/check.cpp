#include "bounce/accuracy/check.hpp"

#include <cinttypes>
#include <cstdio>
#include <memory>
#include <ostream>
#include <string>

#include "bounce/core/error.hpp"

namespace bounce {

using namespace accuracy;

ReflectStats reflect_batch(Reflector& reflector, Layout layout, std::span<const float> dirs,
                           std::span<const float> normals, std::vector<float>& out) {
    out.assign(dirs.size(), 0.0f);
    if (layout == Layout::aos) return reflector.reflect(dirs, normals, out);
    if (dirs.size() % 3 != 0 || normals.size() != dirs.size())
        bad_input("reflect_batch: directions and normals must hold the same multiple of 3 floats");
    const std::size_t rays = dirs.size() / 3;
    std::vector<float> planes(9 * rays);
    auto plane = [&](int k) { return std::span<float>(planes.data() + k * rays, rays); };
    for (std::size_t i = 0; i < rays; ++i)
        for (int k = 0; k < 3; ++k) {
            planes[k * rays + i] = dirs[3 * i + k];
            planes[(3 + k) * rays + i] = normals[3 * i + k];
        }
    const ReflectStats stats = reflector.reflect(ConstPlanes{plane(0), plane(1), plane(2)},
                                                 ConstPlanes{plane(3), plane(4), plane(5)},
                                                 Planes{plane(6), plane(7), plane(8)});
    for (std::size_t i = 0; i < rays; ++i)
        for (int k = 0; k < 3; ++k) out[3 * i + k] = planes[(6 + k) * rays + i];
    return stats;
}

namespace {

struct Family {
    std::string name;
    std::size_t first = 0, count = 0;
};

const Family& family_of(const std::vector<Family>& families, std::size_t index) {
    for (const auto& f : families)
        if (index >= f.first && index < f.first + f.count) return f;
    return families.front();
}

V3f ray_at(const std::vector<float>& v, std::size_t i) {
    return {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
}

WorstRay worst_ray(const std::vector<Family>& families, const RayBatch& batch, Model model,
                   const std::vector<float>& out, std::size_t index, std::string why) {
    WorstRay w;
    if (index == Summary::npos) return w;
    const Family& f = family_of(families, index);
    const Truth t = truth(model, batch.dir(index), batch.normal(index));
    const V3f r = ray_at(out, index);
    const RayResult res = compare(t, r);
    w.present = true;
    w.family = f.name;
    w.index = index - f.first;
    w.why = std::move(why);
    w.d = t.d;
    w.n = t.n;
    w.r = r;
    w.model = t.model_r;
    w.exact = t.exact;
    w.err_ulp = res.err_ulp;
    w.bound_ulp = res.bound_ulp;
    w.detail = describe(t, r);
    return w;
}

}  // namespace

bool CheckReport::pass() const {
    for (const auto& row : rows)
        if (!row.skipped && !row.pass) return false;
    return true;
}

CheckReport run_check(Runtime& runtime, const CheckOptions& options) {
    CheckReport report;
    report.device = runtime.info().platform_name + " / " + runtime.info().name;
    report.build_options = build_options();
    report.seed = options.seed;

    RayBatch batch = random_rays(options.rays, options.seed);
    std::vector<Family> families{{"random", 0, batch.size()}};
    if (options.hard_cases)
        for (auto& hc : hard_cases(options.seed, options.rays_per_family)) {
            families.push_back({hc.name, batch.size(), hc.rays.size()});
            batch.append(hc.rays);
        }
    report.random_rays = options.rays;
    report.hard_rays = batch.size() - options.rays;

    // Reflector shares ownership of its runtime; this one is the caller's, alive for the whole
    // call.
    const std::shared_ptr<Runtime> rt(std::shared_ptr<Runtime>(), &runtime);
    std::vector<const ReflectVariant*> chosen;
    for (const auto& name : options.variants) chosen.push_back(&find_reflect_variant(name));
    if (options.variants.empty())
        for (const auto& variant : reflect_variants()) chosen.push_back(&variant);
    for (const ReflectVariant* vp : chosen) {
        const ReflectVariant& variant = *vp;
        std::vector<Layout> layouts;
        for (Layout l : {Layout::aos, Layout::soa})
            if (supports(variant, l)) layouts.push_back(l);
        const int nl = int(layouts.size());
        std::vector<CheckRow> rows(layouts.size());
        for (int l = 0; l < nl; ++l) {
            rows[l].variant = std::string(variant.name);
            rows[l].layout = layouts[l];
            rows[l].rays = batch.size();
        }
        const auto model = model_for(variant.name);
        std::string skip;
        if (!model)
            skip = "no accuracy model derived for this variant (src/bounce/accuracy/accuracy.hpp)";
        else if (variant.needs_fp64 && !runtime.info().fp64)
            skip = "needs double precision (cl_khr_fp64), which " + runtime.info().name + " lacks";
        if (!skip.empty()) {
            for (auto& row : rows) {
                row.skipped = true;
                row.skip_reason = skip;
                report.rows.push_back(row);
            }
            continue;
        }
        Reflector reflector(rt, variant.name, options.reflect);
        std::vector<std::vector<float>> out(layouts.size());
        std::vector<ReflectStats> stats(layouts.size());
        for (int l = 0; l < nl; ++l)
            stats[l] = reflect_batch(reflector, layouts[l], batch.d, batch.n, out[l]);
        for (std::size_t i = 0; i < batch.size(); ++i) {
            const Truth t = truth(*model, batch.dir(i), batch.normal(i));
            for (int l = 0; l < nl; ++l) rows[l].summary.add(i, t, compare(t, ray_at(out[l], i)));
        }
        for (int l = 0; l < nl; ++l) {
            CheckRow& row = rows[l];
            const Summary& s = row.summary;
            row.angle_primary = angle_is_primary(*model);
            row.unit = row.angle_primary ? "deg" : error_unit(*model);
            row.bound_ulp = component_bound_ulp(*model);
            row.angle_bound_deg = angle_bound_deg(*model);
            row.grazing_threshold_ulp = grazing_threshold_ulp(*model);
            row.stats_non_finite = stats[l].non_finite;
            row.kernel_seconds = stats[l].kernel_seconds;
            row.non_finite_ok = stats[l].non_finite == s.non_finite && s.unexpected == 0;
            row.pass = s.pass() && row.non_finite_ok;
            if (const std::size_t f = s.first_failure(); f != Summary::npos)
                row.worst = worst_ray(families, batch, *model, out[l], f, s.first_failure_kind());
            else if (row.angle_primary)
                row.worst = worst_ray(families, batch, *model, out[l], s.worst_angle,
                                      "largest angle where the headline bound applies");
            else
                row.worst = worst_ray(families, batch, *model, out[l], s.worst,
                                      "largest error where the headline bound applies");
            report.rows.push_back(std::move(row));
        }
    }
    return report;
}

void print_check_report(std::ostream& out, const CheckReport& report, bool worst_rays) {
    char line[512];
    out << "bounce check on " << report.device << "\n";
    out << "  build options: " << report.build_options << "\n";
    std::snprintf(line, sizeof line,
                  "  seed 0x%016" PRIx64
                  ": %zu random rays (unit D, unit N) + %zu hard-case rays\n",
                  report.seed, report.random_rays, report.hard_rays);
    out << line;
    out << "  errors against the exact reflection in long double; bounds from docs/ACCURACY.md\n\n";
    std::snprintf(line, sizeof line,
                  "%-14s %-6s %9s %9s %9s %9s %-10s %8s %11s %10s %10s %14s %11s  %s\n", "variant",
                  "layout", "rays", "max err", "mean", "bound", "unit", "err/bnd", "max angle",
                  "bound deg", "mismatches", "wrong side*", "non-finite", "verdict");
    out << line;
    for (const auto& row : report.rows) {
        if (row.skipped) {
            std::snprintf(line, sizeof line, "%-14s %-6s %9s  skipped: %s\n", row.variant.c_str(),
                          std::string(layout_name(row.layout)).c_str(), "-",
                          row.skip_reason.c_str());
            out << line;
            continue;
        }
        const Summary& s = row.summary;
        char side[32], nf[32];
        std::snprintf(side, sizeof side, "%zu/%zu", s.wrong_side, s.grazing_rays);
        std::snprintf(nf, sizeof nf, "%zu %s", row.stats_non_finite,
                      row.non_finite_ok ? "ok" : "BAD");
        // oct32 stores directions: its primary measure is the angle (its components: ulp(1)).
        const double max = row.angle_primary ? s.headline_max_angle_deg : s.headline_max_err_ulp;
        const double mean =
            row.angle_primary ? s.headline_mean_angle_deg() : s.headline_mean_err_ulp();
        const double bound = row.angle_primary ? row.angle_bound_deg : row.bound_ulp;
        const double ratio = row.angle_primary ? s.max_angle_ratio : s.max_ratio;
        std::snprintf(line, sizeof line,
                      "%-14s %-6s %9zu %9.4g %9.4g %9.4g %-10s %8.5f %11.3e %10.3e %10zu %14s "
                      "%11s  %s\n",
                      row.variant.c_str(), std::string(layout_name(row.layout)).c_str(), row.rays,
                      max, mean, bound, row.unit.c_str(), ratio, s.headline_max_angle_deg,
                      row.angle_bound_deg, s.mismatches, side, nf, row.pass ? "PASS" : "FAIL");
        out << line;
    }
    out << "\n  max err, mean, max angle: over rays where the headline bound applies (unit normal; "
           "any normal for f32-normalize and oct32;\n"
           "    f16: 2^-4 <= |D| <= 2^15), against the headline bound;\n"
           "  unit: ulp(|D|) for float storage, ulp_h(|D|) (the spacing of halves at |D|) for "
           "f16; oct32 is measured by its angle\n"
           "    (deg; its components in ulp(1) = 2^-23 of the unit R);\n"
           "  err/bnd: largest error (oct32: angle) over its per-ray bound, every ray (fails above "
           "1);\n"
           "  * rays below their grazing threshold that land on the wrong side (or on the surface) "
           "/ rays below it;\n"
           "    above the threshold a wrong side fails the row.\n";
    for (const auto& row : report.rows) {
        if (row.skipped || row.summary.outside_contract == 0) continue;
        out << "  " << row.variant << " " << layout_name(row.layout) << ": "
            << row.summary.outside_contract
            << " rays outside its contract (zero, non-finite or out-of-range vectors; "
               "docs/ACCURACY.md §14), not compared\n";
    }
    for (const auto& row : report.rows) {
        if (row.skipped || (row.pass && !worst_rays) || !row.worst.present) continue;
        const WorstRay& w = row.worst;
        out << "\n"
            << row.variant << " " << layout_name(row.layout) << (row.pass ? ": " : " FAILED: ")
            << w.why << " (" << w.family << ", ray " << w.index << ")\n"
            << w.detail << "\n";
        if (row.pass) continue;
        const Summary& s = row.summary;
        std::snprintf(
            line, sizeof line,
            "  mismatches %zu, above bound %zu, angle above bound %zu, unexpected "
            "finite/non-finite "
            "%zu (stats say %zu non-finite, output has %zu), wrong side above threshold %zu, "
            "beyond headline %zu\n",
            s.mismatches, s.bound_violations, s.angle_violations, s.unexpected,
            row.stats_non_finite, s.non_finite, s.wrong_side_safe, s.headline_exceeded);
        out << line;
    }
}

}  // namespace bounce
