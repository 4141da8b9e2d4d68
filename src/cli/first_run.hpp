// The first step of `bounce render`, `reflect` and `intersect`: the kernels built and launched
// once, timed apart from the work the command reports.
#pragma once

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "bounce/core/runtime.hpp"

namespace bounce::cli {

// Times the step that builds a command's programs and launches each of its kernels once on a tiny
// input, where PoCL compiles the work-group functions: on a cold kernel cache that takes seconds
// (measured on PoCL 3.1: 1.5 s for reflect's kernels, 12 s for render's), which the command's
// timed work then does not hold. done() says so on stderr where the step compiled (the cache
// grew) or, with a cache bounce does not know, took a second or more:
//   building kernels (reflect.cl) ... 3.9 s (PoCL caches them in ~/.cache/pocl/kcache: later runs
//   skip this)
// On a terminal "building kernels (reflect.cl) ..." shows while it waits, and is cleared when the
// step was quick.
class KernelBuildStep {
  public:
    KernelBuildStep(const Runtime& runtime, std::string files)
        : runtime_(runtime),
          files_(std::move(files)),
          cached_before_(runtime.kernel_cache_files()) {
        if (terminal_) {
            std::fprintf(stderr, "building kernels (%s) ...", files_.c_str());
            std::fflush(stderr);
        }
    }

    // A step that threw ends the line it started, before the error.
    ~KernelBuildStep() {
        if (terminal_ && !done_) std::fprintf(stderr, "\n");
    }
    KernelBuildStep(const KernelBuildStep&) = delete;
    KernelBuildStep& operator=(const KernelBuildStep&) = delete;

    // `other_seconds`: what the step spent on anything but kernels (a BVH build, reported apart).
    void done(double other_seconds = 0) {
        done_ = true;
        const double seconds =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count() -
            other_seconds;
        const std::string& dir = runtime_.kernel_cache_dir();
        const bool cold =
            dir.empty() ? seconds >= 1.0 : runtime_.kernel_cache_files() > cached_before_;
        if (!cold) {
            if (terminal_) std::fprintf(stderr, "\r%*s\r", int(files_.size()) + 24, "");
            return;
        }
        // On a terminal the line is drawn again whole: the compiler may have printed after it.
        std::fprintf(stderr, "%sbuilding kernels (%s) ... %.1f s", terminal_ ? "\r" : "",
                     files_.c_str(), seconds);
        if (!dir.empty())
            std::fprintf(stderr, " (PoCL caches them in %s: later runs skip this)",
                         home_as_tilde(dir).c_str());
        std::fprintf(stderr, "\n");
    }

  private:
    static std::string home_as_tilde(const std::string& path) {
        const char* home = std::getenv("HOME");
        const std::string prefix = home && *home ? std::string(home) + "/" : std::string();
        if (!prefix.empty() && path.compare(0, prefix.size(), prefix) == 0)
            return "~/" + path.substr(prefix.size());
        return path;
    }

    const Runtime& runtime_;
    std::string files_;
    std::size_t cached_before_;
    bool terminal_ = isatty(STDERR_FILENO);
    bool done_ = false;
    std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

}  // namespace bounce::cli
