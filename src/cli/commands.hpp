// The subcommands of the `bounce` program. Each add_* registers its options on the app and returns
// the function that runs it once parsing succeeded; failures are thrown as bounce::Error (one error
// path, handled in main.cpp).
#pragma once

#include <CLI/CLI.hpp>
#include <cmath>
#include <functional>
#include <string>

#include "bounce/core/limits.hpp"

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

// The limit options that the commands reading user files share (--max-pixels, --max-buffer-mb,
// --max-depth-limit, --max-triangles; docs/ROBUSTNESS.md), read into `limits`.
void add_limit_options(CLI::App& cmd, ResourceLimits& limits);

// For every option of an unsigned type: CLI11 reads "-1" into one as 2^64 - 1 (strtoull's
// wrap-around), so a leading minus sign is refused before the conversion.
inline const CLI::Validator& non_negative() {
    static const CLI::Validator v(
        [](std::string& s) -> std::string {
            const auto at = s.find_first_not_of(" \t");
            if (at != std::string::npos && s[at] == '-')
                return "a non-negative integer is expected, got " + s;
            return {};
        },
        "NONNEGATIVE", "NONNEGATIVE");
    return v;
}

// For options of a floating type: CLI::Range lets NaN through (every comparison with it is false).
inline const CLI::Validator& finite_number() {
    static const CLI::Validator v(
        [](std::string& s) -> std::string {
            double x = 0;
            if (!CLI::detail::lexical_cast(s, x) || !std::isfinite(x))
                return "a finite number is expected, got " + s;
            return {};
        },
        "FINITE", "FINITE");
    return v;
}

// SIGHUP, SIGINT, SIGQUIT, SIGPIPE and SIGTERM (those not ignored on entry) are blocked in every
// thread and taken by a thread of their own: the first sets a flag, a second ends the process at
// once, its temporary files removed. The commands poll the flag between stages through
// check_interrupt(); main() exits with 128 + the signal. Called first in main(), before any thread.
void install_interrupt_handlers();
int interrupt_signal();  // the signal received, 0 when none
// Throws Error(Exit::interrupted, "<what> interrupted <how_far>") once a signal has arrived.
void check_interrupt(const std::string& what, const std::string& how_far = {});

// "; OUT keeps its previous contents" or "; OUT was not written" ("" for no output): what an
// interrupt message says about the output, which is renamed into place only at the end.
std::string output_note(const std::string& output);

// Whether to print progress on stderr: when it is a terminal, or always when $BOUNCE_PROGRESS is 1
// (the interrupt tests wait for the first progress line before they send the signal).
bool progress_wanted();
// "\r" on a terminal (the line is redrawn), "\n" otherwise.
const char* progress_end();
// Clears a redrawn progress line (on a terminal) before the command prints its result.
void progress_clear();

}  // namespace bounce::cli
