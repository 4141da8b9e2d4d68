#include "bounce/core/runtime.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <thread>

#include "bounce/core/error.hpp"
#include "bounce/core/kernel_source.hpp"
#include "bounce/core/limits.hpp"

namespace bounce {

namespace {

std::string lower(std::string s) {
    std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
    return s;
}

const char* kNoOpenCl =
    "no OpenCL platform or device found: install PoCL's CPU device with "
    "`apt-get install pocl-opencl-icd` (or run scripts/install-deps.sh), then check `clinfo`";

// PoCL's kernel cache directory as PoCL chooses it from the environment; "" with the cache off.
std::string pocl_cache_dir_from_env() {
    if (const char* off = std::getenv("POCL_KERNEL_CACHE"); off) {
        const std::string v = lower(off);
        if (v == "0" || v == "false" || v == "no" || v == "off") return {};
    }
    if (const char* dir = std::getenv("POCL_CACHE_DIR"); dir && *dir) return dir;
    if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg && *xdg)
        return std::string(xdg) + "/pocl/kcache";
    if (const char* home = std::getenv("HOME"); home && *home)
        return std::string(home) + "/.cache/pocl/kcache";
    return {};
}

// PoCL's kernel cache directory, chosen as PoCL chooses it; "" for another implementation or with
// the cache off.
std::string pocl_kernel_cache_dir(const DeviceInfo& info) {
    // "Portable Computing Language", "OpenCL 3.0 PoCL 3.1+debian ..."
    if (lower(info.platform_name + " " + info.platform_version).find("pocl") == std::string::npos)
        return {};
    return pocl_cache_dir_from_env();
}

// What keeps PoCL from writing its kernel cache `dir`, found by doing what PoCL does (creating the
// directory and a file in it), or "" when nothing does: PoCL then fails without saying why (no
// platform at all, or a build with an empty log). Called on those failures only.
std::string kernel_cache_problem(const std::string& dir) {
    if (dir.empty()) return {};
    namespace fs = std::filesystem;
    std::error_code ec;
    std::string why;
    if (fs::exists(dir, ec) && !fs::is_directory(dir, ec)) {
        why = "it is not a directory";
    } else if (fs::create_directories(dir, ec); ec) {
        why = ec.message();
    } else {
        const std::string probe = dir + "/.bounce-probe-" + std::to_string(::getpid());
        const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
        if (fd < 0) {
            why = std::strerror(errno);
        } else {
            ::close(fd);
            ::unlink(probe.c_str());
        }
    }
    if (why.empty()) return {};
    for (char& c : why) c = char(std::tolower(static_cast<unsigned char>(c)));
    return "PoCL cannot write its kernel cache " + dir + ": " + why +
           "; set POCL_CACHE_DIR to a writable directory";
}

std::string device_list_text(const std::vector<DeviceInfo>& devices) {
    std::ostringstream out;
    for (const auto& d : devices)
        out << "\n  " << d.index << ": " << d.platform_name << " / " << d.name
            << (d.is_cpu ? " (CPU)" : "");
    return out.str();
}

}  // namespace

