// The streaming driver of the batch wrappers (Reflector, Intersector): a batch of rays held in the
// caller's memory goes through the device in chunks, two in flight. On a device whose memory is
// host memory (PoCL's CPU devices) the kernels run on the caller's memory in place
// (CL_MEM_USE_HOST_PTR, no copies) when every chunk starts on the device's base address alignment
// (128 bytes on PoCL); otherwise each chunk is copied in and out of device buffers, the two chunks
// on the two queues so that one's transfers overlap the other's kernels. A device out of memory
// makes the rays not yet done run again in chunks half as large, down to a floor.
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "bounce/core/runtime.hpp"

namespace bounce {

// The caller's planes: each a pointer to ray 0 and the bytes a ray.
struct StreamPlanes {
    std::vector<std::pair<const void*, std::size_t>> in;  // read
    std::vector<std::pair<void*, std::size_t>> out;       // written
};

struct StreamOptions {
    std::size_t chunk_rays = 1;      // the first attempt's chunk (at most the batch)
    std::size_t min_chunk_rays = 1;  // the smallest chunk a device out of memory halves down to
    // Halved chunks are whole multiples of this (kernels of several rays a work-item keep every
    // work-item's rays together, so that the results are the same bit for bit).
    std::size_t granule = 1;
    bool zero_copy = true;  // in place where the device and the alignment allow it
};

struct StreamCalls {
    // Enqueues one chunk's kernels on q over `buffers` (the in planes, then the out planes, each
    // holding the chunk from its first ray) for `count` rays; returns their events, whose
    // profiling times are summed into StreamStats::kernel_seconds.
    std::function<std::vector<cl::Event>(cl::CommandQueue& q,
                                         const std::vector<cl::Buffer>& buffers, std::size_t count)>
        launch;
    // Called once rays [first, first + count) are in the out planes, chunk after chunk in order.
    // It may throw (a CLI's cancel check): stream_batch rethrows once nothing is in flight into
    // the caller's memory.
    std::function<void(std::size_t first, std::size_t count)> retired = {};
    // What the batch was doing in chunks of `chunk` rays, for its errors; `out_of_memory`: the
    // device was full at the smallest chunk (throw_out_of_memory's words).
    std::function<std::string(std::size_t chunk, bool out_of_memory)> describe;
};

struct StreamStats {
    std::size_t chunks = 0;
    std::size_t retries = 0;     // chunk halvings after the device ran out of memory
    std::size_t chunk_rays = 0;  // the chunk the rays went through in the end
    bool zero_copy = false;      // the last attempt ran in place
    double kernel_seconds = 0;   // sum of the kernels' profiling times
};

// Streams rays [0, rays) of `planes`. OpenCL failures become Error(Exit::device_fault) with
// calls.describe's words.
StreamStats stream_batch(Runtime& runtime, const StreamPlanes& planes, std::size_t rays,
                         const StreamOptions& options, const StreamCalls& calls);

// A stream's figures in a wrapper's stats (ReflectStats, IntersectStats), with the wall time since
// t0.
template <class Stats>
void record_stream(const StreamStats& st, std::chrono::steady_clock::time_point t0, Stats& stats) {
    stats.chunks = st.chunks;
    stats.retries = st.retries;
    stats.chunk_rays = st.chunk_rays;
    if constexpr (requires { stats.zero_copy; }) stats.zero_copy = st.zero_copy;
    stats.kernel_seconds = st.kernel_seconds;
    stats.wall_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace bounce
