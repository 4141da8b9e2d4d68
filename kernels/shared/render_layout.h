// The structs and buffer records src/bounce/render/render.cpp fills for kernels/render.cl (whose
// header comment describes the buffers).
#ifndef BOUNCE_SHARED_RENDER_LAYOUT_H
#define BOUNCE_SHARED_RENDER_LAYOUT_H

#include "shared/types.h"

typedef struct rn_material {
    bounce_f32 albedo[3];
    bounce_i32 checker;
    bounce_f32 checker_albedo[3];
    bounce_f32 checker_size;
    bounce_f32 highlight_strength;
    bounce_f32 highlight_exponent;
    bounce_i32 fresnel;
    bounce_i32 is_mirror;
    bounce_f32 mirror[3];
    bounce_f32 pad;
} rn_material;
// render.cl reads a material as 16 words (rn_material16).
#define RN_MATERIAL_WORDS 16

typedef struct rn_light {
    bounce_i32 type;  // 0 point, 1 directional
    bounce_f32 v[3];  // point: position; directional: the unit direction the light travels in
    bounce_f32 intensity[3];
    bounce_f32 pad;
} rn_light;

typedef struct rn_params {
    bounce_f32 cam_org[3];
    bounce_i32 width;
    // The direction to pixel (0, 0)'s corner; + x du + y dv for the image point (x, y).
    bounce_f32 cam_corner[3];
    bounce_i32 height;
    bounce_f32 cam_du[3];
    bounce_i32 sample;  // this pass's sample index
    bounce_f32 cam_dv[3];
    bounce_i32 strata;  // m: samples below m*m are stratified on an m x m grid
    bounce_f32 cam_fwd[3];
    bounce_i32 bg_type;  // 0 constant, 1 sky, 2 envmap
    bounce_f32 bg_color[3];
    bounce_i32 env_width;
    bounce_f32 bg_zenith[3];
    bounce_i32 env_height;
    bounce_f32 bg_horizon[3];
    bounce_f32 env_scale;
    bounce_f32 bg_ground[3];
    bounce_u32 seed_key;  // hash of the user's seed
    bounce_i32 nlights;
    bounce_i32 depth;  // this wavefront's depth (0: camera rays)
    bounce_i32 max_depth;
    bounce_i32 aov;  // write the AOVs (depth 0 of sample 0)
    // 1: render_shade traces the shadow rays itself (the any-hit traversal of intersect.cl,
    // trace_packet, as intersect_occluded runs it) and adds their light to the pixels; 0: it
    // stores them for Intersector::occluded and render_finish adds the light (the batches the
    // bench's intersect-alone peer and the tests see through RenderOptions::on_trace).
    bounce_i32 shadows_inline;
} rn_params;

// A path between wavefronts: throughput rgb, pixel (as int bits). render.cl reads and writes it
// as the 4 words of a hit record (load_quads16, store_hits16).
typedef struct rn_path {
    bounce_f32 thr[3];
    bounce_i32 pixel;
} rn_path;

// render_shade's counts of a work-item (BOUNCE_LANES paths), RN_COUNT_WORDS words: paths that go
// on, non-empty shadow rays, the lane mask of the first (bits 0-15; RN_COUNT_STORED: the pixels
// are stored), and the offset of its paths in the compaction (set by the host).
typedef struct rn_item_counts {
    bounce_u32 live, shadows, mask, offset;
} rn_item_counts;
#define RN_COUNT_WORDS 4
#define RN_COUNT_LIVE 0
#define RN_COUNT_SHADOWS 1
#define RN_COUNT_MASK 2
#define RN_COUNT_OFFSET 3
#define RN_COUNT_STORED 0x80000000u

#endif
