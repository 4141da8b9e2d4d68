// Generated scenes (scene_gen.hpp). Positions are computed in double on the unit shape, placed in
// double and rounded to float once, so that the same mesh at another scale differs only by that
// rounding; random scenes draw from SplitMix64 (core/splitmix64.hpp), whose output is the same
// everywhere.
#include "bounce/geometry/scene_gen.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <numbers>
#include <numeric>
#include <utility>

#include "bounce/core/error.hpp"
#include "bounce/core/splitmix64.hpp"

namespace bounce::gen {

namespace {

using Vec = std::array<double, 3>;

constexpr double kPi = std::numbers::pi;

Vec operator+(Vec a, Vec b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
Vec operator-(Vec a, Vec b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec operator*(double s, Vec a) { return {s * a[0], s * a[1], s * a[2]}; }
double dot(Vec a, Vec b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec cross(Vec a, Vec b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
Vec normalize(Vec a) { return (1 / std::sqrt(dot(a, a))) * a; }

// Builds a mesh from unit-shape vertices in double.
struct MeshBuilder {
    std::vector<Vec> vertices;
    std::vector<std::uint32_t> indices;

    std::uint32_t vertex(Vec p) {
        vertices.push_back(p);
        return std::uint32_t(vertices.size() - 1);
    }
    void triangle(std::uint32_t a, std::uint32_t b, std::uint32_t c) {
        indices.insert(indices.end(), {a, b, c});
    }
    TriangleMesh finish(const Placement& at) && {
        TriangleMesh m;
        m.positions.reserve(3 * vertices.size());
        for (const Vec& p : vertices)
            for (int k = 0; k < 3; ++k)
                m.positions.push_back(float(at.center[k] + at.scale * p[k]));
        m.indices = std::move(indices);
        return m;
    }
};

void check_placement(const Placement& at, const char* what) {
    if (!(std::isfinite(at.scale) && at.scale > 0))
        bad_input(std::string(what) + ": scale must be finite and > 0, got " +
                  std::to_string(at.scale));
    for (double c : at.center)
        if (!std::isfinite(c)) bad_input(std::string(what) + ": center must be finite");
}

Scene one_mesh(TriangleMesh m, std::string where) {
    Scene s;
    s.add_mesh(std::move(m), std::move(where));
    return s;
}

// A camera on the side `from` of the bounding sphere (center, radius), far enough that the sphere
// fits the vertical field of view, times `zoom` (< 1 fills the frame more).
Camera frame(Vec lo, Vec hi, Vec from, double vfov_degrees, double zoom) {
    Vec center = 0.5 * (lo + hi);
    double radius = 0.5 * std::sqrt(dot(hi - lo, hi - lo));
    double dist = zoom * radius / std::sin(0.5 * vfov_degrees * kPi / 180);
    Vec eye = center + dist * normalize(from);
    Camera c;
    c.eye = {float(eye[0]), float(eye[1]), float(eye[2])};
    c.look_at = {float(center[0]), float(center[1]), float(center[2])};
    c.up = {0, 1, 0};
    c.vfov_degrees = float(vfov_degrees);
    return c;
}

// The bounds of a scene's spheres and triangles, in double.
std::pair<Vec, Vec> bounds(const Scene& s) {
    Vec lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
    auto grow = [&](Vec p, double r) {
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], p[k] - r);
            hi[k] = std::max(hi[k], p[k] + r);
        }
    };
    for (const auto& sp : s.spheres) grow({sp.center[0], sp.center[1], sp.center[2]}, sp.radius);
    for (const auto& m : s.meshes)
        for (std::size_t i = 0; i < m.positions.size(); i += 3)
            grow({m.positions[i], m.positions[i + 1], m.positions[i + 2]}, 0);
    return {lo, hi};
}

}  // namespace

// ---- closed meshes
// -------------------------------------------------------------------------------

TriangleMesh icosphere_mesh(int subdivisions, Placement at) {
    if (subdivisions < 0 || subdivisions > 8)
        bad_input("icosphere: subdivisions must be in [0, 8], got " + std::to_string(subdivisions));
    check_placement(at, "icosphere");
    const double t = (1 + std::sqrt(5.0)) / 2;
    MeshBuilder b;
    for (Vec p : {Vec{-1, t, 0}, Vec{1, t, 0}, Vec{-1, -t, 0}, Vec{1, -t, 0}, Vec{0, -1, t},
                  Vec{0, 1, t}, Vec{0, -1, -t}, Vec{0, 1, -t}, Vec{t, 0, -1}, Vec{t, 0, 1},
                  Vec{-t, 0, -1}, Vec{-t, 0, 1}})
        b.vertex(normalize(p));
    // Counter-clockwise seen from outside.
    b.indices = {0, 11, 5,  0, 5,  1, 0, 1, 7, 0, 7,  10, 0, 10, 11, 1, 5, 9, 5, 11,
                 4, 11, 10, 2, 10, 7, 6, 7, 1, 8, 3,  9,  4, 3,  4,  2, 3, 2, 6, 3,
                 6, 8,  3,  8, 9,  4, 9, 5, 2, 4, 11, 6,  2, 10, 8,  6, 7, 9, 8, 1};
    for (int s = 0; s < subdivisions; ++s) {
        // Each edge's midpoint once, keyed by its two vertices, so neighbours share it.
        std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> mid;
        auto midpoint = [&](std::uint32_t i, std::uint32_t j) {
            auto key = std::minmax(i, j);
            auto [it, fresh] = mid.try_emplace(key, 0);
            if (fresh) it->second = b.vertex(normalize(b.vertices[i] + b.vertices[j]));
            return it->second;
        };
        std::vector<std::uint32_t> old = std::move(b.indices);
        b.indices.clear();
        b.indices.reserve(4 * old.size());
        for (std::size_t f = 0; f < old.size(); f += 3) {
            std::uint32_t v0 = old[f], v1 = old[f + 1], v2 = old[f + 2];
            std::uint32_t a = midpoint(v0, v1), c = midpoint(v1, v2), d = midpoint(v2, v0);
            b.triangle(v0, a, d);
            b.triangle(a, v1, c);
            b.triangle(d, c, v2);
            b.triangle(a, c, d);
        }
    }
    return std::move(b).finish(at);
}

TriangleMesh cube_mesh(Placement at) {
    check_placement(at, "cube");
    MeshBuilder b;
    // Vertex i has x = bit 0, y = bit 1, z = bit 2 (0: -1, 1: +1).
    for (int i = 0; i < 8; ++i)
        b.vertex({i & 1 ? 1.0 : -1.0, i & 2 ? 1.0 : -1.0, i & 4 ? 1.0 : -1.0});
    // Each face as a cycle of corners, then wound so that its normal points away from the center.
    const std::uint32_t faces[6][4] = {{0, 2, 6, 4}, {1, 3, 7, 5}, {0, 1, 5, 4},
                                       {2, 3, 7, 6}, {0, 1, 3, 2}, {4, 5, 7, 6}};
    for (const auto& q : faces) {
        const auto& v = b.vertices;
        Vec n = cross(v[q[1]] - v[q[0]], v[q[2]] - v[q[0]]);
        bool outward = dot(n, v[q[0]] + v[q[2]]) > 0;
        if (outward) {
            b.triangle(q[0], q[1], q[2]);
            b.triangle(q[0], q[2], q[3]);
        } else {
            b.triangle(q[0], q[2], q[1]);
            b.triangle(q[0], q[3], q[2]);
        }
    }
    return std::move(b).finish(at);
}

TriangleMesh torus_mesh(int major_segments, int minor_segments, double minor, Placement at) {
    if (major_segments < 3 || minor_segments < 3)
        bad_input("torus: segment counts must be >= 3, got " + std::to_string(major_segments) +
                  " x " + std::to_string(minor_segments));
    if (std::size_t(major_segments) * std::size_t(minor_segments) > (std::size_t(1) << 31))
        bad_input("torus: more than 2^32 triangles");
    if (!(minor > 0 && minor < 1))
        bad_input("torus: the minor radius must be in (0, 1), got " + std::to_string(minor));
    check_placement(at, "torus");
    const std::uint32_t M = std::uint32_t(major_segments), N = std::uint32_t(minor_segments);
    MeshBuilder b;
    b.vertices.reserve(std::size_t(M) * N);
    for (std::uint32_t i = 0; i < M; ++i) {
        double phi = 2 * kPi * i / M;
        for (std::uint32_t j = 0; j < N; ++j) {
            double theta = 2 * kPi * j / N;
            double rho = 1 + minor * std::cos(theta);
            b.vertex({rho * std::cos(phi), rho * std::sin(phi), minor * std::sin(theta)});
        }
    }
    // d/dphi x d/dtheta points out, so (i, j), (i+1, j), (i+1, j+1) winds counter-clockwise
    // seen from outside.
    b.indices.reserve(6 * std::size_t(M) * N);
    auto id = [&](std::uint32_t i, std::uint32_t j) { return (i % M) * N + (j % N); };
    for (std::uint32_t i = 0; i < M; ++i)
        for (std::uint32_t j = 0; j < N; ++j) {
            std::uint32_t a = id(i, j), bb = id(i + 1, j), c = id(i + 1, j + 1), d = id(i, j + 1);
            b.triangle(a, bb, c);
            b.triangle(a, c, d);
        }
    return std::move(b).finish(at);
}

TriangleMesh closed_mesh(std::size_t triangles, Placement at) {
    if (triangles < 18 || triangles > (std::size_t(1) << 31))
        bad_input("closed_mesh: triangles must be in [18, 2^31], got " + std::to_string(triangles));
    // Minor radius 1/4: quads about square when the major ring has 4x the segments.
    const double aspect = 4;
    auto n = std::max<std::size_t>(3, std::size_t(std::ceil(std::sqrt(triangles / (2 * aspect)))));
    auto m = std::max<std::size_t>(3, (triangles + 2 * n - 1) / (2 * n));
    return torus_mesh(int(m), int(n), 1 / aspect, at);
}

Scene icosphere(int subdivisions, Placement at) {
    return one_mesh(icosphere_mesh(subdivisions, at),
                    "generated icosphere(" + std::to_string(subdivisions) + ")");
}
Scene cube(Placement at) { return one_mesh(cube_mesh(at), "generated cube"); }
Scene closed(std::size_t triangles, Placement at) {
    return one_mesh(closed_mesh(triangles, at),
                    "generated closed_mesh(" + std::to_string(triangles) + ")");
}

// ---- bench scenes
// --------------------------------------------------------------------------------

Scene spheres(std::size_t count, std::uint64_t seed) {
    if (count == 0 || count > 10'000'000)
        bad_input("spheres: count must be in [1, 1e7], got " + std::to_string(count));
    Scene s;
    if (count == 10) {
        // A ring of ten unit spheres of two sizes, bobbing up and down: a scene a primary ray
        // crosses in at most a few candidates.
        for (int i = 0; i < 10; ++i) {
            double a = 2 * kPi * i / 10;
            float r = i % 2 ? 0.6f : 0.9f;
            s.add_sphere(
                {float(4 * std::cos(a)), float(i % 2 ? 0.3 : -0.3), float(4 * std::sin(a))}, r,
                "generated spheres-10[" + std::to_string(i) + "]");
        }
        return s;
    }
    // A slab of random spheres, side growing with the count so that the density stays put
    // (about one sphere per 4 unit cubes at radius 0.2..0.6).
    SplitMix64 rng{seed};
    double side = std::cbrt(double(count) * 4 / 0.2);
    double height = 0.2 * side;
    for (std::size_t i = 0; i < count; ++i) {
        double x = rng.uniform(-side / 2, side / 2);
        double y = rng.uniform(-height / 2, height / 2);
        double z = rng.uniform(-side / 2, side / 2);
        double r = rng.uniform(0.2, 0.6);
        s.add_sphere({float(x), float(y), float(z)}, float(r),
                     "generated spheres[" + std::to_string(i) + "]");
    }
    return s;
}

TriangleMesh heightfield_mesh(int nx, int nz, Placement at) {
    if (nx < 2 || nz < 2 || std::size_t(nx) * std::size_t(nz) > (std::size_t(1) << 31))
        bad_input("heightfield: the grid must be at least 2 x 2 and under 2^31 vertices, got " +
                  std::to_string(nx) + " x " + std::to_string(nz));
    check_placement(at, "heightfield");
    MeshBuilder b;
    b.vertices.reserve(std::size_t(nx) * nz);
    for (int k = 0; k < nz; ++k) {
        double z = -1 + 2.0 * k / (nz - 1);
        for (int i = 0; i < nx; ++i) {
            double x = -1 + 2.0 * i / (nx - 1);
            // Smooth rolling hills; the amplitudes add up to 0.25, so |y| <= 0.25.
            double y = 0.10 * std::sin(3 * x + 0.5) * std::cos(2 * z) +
                       0.08 * std::sin(5.3 * x + 4.1 * z) + 0.05 * std::cos(9.7 * z - 3.1 * x) +
                       0.02 * std::sin(17 * x) * std::sin(19 * z);
            b.vertex({x, y, z});
        }
    }
    // (a, c, b) and (a, d, c) wind counter-clockwise seen from above (+y).
    auto id = [&](int i, int k) { return std::uint32_t(k * nx + i); };
    b.indices.reserve(6 * std::size_t(nx - 1) * (nz - 1));
    for (int k = 0; k + 1 < nz; ++k)
        for (int i = 0; i + 1 < nx; ++i) {
            std::uint32_t a = id(i, k), bb = id(i + 1, k), c = id(i + 1, k + 1), d = id(i, k + 1);
            b.triangle(a, c, bb);
            b.triangle(a, d, c);
        }
    return std::move(b).finish(at);
}

TriangleMesh torus_knot_mesh(int along, int around, int p, int q, double tube, Placement at) {
    if (along < 3 || around < 3 ||
        std::size_t(along) * std::size_t(around) > (std::size_t(1) << 31))
        bad_input("torus_knot: segment counts must be >= 3 and their product under 2^31, got " +
                  std::to_string(along) + " x " + std::to_string(around));
    if (p < 1 || q < 1 || std::gcd(p, q) != 1)
        bad_input("torus_knot: p and q must be positive and coprime, got " + std::to_string(p) +
                  ", " + std::to_string(q));
    if (!(tube > 0 && tube < 1))
        bad_input("torus_knot: the tube radius must be in (0, 1), got " + std::to_string(tube));
    check_placement(at, "torus_knot");
    // The curve lies on a torus of radii 2 and 1; d is the unit direction from that torus's core
    // circle to the curve, never parallel to the tangent and periodic in t, so the frame (n, b)
    // built from it closes up with no twist seam. For (2, 3) strands stay about 1.66 apart and the
    // curvature radius stays above 1.43 (checked numerically), so tubes up to 0.8 do not meet.
    auto curve = [&](double t) {
        return Vec{(2 + std::cos(q * t)) * std::cos(p * t), (2 + std::cos(q * t)) * std::sin(p * t),
                   -std::sin(q * t)};
    };
    auto tangent = [&](double t) {
        return normalize(Vec{
            -q * std::sin(q * t) * std::cos(p * t) - p * (2 + std::cos(q * t)) * std::sin(p * t),
            -q * std::sin(q * t) * std::sin(p * t) + p * (2 + std::cos(q * t)) * std::cos(p * t),
            -q * std::cos(q * t)});
    };
    MeshBuilder b;
    b.vertices.reserve(std::size_t(along) * around);
    for (int i = 0; i < along; ++i) {
        double t = 2 * kPi * i / along;
        Vec c = curve(t), T = tangent(t);
        Vec d{std::cos(q * t) * std::cos(p * t), std::cos(q * t) * std::sin(p * t),
              -std::sin(q * t)};
        Vec n = normalize(d - dot(d, T) * T);
        Vec bn = cross(T, n);
        for (int j = 0; j < around; ++j) {
            double s = 2 * kPi * j / around;
            b.vertex(c + tube * (std::cos(s) * n + std::sin(s) * bn));
        }
    }
    // d/ds x d/dt = bn x T = n points out: (i, j), (i, j+1), (i+1, j+1) is counter-clockwise.
    auto id = [&](int i, int j) { return std::uint32_t((i % along) * around + (j % around)); };
    b.indices.reserve(6 * std::size_t(along) * around);
    for (int i = 0; i < along; ++i)
        for (int j = 0; j < around; ++j) {
            std::uint32_t a = id(i, j), bb = id(i, j + 1), c = id(i + 1, j + 1), d = id(i + 1, j);
            b.triangle(a, bb, c);
            b.triangle(a, c, d);
        }
    return std::move(b).finish(at);
}

const std::vector<std::string>& bench_scene_names() {
    static const std::vector<std::string> names{"spheres-10", "spheres-1000", "heightfield",
                                                "mesh-2m"};
    return names;
}

BenchScene bench_scene(std::string_view name, std::uint64_t seed) {
    BenchScene b;
    b.name = std::string(name);
    const double vfov = 40;
    if (name == "spheres-10") {
        b.scene = spheres(10, seed);
        auto [lo, hi] = bounds(b.scene);
        b.camera = frame(lo, hi, {0, 0.8, 1}, vfov, 0.8);
    } else if (name == "spheres-1000") {
        b.scene = spheres(1000, seed);
        auto [lo, hi] = bounds(b.scene);
        b.camera = frame(lo, hi, {0, 0.8, 1}, vfov, 0.8);
    } else if (name == "heightfield") {
        b.scene = one_mesh(heightfield_mesh(512, 512), "generated heightfield");
        auto [lo, hi] = bounds(b.scene);
        b.camera = frame(lo, hi, {0, 1, 1}, vfov, 0.75);
    } else if (name == "mesh-2m") {
        b.scene = one_mesh(torus_knot_mesh(4000, 250, 2, 3, 0.4), "generated mesh-2m");
        auto [lo, hi] = bounds(b.scene);
        b.camera = frame(lo, hi, {0.3, 0.5, 1}, vfov, 0.8);
    } else {
        std::string list;
        for (const auto& n : bench_scene_names()) list += (list.empty() ? "" : ", ") + n;
        bad_input("unknown bench scene \"" + std::string(name) + "\"; expected one of " + list);
    }
    return b;
}

}  // namespace bounce::gen
