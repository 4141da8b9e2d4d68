// The peers that `bounce bench` measures in the same run as the kernels: a STREAM-triad loop (the
// memory roofline) and the scalar formula as an optimised C++ OpenMP loop. Compiled with -O3
// -march=native (bench/CMakeLists.txt), as a user would build their own loop.
#pragma once

#include <cstddef>
#include <string>

#include "timing.hpp"

namespace bounce::bench {

struct PeerResult {
    std::string name;
    std::size_t rays = 0;  // for stream: elements of each array
    double seconds = 0;    // median
    double bytes = 0;      // bytes moved per repetition, STREAM's way (no write-allocate)
    std::size_t repeats = 0;
    int threads = 0;
};

// a[i] = b[i] + s c[i] over float arrays of `elements`, all cores (OpenMP).
PeerResult stream_triad(std::size_t elements, const TimingOptions& opt);

// R = D - 2(D.N)N with bounce::ref::reflect<float> over packed float3 (aos) or planes (soa), all
// cores.
PeerResult cpp_reflect(std::size_t rays, bool soa, const TimingOptions& opt);

}  // namespace bounce::bench
