// bounce: batch mirror reflection R = D - 2(D.N)N with OpenCL kernels on PoCL's CPU device.
#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <thread>
#include <utility>

#include "bounce/core/error.hpp"
#include "bounce/core/runtime.hpp"
#include "bounce/io/atomic_file.hpp"
#include "commands.hpp"

namespace bounce::cli {

namespace {

// The signals that stop a run cleanly. Each is blocked in every thread (the mask is set before
// any thread starts, and threads inherit it) and taken by one thread in sigwait(), so that no
// handler ever runs inside a library: LLVM, inside PoCL's kernel build, installs its own handlers
// for these signals, and they delete the compiler's temporary files before passing the signal on,
// failing the build ("unable to rename temporary ..."). No system call sees EINTR either.
constexpr int kStopSignals[] = {SIGHUP, SIGINT, SIGQUIT, SIGPIPE, SIGTERM};

std::atomic<int> g_signal{0};
sigset_t g_stop_set;

// The first signal only sets the flag; a second one ends the process at once, as the default
// action does, after removing the temporary files of the outputs.
void take_signals() {
    for (;;) {
        int sig = 0;
        if (sigwait(&g_stop_set, &sig) != 0) continue;
        int none = 0;
        if (g_signal.compare_exchange_strong(none, sig)) continue;
        remove_temporary_files();
        std::signal(sig, SIG_DFL);
        sigset_t one;
        sigemptyset(&one);
        sigaddset(&one, sig);
        pthread_sigmask(SIG_UNBLOCK, &one, nullptr);
        ::raise(sig);
        std::_Exit(128 + sig);
    }
}

const char* signal_name(int sig) {
    static constexpr std::pair<int, const char*> kNames[] = {
        {SIGHUP, "SIGHUP"}, {SIGINT, "SIGINT"}, {SIGQUIT, "SIGQUIT"}, {SIGPIPE, "SIGPIPE"}};
    for (const auto& [s, name] : kNames)
        if (s == sig) return name;
    return "SIGTERM";
}

}  // namespace

void install_interrupt_handlers() {
    sigemptyset(&g_stop_set);
    for (const int sig : kStopSignals) {
        // nohup's SIGHUP stays ignored. The others are taken whatever their disposition on entry:
        // a shell's background job inherits SIGINT ignored, and `kill -INT` still stops it.
        struct sigaction old {};
        if (sig == SIGHUP && sigaction(sig, nullptr, &old) == 0 && old.sa_handler == SIG_IGN)
            continue;
        sigaddset(&g_stop_set, sig);
    }
    pthread_sigmask(SIG_BLOCK, &g_stop_set, nullptr);
    std::thread(take_signals).detach();
}

int interrupt_signal() {
    if (const int sig = g_signal.load()) return sig;
    // A write to a closed pipe raises SIGPIPE in the writing thread, where it stays pending (the
    // signal thread cannot take it): taken here, it stops the run like the others.
    sigset_t pending;
    if (sigismember(&g_stop_set, SIGPIPE) == 1 && sigpending(&pending) == 0 &&
        sigismember(&pending, SIGPIPE) == 1) {
        sigset_t pipe;
        sigemptyset(&pipe);
        sigaddset(&pipe, SIGPIPE);
        const timespec now{0, 0};
        if (sigtimedwait(&pipe, nullptr, &now) == SIGPIPE) {
            int none = 0;
            g_signal.compare_exchange_strong(none, SIGPIPE);
        }
    }
    return g_signal.load();
}

void check_interrupt(const std::string& what, const std::string& how_far) {
    if (const int sig = interrupt_signal())
        throw Error(Exit::interrupted, what + " interrupted by " + signal_name(sig) +
                                           (how_far.empty() ? "" : " " + how_far));
}

std::string output_note(const std::string& output) {
    if (output.empty()) return {};
    std::error_code ec;
    return "; " + output +
           (std::filesystem::exists(output, ec) ? " keeps its previous contents"
                                                : " was not written");
}

bool progress_wanted() {
    static const bool wanted = [] {
        const char* env = std::getenv("BOUNCE_PROGRESS");
        return isatty(STDERR_FILENO) || (env && std::strcmp(env, "1") == 0);
    }();
    return wanted;
}

const char* progress_end() { return isatty(STDERR_FILENO) ? "\r" : "\n"; }

void progress_clear() {
    if (progress_wanted() && isatty(STDERR_FILENO)) std::fprintf(stderr, "\r%72s\r", "");
}

void add_limit_options(CLI::App& cmd, ResourceLimits& limits) {
    const ResourceLimits d;
    const char* group = "Limits (docs/ROBUSTNESS.md)";
    cmd.add_option("--max-pixels", limits.max_pixels,
                   "Largest image read (EXR) or rendered, in pixels")
        ->check(CLI::Range(std::uint64_t(1), std::uint64_t(1) << 40))
        ->default_str(std::to_string(d.max_pixels))
        ->group(group);
    cmd.add_option_function<std::uint64_t>(
           "--max-buffer-mb", [&limits](std::uint64_t mib) { limits.max_buffer_bytes = mib << 20; },
           "Most MiB held in memory for one image, render or generated buffer; a scene file may "
           "be 1/64 of it, an OBJ file 1/2")
        ->check(CLI::Range(std::uint64_t(1), std::uint64_t(1) << 40))
        ->default_str(std::to_string(d.max_buffer_bytes >> 20))
        ->group(group);
    cmd.add_option("--max-depth-limit", limits.max_depth,
                   "Largest --max-depth (mirror bounces) a render may ask for, at most 1000")
        ->check(CLI::Range(0, 1000))
        ->default_str(std::to_string(d.max_depth))
        ->group(group);
    cmd.add_option("--max-triangles", limits.max_triangles, "Most triangles of a scene's meshes")
        ->check(CLI::Range(std::uint64_t(1), std::uint64_t(1) << 40))
        ->default_str(std::to_string(d.max_triangles))
        ->group(group);
}

Command add_devices(CLI::App& app) {
    auto* cmd = app.add_subcommand("devices", "List OpenCL platforms and devices");
    return {cmd, [] {
                const auto devices = list_devices();
                int platform = -1;
                for (const auto& d : devices) {
                    if (d.platform_index != platform) {
                        platform = d.platform_index;
                        std::cout << "platform " << platform << ": " << d.platform_name << " ("
                                  << d.platform_version << ")\n";
                    }
                    std::cout << "  device " << d.index << ": " << d.name
                              << (d.is_cpu ? "  [CPU]" : "") << "\n"
                              << "    " << d.version << ", " << d.c_version << ", driver "
                              << d.driver_version << "\n"
                              << "    compute units " << d.compute_units << ", global memory "
                              << std::fixed << std::setprecision(1)
                              << double(d.global_mem_bytes) / (1 << 30) << " GiB, max allocation "
                              << double(d.max_alloc_bytes) / (1 << 30) << " GiB, fp64 "
                              << (d.fp64 ? "yes" : "no") << "\n";
                }
                return 0;
            }};
}

}  // namespace bounce::cli

