// `bounce check`: every variant against the scalar formula on the chosen device, each measured maximum
// error beside the bound docs/ACCURACY.md derives; exit code 1 on any violation.
#include <iostream>

#include "bounce/accuracy/check.hpp"
#include "bounce/core/error.hpp"
#include "commands.hpp"

namespace bounce::cli {

Command add_check(CLI::App& app) {
    auto* cmd = app.add_subcommand(
        "check", "Validate every reflect kernel on a device: ray by ray against the scalar formula");
    struct Args {
        std::string device;
        double rays = 1 << 20;
        std::uint64_t seed = CheckOptions{}.seed;
        bool no_hard = false;
        std::vector<std::string> variants;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--device", a->device,
                    "Device index or name substring (default: $BOUNCE_DEVICE, first CPU)");
    cmd->add_option("--rays", a->rays, "Seeded random rays per variant and layout")->capture_default_str();
    cmd->add_option("--seed", a->seed, "Seed of the random rays")
        ->check(non_negative())
        ->capture_default_str();
    cmd->add_flag("--no-hard-cases", a->no_hard, "Only the random rays, not the hard-case families");
    cmd->add_option("--variant", a->variants, "Check only this variant (repeatable; default: all)");
    return {cmd, [a] {
                if (!(a->rays >= 1 && a->rays <= 1e9)) bad_input("--rays must be between 1 and 1e9");
                CheckOptions opt;
                opt.rays = std::size_t(a->rays);
                opt.seed = a->seed;
                opt.hard_cases = !a->no_hard;
                opt.variants = a->variants;
                auto rt = Runtime::open(a->device);
                const CheckReport report = run_check(*rt, opt);
                print_check_report(std::cout, report);
                return report.pass() ? int(Exit::ok) : int(Exit::check_failed);
            }};
}

}  // namespace bounce::cli
