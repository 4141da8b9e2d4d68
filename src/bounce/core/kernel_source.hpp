// Kernel sources: embedded at build time by cmake/embed_kernels.cmake, or read from the directory
// named by BOUNCE_KERNEL_DIR while developing.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace bounce {

namespace detail {
struct EmbeddedKernel {
    const char* family;  // file name without .cl
    const char* source;  // with its #include lines inlined
};
extern const EmbeddedKernel kEmbeddedKernels[];
extern const std::size_t kEmbeddedKernelCount;
}  // namespace detail

struct KernelSource {
    std::string family;  // "reflect"
    std::string origin;  // "embedded reflect.cl" or the path read
    std::string text;
    std::string options;  // extra build options the origin needs (-I for files on disk)
};

// The source of kernels/<family>.cl. Throws bounce::Error when it does not exist.
KernelSource kernel_source(std::string_view family);

}  // namespace bounce
