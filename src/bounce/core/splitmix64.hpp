// SplitMix64 (Steele, Lea, Flood 2014): a 64-bit state, the same sequence on every platform. The
// generated scenes (geometry/scene_gen.cpp) and the tests draw from it.
#pragma once

#include <cstdint>

namespace bounce {

struct SplitMix64 {
    std::uint64_t state;
    std::uint64_t next() {
        std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
        z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
        z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
        return z ^ (z >> 31);
    }
    double uniform() { return double(next() >> 11) * 0x1p-53; }  // [0, 1)
    double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
};

}  // namespace bounce
