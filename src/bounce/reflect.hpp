// Host wrapper of kernels/reflect.cl: batch mirror reflection R = D - 2(D.N)N over buffers of rays
// held by the caller, streamed through a bounded amount of device memory.
#pragma once

#include <cstddef>
#include <memory>
#include <span>
#include <string_view>
#include <vector>

#include "bounce/runtime.hpp"

namespace bounce {

enum class Layout { aos, soa };
std::string_view layout_name(Layout layout);

// One row of the variant table: everything that differs between variants lives here, so a new
// variant (compact storage: half, octahedral) is a new kernel pair in reflect.cl and a new row.
struct ReflectVariant {
    std::string_view name;         // what --variant takes
    std::string_view kernel;       // kernel name prefix in reflect.cl; _aos and _soa are appended
    bool needs_fp64;               // built only where cl_khr_fp64 is present
    bool normalizes;               // normalizes N before reflecting
    std::string_view description;  // one line for --help and `bounce check`
};

std::span<const ReflectVariant> reflect_variants();
// The row named `name`; throws Error(Exit::bad_input) listing the valid names when there is none.
const ReflectVariant& find_reflect_variant(std::string_view name);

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
};

struct ReflectStats {
    std::size_t rays = 0;
    std::size_t non_finite = 0;  // rays whose R has an Inf or NaN component
    std::size_t chunks = 0;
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

    // One launch over buffers already on the device (3 for AoS: d, n, r; 9 for SoA), without
    // transfers; returns the kernel's profiling time in seconds. For benchmarks.
    double run_resident(Layout layout, const std::vector<cl::Buffer>& buffers, std::size_t rays);

    const ReflectVariant& variant() const { return *variant_; }
    Runtime& runtime() { return *runtime_; }
    const Runtime& runtime() const { return *runtime_; }
    const ReflectOptions& options() const { return options_; }

  private:
    struct Stream {
        std::vector<const float*> in;  // host planes read, each floats_per_ray[i] floats a ray
        std::vector<float*> out;       // host planes written
        std::vector<std::size_t> in_width, out_width;
    };
    ReflectStats stream(Layout layout, const Stream& s, std::size_t rays);
    bool can_run_in_place(const Stream& s, std::size_t rays, std::size_t chunk) const;
    std::vector<cl::Event> launch(cl::CommandQueue& q, cl::Kernel& k, std::size_t rays);

    std::shared_ptr<Runtime> runtime_;
    const ReflectVariant* variant_;
    ReflectOptions options_;
    cl::Program program_;
};

}  // namespace bounce
