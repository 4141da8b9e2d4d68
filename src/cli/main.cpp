// bounce: batch mirror reflection R = D - 2(D.N)N with OpenCL kernels on PoCL's CPU device.
#include <signal.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>

#include "bounce/core/error.hpp"
#include "bounce/core/runtime.hpp"
#include "commands.hpp"

namespace bounce::cli {

namespace {

volatile std::sig_atomic_t g_signal = 0;

extern "C" void on_interrupt(int sig) { g_signal = sig; }

}  // namespace

void install_interrupt_handlers() {
    struct sigaction sa {};
    sa.sa_handler = on_interrupt;
    sigemptyset(&sa.sa_mask);
    // SA_RESETHAND: the default action is back as the handler runs, so a second signal ends the
    // process as usual; SA_RESTART: no system call of OpenCL's or ours fails with EINTR.
    sa.sa_flags = SA_RESETHAND | SA_RESTART;
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
}

int interrupt_signal() { return g_signal; }

void check_interrupt(const std::string& what, const std::string& how_far) {
    if (const int sig = g_signal)
        throw Error(Exit::interrupted, what + " interrupted by " +
                                           (sig == SIGINT ? "SIGINT" : "SIGTERM") +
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
    cli::install_interrupt_handlers();
    try {
        for (auto* sub : app.get_subcommands())
            if (auto it = runs.find(sub); it != runs.end()) return it->second();
        return 0;
    } catch (const Error& e) {
        if (e.code() == Exit::interrupted) {
            if (isatty(STDERR_FILENO)) std::cerr << "\n";  // below the progress line
            std::cerr << "bounce: " << e.what() << "\n";
            return 128 + cli::interrupt_signal();  // 130 for SIGINT, 143 for SIGTERM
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
