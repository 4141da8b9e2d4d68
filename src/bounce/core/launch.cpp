#include "bounce/core/launch.hpp"

#include <algorithm>

namespace bounce {

std::vector<cl::Event> enqueue_items(cl::CommandQueue& q, const cl::Kernel& kernel,
                                     std::size_t items, std::size_t local, Bounds bounds) {
    std::vector<cl::Event> events;
    if (items == 0) return events;
    local = std::max<std::size_t>(1, local);
    if (bounds == Bounds::tested) {
        events.emplace_back();
        q.enqueueNDRangeKernel(kernel, cl::NullRange,
                               cl::NDRange((items + local - 1) / local * local), cl::NDRange(local),
                               nullptr, &events.back());
        return events;
    }
    local = std::min(local, items);
    const std::size_t main = items / local * local;
    events.emplace_back();
    q.enqueueNDRangeKernel(kernel, cl::NullRange, cl::NDRange(main), cl::NDRange(local), nullptr,
                           &events.back());
    if (const std::size_t rest = items - main) {
        events.emplace_back();
        q.enqueueNDRangeKernel(kernel, cl::NDRange(main), cl::NDRange(rest), cl::NDRange(rest),
                               nullptr, &events.back());
    }
    return events;
}

}  // namespace bounce
