#include "report.hpp"

#include <omp.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <span>
#include <sstream>

#include "bounce/io/atomic_file.hpp"
#include "peers.hpp"

namespace bounce::bench {

RunInfo run_info(const DeviceInfo& info) {
    RunInfo run;
    run.device = info.name;
    run.platform = info.platform_name;
    run.driver = info.driver_version;
    run.build_options = build_options();
    run.peer_build = peer_build();
    run.threads = omp_get_max_threads();
    run.date = now_utc();
    return run;
}

std::string now_utc() {
    std::time_t t = std::time(nullptr);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
    return buf;
}

CpuSample cpu_sample() {
    CpuSample c;
    const double tick = double(sysconf(_SC_CLK_TCK));
    std::ifstream st("/proc/stat");
    std::string cpu;
    double user = 0, nice = 0, system = 0, idle = 0, iowait = 0, irq = 0, softirq = 0, steal = 0;
    st >> cpu >> user >> nice >> system >> idle >> iowait >> irq >> softirq >> steal;
    std::ifstream self("/proc/self/stat");
    std::string line;
    std::getline(self, line);
    // Fields after the command name, which is in parentheses and may hold spaces: state is the
    // 3rd; the 14th to 17th are utime, stime, cutime and cstime.
    std::istringstream rest(line.substr(line.rfind(')') + 2));
    std::string field;
    double t[4] = {};
    for (int i = 3; i <= 17 && rest >> field; ++i)
        if (i >= 14) t[i - 14] = std::atof(field.c_str());
    c.machine_busy = (user + nice + system + irq + softirq + steal) / tick;
    c.self = (t[0] + t[1] + t[2] + t[3]) / tick;
    c.wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
    c.ok = cpu == "cpu" && st && !line.empty();
    return c;
}

double other_cpu_fraction(const CpuSample& before, const CpuSample& after) {
    if (!before.ok || !after.ok || after.wall <= before.wall) return -1;
    const double others = (after.machine_busy - before.machine_busy) - (after.self - before.self);
    return std::max(0.0, others / ((after.wall - before.wall) * std::max(1, omp_get_num_procs())));
}

std::string fmt(const char* f, double x) {
    char buf[64];
    std::snprintf(buf, sizeof buf, f, x);
    return buf;
}

std::string fmt(const char* f, const std::string& x) {
    char buf[256];
    std::snprintf(buf, sizeof buf, f, x.c_str());
    return buf;
}

std::string opencl_failure(const cl::Error& e) {
    return std::string("OpenCL call ") + e.what() + " failed: " + cl_error_name(e.err());
}

void print_run_header(std::ostream& out, std::string_view bench, const RunInfo& run) {
    out << "bounce bench " << bench << "\n"
        << "device:        " << run.device << " (" << run.platform << ", driver " << run.driver
        << ")\n"
        << "build options: " << run.build_options << "\n";
}

void print_other_load(std::ostream& out, const RunInfo& run, std::string_view effect) {
    if (run.other_cpu_fraction >= 0)
        out << "other load:    " << fmt("%.1f", 100 * run.other_cpu_fraction)
            << "% of the CPUs' time went to other processes during the run\n";
    if (run.other_cpu_fraction > 0.05)
        out << "warning:       other processes were running: on a 2-core machine " << effect
            << "\n";
}

nlohmann::ordered_json run_json(std::string_view bench, const RunInfo& run) {
    nlohmann::ordered_json j;
    j["bench"] = std::string(bench);
    j["device"] = run.device;
    j["platform"] = run.platform;
    j["driver"] = run.driver;
    j["build_options"] = run.build_options;
    j["peer_build"] = run.peer_build;
    return j;
}

nlohmann::ordered_json other_cpu_json(const RunInfo& run) {
    return run.other_cpu_fraction >= 0 ? nlohmann::ordered_json(run.other_cpu_fraction)
                                       : nlohmann::ordered_json(nullptr);
}

void write_json_file(const std::filesystem::path& path, const nlohmann::ordered_json& j) {
    const std::string text = j.dump(2) + "\n";
    AtomicFile f(path);
    f.write(std::as_bytes(std::span(text)));
    f.commit();
}

}  // namespace bounce::bench
