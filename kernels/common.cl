// Shared helpers for bounce's kernel families. Pure OpenCL C 1.2.
//
// Operation order is part of the contract: the host's scalar reference (src/bounce/reference/reference.hpp)
// performs the same roundings, so tests can compare bit for bit. Contraction is therefore off, and every
// fused multiply-add is written out as fma().
//
// Vectors are structs of three scalars, never float3: PoCL vectorizes a kernel across work-items with
// LLVM's loop vectorizer, which cannot widen instructions that already have a vector type, so one float3
// operation leaves the whole kernel scalar.
#ifndef BOUNCE_COMMON_CL
#define BOUNCE_COMMON_CL

#pragma OPENCL FP_CONTRACT OFF

// Every helper is inlined at the front end: a struct passed by value to a call that is not inlined
// travels as <2 x float> + float (the x86-64 ABI), and that vector type, too, keeps the work-item
// loop scalar.
#define BOUNCE_INLINE inline __attribute__((always_inline))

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

BOUNCE_INLINE vec3f scale3(float s, vec3f v) { return make_vec3f(s * v.x, s * v.y, s * v.z); }

// a.b with a fixed order: x first, then y and z fused in (docs/ACCURACY.md).
BOUNCE_INLINE float dot3(vec3f a, vec3f b) { return fma(a.z, b.z, fma(a.y, b.y, a.x * b.x)); }

// The bits of max(|v.x|, |v.y|, |v.z|): for non-negative floats the order of the bits as integers is the
// numeric order. Integer mask and max, because PoCL's fabs and fmax are library calls that keep the
// work-item loop from being vectorized.
BOUNCE_INLINE uint max_abs_bits3(vec3f v) {
    const uint m = 0x7fffffffu;
    return max(max(as_uint(v.x) & m, as_uint(v.y) & m), as_uint(v.z) & m);
}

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

// 1 if every component of a and b is finite, else 0. 0*x is +-0 for finite x and NaN for Inf or NaN,
// and a sum of signed zeros cannot overflow, so one NaN test covers all six components without branches.
BOUNCE_INLINE int all_finite6(vec3f a, vec3f b) {
    float z = (0.0f * a.x + 0.0f * a.y) + (0.0f * a.z + 0.0f * b.x) + (0.0f * b.y + 0.0f * b.z);
    return z == z;
}

// ---- mirror reflection, R = D - 2(D.N)N: the f32 variant of kernels/reflect.cl, shared with the
// secondary rays of kernels/intersect.cl so that both reflect bit for bit alike.

// Above this magnitude of the largest component of D, 2(D.N) can overflow float even for unit N
// (|2 D.N| <= 2 sqrt(3) max|D_i| < 2^128 needs max|D_i| < 2^126.2). Scaling D by 1/4 there is exact
// for every component that stays normal, and the result is scaled back by 4.
#define BOUNCE_REFLECT_GUARD 0x1p125f

BOUNCE_INLINE vec3f reflect_f32(vec3f d, vec3f n) {
    const int big = max_abs_bits3(d) >= as_uint(BOUNCE_REFLECT_GUARD);
    d = scale3(big ? 0x1p-2f : 1.0f, d);
    const float s = 2.0f * dot3(d, n);
    vec3f r = make_vec3f(fma(-s, n.x, d.x), fma(-s, n.y, d.y), fma(-s, n.z, d.z));
    return scale3(big ? 0x1p2f : 1.0f, r);
}

// reflect_f32 on 16 lanes (float16 components, as kernels/intersect.cl's packets hold them): each
// lane performs reflect_f32's operations in its order, so the bits are reflect_f32's. Integer
// max and select, no builtin max or fabs (library calls in PoCL).
BOUNCE_INLINE void reflect_f32_x16(float16 dx, float16 dy, float16 dz, float16 nx, float16 ny,
                                   float16 nz, float16* rx, float16* ry, float16* rz) {
    const uint16 m = (uint16)0x7fffffffu;
    const uint16 ax = as_uint16(dx) & m, ay = as_uint16(dy) & m, az = as_uint16(dz) & m;
    const uint16 axy = select(ax, ay, ax < ay);
    const int16 big = select(axy, az, axy < az) >= (uint16)as_uint(BOUNCE_REFLECT_GUARD);
    const float16 down = select((float16)1.0f, (float16)0x1p-2f, big);
    dx = down * dx, dy = down * dy, dz = down * dz;
    const float16 s = 2.0f * fma(dz, nz, fma(dy, ny, dx * nx));
    const float16 up = select((float16)1.0f, (float16)0x1p2f, big);
    *rx = up * fma(-s, nx, dx);
    *ry = up * fma(-s, ny, dy);
    *rz = up * fma(-s, nz, dz);
}

#endif
