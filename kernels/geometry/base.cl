// What the geometry kernels share about the scene's buffers and the hits: the record width of
// this program and the surface points of 16 hits. The layouts: kernels/shared/intersect_layout.h
// and the header comment of kernels/intersect.cl.
#ifndef BOUNCE_GEOMETRY_BASE_CL
#define BOUNCE_GEOMETRY_BASE_CL

#include "lib/gather.cl"
#include "shared/intersect_layout.h"

// Double precision where the device has it: the sphere's c and the triangle's zero edge functions
// (their files), the renderer's energy sums.
#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double16 vd;
typedef long16 vl;
#endif

// Floats a record in this program and its type test: the type word exists only in programs with
// spheres (BOUNCE_TRIANGLE_RECORD_FLOATS otherwise; src/bounce/geometry/intersect.cpp passes the
// same width).
#ifdef BOUNCE_HAS_SPHERES
#define BOUNCE_RECORD BOUNCE_RECORD_FLOATS
#define BOUNCE_IS_SPHERE(r) (as_int((r)[BOUNCE_RECORD_TYPE]) == BOUNCE_TYPE_SPHERE)
#else
#define BOUNCE_RECORD BOUNCE_TRIANGLE_RECORD_FLOATS
#define BOUNCE_IS_SPHERE(r) 0
#endif

// The surface points of 16 hits (geometry/surface.cl).
typedef struct {
    vf px, py, pz;  // the point
    vf nx, ny, nz;  // the unit normal, facing the side the ray arrived from
    vf ex, ey, ez;  // the bound on the point's error
    vi hit;         // -1 where the ray hit a primitive; elsewhere the rest is 0
} Surface16;

#endif
