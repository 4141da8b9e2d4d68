// What every `bounce bench` report says beside its figures (STYLE.md lesson 8): the device, the
// build options, the peers' build, the date and how busy the machine was; and the small pieces of
// output the benches share, so that `bench reflect` and `bench intersect` print them alike.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <ostream>
#include <string>
#include <string_view>

#include "bounce/core/cl.hpp"
#include "bounce/core/runtime.hpp"

namespace bounce::bench {

// Where and when a bench ran. Each bench's report extends it with its figures.
struct RunInfo {
    std::string device, platform, driver, build_options, peer_build, date;
    int threads = 0;  // OpenMP threads of the peers
    // The share of all CPUs' time that other processes used while the bench ran (from /proc/stat
    // less this process and its children); -1 where it could not be read.
    double other_cpu_fraction = -1;
};

// The device's names, bounce's build options, the peers' build, the OpenMP threads and the date
// now; other_cpu_fraction is left for other_cpu_fraction() below at the end of the run.
RunInfo run_info(const DeviceInfo& info);

// The time now in UTC, ISO 8601: 2026-12-13T16:00:00Z.
std::string now_utc();

// CPU time of the whole machine (all CPUs, busy) and of this process with its waited-for children,
// in seconds, and the wall clock: what other processes took from the run is the difference.
struct CpuSample {
    double machine_busy = 0, self = 0, wall = 0;
    bool ok = false;
};
CpuSample cpu_sample();
// The share of all CPUs' time between two samples that went to other processes; -1 where either
// sample could not be read.
double other_cpu_fraction(const CpuSample& before, const CpuSample& after);

// printf of one value, as a string.
std::string fmt(const char* f, double x);
std::string fmt(const char* f, const std::string& x);

// Why a case was skipped after an OpenCL failure: the call and the error's symbolic name.
std::string opencl_failure(const cl::Error& e);

// "bounce bench <name>", then the device and the build options, one line each.
void print_run_header(std::ostream& out, std::string_view bench, const RunInfo& run);
// The other processes' share of the run, when it was read; above 5 %, a warning: "other processes
// were running: on a 2-core machine <effect>", where `effect` says what the load disturbs in this
// bench and what to do.
void print_other_load(std::ostream& out, const RunInfo& run, std::string_view effect);

// {"bench": name, "device", "platform", "driver", "build_options", "peer_build"}: the first keys of
// every bench's JSON, in that order.
nlohmann::ordered_json run_json(std::string_view bench, const RunInfo& run);
// other_cpu_fraction, or null where it could not be read.
nlohmann::ordered_json other_cpu_json(const RunInfo& run);
// `j` indented by 2, written atomically (bounce::AtomicFile); throws Error(Exit::io).
void write_json_file(const std::filesystem::path& path, const nlohmann::ordered_json& j);

}  // namespace bounce::bench