const char* cl_error_name(cl_int code) {
    switch (code) {
#define BOUNCE_CL_ERR(x) \
    case x:              \
        return #x;
        BOUNCE_CL_ERR(CL_SUCCESS)
        BOUNCE_CL_ERR(CL_DEVICE_NOT_FOUND)
        BOUNCE_CL_ERR(CL_DEVICE_NOT_AVAILABLE)
        BOUNCE_CL_ERR(CL_COMPILER_NOT_AVAILABLE)
        BOUNCE_CL_ERR(CL_MEM_OBJECT_ALLOCATION_FAILURE)
        BOUNCE_CL_ERR(CL_OUT_OF_RESOURCES)
        BOUNCE_CL_ERR(CL_OUT_OF_HOST_MEMORY)
        BOUNCE_CL_ERR(CL_PROFILING_INFO_NOT_AVAILABLE)
        BOUNCE_CL_ERR(CL_MEM_COPY_OVERLAP)
        BOUNCE_CL_ERR(CL_IMAGE_FORMAT_MISMATCH)
        BOUNCE_CL_ERR(CL_IMAGE_FORMAT_NOT_SUPPORTED)
        BOUNCE_CL_ERR(CL_BUILD_PROGRAM_FAILURE)
        BOUNCE_CL_ERR(CL_MAP_FAILURE)
        BOUNCE_CL_ERR(CL_MISALIGNED_SUB_BUFFER_OFFSET)
        BOUNCE_CL_ERR(CL_EXEC_STATUS_ERROR_FOR_EVENTS_IN_WAIT_LIST)
        BOUNCE_CL_ERR(CL_COMPILE_PROGRAM_FAILURE)
        BOUNCE_CL_ERR(CL_LINKER_NOT_AVAILABLE)
        BOUNCE_CL_ERR(CL_LINK_PROGRAM_FAILURE)
        BOUNCE_CL_ERR(CL_DEVICE_PARTITION_FAILED)
        BOUNCE_CL_ERR(CL_KERNEL_ARG_INFO_NOT_AVAILABLE)
        BOUNCE_CL_ERR(CL_INVALID_VALUE)
        BOUNCE_CL_ERR(CL_INVALID_DEVICE_TYPE)
        BOUNCE_CL_ERR(CL_INVALID_PLATFORM)
        BOUNCE_CL_ERR(CL_INVALID_DEVICE)
        BOUNCE_CL_ERR(CL_INVALID_CONTEXT)
        BOUNCE_CL_ERR(CL_INVALID_QUEUE_PROPERTIES)
        BOUNCE_CL_ERR(CL_INVALID_COMMAND_QUEUE)
        BOUNCE_CL_ERR(CL_INVALID_HOST_PTR)
        BOUNCE_CL_ERR(CL_INVALID_MEM_OBJECT)
        BOUNCE_CL_ERR(CL_INVALID_IMAGE_FORMAT_DESCRIPTOR)
        BOUNCE_CL_ERR(CL_INVALID_IMAGE_SIZE)
        BOUNCE_CL_ERR(CL_INVALID_SAMPLER)
        BOUNCE_CL_ERR(CL_INVALID_BINARY)
        BOUNCE_CL_ERR(CL_INVALID_BUILD_OPTIONS)
        BOUNCE_CL_ERR(CL_INVALID_PROGRAM)
        BOUNCE_CL_ERR(CL_INVALID_PROGRAM_EXECUTABLE)
        BOUNCE_CL_ERR(CL_INVALID_KERNEL_NAME)
        BOUNCE_CL_ERR(CL_INVALID_KERNEL_DEFINITION)
        BOUNCE_CL_ERR(CL_INVALID_KERNEL)
        BOUNCE_CL_ERR(CL_INVALID_ARG_INDEX)
        BOUNCE_CL_ERR(CL_INVALID_ARG_VALUE)
        BOUNCE_CL_ERR(CL_INVALID_ARG_SIZE)
        BOUNCE_CL_ERR(CL_INVALID_KERNEL_ARGS)
        BOUNCE_CL_ERR(CL_INVALID_WORK_DIMENSION)
        BOUNCE_CL_ERR(CL_INVALID_WORK_GROUP_SIZE)
        BOUNCE_CL_ERR(CL_INVALID_WORK_ITEM_SIZE)
        BOUNCE_CL_ERR(CL_INVALID_GLOBAL_OFFSET)
        BOUNCE_CL_ERR(CL_INVALID_EVENT_WAIT_LIST)
        BOUNCE_CL_ERR(CL_INVALID_EVENT)
        BOUNCE_CL_ERR(CL_INVALID_OPERATION)
        BOUNCE_CL_ERR(CL_INVALID_GL_OBJECT)
        BOUNCE_CL_ERR(CL_INVALID_BUFFER_SIZE)
        BOUNCE_CL_ERR(CL_INVALID_MIP_LEVEL)
        BOUNCE_CL_ERR(CL_INVALID_GLOBAL_WORK_SIZE)
        BOUNCE_CL_ERR(CL_INVALID_PROPERTY)
        BOUNCE_CL_ERR(CL_INVALID_IMAGE_DESCRIPTOR)
        BOUNCE_CL_ERR(CL_INVALID_COMPILER_OPTIONS)
        BOUNCE_CL_ERR(CL_INVALID_LINKER_OPTIONS)
        BOUNCE_CL_ERR(CL_INVALID_DEVICE_PARTITION_COUNT)
        BOUNCE_CL_ERR(CL_PLATFORM_NOT_FOUND_KHR)
#undef BOUNCE_CL_ERR
        default:
            return "unknown OpenCL error";
    }
}

