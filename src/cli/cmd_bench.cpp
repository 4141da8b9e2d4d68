// `bounce bench reflect`: the benchmark of bench/reflect_bench.cpp, on any OpenCL device.
#include <iostream>

#include "bounce/error.hpp"
#include "bounce/reflect.hpp"
#include "commands.hpp"
#include "reflect_bench.hpp"

namespace bounce::cli {

Command add_bench(CLI::App& app) {
    auto* bench =
        app.add_subcommand("bench", "Benchmarks, each beside its peers measured in the same run");
    bench->require_subcommand(1);
    auto* reflect =
        bench->add_subcommand("reflect", "Reflect kernels against STREAM triad and C++ OpenMP");
    struct Opts {
        std::string device;
        std::vector<double> sizes;
        std::vector<std::string> variants;
        double target = 1.0;
        bool no_peers = false;
    };
    auto o = std::make_shared<Opts>();
    reflect->add_option("--device", o->device,
                        "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    reflect->add_option("--sizes", o->sizes, "Batch sizes in rays (e.g. 1e3 1e6 16777216)")
        ->default_str("16777216");
    reflect->add_option("--variant", o->variants, "Variants to time (default: all)");
    reflect->add_option("--target-time", o->target, "Seconds of repeats per measurement")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    reflect->add_flag("--no-peers", o->no_peers, "Skip the STREAM and C++ peers");
    return {bench, [o] {
                bench::ReflectBenchOptions opt;
                if (!o->sizes.empty()) {
                    opt.sizes.clear();
                    for (double s : o->sizes) {
                        if (!(s >= 1 && s <= 4e9))
                            bad_input("--sizes: each size must be in [1, 4e9] rays");
                        opt.sizes.push_back(std::size_t(s));
                    }
                }
                opt.variants = o->variants;
                for (const auto& v : o->variants) find_reflect_variant(v);
                opt.timing.target_s = o->target;
                opt.peers = !o->no_peers;
                auto rt = Runtime::open(o->device);
                auto report = bench::run_reflect_bench(*rt, opt, std::cerr);
                bench::print_reflect_bench(std::cout, report);
                return 0;
            }};
}

}  // namespace bounce::cli
