#include "bounce/core/kernel_source.hpp"

#include <cstdlib>
#include <fstream>
#include <sstream>

#include "bounce/core/error.hpp"

namespace bounce {

KernelSource kernel_source(std::string_view family) {
    if (const char* dir = std::getenv("BOUNCE_KERNEL_DIR"); dir && *dir) {
        const std::string path = std::string(dir) + "/" + std::string(family) + ".cl";
        std::ifstream in(path, std::ios::binary);
        if (!in)
            throw Error(Exit::device_fault,
                        "BOUNCE_KERNEL_DIR: cannot read kernel file " + path +
                            " (unset BOUNCE_KERNEL_DIR to use the embedded kernels)");
        std::ostringstream text;
        text << in.rdbuf();
        // OpenCL build options are split at spaces, with no quoting that every driver honours.
        if (std::string_view(dir).find_first_of(" \t\n") != std::string_view::npos)
            throw Error(Exit::device_fault,
                        "BOUNCE_KERNEL_DIR='" + std::string(dir) +
                            "' contains white space; the OpenCL "
                            "include option -I cannot carry it: use a path without spaces");
        return {std::string(family), path, text.str(), "-I" + std::string(dir)};
    }
    for (std::size_t i = 0; i < detail::kEmbeddedKernelCount; ++i)
        if (family == detail::kEmbeddedKernels[i].family)
            return {std::string(family), "embedded " + std::string(family) + ".cl",
                    detail::kEmbeddedKernels[i].source, ""};
    throw Error(Exit::device_fault, "no embedded kernel family '" + std::string(family) + "'");
}

}  // namespace bounce
