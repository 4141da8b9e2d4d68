// The renderer's own kernels: camera rays, shading, shadow-ray accumulation and path compaction.
// Host wrapper: src/bounce/render.cpp, which runs them as a wavefront around the batch intersect
// kernels (kernels/intersect.cl through bounce::Intersector): camera -> intersect -> surface ->
// shade -> any-hit shadow rays -> shadow_add -> compact -> spawn_reflected -> intersect ...
// The shading model and its formulas: docs/SCENES.md ("Rendering"); the scalar double-precision
// reference that the tests compare with, formula for formula: tests/render_reference.hpp.
#include "common.cl"

// The structs of src/bounce/render.hpp and src/bounce/intersect.hpp, field for field (the host
// static_asserts their sizes and offsets).
typedef struct {
    float org[3];
    float tmin;
    float dir[3];
    float tmax;
} rn_ray;

typedef struct {
    float t;
    int prim;
    float u, v;
} rn_hit;

typedef struct {
    float p[3];
    float u;
    float n[3];
    float v;
    float err[3];
    int prim;
} rn_surface;

typedef struct {
    float thr[3];  // throughput: the product of the mirror reflectances along the path so far
    int pixel;
} rn_path;

typedef struct {
    float albedo[3];
    int checker;
    float checker_albedo[3];
    float checker_size;
    float highlight_strength;
    float highlight_exponent;
    int fresnel;
    int is_mirror;
    float mirror[3];
    float pad;
} rn_material;

typedef struct {
    int type;    // 0 point, 1 directional
    float v[3];  // point: position; directional: the unit direction the light travels in
    float intensity[3];
    float pad;
} rn_light;

typedef struct {
    float cam_org[3];
    int width;
    // The direction to pixel (0, 0)'s corner; + x du + y dv for the image point (x, y).
    float cam_corner[3];
    int height;
    float cam_du[3];
    int sample;  // this pass's sample index
    float cam_dv[3];
    int strata;  // m: samples below m*m are stratified on an m x m grid
    float cam_fwd[3];
    int bg_type;  // 0 constant, 1 sky, 2 envmap
    float bg_color[3];
    int env_width;
    float bg_zenith[3];
    int env_height;
    float bg_horizon[3];
    float env_scale;
    float bg_ground[3];
    uint seed_key;  // hash of the user's seed
    int nlights;
    int depth;  // this wavefront's depth (0: camera rays)
    int max_depth;
    int aov;  // write the AOVs (depth 0 of sample 0)
} rn_params;

#define RN_PI 3.14159265358979323846f
// Shadow rays start at t = FLT_MIN, not 0: a hit point that rounds exactly onto its plane gets an
// error bound of 0 and no offset, and the inclusive interval [0, tmax] would accept its own surface
// at t = 0. No other surface can lie within 1e-38 |d| of the origin.
#define RN_SHADOW_TMIN 0x1p-126f
// A shadow ray to a point light stops this fraction short of it (pbrt-v4's ShadowEpsilon).
#define RN_SHADOW_EPSILON 1e-4f

