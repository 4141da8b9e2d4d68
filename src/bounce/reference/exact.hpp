// The exact (long double) answer of one primitive for one ray with the docs/ACCURACY.md §15 error
// bounds on the kernel's float t: what the intersection tests judge the kernel's hits by.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>

#include "bounce/reference/intersect.hpp"

namespace bounce::ref {

// --- The exact answer of one primitive for one ray, with the §15 bounds on the kernel's t. A
// primitive is judged by: its exact roots t[i] (a sphere has two; a plane and a triangle one: the t
// of its plane), the bound dt[i] on the kernel's float t against each (+inf: ill-conditioned, not
// compared), and whether the ray is inside it exactly (the line meets the sphere, passes inside the
// triangle's edges, is not parallel to the plane) or so close to its boundary that rounding may
// decide either way (marginal: a grazing sphere, an edge or vertex, a near-parallel plane).
struct ExactCandidate {
    int roots = 0;
    long double t[2]{};
    long double dt[2]{};
    bool inside = false;
    bool marginal = false;
    // Above tmin, a band within which the kernel may refuse a hit on purpose: a root is a definite
    // hit only beyond tmin + dt + reject. 0 for spheres and planes, which take all of [tmin, tmax];
    // for a triangle the smaller of its two refusal bounds (§15.3).
    long double reject = 0;
};
using LVec = Vec3<long double>;

inline ExactCandidate sphere_exact(LVec o, LVec d, LVec center, long double r) {
    const SphereTerms<long double> k = sphere_terms(o, d, center, r);
    const long double g = kIntersectSlack, inf = std::numeric_limits<long double>::infinity();
    const LVec f = k.f, v = k.v;
    const long double F2 = dot(f, f), L = std::sqrt(k.a);
    const long double Sfd = dot(vabs(f), vabs(d));
    const long double h2 = k.delta;
    const long double Eh2 = g * (gamma32(2) * (r * r + std::fabs(h2)) + gamma32(6) * dot(v, v) +
                                 2 * gamma32(1) * dot(vabs(v), vabs(f)) +
                                 2 * gamma32(10) * (Sfd / k.a) * dot(vabs(v), vabs(d)));
    ExactCandidate e;
    e.marginal = std::fabs(h2) <= Eh2;
    e.inside = h2 > Eh2;
    if (!(h2 > -Eh2)) return e;  // no real root even after rounding: a definite miss
    const long double h = h2 > 0 ? std::sqrt(h2) : 0;
    const long double dh = std::min(h > 0 ? Eh2 / h : inf, std::sqrt(Eh2));
    const long double bh = std::fabs(k.bh), qs = bh + L * h;  // |q*|
    const long double dq = gamma32(4) * Sfd + L * dh + gamma32(6) * (bh + L * (h + dh));
    const long double tq = (h2 > 0 ? k.q : -(k.bh + std::copysign(0.0L, k.bh))) / k.a;
    const long double tc = h2 > 0 ? k.c / k.q : tq;
    const long double Ec = gamma32(5) * F2 + gamma32(1) * r * r + gamma32(1) * std::fabs(k.c);
    const long double dtq = g * (dq / k.a + gamma32(5) * qs / k.a);
    const long double dtc =
        dq >= qs ? inf : g * ((Ec + std::fabs(tc) * dq) / (qs - dq) + gamma32(1) * std::fabs(tc));
    const long double dt = std::max(dtq, dtc);
    // Both roots carry the larger bound: which formula gives the near root depends on sign(bh).
    e.roots = 2;
    e.t[0] = std::min(tq, tc), e.t[1] = std::max(tq, tc);
    e.dt[0] = e.dt[1] = dt;
    return e;
}

// The kernel measures from the anchor qa, the float rounding of the plane's point nearest the
// origin (scene.hpp plane_anchor): within u |qa_i| per component of the exact plane, so its
// numerator's error is gamma_4 sum |(qa - o)_i n_i| + gamma_1 sum |qa_i n_i| (§15.2).
inline ExactCandidate plane_exact(LVec o, LVec d, LVec q, LVec n, LVec qa) {
    const long double g = kIntersectSlack, inf = std::numeric_limits<long double>::infinity();
    const LVec w = q - o, wa = qa - o;
    const long double num = dot(w, n), den = dot(d, n);
    const long double Swn =
                          dot(vabs(wa), vabs(n)) + gamma32(1) / gamma32(4) * dot(vabs(qa), vabs(n)),
                      Sdn = dot(vabs(d), vabs(n));
    ExactCandidate e;
    e.marginal = std::fabs(den) <= g * gamma32(3) * Sdn;
    e.inside = !e.marginal;
    e.roots = 1;
    if (e.marginal) {  // near-parallel: the kernel's t is unbounded (or the line lies in the plane)
        e.t[0] = den != 0 ? num / den : (num == 0 ? 0 : inf);
        e.dt[0] = inf;
        return e;
    }
    const long double t = num / den;
    e.t[0] = t;
    e.dt[0] = g * ((gamma32(4) * Swn + std::fabs(t) * gamma32(3) * Sdn) /
                       (std::fabs(den) - gamma32(3) * Sdn) * (1 + gamma32(1)) +
                   gamma32(1) * std::fabs(t));
    return e;
}

inline ExactCandidate triangle_exact(LVec o, LVec d, LVec p0, LVec p1, LVec p2) {
    const long double g = kIntersectSlack, inf = std::numeric_limits<long double>::infinity();
    const TriangleTerms<long double> k = triangle_terms(o, d, p0, p1, p2);
    const long double sx = std::fabs(k.Sx), sy = std::fabs(k.Sy);
    // Errors of the sheared coordinates of one vertex (relative vertex a).
    auto dX = [&](LVec a, long double x) {
        return gamma32(1) * std::fabs(x) + gamma32(2) * std::fabs(comp(a, k.kx)) +
               gamma32(4) * sx * std::fabs(comp(a, k.kz));
    };
    auto dY = [&](LVec a, long double y) {
        return gamma32(1) * std::fabs(y) + gamma32(2) * std::fabs(comp(a, k.ky)) +
               gamma32(4) * sy * std::fabs(comp(a, k.kz));
    };
    const long double dAx = dX(k.A, k.Ax), dAy = dY(k.A, k.Ay), dBx = dX(k.B, k.Bx),
                      dBy = dY(k.B, k.By), dCx = dX(k.C, k.Cx), dCy = dY(k.C, k.Cy);
    auto dE = [](long double ax, long double by, long double ay, long double bx, long double dax,
                 long double dby, long double day, long double dbx) {
        return gamma32(2) * (std::fabs(ax * by) + std::fabs(ay * bx)) +
               (1 + gamma32(2)) * (std::fabs(by) * dax + std::fabs(ax) * dby + std::fabs(bx) * day +
                                   std::fabs(ay) * dbx);
    };
    const long double dU = g * dE(k.Cx, k.By, k.Cy, k.Bx, dCx, dBy, dCy, dBx);
    const long double dV = g * dE(k.Ax, k.Cy, k.Ay, k.Cx, dAx, dCy, dAy, dCx);
    const long double dW = g * dE(k.Bx, k.Ay, k.By, k.Ax, dBx, dAy, dBy, dAx);
    const long double U = k.U, V = k.V, W = k.W;
    // Definitely of one sign: beyond its error. Inside: all three definitely on one side.
    const bool pu = U > dU, pv = V > dV, pw = W > dW, nu = U < -dU, nv = V < -dV, nw = W < -dW;
    const bool out_def = (pu || pv || pw) && (nu || nv || nw);
    ExactCandidate e;
    e.inside = (pu && pv && pw) || (nu && nv && nw);
    e.marginal = !e.inside && !out_def;
    if (out_def) return e;
    const long double ddet =
        dU + dV + dW + gamma32(2) * (std::fabs(U) + std::fabs(V) + std::fabs(W));
    const long double Zs[3] = {k.Az, k.Bz, k.Cz}, Es[3] = {U, V, W}, dEs[3] = {dU, dV, dW};
    long double dT = 0, sumEZ = 0;
    for (int j = 0; j < 3; ++j) {
        sumEZ += std::fabs(Es[j] * Zs[j]);
        dT += dEs[j] * std::fabs(Zs[j]) + std::fabs(Es[j]) * gamma32(3) * std::fabs(Zs[j]);
    }
    dT = gamma32(3) * sumEZ + (1 + gamma32(3)) * dT;
    e.roots = 1;
    if (!(ddet < std::fabs(k.det))) {  // degenerate (zero area seen from the ray): t unbounded
        e.t[0] = k.det != 0 ? k.Tn / k.det : 0;
        e.dt[0] = inf;
        e.inside = false;
        e.marginal = true;
        return e;
    }
    const long double t = k.Tn / k.det;
    e.t[0] = t;
    // The kernel refuses a hit that neither its float bound t_bound nor the double check puts
    // beyond tmin (§15.3). Its float evaluation of the bound, from the rounded E, z and t, exceeds
    // this exact one by at most the relative change of 1/det and the shift of |z_j - t| by |t^ -
    // t*| <= dt (first order), with room for the rest.
    const long double dsum = k.dE[0] + k.dE[1] + k.dE[2], adet = std::fabs(k.det);
    e.dt[0] = g * ((dT + std::fabs(t) * ddet) / (std::fabs(k.det) - ddet) * (1 + gamma32(2)) +
                   gamma32(2) * std::fabs(t));
    // Refused only where neither the float bound nor the double check (triangle_plane_check, whose
    // dt evaluated exactly is within its second-order terms of the kernel's) puts t beyond tmin.
    const long double dt_double = triangle_plane_check(o, d, p0, p1, p2).dt;
    e.reject = std::min(
        g * ((1 + 0x1p-4L) * k.t_bound * adet / (adet - ddet) + 2 * dsum * e.dt[0] / (adet - ddet)),
        2 * g * dt_double);
    return e;
}

// The exact candidate of primitive `prim` of `scene` for `ray`.
inline ExactCandidate exact_candidate(const Scene& scene, const Ray& ray, std::int32_t prim) {
    const LVec o = to_vec<long double>(ray.org), d = to_vec<long double>(ray.dir);
    const ShapeInfo& shape = scene.shape_of(prim);
    switch (shape.type) {
        case ShapeType::sphere: {
            const Sphere& s = scene.spheres[shape.index];
            return sphere_exact(o, d, to_vec<long double>(s.center), s.radius);
        }
        case ShapeType::plane: {
            const Plane& p = scene.planes[shape.index];
            return plane_exact(o, d, to_vec<long double>(p.point), to_vec<long double>(p.normal),
                               to_vec<long double>(plane_anchor(p)));
        }
        case ShapeType::mesh: {
            LVec p0, p1, p2;
            triangle_vertices(scene.meshes[shape.index], std::size_t(prim - shape.first_prim), p0,
                              p1, p2);
            return triangle_exact(o, d, p0, p1, p2);
        }
    }
    return {};
}

}  // namespace bounce::ref
