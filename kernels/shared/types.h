// The scalar types of the layouts that the host (C++) and the kernels (OpenCL C) share: every
// header in kernels/shared/ is compiled by both, and the host checks sizes and offsets with
// static_assert where it fills the buffers.
#ifndef BOUNCE_SHARED_TYPES_H
#define BOUNCE_SHARED_TYPES_H

#ifdef __OPENCL_C_VERSION__
typedef int bounce_i32;
typedef uint bounce_u32;
typedef float bounce_f32;
#else
#include <stdint.h>
typedef int32_t bounce_i32;
typedef uint32_t bounce_u32;
typedef float bounce_f32;
#endif

// Rays (paths, hits) a work-item: the 16-lane kernels hold them in float16 vectors.
#define BOUNCE_LANES 16

#endif
