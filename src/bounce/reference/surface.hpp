// Surface points of the scalar reference and the rays spawned from them, in float as
// kernels/intersect.cl computes them.
#pragma once

#include <cmath>
#include <cstddef>
#include <limits>

#include "bounce/reference/intersect.hpp"
#include "bounce/reference/reflect.hpp"

namespace bounce::ref {

// --- Surface point, normal and error bound of a hit, as the surface kernel computes them in float
// (pError: pbrt-v4 shapes.h/cpp, gamma(7) sum|b_i p_i| for triangles, gamma(5)|p| after
// re-projection for spheres; §15 derives the plane's). The normal faces against the ray (dot(n, d)
// <= 0).
inline Vec3<float> face_against(Vec3<float> n, Vec3<float> d) {
    return dot(n, d) > 0.0f ? Vec3<float>{-n.x, -n.y, -n.z} : n;
}
inline SurfacePoint surface_triangle(const Ray& ray, const Hit& hit, Vec3<float> p0, Vec3<float> p1,
                                     Vec3<float> p2) {
    const float b1 = hit.u, b2 = hit.v, b0 = (1.0f - b1) - b2, g7 = gamma<float>(7);
    // The normal in double (triangle_surface16: a needle's float cross product cancels).
    const Vec3<double> d0{p0.x, p0.y, p0.z};
    const Vec3<double> e1 = Vec3<double>{p1.x, p1.y, p1.z} - d0,
                       e2 = Vec3<double>{p2.x, p2.y, p2.z} - d0;
    const Vec3<double> ng = cross(e1, e2);
    const double inv = 1.0 / std::sqrt(dot(ng, ng));
    const Vec3<float> nf{float(inv * ng.x), float(inv * ng.y), float(inv * ng.z)};
    SurfacePoint sp{};
    for (int i = 0; i < 3; ++i) {
        const float a = comp(p0, i), b = comp(p1, i), c = comp(p2, i);
        sp.p[i] = (b0 * a + b1 * b) + b2 * c;
        sp.err[i] = g7 * ((std::fabs(b0 * a) + std::fabs(b1 * b)) + std::fabs(b2 * c));
    }
    const Vec3<float> n = face_against(nf, to_vec<float>(ray.dir));
    sp.n[0] = n.x, sp.n[1] = n.y, sp.n[2] = n.z;
    sp.u = hit.u, sp.v = hit.v, sp.prim = hit.prim;
    return sp;
}
inline SurfacePoint surface_sphere(const Ray& ray, const Hit& hit, const Sphere& s) {
    const Vec3<float> o = to_vec<float>(ray.org), d = to_vec<float>(ray.dir),
                      c = to_vec<float>(s.center);
    // As the kernel on a device with fp64 (sphere_surface16): p~ = o + t d, w = p~ - c
    // re-projected to radius r and p = c + w in double, rounded once; n = w / r.
    const float t = hit.t, r = s.radius;
    double g[3];
    for (int i = 0; i < 3; ++i)
        g[i] = std::fma(double(t), double(comp(d, i)), double(comp(o, i))) - double(comp(c, i));
    const double gs =
        double(r) / std::sqrt(std::fma(g[2], g[2], std::fma(g[1], g[1], g[0] * g[0])));
    for (double& x : g) x = gs * x;
    // Facing: outward when the ray's origin is outside the sphere (c >= 0 in double) and the hit is
    // the near root (a ray whose tmin skips the near root meets the far one from inside); not by
    // the sign of n.d, which rounding decides for a grazing hit (at the chord's midpoint n.d ~ 0),
    // so that a spawned ray is offset to the side the ray came from. The near root is the one t
    // lies nearer (a grazing hit counts as near), as sphere_surface16 decides it.
    const SphereRoots k = sphere_double_roots(o, d, c, r);
    const bool outward = k.outside && std::fabs(t - k.near) <= std::fabs(t - k.far);
    SurfacePoint sp{};
    const float g1 = gamma<float>(1), g48 = 0x1p-48f;
    for (int i = 0; i < 3; ++i) {
        sp.p[i] = float(double(comp(c, i)) + g[i]);
        const float n = float(g[i] / double(r));
        sp.n[i] = outward ? n : -n;
        sp.err[i] =
            g1 * std::fabs(sp.p[i]) + g48 * (((std::fabs(comp(c, i)) + r) + std::fabs(comp(o, i))) +
                                             std::fabs(t * comp(d, i)));
    }
    sp.u = hit.u, sp.v = hit.v, sp.prim = hit.prim;
    return sp;
}
inline SurfacePoint surface_plane(const Ray& ray, const Hit& hit, const Plane& pl) {
    const Vec3<float> o = to_vec<float>(ray.org), d = to_vec<float>(ray.dir),
                      q = to_vec<float>(plane_anchor(pl)), n = to_vec<float>(pl.normal);
    const Vec3<float> p0{o.x + hit.t * d.x, o.y + hit.t * d.y, o.z + hit.t * d.z};
    const Vec3<float> w = p0 - q;
    const float delta = dot(w, n);
    const Vec3<float> p{p0.x - delta * n.x, p0.y - delta * n.y, p0.z - delta * n.z};
    const float along = (std::fabs(w.x * n.x) + std::fabs(w.y * n.y)) + std::fabs(w.z * n.z);
    const Vec3<float> nf = face_against(n, d);
    SurfacePoint sp{};
    // The point's distance from the plane, and the plane test's own rounding from an origin next
    // to p (ACCURACY.md §15.5), in the kernel's order.
    const float g5 = gamma<float>(5), g6 = gamma<float>(6);
    for (int i = 0; i < 3; ++i) {
        sp.p[i] = comp(p, i);
        sp.n[i] = comp(nf, i);
        sp.err[i] = (g5 * along + g6 * std::fabs(comp(p, i))) + g5 * std::fabs(comp(q, i));
    }
    sp.u = hit.u, sp.v = hit.v, sp.prim = hit.prim;
    return sp;
}
// The surface point of `hit` on whichever primitive it names; prim = -1 for a miss.
inline SurfacePoint surface(const Scene& scene, const Ray& ray, const Hit& hit) {
    SurfacePoint sp{};
    sp.prim = -1;
    if (hit.prim < 0) return sp;
    const ShapeInfo& shape = scene.shape_of(hit.prim);
    switch (shape.type) {
        case ShapeType::sphere:
            return surface_sphere(ray, hit, scene.spheres[shape.index]);
        case ShapeType::plane:
            return surface_plane(ray, hit, scene.planes[shape.index]);
        case ShapeType::mesh: {
            Vec3<float> p0, p1, p2;
            triangle_vertices(scene.meshes[shape.index], std::size_t(hit.prim - shape.first_prim),
                              p0, p1, p2);
            return surface_triangle(ray, hit, p0, p1, p2);
        }
    }
    return sp;
}

// pbrt-v4 OffsetRayOrigin (ray.h): offset p along n by d = dot(|n|, pError), to the side of w, and
// round each component away from p, so that the origin lies outside the box p +- pError that holds
// the exact surface point.
// `mirror_side`: the ray leaves on the side n faces (a reflection about a normal that faces the
// incoming ray), so w's side is not tested: for a grazing R the sign of w.n is rounding.
// The offset is at least u max|p_i| (and 2^-100 at p = 0): a bound of exactly 0 would leave the
// origin on the surface, which the closed interval [0, tmax] finds again at t = 0.
inline Vec3<float> offset_ray_origin(Vec3<float> p, Vec3<float> err, Vec3<float> n, Vec3<float> w,
                                     bool mirror_side = false) {
    auto mx = [](float a, float b) { return a < b ? b : a; };  // max_vf
    const float pmax = mx(mx(std::fabs(p.x), std::fabs(p.y)), std::fabs(p.z));
    const float dd = mx(dot(vabs(n), err), mx(gamma<float>(1) * pmax, 0x1p-100f));
    Vec3<float> off = dd * n;
    if (dot(w, n) < 0.0f && !mirror_side) off = {-off.x, -off.y, -off.z};
    Vec3<float> po = p + off;
    auto away = [](float x, float o) {
        return o > 0.0f   ? std::nextafter(x, std::numeric_limits<float>::infinity())
               : o < 0.0f ? std::nextafter(x, -std::numeric_limits<float>::infinity())
                          : x;
    };
    return {away(po.x, off.x), away(po.y, off.y), away(po.z, off.z)};
}
// The mirror-reflected ray leaving a surface point: R = D - 2(D.N)N (reflect<float>), from the
// origin offset to the side N faces (offset_ray_origin16 in kernels/geometry/surface.cl), tmin = 0,
// tmax = +inf. A miss gives the empty ray (0, 0, 0, 0, 0, -1).
inline Ray spawn_reflected(const Ray& in, const SurfacePoint& sp) {
    if (sp.prim < 0) return Ray{{0, 0, 0}, 0, {0, 0, 0}, -1};
    const Vec3<float> n = to_vec<float>(sp.n);
    const Vec3<float> r = reflect(to_vec<float>(in.dir), n);
    const Vec3<float> po =
        offset_ray_origin(to_vec<float>(sp.p), to_vec<float>(sp.err), n, r, true);
    return Ray{{po.x, po.y, po.z}, 0, {r.x, r.y, r.z}, std::numeric_limits<float>::infinity()};
}

}  // namespace bounce::ref