void throw_cl_error(const cl::Error& e, std::string_view while_doing) {
    std::ostringstream msg;
    msg << "OpenCL error while " << while_doing << ": " << e.what() << " returned "
        << cl_error_name(e.err()) << " (" << e.err() << ")";
    throw Error(Exit::device_fault, msg.str());
}

void throw_out_of_memory(const Runtime& runtime, const cl::Error& e, std::string_view while_doing,
                         std::size_t halvings) {
    std::ostringstream msg;
    msg << "the device ran out of memory " << while_doing << ", the smallest chunk tried after "
        << halvings << " halvings: " << e.what() << " returned " << cl_error_name(e.err())
        << "; free device memory or use another device";
    if (runtime.alloc_budget())
        msg << " (an allocation budget of " << runtime.alloc_budget()
            << " bytes is set: BOUNCE_MAX_ALLOC_BYTES)";
    throw Error(Exit::device_fault, msg.str());
}

double event_seconds(const cl::Event& e) {
    const auto start = e.getProfilingInfo<CL_PROFILING_COMMAND_START>();
    const auto end = e.getProfilingInfo<CL_PROFILING_COMMAND_END>();
    return end > start ? double(end - start) * 1e-9 : 0.0;
}

std::vector<DeviceInfo> list_devices() {
    std::vector<cl::Platform> platforms;
    try {
        cl::Platform::get(&platforms);
    } catch (const cl::Error& e) {
        // PoCL refuses to load when it cannot write its kernel cache: say so, not "install PoCL".
        if (const std::string why = kernel_cache_problem(pocl_cache_dir_from_env()); !why.empty())
            throw Error(Exit::no_device, "no OpenCL platform found: " + why);
        // The ICD loader reports "no platform" as CL_PLATFORM_NOT_FOUND_KHR.
        throw Error(Exit::no_device, std::string(kNoOpenCl) + " [" + cl_error_name(e.err()) + "]");
    }
    std::vector<DeviceInfo> out;
    try {
        for (std::size_t p = 0; p < platforms.size(); ++p) {
            std::vector<cl::Device> devices;
            try {
                platforms[p].getDevices(CL_DEVICE_TYPE_ALL, &devices);
            } catch (const cl::Error& e) {
                if (e.err() == CL_DEVICE_NOT_FOUND) continue;
                throw;
            }
            for (auto& dev : devices) {
                DeviceInfo d;
                d.index = int(out.size());
                d.platform_index = int(p);
                d.platform_name = platforms[p].getInfo<CL_PLATFORM_NAME>();
                d.platform_version = platforms[p].getInfo<CL_PLATFORM_VERSION>();
                d.name = dev.getInfo<CL_DEVICE_NAME>();
                d.vendor = dev.getInfo<CL_DEVICE_VENDOR>();
                d.version = dev.getInfo<CL_DEVICE_VERSION>();
                d.c_version = dev.getInfo<CL_DEVICE_OPENCL_C_VERSION>();
                d.driver_version = dev.getInfo<CL_DRIVER_VERSION>();
                d.is_cpu = (dev.getInfo<CL_DEVICE_TYPE>() & CL_DEVICE_TYPE_CPU) != 0;
                d.fp64 = dev.getInfo<CL_DEVICE_DOUBLE_FP_CONFIG>() != 0;
                d.compute_units = dev.getInfo<CL_DEVICE_MAX_COMPUTE_UNITS>();
                d.global_mem_bytes = dev.getInfo<CL_DEVICE_GLOBAL_MEM_SIZE>();
                d.max_alloc_bytes = dev.getInfo<CL_DEVICE_MAX_MEM_ALLOC_SIZE>();
                d.host_unified_memory = dev.getInfo<CL_DEVICE_HOST_UNIFIED_MEMORY>() != 0;
                d.base_align_bytes =
                    std::max<cl_uint>(1, dev.getInfo<CL_DEVICE_MEM_BASE_ADDR_ALIGN>() / 8);
                d.device = dev;
                out.push_back(std::move(d));
            }
        }
    } catch (const cl::Error& e) {
        throw_cl_error(e, "listing OpenCL devices");
    }
    if (out.empty()) {
        if (const std::string why = kernel_cache_problem(pocl_cache_dir_from_env()); !why.empty())
            throw Error(Exit::no_device, "no OpenCL device found: " + why);
        throw Error(Exit::no_device, kNoOpenCl);
    }
    return out;
}

