// The buffers src/bounce/geometry/intersect.cpp fills for kernels/intersect.cl (whose header
// comment describes them), all arrays of 32-bit words.
#ifndef BOUNCE_SHARED_INTERSECT_LAYOUT_H
#define BOUNCE_SHARED_INTERSECT_LAYOUT_H

#include "shared/bvh_layout.h"
#include "shared/types.h"

// Floats a Ray (origin xyz, tmin, direction xyz, tmax), a Hit (t, prim, u, v) and a surface
// point (point xyz, u, normal xyz, v, error bound xyz, prim).
#define BOUNCE_RAY_FLOATS 8
#define BOUNCE_HIT_FLOATS 4
#define BOUNCE_SURFACE_FLOATS 12

// A BVH primitive slot's record: 12 floats where spheres are in the BVH, 10 (no type word) in
// triangle-only programs.
//   triangle: v0 xyz, v1 xyz, v2 xyz, prim, type
//   sphere:   center xyz, radius, 0 x5, prim, type, 0
#define BOUNCE_RECORD_FLOATS 12
#define BOUNCE_TRIANGLE_RECORD_FLOATS 10
#define BOUNCE_RECORD_PRIM 9
#define BOUNCE_RECORD_TYPE 10
#define BOUNCE_TYPE_SPHERE 0
#define BOUNCE_TYPE_TRIANGLE 1

// A plane: point xyz, normal xyz, Duff basis b1 xyz, b2 xyz, prim, anchor xyz (the plane's point
// nearest the world origin: scene.hpp plane_anchor), offset hi, lo (q.n as the sum of two floats,
// which the intersection test measures from: scene.hpp plane_offset), 0, 0.
#define BOUNCE_PLANE_FLOATS 20
#define BOUNCE_PLANE_PRIM 12
#define BOUNCE_PLANE_ANCHOR 13
#define BOUNCE_PLANE_OFFSET 16

// slots[prim]: the prim's record slot, or BOUNCE_PLANE_BIT | its plane index.
#define BOUNCE_PLANE_BIT 0x80000000u

// A triangle-only program's leaf block names its vertices by byte offsets 3 i: at most 3 a
// triangle of a full leaf.
#define BOUNCE_LEAF_MAX_VERTICES (3 * BOUNCE_BVH_MAX_LEAF_SIZE)

#endif
