// The renderer's own kernels: camera rays, shading and the shadow rays' light with the path
// compaction. Host wrapper: src/bounce/render/render.cpp, which runs them as a wavefront around the batch
// intersect kernels (kernels/intersect.cl through bounce::Intersector):
//   render_camera -> intersect (closest) -> render_shade (the shadow rays traced in it, with
//   intersect.cl's any-hit traversal) -> render_finish (compaction) -> intersect (closest, the
//   mirror rays) -> render_shade ...
// With P->shadows_inline 0 (a render with RenderOptions::on_trace) render_shade stores the shadow
// rays instead, they go as a batch through Intersector::occluded (intersect_occluded: the same
// packet setup and traversal), and render_finish adds their light: the same bits. Tracing them
// where they are made saves writing and reading back 64 bytes of shadow rays, 24 of contributions
// and the flags a path (docs/BENCHMARKS.md, "Shadow rays traced in shading").
// The shading model and its formulas: docs/SCENES.md ("Rendering"); the scalar double-precision
// reference that the tests compare with, formula for formula: tests/render_reference.hpp.
//
// Every kernel takes 16 paths a work-item in float16 lanes, as the traversal takes 16 rays: PoCL
// does not vectorize these kernels across work-items (the adjacent loads and stores of one path
// are packed into small vectors first, which keeps its work-item loop scalar), so the SIMD width
// comes from explicit vector types, with select and bit operations for the branches. Each lane
// performs the scalar formulas' operations in their order. The program includes the geometry of
// kernels/intersect.cl: its surface points (surface16, the very code of the surface and
// spawn_reflected kernels), its packets and traversal; it is built with the Intersector's options
// (BOUNCE_HAS_*). The structs and the paths' and counts' records: kernels/shared/render_layout.h.
//
// Buffers of a wavefront of n paths (n16 = n rounded up to 16; lanes past n are dead):
//   rays, hits         n16 Rays and Hits (8 and 4 floats), path k's current ray and its hit
//   paths              n16 records: throughput rgb, pixel (as int bits); at depth 0 implicit
//                      (throughput 1, pixel first_pixel + k) and written only where a path goes on
// The shadow batches' buffers (shadow_rays to slot_masks) are used only where P->shadows_inline is
// 0:
//   shadow_rays        nl * n16 Rays, light-major: light l's ray of path k at l * n16 + k (16
//                      consecutive shadow rays go to one light: coherent packets); empty where
//                      the light is below the horizon
//   shadow_occluded    nl * n16 bytes, the shadow rays' occlusion flags (Intersector::occluded,
//                      the any-hit query as 1 where blocked, else 0)
//   shadow_contrib     3 * nl * n16 floats, light-major planes: (3 l + c) * n16 + k, 0 where empty
//                      (light 0's slot of a path that missed: its background); the 16 slots
//                      of a work-item and light are stored only where its slot mask is not 0
//   slot_masks         nl * n16 / 16 uints, light-major: light l's lanes of work-item w at
//                      l * n16 / 16 + w whose slot may add light: the lit ones in bits 0-15, for
//                      light 0 the misses (their background) in bits 16-31; 0: render_finish
//                      skips the slots (all their contributions are 0); no lit lane: it adds
//                      the contributions without reading the occlusion flags (all empty slots)
//   mirror_rays        n16 Rays: the reflected rays of the paths that go on
//   counts             4 uints a work-item: paths that go on, non-empty shadow rays, the lane
//                      mask of the paths that go on (bits 0-15; bit 31: render_shade has stored
//                      the 16 pixels, all misses of sample 0), and (set by the host) the
//                      exclusive prefix of the first: where the work-item's paths go in the
//                      compaction
#include "geometry/surface.cl"
#include "geometry/traverse.cl"
#include "lib/reflect16.cl"
#include "shared/render_layout.h"

#define RN_PI 3.14159265358979323846f
// Shadow rays start at t = FLT_MIN, not 0: a second guard, beside the spawn offset's floor
// (geometry/surface.cl), against a hit point that rounds exactly onto its plane, which the
// inclusive interval [0, tmax] would find at t = 0. No other surface can lie within 1e-38 |d| of
// the origin.
#define RN_SHADOW_TMIN 0x1p-126f
// A shadow ray to a point light stops this fraction short of it (pbrt-v4's ShadowEpsilon).
#define RN_SHADOW_EPSILON 1e-4f

#define RN_LANES (vi)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)

