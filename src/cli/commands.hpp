// The subcommands of the `bounce` program. Each add_* registers its options on the app and returns
// the function that runs it once parsing succeeded; failures are thrown as bounce::Error (one error
// path, handled in main.cpp).
#pragma once

#include <CLI/CLI.hpp>
#include <functional>

namespace bounce::cli {

using Run = std::function<int()>;
struct Command {
    CLI::App* app;  // the subcommand
    Run run;        // what it does, called after parsing succeeded
};

Command add_devices(CLI::App& app);
Command add_reflect(CLI::App& app);
Command add_check(CLI::App& app);
Command add_bench(CLI::App& app);
Command add_intersect(CLI::App& app);
Command add_render(CLI::App& app);

}  // namespace bounce::cli
