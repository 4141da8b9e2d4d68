// A scalar reference renderer in double precision of the scene model of kernels/render.cl
// (docs/SCENES.md, "Rendering"): the same camera, the same random numbers (integer hash, exact in
// both), the same shading formulas, but brute-force intersection in double and none of the
// float32 roundings. The tests compare bounce's images with it pixel by pixel
// (docs/ACCURACY.md section 16).
//
// Beside each pixel's value it reports what the comparison needs to be fair at discontinuities:
// a signature of the pixel's paths (the primitives hit, the checker cells, which lights were
// visible and above the horizon, at every bounce), and how much the pixel changes when every
// sample moves by kPerturbPixels. A pixel whose signature changes under that shift lies on an
// edge (a silhouette, a checker border, a shadow boundary): a float32 renderer may land on either
// side of it, so it is not compared; elsewhere the change measures the pixel's slope.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "bounce/render/render_scene.hpp"

namespace bounce::refrender {

using V3 = std::array<double, 3>;

inline V3 v3(const Float3& f) { return {f[0], f[1], f[2]}; }
inline V3 operator+(V3 a, V3 b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
inline V3 operator-(V3 a, V3 b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
inline V3 operator*(double s, V3 a) { return {s * a[0], s * a[1], s * a[2]}; }
inline V3 mul(V3 a, V3 b) { return {a[0] * b[0], a[1] * b[1], a[2] * b[2]}; }
inline double dot(V3 a, V3 b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline V3 cross(V3 a, V3 b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
inline V3 normalize(V3 a) { return (1 / std::sqrt(dot(a, a))) * a; }
inline V3 lerp(V3 a, V3 b, double s) { return a + s * (b - a); }

// kernels/render.cl's hash and uniform numbers, bit for bit.
inline std::uint32_t pcg(std::uint32_t v) {
    const std::uint32_t state = v * 747796405u + 2891336453u;
    const std::uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
inline std::uint32_t seed_key(std::uint64_t seed) {
    return pcg(std::uint32_t(seed) ^ pcg(std::uint32_t(seed >> 32)));
}
inline double uniform(std::uint32_t key, std::uint32_t pixel, std::uint32_t sample,
                      std::uint32_t dim) {
    const std::uint32_t h = pcg(key ^ pcg(pixel ^ pcg(sample * 2u + dim)));
    return double(h >> 8) * 0x1p-24;
}

// A sample's shift, in pixels, for the edge and slope detection.
inline constexpr double kPerturbPixels = 1e-3;

struct Options {
    int width = 0, height = 0;  // 0: the camera's
    int spp = 1;
    int max_depth = 4;
    std::uint64_t seed = 0;
};

struct Pixel {
    V3 value{};         // mean radiance
    double slope = 0;   // largest change of a component under a shift of kPerturbPixels
    bool edge = false;  // the path signature changes under that shift
};

class Reference {
  public:
    explicit Reference(const RenderScene& s) : s_(s), prim_material_(s.primitive_materials()) {
        for (const auto& m : s.shapes.meshes)
            for (std::size_t t = 0; t < m.triangle_count(); ++t) {
                Tri tri;
                for (int k = 0; k < 3; ++k) {
                    const std::uint32_t vi = m.indices[3 * t + k];
                    tri.p[k] = {m.positions[3 * vi], m.positions[3 * vi + 1],
                                m.positions[3 * vi + 2]};
                }
                tri.prim = m.first_prim + std::int32_t(t);
                tris_.push_back(tri);
            }
    }

    // Pixel values of the whole image (rows top to bottom).
    std::vector<Pixel> render(const Options& o) const {
        const int W = o.width > 0 ? o.width : s_.camera.width;
        const int H = o.height > 0 ? o.height : s_.camera.height;
        frame(W, H);
        std::vector<Pixel> out(std::size_t(W) * H);
        const std::uint32_t key = seed_key(o.seed);
        int m = 0;
        while ((m + 1) * (m + 1) <= o.spp) ++m;
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const std::uint32_t i = std::uint32_t(y) * std::uint32_t(W) + std::uint32_t(x);
                static constexpr double shifts[5][2] = {{0, 0},
                                                        {kPerturbPixels, 0},
                                                        {-kPerturbPixels, 0},
                                                        {0, kPerturbPixels},
                                                        {0, -kPerturbPixels}};
                V3 vals[5]{};
                std::vector<std::int64_t> sigs[5];
                for (int s = 0; s < o.spp; ++s) {
                    const double u0 = uniform(key, i, std::uint32_t(s), 0),
                                 u1 = uniform(key, i, std::uint32_t(s), 1);
                    const bool strat = s < m * m;
                    const double jx = strat ? (s % m + u0) / m : u0,
                                 jy = strat ? (s / m + u1) / m : u1;
                    for (int k = 0; k < 5; ++k)
                        vals[k] = vals[k] + trace(x + jx + shifts[k][0], y + jy + shifts[k][1],
                                                  o.max_depth, sigs[k]);
                }
                Pixel& p = out[i];
                p.value = (1.0 / o.spp) * vals[0];
                for (int k = 1; k < 5; ++k) {
                    p.edge = p.edge || sigs[k] != sigs[0];
                    for (int c = 0; c < 3; ++c)
                        p.slope = std::max(p.slope, std::abs((vals[k][c] - vals[0][c]) / o.spp));
                }
            }
        return out;
    }

  private:
    struct Tri {
        V3 p[3];
        std::int32_t prim;
    };
    struct HitRec {
        double t = std::numeric_limits<double>::infinity();
        std::int32_t prim = -1;
        V3 n{};  // geometric unit normal (not yet facing the ray)
        double u = 0, v = 0;
    };

    mutable V3 org_{}, corner_{}, du_{}, dv_{};

    void frame(int W, int H) const {
        const RenderCamera& c = s_.camera;
        const V3 f = normalize(v3(c.look_at) - v3(c.position));
        const V3 r = normalize(cross(f, v3(c.up)));
        const V3 u = cross(r, f);
        const double th = std::tan(double(c.vfov_deg) * M_PI / 360.0), tw = th * W / H;
        org_ = v3(c.position);
        corner_ = f - tw * r + th * u;
        du_ = (2 * tw / W) * r;
        dv_ = (-2 * th / H) * u;
    }

    // The closest hit with t in (tmin, tmax); equal t: the smaller primitive id (intersect.cl's
    // rule).
    HitRec closest(V3 o, V3 d, double tmin, double tmax, bool any = false) const {
        HitRec best;
        best.t = tmax;
        auto take = [&](double t, std::int32_t prim) {
            if (t > tmin && (t < best.t || (t == best.t && prim < best.prim))) {
                best.t = t;
                best.prim = prim;
                return true;
            }
            return false;
        };
        for (const auto& sp : s_.shapes.spheres) {
            const V3 f = o - v3(sp.center);
            const double a = dot(d, d), b = dot(f, d), r = sp.radius;
            const V3 vv = f - (b / a) * d;
            const double disc = r * r - dot(vv, vv);
            if (disc < 0) continue;
            const double q = -(b + std::copysign(std::sqrt(a * disc), b));
            const double c = dot(f, f) - r * r;
            double t0 = c / q, t1 = q / a;
            if (t0 > t1) std::swap(t0, t1);
            if (!take(t0, sp.prim)) take(t1, sp.prim);
            if (any && best.prim >= 0) return best;
        }
        for (const auto& pl : s_.shapes.planes) {
            const double t = dot(v3(pl.point) - o, v3(pl.normal)) / dot(d, v3(pl.normal));
            if (std::isfinite(t)) take(t, pl.prim);
            if (any && best.prim >= 0) return best;
        }
        for (const auto& tr : tris_) {
            // Moeller-Trumbore in double; the rays that graze an edge are the edge pixels.
            const V3 e1 = tr.p[1] - tr.p[0], e2 = tr.p[2] - tr.p[0];
            const V3 pv = cross(d, e2);
            const double det = dot(e1, pv);
            if (det == 0) continue;
            const V3 tv = o - tr.p[0];
            const double b1 = dot(tv, pv) / det;
            const V3 qv = cross(tv, e1);
            const double b2 = dot(d, qv) / det;
            if (b1 < 0 || b2 < 0 || b1 + b2 > 1) continue;
            if (take(dot(e2, qv) / det, tr.prim)) best.u = b1, best.v = b2;
            if (any && best.prim >= 0) return best;
        }
        return best;
    }

    // What intersect.cl's surface() reports: the unit normal and (u, v).
    void surface(HitRec& h, V3 p) const {
        const ShapeInfo& info = s_.shapes.shape_of(h.prim);
        if (info.type == ShapeType::sphere) {
            const Sphere& sp = s_.shapes.spheres[info.index];
            const V3 w = p - v3(sp.center);
            h.n = normalize(w);
            double phi = std::atan2(h.n[1], h.n[0]);
            if (phi < 0) phi += 2 * M_PI;
            h.u = phi / (2 * M_PI);
            h.v = std::acos(std::clamp(h.n[2], -1.0, 1.0)) / M_PI;
        } else if (info.type == ShapeType::plane) {
            const Plane& pl = s_.shapes.planes[info.index];
            const V3 n = v3(pl.normal);
            h.n = n;
            // Duff et al. 2017's orthonormal basis of n (as intersect.cl's surface kernel).
            const double sg = std::copysign(1.0, n[2]), a = -1 / (sg + n[2]), b = n[0] * n[1] * a;
            const V3 b1 = {1 + sg * n[0] * n[0] * a, sg * b, -sg * n[0]};
            const V3 b2 = {b, sg + n[1] * n[1] * a, -n[1]};
            const V3 w = p - v3(pl.point);
            h.u = dot(w, b1);
            h.v = dot(w, b2);
        } else {
            const Tri& tr = *std::find_if(tris_.begin(), tris_.end(),
                                          [&](const Tri& t) { return t.prim == h.prim; });
            h.n = normalize(cross(tr.p[1] - tr.p[0], tr.p[2] - tr.p[0]));
        }
    }

    V3 background(V3 d) const {
        const RenderBackground& b = s_.background;
        if (b.type == BackgroundType::constant) return v3(b.color);
        if (b.type == BackgroundType::sky)
            return d[1] >= 0 ? lerp(v3(b.horizon), v3(b.zenith), d[1])
                             : lerp(v3(b.horizon), v3(b.ground), -d[1]);
        const int w = b.env_width, h = b.env_height;
        const double lon = std::atan2(d[0], d[2]), lat = std::atan2(d[1], std::hypot(d[0], d[2]));
        const double fx = std::clamp((0.5 - lon / (2 * M_PI)) * (w - 1), 0.0, double(w - 1));
        const double fy = std::clamp((0.5 - lat / M_PI) * (h - 1), 0.0, double(h - 1));
        const int x0 = std::min(int(fx), w - 2), y0 = std::min(int(fy), h - 2);
        const double ax = fx - x0, ay = fy - y0;
        auto texel = [&](int x, int y) {
            const float* t = &b.env_rgb[3 * (std::size_t(y) * w + x)];
            return V3{t[0], t[1], t[2]};
        };
        const V3 top = lerp(texel(x0, y0), texel(x0 + 1, y0), ax);
        const V3 bottom = lerp(texel(x0, y0 + 1), texel(x0 + 1, y0 + 1), ax);
        return double(b.scale) * lerp(top, bottom, ay);
    }

    // One camera sample at image point (px, py): its radiance; its events go into `sig`.
    V3 trace(double px, double py, int max_depth, std::vector<std::int64_t>& sig) const {
        V3 o = org_, d = normalize(corner_ + px * du_ + py * dv_);
        V3 thr{1, 1, 1}, L{0, 0, 0};
        for (int depth = 0;; ++depth) {
            HitRec h = closest(o, d, depth == 0 ? 0.0 : kSpawnT * scale(o),
                               std::numeric_limits<double>::infinity());
            sig.push_back(h.prim);
            if (h.prim < 0) {
                const double lon = std::atan2(d[0], d[2]);
                sig.push_back(std::abs(lon) > M_PI / 2 ? (lon > 0 ? 1 : -1) : 0);  // the map's seam
                return L + mul(thr, background(d));
            }
            const V3 p = o + h.t * d;
            surface(h, p);
            V3 n = h.n;
            if (dot(n, d) > 0) n = -1.0 * n;
            const RenderMaterial& m = s_.materials[prim_material_[h.prim]];
            V3 albedo = v3(m.albedo);
            if (m.checker) {
                // The cell itself, not only its parity: a shift that crosses two borders keeps the
                // parity, but the pixel is no less ill-conditioned.
                const long long cu = (long long)std::floor(h.u / m.checker_size);
                const long long cv = (long long)std::floor(h.v / m.checker_size);
                sig.push_back(cu);
                sig.push_back(cv);
                if ((cu + cv) & 1) albedo = v3(m.checker_albedo);
            }
            const V3 view = -1.0 * d;
            for (const RenderLight& l : s_.lights) {
                V3 wl, e;
                double tmax;
                if (l.type == LightType::point) {
                    const V3 to = v3(l.position) - p;
                    const double d2 = dot(to, to), dist = std::sqrt(d2);
                    wl = (1 / dist) * to;
                    e = (1 / d2) * v3(l.intensity);
                    tmax = dist * (1 - 1e-4);
                } else {
                    wl = -1.0 * v3(l.direction);
                    e = v3(l.intensity);
                    tmax = std::numeric_limits<double>::infinity();
                }
                const double cos_l = dot(n, wl);
                bool lit = cos_l > 0;
                if (lit) lit = closest(p, wl, kSpawnT * scale(p), tmax, true).prim < 0;
                sig.push_back(cos_l > 0 ? (lit ? 2 : 1) : 0);
                if (!lit) continue;
                const V3 r = 2 * dot(wl, n) * n - wl;  // reflect(-wl, n)
                const double cos_r = dot(r, view);
                const double spec =
                    cos_r > 0 ? m.highlight_strength * std::pow(cos_r, double(m.highlight_exponent))
                              : 0;
                const double kd = cos_l / M_PI;
                L = L + mul(thr, mul(e, V3{kd * albedo[0] + spec, kd * albedo[1] + spec,
                                           kd * albedo[2] + spec}));
            }
            if (!(m.is_mirror() && depth < max_depth)) return L;
            const double c = 1 - std::clamp(-dot(d, n), 0.0, 1.0), c5 = c * c * c * c * c;
            const V3 r0 = v3(m.mirror);
            thr = mul(thr, m.fresnel ? r0 + c5 * (V3{1, 1, 1} - r0) : r0);
            d = d - 2 * dot(d, n) * n;
            o = p;
        }
    }

    // Secondary rays start kSpawnT x (1 + |p|) along: far above double's rounding of the hit
    // point (1e-16 relative) and far below any feature of the scenes.
    static constexpr double kSpawnT = 1e-9;
    static double scale(V3 p) {
        return 1 + std::max({std::abs(p[0]), std::abs(p[1]), std::abs(p[2])});
    }

    const RenderScene& s_;
    std::vector<std::int32_t> prim_material_;
    std::vector<Tri> tris_;
};

}  // namespace bounce::refrender