int main(int argc, char** argv) {
    using namespace bounce;
    // Before anything else (and before any thread starts): a signal from here on stops the run.
    cli::install_interrupt_handlers();
    CLI::App app{"bounce: batch mirror reflection R = D - 2(D.N)N on OpenCL devices (PoCL CPU)"};
    app.require_subcommand(1);
    app.set_version_flag("--version", "bounce 0.1.0");
    std::map<CLI::App*, cli::Run> runs;
    for (auto add : {cli::add_devices, cli::add_reflect, cli::add_intersect, cli::add_render,
                      cli::add_check, cli::add_bench}) {
        auto [sub, run] = add(app);
        runs[sub] = std::move(run);
    }
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        // --help and --version arrive as "errors" of code 0; every other is an argument that
        // cannot be used: exit 3, as for any bad input (CLI11's own codes are 100 and up).
        return app.exit(e) == 0 ? 0 : int(Exit::bad_input);
    }
    try {
        for (auto* sub : app.get_subcommands())
            if (auto it = runs.find(sub); it != runs.end()) {
                const int code = it->second();
                // A signal after the command's last check: its outputs are whole, and the exit
                // code still says that it was signalled.
                if (const int sig = cli::interrupt_signal()) {
                    std::cerr << "bounce: " << sub->get_name() << " received "
                              << cli::signal_name(sig)
                              << " as it finished; its output is complete\n";
                    return 128 + sig;
                }
                return code;
            }
        return 0;
    } catch (const Error& e) {
        if (e.code() == Exit::interrupted) {
            if (isatty(STDERR_FILENO)) std::cerr << "\n";  // below the progress line
            std::cerr << "bounce: " << e.what() << "\n";
            // 129 SIGHUP, 130 SIGINT, 131 SIGQUIT, 141 SIGPIPE, 143 SIGTERM
            return 128 + cli::interrupt_signal();
        }
        std::cerr << "bounce: error: " << e.what() << "\n";
        return int(e.code());
    } catch (const cl::Error& e) {
        std::cerr << "bounce: error: OpenCL call " << e.what()
                  << " failed: " << cl_error_name(e.err()) << " (" << e.err() << ")\n";
        return int(Exit::device_fault);
    } catch (const std::bad_alloc&) {
        std::cerr << "bounce: error: out of host memory\n";
        return int(Exit::device_fault);
    } catch (const std::exception& e) {
        // Anything else is a fault of bounce itself, reported rather than left to std::terminate.
        std::cerr << "bounce: internal error: " << e.what() << "\n";
        return int(Exit::device_fault);
    }
}
