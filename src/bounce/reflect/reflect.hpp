// Host wrapper of kernels/reflect.cl: batch mirror reflection R = D - 2(D.N)N over buffers of rays
// held by the caller, streamed through a bounded amount of device memory.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string_view>
#include <vector>

#include "bounce/core/runtime.hpp"

namespace bounce {

enum class Layout { aos, soa };
std::string_view layout_name(Layout layout);

// How the kernel stores a vector: float32 (12 bytes), IEEE half (6 bytes, 3 halves), or one 32-bit
// octahedral word (4 bytes; Cigolle et al. 2014). Defined in src/bounce/reference/storage.hpp.
enum class Storage { f32, f16, oct32 };
std::size_t storage_bytes(Storage storage);  // bytes a stored vector

// One row of the variant table: everything that differs between variants lives here, so a new
// variant is a new kernel pair in reflect.cl and a new row.
struct ReflectVariant {
    std::string_view name;         // what --variant takes
    std::string_view kernel;       // kernel name prefix in reflect.cl; _aos and _soa are appended
    bool needs_fp64;               // built only where cl_khr_fp64 is present
    bool normalizes;               // normalizes N before reflecting
    std::string_view description;  // one line for --help and `bounce check`
    Storage storage = Storage::f32;
    bool has_soa = true;            // an octahedral word is one value a vector: there is no SoA form
    std::size_t rays_per_item = 1;  // rays a work-item; above 1, a _tail kernel takes the remainder
};

std::span<const ReflectVariant> reflect_variants();
// The row named `name`; throws Error(Exit::bad_input) listing the valid names when there is none.
const ReflectVariant& find_reflect_variant(std::string_view name);
bool supports(const ReflectVariant& variant, Layout layout);

// Host codecs between float values and a variant's storage, with the scalar definitions of
// src/bounce/reference/storage.hpp, over all cores (OpenMP). f32 and f16 convert value by value (so packed
// xyz and a single plane alike); oct32 takes xyz triples and encodes each with the precise encoder:
// any finite nonzero vector by its direction, a zero or non-finite one as the word 0 (the float
// API's reflect gives such rays NaN and counts them non-finite; docs/ACCURACY.md §14).
std::vector<std::byte> encode_vectors(const ReflectVariant& variant, std::span<const float> values);
void decode_vectors(const ReflectVariant& variant, std::span<const std::byte> stored,
                    std::span<float> values);

struct ReflectOptions {
    // Rays per device chunk. Two chunks are in flight (double buffering), so the device footprint
    // is 2 * chunk_rays * 36 bytes whatever the batch size.
    std::size_t chunk_rays = std::size_t(1) << 20;
    // Work-group size of the main launch; the remainder runs as one smaller work-group.
    std::size_t local_size = 256;
    // On a device whose memory is host memory (PoCL's CPU devices), run the kernel on the caller's
    // buffers in place (CL_MEM_USE_HOST_PTR) instead of copying chunks in and out, when every
    // buffer is aligned to the device's base address alignment (128 bytes on PoCL). Otherwise
    // chunks are copied.
    bool zero_copy = true;
    // A device out of memory (CL_MEM_OBJECT_ALLOCATION_FAILURE, CL_OUT_OF_RESOURCES or
    // CL_OUT_OF_HOST_MEMORY) makes the rays not yet done run again in chunks half as large, down to
    // this many rays; below it the failure is an Error(Exit::device_fault).
    std::size_t min_chunk_rays = 1024;
    // Called after each chunk with the rays done and the rays of the call. It may throw (a CLI's
    // cancel check): reflect() then rethrows once no transfer is in flight into the caller's
    // buffers.
    std::function<void(std::size_t done, std::size_t rays)> progress = {};
};

struct ReflectStats {
    std::size_t rays = 0;
    std::size_t non_finite = 0;  // rays whose R has an Inf or NaN component
    std::size_t chunks = 0;
    std::size_t retries = 0;     // chunk halvings after the device ran out of memory
    std::size_t chunk_rays = 0;  // the chunk the rays went through in the end
    bool zero_copy = false;     // the kernels ran on the caller's memory, without copies
    double kernel_seconds = 0;  // sum of the kernels' profiling times
    double wall_seconds = 0;    // the whole call, transfers included
};

// Views of three float planes (structure of arrays); all of one length.
struct ConstPlanes {
    std::span<const float> x, y, z;
};
struct Planes {
    std::span<float> x, y, z;
};

class Reflector {
  public:
    Reflector(std::shared_ptr<Runtime> runtime, std::string_view variant,
              ReflectOptions options = {});

    // Packed float3 (AoS): ray i's direction is dirs[3i..3i+2]. All three spans hold 3n floats.
    // `out` may be the very span of `dirs` or `normals` (in place); partial overlaps are not
    // allowed.
    ReflectStats reflect(std::span<const float> dirs, std::span<const float> normals,
                         std::span<float> out);
    // Structure of arrays: nine planes of n floats.
    ReflectStats reflect(const ConstPlanes& dirs, const ConstPlanes& normals, const Planes& out);
    // Compact variants take float input too: blocks are encoded on the host (oct32 with the precise
    // encoder), reflected by the kernel and decoded, so the error is that of the whole round trip.
    // oct32: a ray whose D or N is zero or has an Inf or NaN comes out NaN (counted non-finite);
    // other lengths are ignored (directions only).

    // Compact storage as the kernels read it, for callers that keep their rays that way: the f16
    // variant takes packed half3 (3 IEEE halves a ray), the oct32 variant one octahedral word a ray.
    ReflectStats reflect(std::span<const std::uint16_t> dirs, std::span<const std::uint16_t> normals,
                         std::span<std::uint16_t> out);
    ReflectStats reflect(std::span<const std::uint32_t> dirs, std::span<const std::uint32_t> normals,
                         std::span<std::uint32_t> out);

    // One launch over buffers already on the device (3 for AoS: d, n, r; 9 for SoA), without
    // transfers; returns the kernel's profiling time in seconds. For benchmarks.
    double run_resident(Layout layout, const std::vector<cl::Buffer>& buffers, std::size_t rays);

    const ReflectVariant& variant() const { return *variant_; }
    Runtime& runtime() { return *runtime_; }
    const Runtime& runtime() const { return *runtime_; }
    const ReflectOptions& options() const { return options_; }

  private:
    // Host planes in the variant's storage: `in` read, `out` written, each `width` bytes a ray.
    struct Stream {
        std::vector<const std::byte*> in;
        std::vector<std::byte*> out;
        std::size_t width = 0;
    };
    struct Kernels {
        cl::Kernel main, tail;  // tail: only for variants of several rays a work-item
    };
    // Rays [0, rays) of `s` through the streaming driver (src/bounce/core/stream.hpp); progress
    // reports base + rays done out of `total`.
    ReflectStats stream(Layout layout, const Stream& s, std::size_t rays, std::size_t base,
                        std::size_t total);
    ReflectStats reflect_floats(Layout layout, const std::vector<const float*>& in,
                                const std::vector<float*>& out, std::size_t rays);
    ReflectStats reflect_stored(const void* d, const void* n, void* r, std::size_t rays);
    Kernels make_kernels(Layout layout);
    // Binds `buffers` (the planes in, then out) and enqueues the kernels over `rays` rays.
    std::vector<cl::Event> launch(cl::CommandQueue& q, Kernels& k,
                                  const std::vector<cl::Buffer>& buffers, std::size_t rays);

    std::shared_ptr<Runtime> runtime_;
    const ReflectVariant* variant_;
    ReflectOptions options_;
    cl::Program program_;
};

}  // namespace bounce
