// The ray generators of the accuracy checks: random unit rays, grazing rays and the hard cases.
#include "bounce/accuracy/accuracy.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "bounce/accuracy/internal.hpp"

namespace bounce::accuracy {

using namespace internal;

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