DeviceInfo select_device(std::string_view selector) {
    std::string sel(selector);
    std::string source = "--device";
    if (sel.empty()) {
        if (const char* env = std::getenv("BOUNCE_DEVICE"); env && *env) {
            sel = env;
            source = "BOUNCE_DEVICE";
        }
    }
    auto devices = list_devices();
    if (sel.empty()) {
        for (auto& d : devices)
            if (d.is_cpu) return d;
        throw Error(Exit::no_device, std::string("no CPU OpenCL device; devices found:") +
                                         device_list_text(devices) + "\nchoose one with --device");
    }
    int index = -1;
    auto [ptr, ec] = std::from_chars(sel.data(), sel.data() + sel.size(), index);
    if (ec == std::errc() && ptr == sel.data() + sel.size()) {
        if (index >= 0 && index < int(devices.size())) return devices[index];
        throw Error(Exit::no_device, source + "=" + sel + ": no device with that index; devices:" +
                                         device_list_text(devices));
    }
    const std::string needle = lower(sel);
    for (auto& d : devices)
        if (lower(d.platform_name + " " + d.name).find(needle) != std::string::npos) return d;
    throw Error(Exit::no_device,
                source + "=" + sel +
                    ": no device whose name contains it; devices:" + device_list_text(devices));
}

std::string build_options(std::string_view extra) {
    // -cl-fp32-correctly-rounded-divide-sqrt: the scalar reference divides and takes square roots
    // with IEEE rounding, and so must the kernels for the two to agree bit for bit
    // (docs/ACCURACY.md).
    std::string opts = "-cl-std=CL1.2 -cl-fp32-correctly-rounded-divide-sqrt";
    if (!extra.empty()) opts.append(" ").append(extra);
    if (const char* env = std::getenv("BOUNCE_CL_OPTIONS"); env && *env)
        opts.append(" ").append(env);
    return opts;
}

std::shared_ptr<Runtime> Runtime::open(std::string_view selector) {
    static std::mutex mutex;
    static std::map<cl_device_id, std::weak_ptr<Runtime>> open_runtimes;
    DeviceInfo info = select_device(selector);
    std::lock_guard lock(mutex);
    auto& slot = open_runtimes[info.device()];
    if (auto rt = slot.lock()) return rt;
    auto rt = std::make_shared<Runtime>(std::move(info));
    slot = rt;
    return rt;
}

Runtime::Runtime(DeviceInfo info) : info_(std::move(info)) {
    device_max_alloc_bytes_ = info_.max_alloc_bytes;
    kernel_cache_dir_ = pocl_kernel_cache_dir(info_);
    if (const char* env = std::getenv("BOUNCE_MAX_ALLOC_BYTES"); env && *env) {
        std::uint64_t bytes = 0;
        const std::string_view text(env);
        auto [ptr, ec] = std::from_chars(text.data(), text.data() + text.size(), bytes);
        if (ec != std::errc() || ptr != text.data() + text.size() || bytes == 0)
            throw Error(Exit::bad_input, "BOUNCE_MAX_ALLOC_BYTES='" + std::string(text) +
                                             "': expected a positive number of bytes");
        set_alloc_budget(bytes);
    }
    try {
        context_ = cl::Context(info_.device);
        for (auto& q : queues_)
            q = cl::CommandQueue(context_, info_.device, CL_QUEUE_PROFILING_ENABLE);
    } catch (const cl::Error& e) {
        throw_cl_error(e, "creating a context on " + info_.name);
    }
}

void Runtime::set_alloc_budget(std::uint64_t bytes) {
    budget_ = bytes;
    info_.max_alloc_bytes =
        bytes ? std::min<cl_ulong>(device_max_alloc_bytes_, bytes) : device_max_alloc_bytes_;
}

namespace {

// What a budgeted buffer's destructor callback gives back.
struct BudgetShare {
    std::shared_ptr<std::atomic<std::uint64_t>> allocated;
    std::uint64_t bytes;
};

void CL_CALLBACK return_budget(cl_mem, void* user_data) {
    auto* share = static_cast<BudgetShare*>(user_data);
    share->allocated->fetch_sub(share->bytes);
    delete share;
}

}  // namespace

