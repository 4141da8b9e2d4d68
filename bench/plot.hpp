// `bounce bench reflect --plot`: speed against error as a hand-written SVG, with the Pareto
// frontier of the kernel variants (fastest for a given error).
#pragma once

#include <cstddef>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include "reflect_bench.hpp"

namespace bounce::bench {

struct ParetoPoint {
    double error = 0;  // smaller is better
    double speed = 0;  // larger is better
};

// The indices of the points that no other point dominates (one dominates another when its error is
// no larger and its speed no smaller, one of them strictly), ordered by error ascending (and so by
// speed ascending). Equal points do not dominate each other: all of them are on the frontier.
// Points with a NaN or infinite coordinate are left out.
std::vector<std::size_t> pareto_frontier(std::span<const ParetoPoint> points);

// The plot at report.plot_rays(): x the max angle error in degrees (log scale), y the kernel's
// Mrays/s; every variant and layout a labelled circle, the C++ loop (squares) and NumPy (diamonds)
// at their measured error, the STREAM roofline as a dashed line at float32's 36 bytes a ray, and
// the frontier as a staircase (path id "pareto-frontier"). Title with the device and the date.
std::string speed_error_svg(const ReflectBenchReport& report);
// Written atomically (bounce::AtomicFile); throws Error(Exit::io).
void write_speed_error_svg(const std::filesystem::path& path, const ReflectBenchReport& report);

}  // namespace bounce::bench
