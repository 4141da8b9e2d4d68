// Kernel arguments bound in one call, in the kernel's declaration order: bind_args(kernel, a, b,
// ...) sets argument 0 to a, 1 to b, and so on, and first checks that the kernel declares exactly
// as many (CL_KERNEL_NUM_ARGS), so that a parameter added on one side and not the other is an Error
// at the first launch instead of arguments bound one place off. The values are typed: buffers,
// 32-bit integers and floats, and groups that expand in place (ArgGroup: the scene buffers an
// Intersector lends to kernels that include its traversal; a vector of buffers: a plane each).
#pragma once

#include <cstddef>
#include <string>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include "bounce/core/cl.hpp"
#include "bounce/core/error.hpp"

namespace bounce {

// Consecutive arguments that bind_args sets one after the other where the group stands.
template <class... T>
struct ArgGroup {
    std::tuple<T...> values;
};

template <class... T>
ArgGroup<T...> arg_group(T... values) {
    return {std::tuple<T...>(std::move(values)...)};
}

namespace detail {

template <class T>
constexpr bool is_scalar_arg = std::is_same_v<T, cl::Buffer> || std::is_same_v<T, cl_uint> ||
                               std::is_same_v<T, cl_int> || std::is_same_v<T, cl_float>;

template <class T>
std::size_t arg_count(const T&) {
    static_assert(is_scalar_arg<T>,
                  "a kernel argument is a cl::Buffer, cl_uint, cl_int, cl_float, an ArgGroup or "
                  "a std::vector<cl::Buffer>");
    return 1;
}
template <class... T>
std::size_t arg_count(const ArgGroup<T...>& g) {
    return std::apply([](const auto&... v) { return (arg_count(v) + ... + std::size_t(0)); },
                      g.values);
}
inline std::size_t arg_count(const std::vector<cl::Buffer>& v) { return v.size(); }

template <class T>
void set_arg(cl::Kernel& k, cl_uint& index, const T& v) {
    k.setArg(index++, v);
}
template <class... T>
void set_arg(cl::Kernel& k, cl_uint& index, const ArgGroup<T...>& g) {
    std::apply([&](const auto&... v) { (set_arg(k, index, v), ...); }, g.values);
}
inline void set_arg(cl::Kernel& k, cl_uint& index, const std::vector<cl::Buffer>& v) {
    for (const cl::Buffer& b : v) k.setArg(index++, b);
}

// Throws Error(Exit::device_fault) naming the kernel and both counts when `kernel` does not
// declare `bound` arguments.
inline void check_arg_count(const cl::Kernel& kernel, std::size_t bound) {
    const cl_uint declared = kernel.getInfo<CL_KERNEL_NUM_ARGS>();
    if (declared == bound) return;
    throw Error(Exit::device_fault, "kernel " + kernel.getInfo<CL_KERNEL_FUNCTION_NAME>() +
                                        " declares " + std::to_string(declared) +
                                        " arguments, but the host binds " + std::to_string(bound));
}

}  // namespace detail

// Sets every argument of `kernel` from `args` in declaration order (groups expanded); throws
// Error(Exit::device_fault) before setting any when their number is not the kernel's.
template <class... Args>
void bind_args(cl::Kernel& kernel, const Args&... args) {
    detail::check_arg_count(kernel, (detail::arg_count(args) + ... + std::size_t(0)));
    cl_uint index = 0;
    (detail::set_arg(kernel, index, args), ...);
}

}  // namespace bounce