cl::Buffer Runtime::buffer(cl_mem_flags flags, std::size_t bytes, void* host_ptr) {
    if (budget_ == 0) return cl::Buffer(context_, flags, bytes, host_ptr);
    // What a full device answers (clCreateBuffer may also defer the failure to the first command
    // that uses the buffer, as CL_MEM_OBJECT_ALLOCATION_FAILURE or CL_OUT_OF_RESOURCES).
    if (bytes > budget_) throw cl::Error(CL_MEM_OBJECT_ALLOCATION_FAILURE, "clCreateBuffer");
    // Buffers released a moment ago may still be on their way back: PoCL runs the destructor
    // callbacks from its worker threads once the commands that used a buffer are cleaned up,
    // which can be just after clFinish returns. A real device's memory is free once they are, so
    // wait for them briefly (at most about 0.2 s) before answering as a full device does.
    for (int wait = 0;; ++wait) {
        if (allocated_->fetch_add(bytes) + bytes <= budget_) break;
        allocated_->fetch_sub(bytes);
        if (wait == 200) throw cl::Error(CL_MEM_OBJECT_ALLOCATION_FAILURE, "clCreateBuffer");
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    try {
        cl::Buffer buf(context_, flags, bytes, host_ptr);
        auto* share = new BudgetShare{allocated_, bytes};
        if (const cl_int err = clSetMemObjectDestructorCallback(buf(), return_budget, share);
            err != CL_SUCCESS) {
            delete share;
            throw cl::Error(err, "clSetMemObjectDestructorCallback");
        }
        return buf;
    } catch (...) {
        allocated_->fetch_sub(bytes);
        throw;
    }
}

void Runtime::throw_build_failure(const std::string& origin, const std::string& options,
                                  const std::string& log) const {
    std::ostringstream msg;
    msg << "kernel build failed: " << origin << "\n  device: " << info_.name
        << "\n  options: " << options;
    // PoCL's log holds no compiler message when it could not use its kernel cache.
    const bool has_error = log.find("error") != std::string::npos;
    if (const std::string why = has_error ? "" : kernel_cache_problem(kernel_cache_dir_);
        !why.empty())
        msg << "\n  " << why;
    msg << "\n  build log:" << log;
    throw Error(Exit::device_fault, msg.str());
}

cl::Program Runtime::program(std::string_view family, std::string_view extra_options) {
    KernelSource src = kernel_source(family);
    std::string extra(extra_options);
    if (!src.options.empty()) extra = src.options + (extra.empty() ? "" : " " + extra);
    const std::string options = build_options(extra);

    std::lock_guard lock(mutex_);
    auto key = std::make_pair(src.text, options);
    if (auto it = programs_.find(key); it != programs_.end()) return it->second;
    check_address_space("building " + src.origin,
                        kKernelBuildAddressBytes +
                            kAddressBytesPerComputeUnit * std::uint64_t(info_.compute_units));

    cl::Program program;
    ProgramBuild record{src.family, options, 0, KernelCache::unknown};
    const std::size_t cached_before = kernel_cache_files();
    const auto start = std::chrono::steady_clock::now();
    try {
        program = cl::Program(context_, src.text);
        program.build(std::vector<cl::Device>{info_.device}, options.c_str());
    } catch (const cl::BuildError& e) {
        std::string log;
        for (const auto& [dev, text] : e.getBuildLog()) log += "\n" + text;
        throw_build_failure(src.origin, options, log);
    } catch (const cl::Error& e) {
        if (e.err() == CL_BUILD_PROGRAM_FAILURE)
            throw_build_failure(src.origin, options,
                                "\n" + program.getBuildInfo<CL_PROGRAM_BUILD_LOG>(info_.device));
        throw_cl_error(e, "building " + src.origin + " with options " + options);
    }
    record.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (!kernel_cache_dir_.empty())
        record.cache = kernel_cache_files() > cached_before ? KernelCache::miss : KernelCache::hit;
    builds_.push_back(std::move(record));
    programs_.emplace(std::move(key), program);
    return program;
}

std::vector<ProgramBuild> Runtime::builds() const {
    std::lock_guard lock(mutex_);
    return builds_;
}

std::size_t Runtime::kernel_cache_files() const {
    if (kernel_cache_dir_.empty()) return 0;
    namespace fs = std::filesystem;
    // Other processes add and remove entries meanwhile (PoCL's temporary files): errors skip them.
    std::error_code ec;
    std::size_t n = 0;
    for (fs::recursive_directory_iterator
             it(kernel_cache_dir_, fs::directory_options::skip_permission_denied, ec),
         end;
         !ec && it != end; it.increment(ec)) {
        const fs::path& p = it->path();
        if (p.filename() == "program.bc" || p.extension() == ".so") ++n;
    }
    return n;
}

}  // namespace bounce
