// The peers that `bounce bench` measures in the same run as the kernels: a STREAM-triad loop (the
// memory roofline) and the scalar formula as an optimised C++ OpenMP loop. Compiled with -O3
// -march=native (bench/CMakeLists.txt), as a user would build their own loop. The NumPy peer is in
// numpy_peer.hpp.
#pragma once

#include <cstddef>
#include <span>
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
    std::string note;  // how it was computed, where that needs saying (NumPy's form)
};

// a[i] = b[i] + s c[i] over float arrays of `elements`, all cores (OpenMP). With streaming stores
// ("stream-triad-nt", where the compiler targets AVX-512 or AVX) a is written past the caches, as
// the f32 and compact reflect kernels write R: no read of each line before it is filled, so the
// bytes counted are the bytes moved. The roofline is the faster of the two.
PeerResult stream_triad(std::size_t elements, const TimingOptions& opt, bool streaming = false);
// Whether this build has the streaming-store triad.
bool have_streaming_triad();

// R = D - 2(D.N)N with bounce::ref::reflect<float> over packed float3 (aos) or planes (soa), all
// cores.
PeerResult cpp_reflect(std::size_t rays, bool soa, const TimingOptions& opt);

// The AoS loop that cpp_reflect times, run once over packed xyz (d, n, r of 3n floats each): what
// is timed is what `bounce bench reflect` measures the error of.
void cpp_reflect_batch(std::span<const float> d, std::span<const float> n, std::span<float> r);

// How the peers were compiled: the compiler and the flags of bench/CMakeLists.txt.
std::string peer_build();

}  // namespace bounce::bench
