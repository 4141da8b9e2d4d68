// `bounce bench reflect`: every reflect variant and layout timed on resident device buffers, beside
// the peers measured in the same run (STREAM triad as the roofline, the C++ OpenMP loop).
#pragma once

#include <cstddef>
#include <ostream>
#include <string>
#include <vector>

#include "bounce/runtime.hpp"
#include "peers.hpp"
#include "timing.hpp"

namespace bounce::bench {

struct ReflectBenchOptions {
    std::vector<std::size_t> sizes{std::size_t(1) << 24};
    std::vector<std::string> variants;  // empty: all the device supports
    TimingOptions timing{};
    bool peers = true;
};

struct ReflectBenchResult {
    std::string variant, layout;
    std::size_t rays = 0;
    double kernel_s = 0;      // median kernel time from profiling events
    double end_to_end_s = 0;  // median of a streamed Reflector::reflect call, transfers included
    std::size_t repeats = 0;
    double bytes = 0;  // bytes the kernel reads and writes per launch
};

struct ReflectBenchReport {
    std::string device, build_options, date;
    double roofline_bytes_per_s = 0;  // STREAM triad, same run
    std::vector<ReflectBenchResult> results;
    std::vector<PeerResult> peers;
};

ReflectBenchReport run_reflect_bench(Runtime& rt, const ReflectBenchOptions& opt,
                                     std::ostream& log);
void print_reflect_bench(std::ostream& out, const ReflectBenchReport& report);

}  // namespace bounce::bench
