#include "bounce/core/stream.hpp"

#include <algorithm>
#include <array>
#include <cstdint>

namespace bounce {

namespace {

// Waits for both queues, ignoring their errors: no transfer may still write into the caller's
// memory when stream_batch returns or throws.
void drain(Runtime& runtime) noexcept {
    for (int i = 0; i < 2; ++i) {
        try {
            runtime.queue(i).finish();
        } catch (const cl::Error&) {
        }
    }
}

// One attempt: the rays from `done` on in chunks of `chunk`, `done` advanced past each chunk
// whose results are in the caller's memory.
void stream_chunks(Runtime& runtime, const StreamPlanes& planes, std::size_t rays,
                   std::size_t chunk, bool zero_copy, const StreamCalls& calls, std::size_t& done,
                   StreamStats& stats) {
    const std::size_t left = rays - done;
    // In place when every chunk of this attempt starts aligned in every plane: its first at
    // `done`, the others a whole number of chunks on (when there are others).
    const auto& info = runtime.info();
    const std::size_t align = info.base_align_bytes;
    auto aligned = [&](const void* p, std::size_t width) {
        return (reinterpret_cast<std::uintptr_t>(p) + done * width) % align == 0 &&
               (left <= chunk || chunk * width % align == 0);
    };
    bool in_place = zero_copy && info.host_unified_memory;
    for (const auto& [p, w] : planes.in) in_place = in_place && aligned(p, w);
    for (const auto& [p, w] : planes.out) in_place = in_place && aligned(p, w);
    stats.zero_copy = in_place;

    // Two slots, each with its own queue and buffers: while one slot's chunk computes, the
    // other's is being written or read back.
    struct Slot {
        std::vector<cl::Buffer> buffers;  // in planes, then out planes
        std::vector<cl::Event> kernel_events;
        cl::Event done;
        std::size_t first = 0, count = 0;
        bool busy = false;
    };
    std::array<Slot, 2> slots;
    const std::size_t nslots = left > chunk ? 2 : 1;
    const std::size_t rays_a_buffer = std::min(chunk, left);
    for (std::size_t si = 0; si < nslots && !in_place; ++si) {
        for (const auto& [p, w] : planes.in)
            slots[si].buffers.push_back(runtime.buffer(CL_MEM_READ_ONLY, rays_a_buffer * w));
        for (const auto& [p, w] : planes.out)
            slots[si].buffers.push_back(runtime.buffer(CL_MEM_WRITE_ONLY, rays_a_buffer * w));
    }
    // Chunks retire in order (each slot's before its next use, the older slot first at the end),
    // so `done` always ends a run of finished chunks.
    auto retire = [&](Slot& slot) {
        if (!slot.busy) return;
        slot.done.wait();
        for (auto& e : slot.kernel_events) stats.kernel_seconds += event_seconds(e);
        slot.busy = false;
        if (in_place) slot.buffers.clear();  // one chunk's wraps
        ++stats.chunks;
        done = slot.first + slot.count;
        if (calls.retired) calls.retired(slot.first, slot.count);
    };
    const std::size_t nin = planes.in.size(), nout = planes.out.size();
    for (std::size_t first = done, c = 0; first < rays; first += chunk, ++c) {
        Slot& slot = slots[c % nslots];
        // In place there is no transfer to overlap: one queue, so that kernels do not split the
        // cores between them (and their profiled times do not overlap).
        auto& q = runtime.queue(in_place ? 0 : int(c % 2));
        retire(slot);
        slot.first = first;
        slot.count = std::min(chunk, rays - first);
        const std::size_t n = slot.count;
        if (in_place) {
            // The caller's memory wrapped as buffers: no copies; mapping the outputs afterwards is
            // the synchronisation point OpenCL requires before the host reads them.
            for (const auto& [p, w] : planes.in)
                slot.buffers.push_back(
                    runtime.buffer(CL_MEM_READ_ONLY | CL_MEM_USE_HOST_PTR, n * w,
                                   const_cast<char*>(static_cast<const char*>(p) + first * w)));
            for (const auto& [p, w] : planes.out)
                slot.buffers.push_back(runtime.buffer(CL_MEM_WRITE_ONLY | CL_MEM_USE_HOST_PTR,
                                                      n * w, static_cast<char*>(p) + first * w));
            slot.kernel_events = calls.launch(q, slot.buffers, n);
            for (std::size_t i = 0; i < nout; ++i) {
                cl::Buffer& buf = slot.buffers[nin + i];
                void* mapped =
                    q.enqueueMapBuffer(buf, CL_FALSE, CL_MAP_READ, 0, n * planes.out[i].second);
                q.enqueueUnmapMemObject(buf, mapped, nullptr, i + 1 == nout ? &slot.done : nullptr);
            }
        } else {
            for (std::size_t i = 0; i < nin; ++i) {
                const auto& [p, w] = planes.in[i];
                q.enqueueWriteBuffer(slot.buffers[i], CL_FALSE, 0, n * w,
                                     static_cast<const char*>(p) + first * w);
            }
            slot.kernel_events = calls.launch(q, slot.buffers, n);
            for (std::size_t i = 0; i < nout; ++i) {
                const auto& [p, w] = planes.out[i];
                q.enqueueReadBuffer(slot.buffers[nin + i], CL_FALSE, 0, n * w,
                                    static_cast<char*>(p) + first * w, nullptr,
                                    i + 1 == nout ? &slot.done : nullptr);
            }
        }
        q.flush();
        slot.busy = true;
    }
    Slot& older = slots[0].first <= slots[1].first ? slots[0] : slots[1];
    retire(older);
    retire(&older == &slots[0] ? slots[1] : slots[0]);
}

}  // namespace

StreamStats stream_batch(Runtime& runtime, const StreamPlanes& planes, std::size_t rays,
                         const StreamOptions& options, const StreamCalls& calls) {
    StreamStats stats;
    if (rays == 0) return stats;
    std::size_t chunk = std::max<std::size_t>(1, std::min(options.chunk_rays, rays));
    const std::size_t floor = std::min(options.min_chunk_rays, chunk);
    const std::size_t granule = std::max<std::size_t>(1, options.granule);
    std::size_t done = 0;  // rays [0, done) are done
    for (;;) {
        try {
            stream_chunks(runtime, planes, rays, chunk, options.zero_copy, calls, done, stats);
            break;
        } catch (const cl::Error& e) {
            drain(runtime);
            // A full device: the rays not yet done again, in chunks half as large (their buffers
            // are gone with the attempt), down to the floor. Each ray's result depends on that
            // ray (or its work-item's, kept whole by the granule) alone, so the output is the
            // same bit for bit.
            if (is_out_of_memory(e.err()) && chunk > floor) {
                chunk = std::max(floor, chunk / 2 / granule * granule);
                ++stats.retries;
                continue;
            }
            if (is_out_of_memory(e.err()))
                throw_out_of_memory(runtime, e, calls.describe(chunk, true), stats.retries);
            throw_cl_error(e, calls.describe(chunk, false));
        } catch (...) {
            drain(runtime);  // a cancelled run (a callback threw): nothing may still be in flight
            throw;
        }
    }
    stats.chunk_rays = chunk;
    return stats;
}

}  // namespace bounce
