// Shared helpers for bounce's kernel families. Pure OpenCL C 1.2.
//
// Operation order is part of the contract: the host's scalar reference (src/bounce/reference.hpp)
// performs the same roundings, so tests can compare bit for bit. Contraction is therefore off, and every
// fused multiply-add is written out as fma().
#ifndef BOUNCE_COMMON_CL
#define BOUNCE_COMMON_CL

#pragma OPENCL FP_CONTRACT OFF

// D.N with a fixed order: x first, then y and z fused in (docs/ACCURACY.md, "dot product").
inline float dot_f32(float3 a, float3 b) { return fma(a.z, b.z, fma(a.y, b.y, a.x * b.x)); }

// 1 if every component of a and b is finite, else 0. 0*x is +-0 for finite x and NaN for Inf or NaN,
// and a sum of signed zeros cannot overflow, so one NaN test covers all six components without branches.
inline int all_finite6(float3 a, float3 b) {
    float z = (0.0f * a.x + 0.0f * a.y) + (0.0f * a.z + 0.0f * b.x) + (0.0f * b.y + 0.0f * b.z);
    return z == z;
}

#endif
