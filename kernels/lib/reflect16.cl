// Mirror reflection R = D - 2(D.N)N on 16 lanes: the f32 formula, shared by the f32 reflect
// variants (kernels/reflect.cl), the secondary rays of kernels/intersect.cl and the renderer's
// mirror rays and highlights (kernels/render.cl), so that all of them reflect bit for bit alike.
#ifndef BOUNCE_LIB_REFLECT16_CL
#define BOUNCE_LIB_REFLECT16_CL

#include "lib/lanes.cl"

// Above this magnitude of the largest component of D, 2(D.N) can overflow float even for unit N
// (|2 D.N| <= 2 sqrt(3) max|D_i| < 2^128 needs max|D_i| < 2^126.2). Scaling D by 1/4 there is exact
// for every component that stays normal, and the result is scaled back by 4.
#define BOUNCE_REFLECT_GUARD 0x1p125f

// Per lane: the guard's scaling, s = 2 fma(dz, nz, fma(dy, ny, dx nx)) (the order of dot3), then
// fma(-s, n_i, d_i), scaled back. Integer max and select for max |D_i|, no builtin max or fabs
// (library calls in PoCL).
BOUNCE_INLINE void reflect_f32_x16(vf dx, vf dy, vf dz, vf nx, vf ny, vf nz, vf* rx, vf* ry,
                                   vf* rz) {
    const vu m = (vu)0x7fffffffu;
    const vu ax = as_uint16(dx) & m, ay = as_uint16(dy) & m, az = as_uint16(dz) & m;
    const vu axy = select(ax, ay, ax < ay);
    const vi big = select(axy, az, axy < az) >= (vu)as_uint(BOUNCE_REFLECT_GUARD);
    const vf down = select((vf)1.0f, (vf)0x1p-2f, big);
    dx = down * dx, dy = down * dy, dz = down * dz;
    const vf s = 2.0f * fma(dz, nz, fma(dy, ny, dx * nx));
    const vf up = select((vf)1.0f, (vf)0x1p2f, big);
    *rx = up * fma(-s, nx, dx);
    *ry = up * fma(-s, ny, dy);
    *rz = up * fma(-s, nz, dz);
}

#endif
