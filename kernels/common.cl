// The base of every kernel family: scalar helpers and the conventions. Pure OpenCL C 1.2.
//
// Operation order is part of the contract: the host's scalar reference (src/bounce/reference/reference.hpp)
// performs the same roundings, so tests can compare bit for bit. Contraction is therefore off, and every
// fused multiply-add is written out as fma().
//
// Vectors of one ray are structs of three scalars, never float3: PoCL vectorizes a kernel across
// work-items with LLVM's loop vectorizer, which cannot widen instructions that already have a vector
// type, so one float3 operation leaves the whole kernel scalar. The 16-lane kernels hold 16 rays in
// explicit float16 vectors instead (lib/lanes.cl).
#ifndef BOUNCE_COMMON_CL
#define BOUNCE_COMMON_CL

#pragma OPENCL FP_CONTRACT OFF

// Every helper is inlined at the front end: a struct passed by value to a call that is not inlined
// travels as <2 x float> + float (the x86-64 ABI), and that vector type, too, keeps the work-item
// loop scalar.
#define BOUNCE_INLINE inline __attribute__((always_inline))

#if __has_builtin(__builtin_prefetch)
#define BOUNCE_PREFETCH(p) __builtin_prefetch(p)
#else
#define BOUNCE_PREFETCH(p) (void)(p)
#endif

// gamma(n) = n eps / (1 - n eps), eps = 2^-24 (pbrt-v4 util/float.h), evaluated in float at
// compile time by the front end: every use is a constant.
#define BOUNCE_EPS 0x1p-24f
#define BOUNCE_GAMMA(n) (((float)(n)*BOUNCE_EPS) / (1.0f - (float)(n)*BOUNCE_EPS))

// The non-finite test of six values, scalars or vectors: +-0 where all six are finite, NaN where
// one is Inf or NaN. 0*x is +-0 for finite x and NaN for Inf or NaN, and a sum of signed zeros
// cannot overflow, so one NaN test of the result covers all six without branches (as float
// operations: integer bit tests on 16 lanes come out as 256-bit packing sequences).
#define BOUNCE_FINITE_ZERO6(a, b, c, d, e, f) \
    (((0.0f * (a) + 0.0f * (b)) + (0.0f * (c) + 0.0f * (d))) + (0.0f * (e) + 0.0f * (f)))

typedef struct {
    float x, y, z;
} vec3f;

BOUNCE_INLINE vec3f make_vec3f(float x, float y, float z) {
    vec3f v;
    v.x = x;
    v.y = y;
    v.z = z;
    return v;
}

// a.b with a fixed order: x first, then y and z fused in (docs/ACCURACY.md).
BOUNCE_INLINE float dot3(vec3f a, vec3f b) { return fma(a.z, b.z, fma(a.y, b.y, a.x * b.x)); }

// Packed float3 access (12 bytes a vector). The component offsets 1 and 2 are written as
// get_local_size(1) (always 1 in bounce's 1-D launches) so that the front end cannot see that the three
// accesses are adjacent: otherwise it fuses them into one 3-wide vector access (SLP) before PoCL builds
// the work-item loop, and a vector-typed instruction keeps the loop vectorizer from widening the kernel
// across work-items. Measured: 22 GB/s with plain offsets, 28 GB/s (the STREAM triad) with these.
#define BOUNCE_ONE get_local_size(1)
BOUNCE_INLINE vec3f load_aos(__global const float* p, size_t i) {
    return make_vec3f(p[3 * i], p[3 * i + BOUNCE_ONE], p[3 * i + 2 * BOUNCE_ONE]);
}
BOUNCE_INLINE void store_aos(__global float* p, size_t i, vec3f v) {
    p[3 * i] = v.x;
    p[3 * i + BOUNCE_ONE] = v.y;
    p[3 * i + 2 * BOUNCE_ONE] = v.z;
}

// 1 if every component of a and b is finite, else 0 (BOUNCE_FINITE_ZERO6).
BOUNCE_INLINE int all_finite6(vec3f a, vec3f b) {
    float z = BOUNCE_FINITE_ZERO6(a.x, a.y, a.z, b.x, b.y, b.z);
    return z == z;
}

#endif
