// The one way bounce enqueues a batch kernel: a number of work-items in work-groups of a size the
// caller's options give, in whole work-groups where the kernel tests its bounds.
#pragma once

#include <cstddef>
#include <vector>

#include "bounce/core/cl.hpp"

namespace bounce {

// What a kernel does with work-items past its count.
enum class Bounds {
    // It returns at once past its count: whole work-groups, the last one partly idle, in one
    // enqueue (each enqueue has a fixed cost on PoCL).
    tested,
    // It has no bounds test: full work-groups, then the remaining items as one smaller work-group
    // at an offset (OpenCL C 1.2 has no non-uniform work-groups).
    exact,
};

// Enqueues `items` work-items of `kernel` on q in work-groups of `local` (of at most `items` for
// Bounds::exact); returns the events of its enqueues, none when there are no items.
std::vector<cl::Event> enqueue_items(cl::CommandQueue& q, const cl::Kernel& kernel,
                                     std::size_t items, std::size_t local, Bounds bounds);

}  // namespace bounce
