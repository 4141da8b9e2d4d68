// The one place that includes the Khronos C++ bindings, with their configuration set once.
#pragma once

#define CL_HPP_ENABLE_EXCEPTIONS
// OpenCL 1.2 is all bounce needs, and it keeps the bindings off the 2.0 code paths, which this
// version of the header cannot compile with a 1.2 minimum.
#define CL_HPP_TARGET_OPENCL_VERSION 120
#define CL_HPP_MINIMUM_OPENCL_VERSION 120
#include <CL/opencl.hpp>
#include <string>

namespace bounce {

// The symbolic name of an OpenCL error code (CL_OUT_OF_RESOURCES, ...).
const char* cl_error_name(cl_int code);

}  // namespace bounce
