// bounce: batch mirror reflection R = D - 2(D.N)N with OpenCL kernels on PoCL's CPU device.
#include <iomanip>
#include <iostream>
#include <map>

#include "bounce/error.hpp"
#include "bounce/runtime.hpp"
#include "commands.hpp"

namespace bounce::cli {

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
        return app.exit(e);
    }
    try {
        for (auto* sub : app.get_subcommands())
            if (auto it = runs.find(sub); it != runs.end()) return it->second();
        return 0;
    } catch (const Error& e) {
        std::cerr << "bounce: error: " << e.what() << "\n";
        return int(e.code());
    } catch (const cl::Error& e) {
        std::cerr << "bounce: error: OpenCL call " << e.what()
                  << " failed: " << cl_error_name(e.err()) << " (" << e.err() << ")\n";
        return int(Exit::device_fault);
    } catch (const std::bad_alloc&) {
        std::cerr << "bounce: error: out of host memory\n";
        return int(Exit::device_fault);
    }
}
