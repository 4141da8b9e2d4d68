// OpenCL runtime: platform and device discovery, device selection, and one context per device with
// its command queues and its cache of built programs.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "bounce/core/cl.hpp"

namespace bounce {

struct DeviceInfo {
    int index = 0;  // position in list_devices(), what `--device N` selects
    int platform_index = 0;
    std::string platform_name, platform_version;
    std::string name, vendor, version, c_version, driver_version;
    bool is_cpu = false;
    bool fp64 = false;
    cl_uint compute_units = 0;
    cl_ulong global_mem_bytes = 0, max_alloc_bytes = 0;
    bool host_unified_memory = false;  // device memory is host memory (CPU devices)
    cl_uint base_align_bytes = 128;    // CL_DEVICE_MEM_BASE_ADDR_ALIGN, in bytes
    cl::Device device;
};

// Every device of every platform. Throws Error(Exit::no_device) naming pocl-opencl-icd when OpenCL
// has no platform or no device at all.
std::vector<DeviceInfo> list_devices();

// The device that `selector` names: "" means $BOUNCE_DEVICE, or the first CPU device when that is
// unset too; a number is an index into list_devices(); anything else is a case-insensitive
// substring of
// "<platform name> <device name>". Throws Error(Exit::no_device) listing the devices when none
// matches.
DeviceInfo select_device(std::string_view selector);

// The build options every bounce kernel is compiled with, plus `extra`, plus $BOUNCE_CL_OPTIONS
// (appended last, so that it can override). The one place build options come from.
std::string build_options(std::string_view extra = {});

// What a device answers when it has no room for a buffer: at clCreateBuffer, or (drivers may
// allocate lazily) at the first command that uses it. The batch drivers retry in smaller chunks.
inline bool is_out_of_memory(cl_int err) {
    return err == CL_MEM_OBJECT_ALLOCATION_FAILURE || err == CL_OUT_OF_RESOURCES ||
           err == CL_OUT_OF_HOST_MEMORY;
}

// Whether the OpenCL implementation's own cache of compiled kernels, kept on disk across processes,
// served a build: known where bounce knows that cache (PoCL's), else unknown.
enum class KernelCache { unknown, hit, miss };

// One program built by Runtime::program (not one served from the runtime's own map).
struct ProgramBuild {
    std::string family;   // "render": kernels/render.cl
    std::string options;  // the whole option string it was built with
    double seconds = 0;   // wall clock of the build
    KernelCache cache = KernelCache::unknown;
};

class Runtime : public std::enable_shared_from_this<Runtime> {
  public:
    // The runtime of the selected device, shared per device within the process.
    static std::shared_ptr<Runtime> open(std::string_view selector = {});

    explicit Runtime(DeviceInfo info);

    const DeviceInfo& info() const { return info_; }
    const cl::Context& context() const { return context_; }
    // Two in-order queues with profiling on: chunked streaming alternates between them so that one
    // chunk's transfers overlap the other's kernel.
    cl::CommandQueue& queue(int i = 0) { return queues_[i & 1]; }

    // kernels/<family>.cl built with build_options(extra), cached per (source, options). A build
    // failure throws Error(Exit::device_fault) with the file, the options and the whole build log.
    cl::Program program(std::string_view family, std::string_view extra_options = {});
    // The builds program() made, in order: how long each took and whether the kernel cache served
    // it. On PoCL a cold build of reflect.cl takes about 2.5 s, a cached one 0.1 s.
    std::vector<ProgramBuild> builds() const;

    // The directory where PoCL keeps compiled kernels across processes: $POCL_CACHE_DIR, else
    // $XDG_CACHE_HOME/pocl/kcache or ~/.cache/pocl/kcache. Empty where the device is not PoCL's or
    // its cache is off (POCL_KERNEL_CACHE=0).
    const std::string& kernel_cache_dir() const { return kernel_cache_dir_; }
    // The compiled programs (program.bc) and work-group functions (*.so) in it now, 0 without it.
    // PoCL writes them on a cache miss only: at a build, and at a kernel's first launch with a
    // new work-group size (or offset), where it compiles the work-group function. What grows
    // across a step is what the step compiled.
    std::size_t kernel_cache_files() const;

    // A buffer of this context. Under an allocation budget it fails as a device out of memory
    // does (cl::Error CL_MEM_OBJECT_ALLOCATION_FAILURE from clCreateBuffer) when `bytes` is over
    // the budget or the buffers made here and still alive would hold more than it, so that the
    // drivers' recovery from a full device can be tested on any device.
    cl::Buffer buffer(cl_mem_flags flags, std::size_t bytes, void* host_ptr = nullptr);

    // The budget: at most `bytes` in buffers from buffer() at once, and info().max_alloc_bytes
    // lowered to it; 0 lifts it. Runtime::open() sets it from $BOUNCE_MAX_ALLOC_BYTES (a byte
    // count) when that is set: a tiny CL_DEVICE_MAX_MEM_ALLOC_SIZE and device memory, simulated.
    void set_alloc_budget(std::uint64_t bytes);
    std::uint64_t alloc_budget() const { return budget_; }
    // Bytes held by live buffers made by buffer() since the budget was set.
    std::uint64_t allocated_bytes() const { return allocated_->load(); }

  private:
    // The build failure of program(): the file, the device, the options, what keeps PoCL from
    // its kernel cache when the log holds no compiler error, and the log.
    [[noreturn]] void throw_build_failure(const std::string& origin, const std::string& options,
                                          const std::string& log) const;

    DeviceInfo info_;
    cl_ulong device_max_alloc_bytes_ = 0;  // what the device reports, before any budget
    std::uint64_t budget_ = 0;
    // Shared with the buffers' destructor callbacks, which may run after the Runtime is gone.
    std::shared_ptr<std::atomic<std::uint64_t>> allocated_ =
        std::make_shared<std::atomic<std::uint64_t>>(0);
    cl::Context context_;
    cl::CommandQueue queues_[2];
    mutable std::mutex mutex_;
    std::map<std::pair<std::string, std::string>, cl::Program> programs_;
    std::vector<ProgramBuild> builds_;
    std::string kernel_cache_dir_;
};

// Turns an OpenCL exception into a bounce::Error naming the call and the error's symbolic name.
[[noreturn]] void throw_cl_error(const cl::Error& e, std::string_view while_doing);

// The batch drivers' error once the device is out of memory (is_out_of_memory) at their smallest
// chunk: a device fault saying what was being done, after how many halvings, the call and its
// error, and the allocation budget where one is set.
[[noreturn]] void throw_out_of_memory(const Runtime& runtime, const cl::Error& e,
                                      std::string_view while_doing, std::size_t halvings);

// Seconds between an event's profiling start and end.
double event_seconds(const cl::Event& e);

}  // namespace bounce
