// Benchmark timing in clpeak's manner: one warm-up run, a probe that calibrates how many repeats
// fill the target time, then the median of the repeats. The machine is shared and noisy: medians,
// never means.
#pragma once

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <functional>
#include <vector>

namespace bounce::bench {

struct Timing {
    double median_s = 0;
    double min_s = 0;
    std::size_t repeats = 0;
};

struct TimingOptions {
    double target_s = 1.0;  // total time the repeats should take
    std::size_t min_repeats = 5;
    std::size_t max_repeats = 1000;
};

// The median of ascending values; 0 for none.
inline double sorted_median(const std::vector<double>& t) {
    const std::size_t n = t.size();
    if (n == 0) return 0;
    return n % 2 ? t[n / 2] : 0.5 * (t[n / 2 - 1] + t[n / 2]);
}

// `run` performs one repetition and returns its duration in seconds (a profiling-event time, or a
// wall-clock time measured by the caller).
inline Timing measure(const std::function<double()>& run, const TimingOptions& opt = {}) {
    run();  // warm-up: kernel compilation, page faults, caches
    const double probe = std::max(run(), 1e-9);
    const auto want = static_cast<std::size_t>(opt.target_s / probe);
    const std::size_t reps = std::clamp(want, opt.min_repeats, opt.max_repeats);
    std::vector<double> t(reps);
    for (auto& x : t) x = run();
    std::sort(t.begin(), t.end());
    return {sorted_median(t), t.front(), reps};
}

// Interleaved timing for figures compared on a shared machine (tracers, reflect variants): every
// round runs each of them once, so that a load that comes and goes slows all of them alike, and
// their ratios stay fair. One warm-up round, a probe round that calibrates how many rounds fill
// target_s in all (within min_repeats and max_repeats), then the median of each one's times.
inline std::vector<Timing> measure_interleaved(const std::vector<std::function<double()>>& runs,
                                               const TimingOptions& opt = {}) {
    for (const auto& run : runs) run();  // warm-up: kernel compilation, page faults, caches
    double round = 0;
    for (const auto& run : runs) round += std::max(run(), 1e-9);
    const std::size_t reps = std::clamp(static_cast<std::size_t>(opt.target_s / round),
                                        opt.min_repeats, opt.max_repeats);
    std::vector<std::vector<double>> t(runs.size(), std::vector<double>(reps));
    for (std::size_t r = 0; r < reps; ++r)
        for (std::size_t k = 0; k < runs.size(); ++k) t[k][r] = runs[k]();
    std::vector<Timing> out;
    for (auto& x : t) {
        std::sort(x.begin(), x.end());
        out.push_back({sorted_median(x), x.front(), reps});
    }
    return out;
}

// Wall-clock seconds of one call of f.
template <class F>
double wall_seconds(F&& f) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace bounce::bench
