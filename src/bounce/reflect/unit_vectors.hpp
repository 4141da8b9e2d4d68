// Uniform random unit vectors from a counter-based hash (splitmix64): fast, parallel (OpenMP where
// the including target builds with it) and reproducible from the seed. Used for the generated
// buffers of `bounce reflect` and `bounce bench`.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <span>

namespace bounce {

// Ray i's components go to v[stride i], v[stride i + plane], v[stride i + 2 plane]: stride 3 and
// plane 1 for packed xyz, stride 1 and plane n for three planes.
inline void fill_unit_vectors(std::span<float> v, std::size_t n, std::size_t stride,
                              std::size_t plane, std::uint64_t seed) {
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        auto u01 = [&](std::uint64_t k) {
            std::uint64_t z = seed * 0x9E3779B97F4A7C15ULL + k;
            z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
            z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
            return double((z ^ (z >> 31)) >> 11) * 0x1p-53;
        };
        const double z = 2 * u01(2 * i) - 1, phi = 2 * std::numbers::pi * u01(2 * i + 1);
        const double s = std::sqrt(std::max(0.0, 1 - z * z));
        v[stride * i] = float(s * std::cos(phi));
        v[stride * i + plane] = float(s * std::sin(phi));
        v[stride * i + 2 * plane] = float(z);
    }
}

}  // namespace bounce