// ---- random numbers: a seeded hash of (pixel, sample, dimension), so that the same seed gives the
// same image whatever the launch order. PCG's output permutation as a hash (Jarzynski and Olano,
// "Hash Functions for GPU Rendering", JCGT 2020).
BOUNCE_INLINE uint rn_pcg(uint v) {
    const uint state = v * 747796405u + 2891336453u;
    const uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// A float in [0, 1) with 24 random bits: exact in float and in double.
BOUNCE_INLINE float rn_uniform(uint key, uint pixel, uint sample, uint dim) {
    const uint h = rn_pcg(key ^ rn_pcg(pixel ^ rn_pcg(sample * 2u + dim)));
    return (float)(h >> 8) * 0x1p-24f;
}

BOUNCE_INLINE vec3f rn_v3(const float* a) { return make_vec3f(a[0], a[1], a[2]); }
BOUNCE_INLINE vec3f rn_g3(__global const float* a) { return make_vec3f(a[0], a[1], a[2]); }

BOUNCE_INLINE vec3f rn_mul(vec3f a, vec3f b) { return make_vec3f(a.x * b.x, a.y * b.y, a.z * b.z); }
BOUNCE_INLINE vec3f rn_add(vec3f a, vec3f b) { return make_vec3f(a.x + b.x, a.y + b.y, a.z + b.z); }
BOUNCE_INLINE vec3f rn_sub(vec3f a, vec3f b) { return make_vec3f(a.x - b.x, a.y - b.y, a.z - b.z); }
BOUNCE_INLINE vec3f rn_neg(vec3f a) { return make_vec3f(-a.x, -a.y, -a.z); }

// a + s (b - a) for each component.
BOUNCE_INLINE vec3f rn_lerp(vec3f a, vec3f b, float s) {
    return make_vec3f(fma(s, b.x - a.x, a.x), fma(s, b.y - a.y, a.y), fma(s, b.z - a.z, a.z));
}

// ---- camera rays: one work-item per pixel of the chunk that starts at pixel `first`, sample
// `params.sample`.
__kernel void render_camera(__global const rn_params* restrict params,
                            __global rn_ray* restrict rays, __global rn_path* restrict paths,
                            uint first) {
    const uint k = (uint)get_global_id(0), i = first + k;
    const rn_params P = *params;
    const uint x = i % (uint)P.width, y = i / (uint)P.width;
    const uint s = (uint)P.sample, m = (uint)P.strata;
    const float u0 = rn_uniform(P.seed_key, i, s, 0u), u1 = rn_uniform(P.seed_key, i, s, 1u);
    // Stratified: sample s < m^2 lies in cell (s mod m, s div m) of an m x m grid over the pixel;
    // the samples beyond m^2 are uniform over the pixel.
    const int strat = s < m * m;
    const float fm = (float)m;
    const float jx = strat ? ((float)(s % m) + u0) / fm : u0;
    const float jy = strat ? ((float)(s / m) + u1) / fm : u1;
    const float px = (float)x + jx, py = (float)y + jy;
    const vec3f c = rn_v3(P.cam_corner), du = rn_v3(P.cam_du), dv = rn_v3(P.cam_dv);
    vec3f d = make_vec3f(fma(py, dv.x, fma(px, du.x, c.x)), fma(py, dv.y, fma(px, du.y, c.y)),
                         fma(py, dv.z, fma(px, du.z, c.z)));
    d = scale3(1.0f / sqrt(dot3(d, d)), d);
    rn_ray r;
    r.org[0] = P.cam_org[0], r.org[1] = P.cam_org[1], r.org[2] = P.cam_org[2];
    r.dir[0] = d.x, r.dir[1] = d.y, r.dir[2] = d.z;
    r.tmin = 0.0f;
    r.tmax = INFINITY;
    rays[k] = r;
    rn_path p;
    p.thr[0] = p.thr[1] = p.thr[2] = 1.0f;
    p.pixel = (int)i;
    paths[k] = p;
}

// ---- background

// Bilinear lookup in the latitude-longitude map, OpenEXR's convention (ImfEnvmap.h, LatLong):
// longitude atan2(x, z) and latitude asin(y) of the unit direction, texel (0.5 - lon / 2pi)(W - 1),
// (0.5 - lat / pi)(H - 1), so both the left and the right column hold longitude -+pi and no wrap
// is needed.
BOUNCE_INLINE vec3f rn_envmap(__global const rn_params* P, __global const float* env, vec3f d) {
    const int w = P->env_width, h = P->env_height;
    const float lon = atan2(d.x, d.z);
    const float lat = atan2(d.y, sqrt(fma(d.z, d.z, d.x * d.x)));
    const float fx = clamp((0.5f - lon * (0.5f / RN_PI)) * (float)(w - 1), 0.0f, (float)(w - 1));
    const float fy = clamp((0.5f - lat * (1.0f / RN_PI)) * (float)(h - 1), 0.0f, (float)(h - 1));
    const int x0 = min((int)fx, w - 2), y0 = min((int)fy, h - 2);
    const float ax = fx - (float)x0, ay = fy - (float)y0;
    __global const float* t00 = env + 3 * (y0 * w + x0);
    __global const float* t10 = t00 + 3;
    __global const float* t01 = t00 + 3 * w;
    __global const float* t11 = t01 + 3;
    const vec3f top = rn_lerp(rn_g3(t00), rn_g3(t10), ax);
    const vec3f bottom = rn_lerp(rn_g3(t01), rn_g3(t11), ax);
    return scale3(P->env_scale, rn_lerp(top, bottom, ay));
}

// What a ray leaving the scene in the unit direction d sees.
BOUNCE_INLINE vec3f rn_background(__global const rn_params* P, __global const float* env, vec3f d) {
    if (P->bg_type == 0) return rn_g3(P->bg_color);
    if (P->bg_type == 1) {
        // Linear in d.y from the horizon up to the zenith and down to the ground.
        const vec3f h = rn_g3(P->bg_horizon);
        return d.y >= 0.0f ? rn_lerp(h, rn_g3(P->bg_zenith), d.y)
                           : rn_lerp(h, rn_g3(P->bg_ground), -d.y);
    }
    return rn_envmap(P, env, d);
}

// ---- shading

// pbrt-v4's NextFloatUp / NextFloatDown by the bits (nextafter is a library call in PoCL).
BOUNCE_INLINE float rn_next_up(float x) {
    if (isinf(x) && x > 0.0f) return x;
    if (x == -0.0f) x = 0.0f;
    const uint b = as_uint(x);
    return as_float(x >= 0.0f ? b + 1u : b - 1u);
}
BOUNCE_INLINE float rn_next_down(float x) {
    if (isinf(x) && x < 0.0f) return x;
    if (x == 0.0f) x = -0.0f;
    const uint b = as_uint(x);
    return as_float(x > 0.0f ? b - 1u : b + 1u);
}

// |x| by the sign bit (PoCL's fabs is a library call).
BOUNCE_INLINE float rn_abs(float x) { return as_float(as_uint(x) & 0x7fffffffu); }

// pbrt-v4's OffsetRayOrigin: move p off the surface along n by the bound on its rounding error, to
// the side w leaves on, and round away from the surface. The same rule as spawn_reflected's.
BOUNCE_INLINE vec3f rn_offset_origin(vec3f p, vec3f err, vec3f n, vec3f w) {
    const float d = fma(rn_abs(n.z), err.z, fma(rn_abs(n.y), err.y, rn_abs(n.x) * err.x));
    vec3f off = scale3(d, n);
    if (dot3(w, n) < 0.0f) off = rn_neg(off);
    vec3f po = rn_add(p, off);
    po.x = off.x > 0.0f ? rn_next_up(po.x) : off.x < 0.0f ? rn_next_down(po.x) : po.x;
    po.y = off.y > 0.0f ? rn_next_up(po.y) : off.y < 0.0f ? rn_next_down(po.y) : po.y;
    po.z = off.z > 0.0f ? rn_next_up(po.z) : off.z < 0.0f ? rn_next_down(po.z) : po.z;
    return po;
}

BOUNCE_INLINE void rn_accumulate(__global float* radiance, int pixel, vec3f c) {
    __global float* p = radiance + 3 * pixel;
    p[0] += c.x;
    p[1] += c.y;
    p[2] += c.z;
}

// One work-item per live path: a miss adds the background; a hit prepares one shadow ray per light
// with the light's contribution should it be unoccluded (diffuse + the Phong highlight from the
// reflected light direction), and a mirror multiplies the throughput by its reflectance and marks
// the path live for the next wavefront.
__kernel void render_shade(
    __global const rn_params* restrict P, __global const rn_ray* restrict rays,
    __global const rn_surface* restrict surf, __global rn_path* restrict paths,
    __global const rn_material* restrict materials, __global const int* restrict prim_material,
    __global const rn_light* restrict lights, __global const float* restrict env,
    __global float* restrict radiance, __global rn_ray* restrict shadow_rays,
    __global float* restrict shadow_contrib, __global uchar* restrict live,
    __global float* restrict aov_z, __global float* restrict aov_n,
    __global float* restrict aov_bounces) {
    const size_t i = get_global_id(0);
    const int nl = P->nlights;
    rn_path path = paths[i];
    const rn_ray ray = rays[i];
    const rn_surface sp = surf[i];
    const vec3f d = rn_v3(ray.dir);
    const vec3f thr = rn_v3(path.thr);
    const int aov = P->aov && P->sample == 0;
    if (aov) aov_bounces[path.pixel] = (float)P->depth;
    if (sp.prim < 0) {
        rn_accumulate(radiance, path.pixel, rn_mul(thr, rn_background(P, env, d)));
        for (int l = 0; l < nl; ++l) {
            __global rn_ray* sr = shadow_rays + (size_t)nl * i + l;
            sr->tmin = 0.0f;
            sr->tmax = -1.0f;
            sr->org[0] = sr->org[1] = sr->org[2] = 0.0f;
            sr->dir[0] = sr->dir[1] = sr->dir[2] = 0.0f;
        }
        live[i] = 0;
        if (aov && P->depth == 0) {
            aov_z[path.pixel] = INFINITY;
            aov_n[3 * path.pixel] = aov_n[3 * path.pixel + 1] = aov_n[3 * path.pixel + 2] = 0.0f;
        }
        return;
    }
    const rn_material m = materials[prim_material[sp.prim]];
    const vec3f p = rn_v3(sp.p), n = rn_v3(sp.n), err = rn_v3(sp.err);
    if (aov && P->depth == 0) {
        aov_z[path.pixel] = dot3(rn_sub(p, rn_g3(P->cam_org)), rn_g3(P->cam_fwd));
        aov_n[3 * path.pixel] = n.x, aov_n[3 * path.pixel + 1] = n.y,
                  aov_n[3 * path.pixel + 2] = n.z;
    }
    // The albedo: a checker on the surface's (u, v) in cells of checker_size.
    vec3f albedo = rn_v3(m.albedo);
    if (m.checker) {
        const float cu = floor(sp.u / m.checker_size), cv = floor(sp.v / m.checker_size);
        const int odd = ((int)cu + (int)cv) & 1;
        if (odd) albedo = rn_v3(m.checker_albedo);
    }
    const vec3f view = rn_neg(d);
    uint shadows = 0;
    for (int l = 0; l < nl; ++l) {
        const rn_light L = lights[l];
        vec3f wl, e;
        float tmax;
        if (L.type == 0) {
            const vec3f to = rn_sub(rn_v3(L.v), p);
            const float dist2 = dot3(to, to), dist = sqrt(dist2);
            wl = scale3(1.0f / dist, to);
            e = scale3(1.0f / dist2, rn_v3(L.intensity));
            tmax = dist * (1.0f - RN_SHADOW_EPSILON);
        } else {
            wl = rn_neg(rn_v3(L.v));
            e = rn_v3(L.intensity);
            tmax = INFINITY;
        }
        const float cos_l = dot3(n, wl);
        __global rn_ray* sr = shadow_rays + (size_t)nl * i + l;
        __global float* sc = shadow_contrib + 3 * ((size_t)nl * i + l);
        if (cos_l > 0.0f) {
            // Lambert, plus Phong's highlight: the light direction mirrored about n (the reflect
            // kernel's formula), raised to the exponent against the direction to the eye.
            const vec3f r = reflect_f32(rn_neg(wl), n);
            const float cos_r = dot3(r, view);
            // cos_r^e as exp2(e log2 cos_r): builtin pow is a slow library call in PoCL (0.45 s of
            // a 1080p frame); the error this adds is bounded in docs/ACCURACY.md section 16.
            const float spec = m.highlight_strength > 0.0f && cos_r > 0.0f
                                   ? m.highlight_strength * exp2(m.highlight_exponent * log2(cos_r))
                                   : 0.0f;
            const float kd = cos_l * (1.0f / RN_PI);
            const vec3f f = make_vec3f(fma(kd, albedo.x, spec), fma(kd, albedo.y, spec),
                                       fma(kd, albedo.z, spec));
            const vec3f c = rn_mul(thr, rn_mul(e, f));
            const vec3f o = rn_offset_origin(p, err, n, wl);
            sr->org[0] = o.x, sr->org[1] = o.y, sr->org[2] = o.z;
            sr->dir[0] = wl.x, sr->dir[1] = wl.y, sr->dir[2] = wl.z;
            sr->tmin = RN_SHADOW_TMIN;
            sr->tmax = tmax;
            sc[0] = c.x, sc[1] = c.y, sc[2] = c.z;
            ++shadows;
        } else {
            sr->org[0] = sr->org[1] = sr->org[2] = 0.0f;
            sr->dir[0] = sr->dir[1] = sr->dir[2] = 0.0f;
            sr->tmin = 0.0f;
            sr->tmax = -1.0f;
            sc[0] = sc[1] = sc[2] = 0.0f;
        }
    }
    // The mirror: F = R0, or Schlick's R0 + (1 - R0)(1 - cos)^5 with cos = -d.n.
    const int go_on = m.is_mirror && P->depth < P->max_depth;
    if (go_on) {
        const float c = 1.0f - clamp(-dot3(d, n), 0.0f, 1.0f);
        const float c2 = c * c, c5 = c2 * c2 * c;
        const vec3f r0 = rn_v3(m.mirror);
        const vec3f f = m.fresnel
                            ? make_vec3f(fma(1.0f - r0.x, c5, r0.x), fma(1.0f - r0.y, c5, r0.y),
                                         fma(1.0f - r0.z, c5, r0.z))
                            : r0;
        const vec3f t = rn_mul(thr, f);
        path.thr[0] = t.x, path.thr[1] = t.y, path.thr[2] = t.z;
        paths[i] = path;
    }
    live[i] = (uchar)(go_on | (shadows << 1));
}

// One work-item per path: the contributions of its unoccluded shadow rays, in light order.
__kernel void render_shadow_add(__global const rn_params* restrict P,
                                __global const rn_path* restrict paths,
                                __global const rn_hit* restrict shadow_hits,
                                __global const rn_ray* restrict shadow_rays,
                                __global const float* restrict shadow_contrib,
                                __global float* restrict radiance) {
    const size_t i = get_global_id(0);
    const int nl = P->nlights;
    const int pixel = paths[i].pixel;
    vec3f sum = make_vec3f(0.0f, 0.0f, 0.0f);
    for (int l = 0; l < nl; ++l) {
        const size_t k = (size_t)nl * i + l;
        const int lit = shadow_rays[k].tmax >= 0.0f && shadow_hits[k].prim < 0;
        if (lit) sum = rn_add(sum, rn_g3(shadow_contrib + 3 * k));
    }
    rn_accumulate(radiance, pixel, sum);
}

// ---- path compaction: the live paths, in order, at the front (stable, so the image does not
// depend on it). One work-item per block of RN_BLOCK paths: count, then (after an exclusive scan
// of the counts on the host) scatter the path, its ray and its hit.
#define RN_BLOCK 256

// live[i]: bit 0 the path goes on, bits 1-7 its number of non-empty shadow rays.
__kernel void render_count(__global const uchar* restrict live, __global uint* restrict counts,
                           __global uint* restrict shadow_counts, uint n) {
    const uint b = (uint)get_global_id(0);
    const uint end = min(n, (b + 1u) * RN_BLOCK);
    uint c = 0, sc = 0;
    for (uint i = b * RN_BLOCK; i < end; ++i) {
        c += live[i] & 1u;
        sc += live[i] >> 1;
    }
    counts[b] = c;
    shadow_counts[b] = sc;
}

__kernel void render_compact(
    __global const uchar* restrict live, __global const uint* restrict offsets, uint n,
    __global const rn_path* restrict paths, __global const rn_ray* restrict rays,
    __global const rn_hit* restrict hits, __global rn_path* restrict out_paths,
    __global rn_ray* restrict out_rays, __global rn_hit* restrict out_hits) {
    const uint b = (uint)get_global_id(0);
    const uint end = min(n, (b + 1u) * RN_BLOCK);
    uint o = offsets[b];
    for (uint i = b * RN_BLOCK; i < end; ++i) {
        if (live[i] & 1u) {
            out_paths[o] = paths[i];
            out_rays[o] = rays[i];
            out_hits[o] = hits[i];
            ++o;
        }
    }
}