// ---- random numbers: a seeded hash of (pixel, sample, dimension), so that the same seed gives the
// same image whatever the launch order. PCG's output permutation as a hash (Jarzynski and Olano,
// "Hash Functions for GPU Rendering", JCGT 2020).
BOUNCE_INLINE uint rn_pcg(uint v) {
    const uint state = v * 747796405u + 2891336453u;
    const uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
BOUNCE_INLINE vu rn_pcg16(vu v) {
    const vu state = v * 747796405u + 2891336453u;
    const vu word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// Floats in [0, 1) with 24 random bits (exact in float and in double): rn_pcg(key ^ rn_pcg(pixel ^
// rn_pcg(sample * 2 + dim))), where `sample_hash` is the innermost rn_pcg.
BOUNCE_INLINE vf rn_uniform16(uint key, vu pixel, uint sample_hash) {
    const vu h = rn_pcg16(key ^ rn_pcg16(pixel ^ sample_hash));
    return __builtin_convertvector(as_int16(h >> 8), vf) * 0x1p-24f;  // exact: below 2^24
}

// a + s (b - a), with b - a the same for every lane.
BOUNCE_INLINE vf rn_lerp16(float a, float b, vf s) { return fma(s, b - a, a); }
BOUNCE_INLINE vf rn_lerp16v(vf a, vf b, vf s) { return fma(s, b - a, a); }

// clamp(x, lo, hi) as min(max(x, lo), hi) with max(NaN, lo) = lo, by select (PoCL's clamp, fmin
// and fmax are library calls).
BOUNCE_INLINE vf rn_clamp16(vf x, float lo, float hi) {
    x = select((vf)lo, x, x >= lo);
    return select(x, (vf)hi, x > hi);
}
BOUNCE_INLINE vi rn_min16(vi a, int b) { return select(a, (vi)b, a > b); }

// Lane k set where m's lane k is: a 16-bit mask.
BOUNCE_INLINE uint rn_bits(vi m) {
#if __has_builtin(__builtin_reduce_or)
    return (uint)__builtin_reduce_or(m & (vi)(1 << 0, 1 << 1, 1 << 2, 1 << 3, 1 << 4, 1 << 5,
                                              1 << 6, 1 << 7, 1 << 8, 1 << 9, 1 << 10, 1 << 11,
                                              1 << 12, 1 << 13, 1 << 14, 1 << 15));
#else
    uint b = 0;
    int a[16];
    vstore16(m, 0, a);
    for (int k = 0; k < 16; ++k) b |= (a[k] != 0) << k;
    return b;
#endif
}

// The first write of 16 consecutive pixels' radiance (interleave3_vf's 48 floats) at rp. Streaming
// stores where rp is 64-byte aligned (the radiance buffer is, and 16 pixels are 192 bytes: all
// but chunks whose first pixel is not a multiple of 16): no read for ownership of lines that are
// only written here, and read back, if at all, after tens of MB of other traffic.
BOUNCE_INLINE void rn_store_pixels16(__global float* rp, const vf* o) {
    if (((size_t)rp & 63u) == 0) {
        __global vf* q = (__global vf*)rp;
        __builtin_nontemporal_store(o[0], q), __builtin_nontemporal_store(o[1], q + 1);
        __builtin_nontemporal_store(o[2], q + 2);
    } else {
        vstore16(o[0], 0, rp), vstore16(o[1], 1, rp), vstore16(o[2], 2, rp);
    }
}

// ---- camera rays: the unit directions of 16 consecutive pixels from image pixel i0, sample
// P->sample. render_shade recomputes them at depth 0 (the same operations: the same bits) instead
// of reading the camera rays back: 32 bytes a path less to move.
BOUNCE_INLINE void rn_camera16(__global const rn_params* P, uint i0, vf* dx, vf* dy, vf* dz) {
    const uint W = (uint)P->width;
    const vu pixel = (vu)i0 + as_uint16(RN_LANES);
    // x = i mod W, y = i div W: lane 0's, then each lane past the row's end wraps (16 pixels
    // cross at most 16 row ends).
    vu x = (vu)(i0 % W) + as_uint16(RN_LANES), y = (vu)(i0 / W);
    for (vi wrap = x >= W; any_v(wrap); wrap = x >= W) {
        x = select(x, x - W, wrap);
        y = y + (as_uint16(wrap) & 1u);
    }
    const uint s = (uint)P->sample, m = (uint)P->strata;
    const vf u0 = rn_uniform16(P->seed_key, pixel, rn_pcg(s * 2u));
    const vf u1 = rn_uniform16(P->seed_key, pixel, rn_pcg(s * 2u + 1u));
    // Stratified: sample s < m^2 lies in cell (s mod m, s div m) of an m x m grid over the pixel;
    // the samples beyond m^2 are uniform over the pixel. With m = 1 the cell is the pixel:
    // (0 + u) / 1 is u exactly, and the two divisions are skipped.
    const float fm = (float)m;
    vf jx = u0, jy = u1;
    if (s < m * m && m > 1u) {
        jx = ((float)(s % m) + u0) / fm;
        jy = ((float)(s / m) + u1) / fm;
    }
    const vf px = __builtin_convertvector(as_int16(x), vf) + jx;
    const vf py = __builtin_convertvector(as_int16(y), vf) + jy;
    const vf ex = fma(py, P->cam_dv[0], fma(px, P->cam_du[0], P->cam_corner[0]));
    const vf ey = fma(py, P->cam_dv[1], fma(px, P->cam_du[1], P->cam_corner[1]));
    const vf ez = fma(py, P->cam_dv[2], fma(px, P->cam_du[2], P->cam_corner[2]));
    const vf inv = 1.0f / sqrt(dot3_vf(ex, ey, ez, ex, ey, ez));
    *dx = inv * ex, *dy = inv * ey, *dz = inv * ez;
}

// 16 pixels a work-item, from pixel `first` of the image (the chunk's first); ray k of the chunk
// is pixel first + k: origin the camera's, [0, +inf]. `count` pixels (the launch is rounded up to
// whole work-groups; the last work-item's lanes past count are written, within the buffer's 16).
__kernel void render_camera(__global const rn_params* restrict P, __global float* restrict rays,
                            uint first, uint count) {
    const uint k0 = 16u * (uint)get_global_id(0);
    if (k0 >= count) return;
    vf dx, dy, dz;
    rn_camera16(P, first + k0, &dx, &dy, &dz);
    store_rays16(rays + 8 * k0, (vf)P->cam_org[0], (vf)P->cam_org[1], (vf)P->cam_org[2], (vf)0.0f,
                 dx, dy, dz, (vf)INFINITY);
}

// ---- background

// Bilinear lookup in the latitude-longitude map, OpenEXR's convention (ImfEnvmap.h, LatLong):
// longitude atan2(x, z) and latitude asin(y) of the unit direction, texel (0.5 - lon / 2pi)(W - 1),
// (0.5 - lat / pi)(H - 1), so both the left and the right column hold longitude -+pi and no wrap
// is needed. Lanes outside `on` read texel 0.
BOUNCE_INLINE void rn_envmap16(__global const rn_params* P, __global const float* env, vf dx, vf dy,
                               vf dz, vi on, vf* r, vf* g, vf* b) {
    const int w = P->env_width, h = P->env_height;
    const vf lon = atan2(dx, dz);
    const vf lat = atan2(dy, sqrt(fma(dz, dz, dx * dx)));
    const vf fx = rn_clamp16((0.5f - lon * (0.5f / RN_PI)) * (float)(w - 1), 0.0f, (float)(w - 1));
    const vf fy = rn_clamp16((0.5f - lat * (1.0f / RN_PI)) * (float)(h - 1), 0.0f, (float)(h - 1));
    const vi x0 = select((vi)0, rn_min16(__builtin_convertvector(fx, vi), w - 2), on);
    const vi y0 = select((vi)0, rn_min16(__builtin_convertvector(fy, vi), h - 2), on);
    const vf ax = fx - __builtin_convertvector(x0, vf), ay = fy - __builtin_convertvector(y0, vf);
    // Texels (x0, y0) and (x0 + 1, y0) are 6 consecutive floats, as are the two below: one
    // shuffled 8-float load a row (the host pads the map by 2 floats).
    const vi t00 = 3 * (y0 * w + x0), t01 = t00 + 3 * w;
    vf r0[8], r1[8];
    gather8x16(env, t00, r0);
    gather8x16(env, t01, r1);
    vf c[3];
    for (int k = 0; k < 3; ++k) {
        const vf top = rn_lerp16v(r0[k], r0[3 + k], ax);
        const vf bottom = rn_lerp16v(r1[k], r1[3 + k], ax);
        c[k] = P->env_scale * rn_lerp16v(top, bottom, ay);
    }
    *r = c[0], *g = c[1], *b = c[2];
}

// What rays leaving the scene in the unit directions d see (lanes outside `on`: unspecified).
BOUNCE_INLINE void rn_background16(__global const rn_params* P, __global const float* env, vf dx,
                                   vf dy, vf dz, vi on, vf* r, vf* g, vf* b) {
    if (P->bg_type == 0) {
        *r = (vf)P->bg_color[0], *g = (vf)P->bg_color[1], *b = (vf)P->bg_color[2];
    } else if (P->bg_type == 1) {
        // Linear in d.y from the horizon up to the zenith and down to the ground.
        const vi up = dy >= 0.0f;
        const vf s = select(-dy, dy, up);
        *r = select(rn_lerp16(P->bg_horizon[0], P->bg_ground[0], s),
                    rn_lerp16(P->bg_horizon[0], P->bg_zenith[0], s), up);
        *g = select(rn_lerp16(P->bg_horizon[1], P->bg_ground[1], s),
                    rn_lerp16(P->bg_horizon[1], P->bg_zenith[1], s), up);
        *b = select(rn_lerp16(P->bg_horizon[2], P->bg_ground[2], s),
                    rn_lerp16(P->bg_horizon[2], P->bg_zenith[2], s), up);
    } else {
        rn_envmap16(P, env, dx, dy, dz, on, r, g, b);
    }
}

// ---- materials: the fields of each lane's material (rn_material as 16 floats), one load and a
// broadcast where the live lanes share one material (large parts of a frame), else gathers.
typedef struct {
    vf ar, ag, ab;  // albedo
    vf cr, cg, cb;  // checker albedo
    vf size, hs, he;
    vf mr, mg, mb;  // mirror reflectance
    vi checker, fresnel, mirror;
} rn_mat16;

BOUNCE_INLINE void rn_material16(__global const rn_material* materials,
                                 __global const int* prim_material, vi prim, vi hit, rn_mat16* m) {
    __global const float* mf = (__global const float*)materials;
    const vi mi = gather_vi(prim_material, select((vi)0, prim, hit));
    int ma[16];
    vstore16(mi, 0, ma);
    const uint hits = rn_bits(hit);
    const int m0 = ma[hits ? __builtin_ctz(hits) : 0];  // the first hit's
    vf f[16];
    if (all_v((mi == m0) | ~hit)) {
        for (int k = 0; k < 16; ++k) f[k] = (vf)mf[RN_MATERIAL_WORDS * m0 + k];
    } else {
        const vi b = mi * RN_MATERIAL_WORDS;
        for (int k = 0; k < 16; ++k) f[k] = gather_vf(mf + k, b);
    }
    m->ar = f[0], m->ag = f[1], m->ab = f[2], m->checker = as_int16(f[3]) != 0;
    m->cr = f[4], m->cg = f[5], m->cb = f[6], m->size = f[7];
    m->hs = f[8], m->he = f[9], m->fresnel = as_int16(f[10]) != 0;
    m->mirror = as_int16(f[11]) != 0;
    m->mr = f[12], m->mg = f[13], m->mb = f[14];
}

// radiance[pixel] += c for the lanes in `on` (pixels are distinct within a wavefront).
BOUNCE_INLINE void rn_scatter_add(__global float* radiance, vi pixel, vf r, vf g, vf b, vi on) {
    int pa[16], oa[16];
    float ra[16], ga[16], ba[16];
    vstore16(pixel, 0, pa), vstore16(on, 0, oa);
    vstore16(r, 0, ra), vstore16(g, 0, ga), vstore16(b, 0, ba);
    for (int k = 0; k < 16; ++k) {
        if (!oa[k]) continue;
        __global float* p = radiance + 3 * pa[k];
        p[0] += ra[k];
        p[1] += ga[k];
        p[2] += ba[k];
    }
}

// The light of 16 paths added to their pixels: render_finish's sums, or render_shade's where it
// traces the shadow rays itself. Depth 0 of sample 0 (`fresh`) is the first write of these pixels:
// a store (0 + x is x for the non-negative x here), no clearing beforehand. `live` paths from
// path `first` of the wavefront; pixel: each path's.
BOUNCE_INLINE void rn_add_pixels16(__global float* radiance, uint first_pixel, uint first,
                                   uint live, int depth, int fresh, vi pixel, vf sr, vf sg,
                                   vf sb) {
    if (depth == 0 && live == 16u) {
        vf o[3];
        interleave3_vf(sr, sg, sb, o);
        __global float* rp = radiance + 3 * (first_pixel + first);
        if (fresh) {
            rn_store_pixels16(rp, o);
        } else {
            vstore16(vload16(0, rp) + o[0], 0, rp);
            vstore16(vload16(1, rp) + o[1], 1, rp);
            vstore16(vload16(2, rp) + o[2], 2, rp);
        }
    } else if (fresh) {
        float ra[16], ga[16], ba[16];
        vstore16(sr, 0, ra), vstore16(sg, 0, ga), vstore16(sb, 0, ba);
        for (uint k = 0; k < live; ++k) {
            __global float* rp = radiance + 3 * (first_pixel + first + k);
            rp[0] = ra[k], rp[1] = ga[k], rp[2] = ba[k];
        }
    } else {
        const int p0 = pixel.s0;
        if (live == 16u && all_v(pixel == (vi)p0 + RN_LANES)) {
            // 16 consecutive pixels (whole runs of paths go on, as in the hall of mirrors):
            // the same additions as the scatter, as three vector read-modify-writes.
            vf o[3];
            interleave3_vf(sr, sg, sb, o);
            __global float* rp = radiance + 3 * p0;
            vstore16(vload16(0, rp) + o[0], 0, rp);
            vstore16(vload16(1, rp) + o[1], 1, rp);
            vstore16(vload16(2, rp) + o[2], 2, rp);
        } else {
            rn_scatter_add(radiance, pixel, sr, sg, sb, RN_LANES < (int)live);
        }
    }
}

// ---- shading: 16 paths a work-item. The surface point of each hit (surface16), then for a miss
// the background times the throughput into the pixel; for a hit, one shadow ray per light with the
// light's contribution should it be unoccluded (diffuse + the Phong highlight from the reflected
// light direction); and for a mirror at depth < max_depth the throughput times its reflectance and
// the mirror ray (reflect_f32 about the normal, from the origin offset as spawn_reflected's), the
// path marked live for the compaction.
__kernel void render_shade(
    __global const rn_params* restrict P, uint n, uint first_pixel,
    __global const float* restrict rays, __global const float* restrict hits,
    __global float* restrict paths, __global const rn_material* restrict materials,
    __global const int* restrict prim_material, __global const rn_light* restrict lights,
    __global const float* restrict env, __global const float* restrict records,
    __global const float* restrict planes, __global const uint* restrict slots,
    __global float* restrict radiance, __global float* restrict shadow_rays,
    __global float* restrict shadow_contrib, __global float* restrict mirror_rays,
    __global uint* restrict counts, __global float* restrict aov_z, __global float* restrict aov_n,
    __global float* restrict aov_bounces, __global uint* restrict slot_masks,
    __global const float* restrict nodes, __global const float* restrict trace_records, uint root,
    uint plane_count) {
    const uint w = (uint)get_global_id(0), first = 16u * w, n16 = (n + 15u) & ~15u;
    if (first >= n) return;  // past the paths: the launch is whole work-groups
    const int nl = P->nlights, depth = P->depth;
    const vi valid = RN_LANES < (int)(n - first);
    // Light l's mask at sm[l * n16 / 16] (not used, and the buffer not sized, with inline shadows).
    __global uint* const sm = slot_masks + (P->shadows_inline ? 0u : w);
    vf c[8], h[4];
    if (depth == 0) {
        c[0] = (vf)P->cam_org[0], c[1] = (vf)P->cam_org[1], c[2] = (vf)P->cam_org[2];
        rn_camera16(P, first_pixel + first, &c[4], &c[5], &c[6]);
    } else {
        load_rays16(rays + 8 * first, c);
    }
    load_quads16(hits + 4 * first, h);
    const vf dx = c[4], dy = c[5], dz = c[6];
    const vi prim = select((vi)-1, as_int16(h[1]), valid);
    vf tr = (vf)1.0f, tg = (vf)1.0f, tb = (vf)1.0f;
    vi pixel = (int)(first_pixel + first) + RN_LANES;
    if (depth > 0) {
        vf pa[4];
        load_quads16(paths + 4 * first, pa);
        tr = pa[0], tg = pa[1], tb = pa[2], pixel = as_int16(pa[3]);
    }
    Surface16 s;
    surface16(c[0], c[1], c[2], dx, dy, dz, h[0], prim, h[2], h[3], records, planes, slots, &s);
    const vi hit = s.hit, miss = valid & ~hit;
    // Depth 0 of sample 0 is the first write of these pixels: a store, no clearing beforehand.
    const int fresh = depth == 0 && P->sample == 0;
    const int full = n - first >= 16u;

    // The misses: the background times the throughput. With lights it goes to the pixel with
    // them, in render_finish, as the contribution of light 0's shadow slot (empty for a miss, so
    // "unoccluded"): the same additions in the same order as adding it here, one pass over the
    // pixels fewer.
    vf br = (vf)0.0f, bg = (vf)0.0f, bb = (vf)0.0f;
    if (any_v(miss)) {
        vf er, eg, eb;
        rn_background16(P, env, dx, dy, dz, miss, &er, &eg, &eb);
        br = select(br, tr * er, miss), bg = select(bg, tg * eg, miss);
        bb = select(bb, tb * eb, miss);
    }
    if (nl > 0) {
        // Added with the lights: below (inline shadows), or by render_finish.
    } else if (fresh && full) {
        vf o[3];
        interleave3_vf(br, bg, bb, o);
        __global float* rp = radiance + 3 * (first_pixel + first);
        vstore16(o[0], 0, rp), vstore16(o[1], 1, rp), vstore16(o[2], 2, rp);
    } else if (fresh) {
        float ra[16], ga[16], ba[16];
        vstore16(br, 0, ra), vstore16(bg, 0, ga), vstore16(bb, 0, ba);
        for (uint k = 0; k < n - first; ++k) {
            __global float* rp = radiance + 3 * (first_pixel + first + k);
            rp[0] = ra[k], rp[1] = ga[k], rp[2] = ba[k];
        }
    } else if (any_v(miss)) {
        rn_scatter_add(radiance, pixel, br, bg, bb, miss);
    }

    rn_mat16 m;
    rn_material16(materials, prim_material, prim, hit, &m);
    // The albedo: a checker on the surface's (u, v) in cells of checker_size.
    vf ar = m.ar, ag = m.ag, ab = m.ab;
    const vi chk = hit & m.checker;
    if (any_v(chk)) {
        const vf cu = floor(h[2] / m.size), cv = floor(h[3] / m.size);
        const vi odd =
            chk & (((__builtin_convertvector(cu, vi) + __builtin_convertvector(cv, vi)) & 1) != 0);
        ar = select(ar, m.cr, odd), ag = select(ag, m.cg, odd), ab = select(ab, m.cb, odd);
    }
    const vf vx = -dx, vy = -dy, vz = -dz;  // towards the eye
    // The shadow rays start off the surface, on the light's side (pbrt-v4's OffsetRayOrigin; the
    // side test w.n < 0 of rn_offset_origin never holds for a ray that is stored: w.n = cos_l > 0).
    vf sox, soy, soz;
    offset_ray_origin16(&s, &sox, &soy, &soz);
    uint shadows = 0;
    const int any_hit = any_v(hit);
    // 16 misses at the first write of their pixels (the sky of sample 0): the pixels get their
    // background here, as 0 + background, the sum render_finish would form from light 0's slot,
    // and render_finish leaves them alone (bit 31 of the counts' lane mask): no contributions
    // stored and read back, one kernel less touching the pixels.
    const int inline_shadows = nl > 0 && P->shadows_inline;
    const int sky_done = nl > 0 && !inline_shadows && !any_hit && fresh && full;
    // With inline shadows: the sum render_finish forms, light by light in the same order, from
    // the same values (a slot's contribution, 0 where its ray is occluded).
    vf acc_r = (vf)0.0f, acc_g = (vf)0.0f, acc_b = (vf)0.0f;
    if (sky_done) {
        vf o[3];
        interleave3_vf(0.0f + br, 0.0f + bg, 0.0f + bb, o);
        rn_store_pixels16(radiance + 3 * (first_pixel + first), o);
    }
    for (int l = 0; l < nl; ++l) {
        if (!any_hit && inline_shadows) {
            // 16 misses: light 0's slot holds the background, behind an empty (unoccluded) ray.
            if (l == 0) acc_r = acc_r + br, acc_g = acc_g + bg, acc_b = acc_b + bb;
            continue;
        }
        if (!any_hit) {
            // 16 misses (the sky): empty shadow rays, the background in light 0's slot (unless
            // stored above), the other lights' slots all 0: not stored (their mask is 0).
            const vf zero = (vf)0.0f;
            const uint slots = l == 0 && !sky_done ? rn_bits(miss) << 16 : 0u;
            sm[(uint)l * (n16 / 16u)] = slots;
            if (slots) {
                __global float* sc = shadow_contrib + first;
                __builtin_nontemporal_store(br, (__global vf*)sc);
                __builtin_nontemporal_store(bg, (__global vf*)(sc + n16));
                __builtin_nontemporal_store(bb, (__global vf*)(sc + 2 * n16));
            }
            store_rays16(shadow_rays + 8 * ((uint)l * n16 + first), zero, zero, zero, zero, zero,
                         zero, zero, (vf)-1.0f);
            continue;
        }
        const rn_light L = lights[l];
        vf wx, wy, wz, er, eg, eb, tmax;
        if (L.type == 0) {
            const vf tx = L.v[0] - s.px, ty = L.v[1] - s.py, tz = L.v[2] - s.pz;
            const vf dist2 = dot3_vf(tx, ty, tz, tx, ty, tz), dist = sqrt(dist2);
            const vf inv = 1.0f / dist, inv2 = 1.0f / dist2;
            wx = inv * tx, wy = inv * ty, wz = inv * tz;
            er = inv2 * L.intensity[0], eg = inv2 * L.intensity[1], eb = inv2 * L.intensity[2];
            tmax = dist * (1.0f - RN_SHADOW_EPSILON);
        } else {
            wx = (vf)-L.v[0], wy = (vf)-L.v[1], wz = (vf)-L.v[2];
            er = (vf)L.intensity[0], eg = (vf)L.intensity[1], eb = (vf)L.intensity[2];
            tmax = (vf)INFINITY;
        }
        const vf cos_l = dot3_vf(s.nx, s.ny, s.nz, wx, wy, wz);
        const vi lit = hit & (cos_l > 0.0f);
        // Lambert, plus Phong's highlight: the light direction mirrored about n (the reflect
        // kernel's formula), raised to the exponent against the direction to the eye.
        // Only where a lit lane has a highlight (not on most of a frame: a floor, a wall).
        vf spec = (vf)0.0f;
        const vi shiny = lit & (m.hs > 0.0f);
        if (any_v(shiny)) {
            vf rx, ry, rz;
            reflect_f32_x16(-wx, -wy, -wz, s.nx, s.ny, s.nz, &rx, &ry, &rz);
            const vf cos_r = dot3_vf(rx, ry, rz, vx, vy, vz);
            // cos_r^e as exp2(e log2 cos_r): builtin pow is a slow library call in PoCL; the
            // error this adds is bounded in docs/ACCURACY.md section 16.
            const vi glint = shiny & (cos_r > 0.0f);
            if (any_v(glint)) spec = select(spec, m.hs * exp2(m.he * log2(cos_r)), glint);
        }
        const vf kd = cos_l * (1.0f / RN_PI);
        const vf fr = fma(kd, ar, spec), fg = fma(kd, ag, spec), fb = fma(kd, ab, spec);
        const vf zero = (vf)0.0f;
        // Light 0's slot of a miss holds the background (br, bg, bb are 0 at the hits).
        const vf zr = l == 0 ? br : zero, zg = l == 0 ? bg : zero, zb = l == 0 ? bb : zero;
        const uint lit_bits = rn_bits(lit);
        shadows += __builtin_popcount(lit_bits);
        // The light's shadow rays, empty where it is below the horizon, and what each slot adds
        // unless its ray is occluded.
        const vf ray[8] = {select(zero, sox, lit), select(zero, soy, lit),
                           select(zero, soz, lit), select(zero, (vf)RN_SHADOW_TMIN, lit),
                           select(zero, wx, lit), select(zero, wy, lit),
                           select(zero, wz, lit), select((vf)-1.0f, tmax, lit)};
        const vf cr = select(zr, tr * (er * fr), lit), cg = select(zg, tg * (eg * fg), lit),
                 cb = select(zb, tb * (eb * fb), lit);
        if (inline_shadows) {
            // The rays traced here: intersect_occluded's packet setup and any-hit traversal on
            // what the batch path stores, so the same flags (tests/test_render.cpp).
            vi occ = (vi)0;
            if (lit_bits) {
                Packet p;
                packet_init(ray, 16u, &p);
                BOUNCE_WOOP_SETUP(&p);
                trace_packet(&p, nodes, trace_records, root, planes, plane_count, 1);
                occ = p.prim != (vi)INT_MAX;
            }
            acc_r = acc_r + select(cr, zero, occ);
            acc_g = acc_g + select(cg, zero, occ);
            acc_b = acc_b + select(cb, zero, occ);
            continue;
        }
        // The lanes whose slot may add light: where every one is 0, render_finish skips the
        // light's slots of this work-item, and they are not stored.
        const uint slots = lit_bits | (l == 0 ? rn_bits(miss) << 16 : 0u);
        sm[(uint)l * (n16 / 16u)] = slots;
        if (slots) {
            __global float* sc = shadow_contrib + 3 * (uint)l * n16 + first;
            __builtin_nontemporal_store(cr, (__global vf*)sc);
            __builtin_nontemporal_store(cg, (__global vf*)(sc + n16));
            __builtin_nontemporal_store(cb, (__global vf*)(sc + 2 * n16));
        }
        store_rays16(shadow_rays + 8 * ((uint)l * n16 + first), ray[0], ray[1], ray[2], ray[3],
                     ray[4], ray[5], ray[6], ray[7]);
    }

    if (inline_shadows)
        rn_add_pixels16(radiance, first_pixel, first, min(n - first, 16u), depth, fresh, pixel,
                        acc_r, acc_g, acc_b);

    // The mirror: F = R0, or Schlick's R0 + (1 - R0)(1 - cos)^5 with cos = -d.n.
    const vi go_on = depth < P->max_depth ? hit & m.mirror : (vi)0;
    const uint mask = rn_bits(go_on);
    if (mask) {
        const vf cn = 1.0f - rn_clamp16(-dot3_vf(dx, dy, dz, s.nx, s.ny, s.nz), 0.0f, 1.0f);
        const vf c2 = cn * cn, c5 = c2 * c2 * cn;
        const vf fr = select(m.mr, fma(1.0f - m.mr, c5, m.mr), m.fresnel);
        const vf fg = select(m.mg, fma(1.0f - m.mg, c5, m.mg), m.fresnel);
        const vf fb = select(m.mb, fma(1.0f - m.mb, c5, m.mb), m.fresnel);
        store_hits16(paths + 4 * first, select(tr, tr * fr, go_on), select(tg, tg * fg, go_on),
                     select(tb, tb * fb, go_on), as_float16(pixel));
        vf rx, ry, rz;
        reflect_f32_x16(dx, dy, dz, s.nx, s.ny, s.nz, &rx, &ry, &rz);
        // spawn_reflected's origin: offset along n, whatever side R leaves by.
        store_rays16(mirror_rays + 8 * first, sox, soy, soz, (vf)0.0f, rx, ry, rz, (vf)INFINITY);
    }
    __global uint* const item = counts + RN_COUNT_WORDS * w;
    item[RN_COUNT_LIVE] = __builtin_popcount(mask);
    item[RN_COUNT_SHADOWS] = shadows;
    item[RN_COUNT_MASK] = mask | (sky_done || inline_shadows ? RN_COUNT_STORED : 0u);

    if (P->aov && P->sample == 0) {
        int pa[16], ha[16];
        float za[16], na[3][16];
        vstore16(pixel, 0, pa), vstore16(hit, 0, ha);
        const vf z = dot3_vf(s.px - P->cam_org[0], s.py - P->cam_org[1], s.pz - P->cam_org[2],
                             (vf)P->cam_fwd[0], (vf)P->cam_fwd[1], (vf)P->cam_fwd[2]);
        vstore16(select((vf)INFINITY, z, hit), 0, za);
        vstore16(s.nx, 0, na[0]), vstore16(s.ny, 0, na[1]), vstore16(s.nz, 0, na[2]);
        for (uint k = 0; k < min(n - first, 16u); ++k) {
            aov_bounces[pa[k]] = (float)depth;
            if (depth == 0) {
                aov_z[pa[k]] = za[k];
                for (int j = 0; j < 3; ++j) aov_n[3 * pa[k] + j] = na[j][k];
            }
        }
    }
}

// The energy that the paths in `mask` carry on (RenderStats::carried): each path's mean
// throughput, (t_r + t_g + t_b) / 3 in double (float without cl_khr_fp64), summed in lane order.
#ifdef cl_khr_fp64
typedef double rn_acc;
#else
typedef float rn_acc;
#endif
BOUNCE_INLINE rn_acc rn_carried16(__global const float* paths, uint mask) {
    rn_acc e = 0;
    for (uint m = mask; m; m &= m - 1u) {
        __global const float* t = paths + 4 * __builtin_ctz(m);
        e += ((rn_acc)t[0] + (rn_acc)t[1] + (rn_acc)t[2]) / 3;
    }
    return e;
}

// ---- the shadow rays' light and the compaction: 16 paths a work-item. Each path's unoccluded
// shadow rays add their contributions, in light order, to its pixel; then (with `compact`) the
// paths that go on move with their mirror rays to the front of out_paths and rays, in order
// (stable, so that the image does not depend on it), at the work-item's offset (RN_COUNT_OFFSET).
__kernel void render_finish(__global const rn_params* restrict P, uint n, uint first_pixel,
                            int compact, __global const uchar* restrict shadow_occluded,
                            __global const float* restrict shadow_contrib,
                            __global const uint* restrict counts,
                            __global const float* restrict paths,
                            __global const float* restrict mirror_rays,
                            __global float* restrict radiance, __global float* restrict out_paths,
                            __global float* restrict out_rays,
                            __global const uint* restrict slot_masks,
                            __global float* restrict carried) {
    const uint w = (uint)get_global_id(0), first = 16u * w, n16 = (n + 15u) & ~15u;
    if (first >= n) return;  // past the paths: the launch is whole work-groups
    const int nl = P->nlights, depth = P->depth;
    const uint live = min(n - first, 16u);
    // Bit 31 of the lane mask: render_shade has stored these pixels (16 misses of sample 0, or
    // every path where it traces the shadow rays itself).
    const uint lanes = counts[RN_COUNT_WORDS * w + RN_COUNT_MASK];
    if (nl > 0 && !(lanes & RN_COUNT_STORED)) {
        vf sr = (vf)0.0f, sg = (vf)0.0f, sb = (vf)0.0f;
        for (int l = 0; l < nl; ++l) {
            // No lane lit and no background in the slots: every contribution is 0 (not stored),
            // and adding +0 to the sums (>= +0) changes no bit.
            const uint slots = slot_masks[(uint)l * (n16 / 16u) + w];
            if (!slots) continue;
            __global const float* sc = shadow_contrib + 3 * (uint)l * n16 + first;
            if (!(slots & 0xffffu)) {
                // Only misses' backgrounds (0 elsewhere), behind empty shadow rays: unoccluded.
                sr = sr + vload16(0, sc);
                sg = sg + vload16(0, sc + n16);
                sb = sb + vload16(0, sc + 2 * n16);
                continue;
            }
            // The 16 slots' occlusion flags (Intersector::occluded); an empty slot is never
            // occluded and holds 0 light.
            const uchar16 occ = vload16(0, shadow_occluded + (uint)l * n16 + first);
            const vi lit = __builtin_convertvector(occ, vi) == 0;
            sr = sr + select((vf)0.0f, vload16(0, sc), lit);
            sg = sg + select((vf)0.0f, vload16(0, sc + n16), lit);
            sb = sb + select((vf)0.0f, vload16(0, sc + 2 * n16), lit);
        }
        vi pixel = (int)(first_pixel + first) + RN_LANES;
        if (depth > 0) {
            vf pa[4];
            load_quads16(paths + 4 * first, pa);
            pixel = as_int16(pa[3]);
        }
        rn_add_pixels16(radiance, first_pixel, first, live, depth, depth == 0 && P->sample == 0,
                        pixel, sr, sg, sb);
    }
    if (!compact) return;
    const uint mask = lanes & 0xffffu;
    uint o = counts[RN_COUNT_WORDS * w + RN_COUNT_OFFSET];
    // One partial sum a work-item (8 bytes: a double, or a float in the first 4 without fp64),
    // which the host adds up in order: no host pass over the paths.
    ((__global rn_acc*)carried)[w] = rn_carried16(paths + 4 * first, mask);
    if (mask == 0xffffu) {
        // All 16 go on (the hall of mirrors): one block copy (unaligned at the destination).
        for (int j = 0; j < 4; ++j) vstore16(vload16(j, paths + 4 * first), j, out_paths + 4 * o);
        for (int j = 0; j < 8; ++j)
            vstore16(vload16(j, mirror_rays + 8 * first), j, out_rays + 8 * o);
        return;
    }
    // The set lanes only (the mask holds live lanes only), lowest first: in order.
    for (uint m = mask; m; m &= m - 1u, ++o) {
        const uint i = first + (uint)__builtin_ctz(m);
        vstore4(vload4(i, paths), o, out_paths);
        vstore8(vload8(i, mirror_rays), o, out_rays);
    }
}
