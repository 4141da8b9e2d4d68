#include "error_stats.hpp"

#include <algorithm>
#include <cmath>

#include "bounce/core/error.hpp"

namespace bounce::bench {

using accuracy::V3f;
using accuracy::V3l;

std::string ErrorReference::name() const { return model ? "model " + model_name : "exact mirror"; }

ErrorReference reference_for(const ReflectVariant& variant) {
    return {accuracy::model_for(variant.name), std::string(variant.name)};
}

ErrorReference formula_reference() { return {accuracy::Model::f32, "f32"}; }

V3l exact_mirror(V3f d, V3f n) {
    const V3l D(d), N(n);
    const long double len = ref::length(N);
    if (!(len > 0)) return {NAN, NAN, NAN};  // no mirror without a normal
    const V3l m{N.x / len, N.y / len, N.z / len};
    const long double c = ref::dot(D, m);
    return D - (2 * c) * m;
}

V3l exact_for(const ErrorReference& reference, V3f d, V3f n) {
    return reference.model ? accuracy::exact_reflect(*reference.model, d, n) : exact_mirror(d, n);
}

ErrorInputs error_inputs(std::size_t random_rays, std::size_t grazing_rays_per_level,
                         std::span<const double> grazing_levels, std::uint64_t seed) {
    ErrorInputs in;
    in.rays = accuracy::random_rays(random_rays, seed);
    in.random = in.rays.size();
    std::uint64_t stream = 0;
    for (double g : grazing_levels) {
        if (grazing_rays_per_level == 0) break;
        const std::size_t first = in.rays.size();
        in.rays.append(accuracy::grazing_rays(grazing_rays_per_level, seed + ++stream, g));
        in.grazing.push_back({g, first, in.rays.size() - first});
    }
    return in;
}

ErrorStats measure_error(const ErrorInputs& in, std::span<const float> out,
                         const ErrorReference& reference) {
    if (out.size() != in.rays.d.size())
        bad_input("measure_error: the output holds a different number of rays than the inputs");
    auto r_at = [&](std::size_t i) { return V3f{out[3 * i], out[3 * i + 1], out[3 * i + 2]}; };
    ErrorStats s;
    s.measured = true;
    s.reference = reference.name();
    double max_ulp = 0, sum_ulp = 0, max_angle = 0, sum_angle = 0;
    std::size_t measured = 0, non_finite = 0;
    const auto n = static_cast<std::ptrdiff_t>(in.random);
#pragma omp parallel for schedule(static) \
    reduction(max : max_ulp, max_angle) reduction(+ : sum_ulp, sum_angle, measured, non_finite)
    for (std::ptrdiff_t k = 0; k < n; ++k) {
        const auto i = static_cast<std::size_t>(k);
        const V3f d = in.rays.dir(i), nn = in.rays.normal(i), r = r_at(i);
        if (!ref::finite(r)) {
            ++non_finite;
            continue;
        }
        const V3l R = exact_for(reference, d, nn), rl(r);
        const long double ulp = ref::ulp_f32(ref::length(V3l(d)));
        const long double e =
            std::max({std::fabs(rl.x - R.x), std::fabs(rl.y - R.y), std::fabs(rl.z - R.z)}) / ulp;
        const double a = double(ref::angle_deg(rl, R));
        max_ulp = std::max(max_ulp, double(e));
        sum_ulp += double(e);
        max_angle = std::max(max_angle, a);
        sum_angle += a;
        ++measured;
    }
    s.rays = measured;
    s.non_finite = non_finite;
    s.max_ulp = max_ulp;
    s.max_angle_deg = max_angle;
    s.mean_ulp = measured ? sum_ulp / double(measured) : 0;
    s.mean_angle_deg = measured ? sum_angle / double(measured) : 0;

    // The grazing rays: the exact reflection lies on the other side of the surface from D
    // (R_exact.N = -(D.N) for the mirror, (D.N)(1 - 2|N|^2) for the formula, and |N|^2 > 1/2), so
    // r must have sign(r.N) = -sign(D.N); a zero r.N is on the surface, also counted.
    for (const auto& level : in.grazing) {
        GrazingCount g{level.cos_theta, level.count, 0};
        for (std::size_t i = level.first; i < level.first + level.count; ++i) {
            const V3l d(in.rays.dir(i)), nn(in.rays.normal(i)), r(r_at(i));
            const long double dn = d.x * nn.x + d.y * nn.y + d.z * nn.z;
            const long double rn = r.x * nn.x + r.y * nn.y + r.z * nn.z;
            g.wrong_side += !(rn * dn < 0);  // NaN r counts as wrong
        }
        s.grazing.push_back(g);
    }
    return s;
}

}  // namespace bounce::bench
