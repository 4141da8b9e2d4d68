// The scalar formulas, shared by the tests and by `bounce bench`: the seed's formula written letter
// for letter and templated on the float type (float, double, long double). The kernels in
// kernels/*.cl perform the same roundings in the same order, so at equal precision the two agree
// bit for bit (docs/ACCURACY.md says where and why they may not).
#pragma once

// One header for all of it, by concept:
#include "bounce/reference/vec.hpp"        // Vec3, its products and norms, ulp and angle
#include "bounce/reference/reflect.hpp"    // R = D - 2(D.N)N, normalize, the oct32 kernel's reflection
#include "bounce/reference/storage.hpp"    // half and oct32 codecs
#include "bounce/reference/intersect.hpp"  // the primitives and the brute-force closest/any hit
#include "bounce/reference/surface.hpp"    // surface points and spawned rays
#include "bounce/reference/exact.hpp"      // exact candidates with their error bounds
