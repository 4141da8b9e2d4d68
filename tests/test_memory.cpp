// Memory bounded by the limits: an OBJ mesh is refused from its line counts when reading it would
// take more than --max-buffer-mb, a run's peak resident memory stays within that estimate, and a
// kernel build under an address-space limit too small for it is refused instead of aborting or
// deadlocking inside PoCL (docs/ROBUSTNESS.md, "Limits").
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

#include "bounce/core/limits.hpp"
#include "bounce/io/npy.hpp"
#include "support.hpp"

using bounce::test::run;
using bounce::test::TempDir;

namespace {

bool contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

struct GridObj {
    std::size_t bytes = 0, vertices = 0, triangles = 0;
};

// An n x n grid of quads at z = 5 (2 n^2 triangles), written with short lines.
GridObj write_grid(const std::string& path, int n) {
    std::string text;
    for (int j = 0; j <= n; ++j)
        for (int i = 0; i <= n; ++i)
            text += "v " + std::to_string(i) + " " + std::to_string(j) + " 5\n";
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) {
            const int a = j * (n + 1) + i + 1;
            text += "f " + std::to_string(a) + " " + std::to_string(a + 1) + " " +
                    std::to_string(a + n + 2) + " " + std::to_string(a + n + 1) + "\n";
        }
    std::ofstream(path, std::ios::binary) << text;
    return {text.size(), std::size_t(n + 1) * (n + 1), std::size_t(2) * n * n};
}

// Runs the CLI with `args` through /bin/sh (exec'd, so the shell becomes bounce) and returns its
// exit code and peak resident set in bytes, from wait4.
std::pair<int, std::uint64_t> run_peak(const std::string& args) {
    const std::string cmd = "exec '" BOUNCE_CLI "' " + args + " >/dev/null 2>&1";
    const pid_t pid = fork();
    REQUIRE(pid >= 0);
    if (pid == 0) {
        execl("/bin/sh", "sh", "-c", cmd.c_str(), (char*)nullptr);
        _exit(127);
    }
    int status = 0;
    rusage ru{};
    REQUIRE(wait4(pid, &status, 0, &ru) == pid);
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, std::uint64_t(ru.ru_maxrss) * 1024};
}

}  // namespace

TEST_CASE("limits: an OBJ whose reading would take more than --max-buffer-mb is refused first",
          "[robustness][limits][memory][cli]") {
    TempDir dir;
    // 20,000 triangles in 0.3 MB of text: under the text's share of 1 MiB, but reading them takes
    // about 4 MB.
    const GridObj g = write_grid(dir / "grid.obj", 100);
    REQUIRE(g.bytes < 512 * 1024);
    std::ofstream(dir / "grid.json") << R"({"shapes": [{"type": "mesh", "obj": "grid.obj"}]})";
    const std::vector<float> rays{0.5f, 0.5f, 0, 0, 0, 1};
    bounce::write_npy_f32(dir / "r.npy", rays, 1, 6);
    const std::string args = "intersect --scene " + dir / "grid.json" + " --rays " + dir / "r.npy" +
                             " -o " + dir / "h.npy";
    const auto small = run(args + " --max-buffer-mb 1");
    INFO(small.output);
    CHECK(small.code == 3);
    CHECK(contains(small.output,
                   "grid.obj: reading its 20000 triangles and 10201 vertices needs about"));
    CHECK(contains(small.output,
                   "over the limit of 1.00 MiB (raise the limit with --max-buffer-mb N)"));
    const std::uint64_t need = bounce::obj_load_bytes(g.bytes, g.vertices, g.triangles);
    CHECK(contains(small.output, "needs about " + bounce::mib_text(need)));
    const auto enough = run(args + " --max-buffer-mb " + std::to_string((need >> 20) + 1));
    INFO(enough.output);
    CHECK(enough.code == 0);
}

TEST_CASE("memory: the peak of a run with an OBJ mesh stays within the mesh's estimate",
          "[robustness][limits][memory][cli]") {
    if (bounce::test::kUnderAsan) {
        WARN(bounce::test::kAsanSkip);
        return;
    }
    TempDir dir;
    const GridObj one = write_grid(dir / "one.obj", 1);
    const GridObj big = write_grid(dir / "big.obj", 400);  // 320,000 triangles
    std::ofstream(dir / "one.json") << R"({"shapes": [{"type": "mesh", "obj": "one.obj"}]})";
    std::ofstream(dir / "big.json") << R"({"shapes": [{"type": "mesh", "obj": "big.obj"}]})";
    const std::vector<float> rays{0.5f, 0.5f, 0, 0, 0, 1};
    bounce::write_npy_f32(dir / "r.npy", rays, 1, 6);
    const std::string tail = " --rays " + dir / "r.npy" + " -o " + dir / "h.npy";
    const auto [code_one, peak_one] = run_peak("intersect --scene " + dir / "one.json" + tail);
    const auto [code_big, peak_big] = run_peak("intersect --scene " + dir / "big.json" + tail);
    REQUIRE(code_one == 0);
    REQUIRE(code_big == 0);
    const std::uint64_t estimate = bounce::obj_load_bytes(big.bytes, big.vertices, big.triangles) -
                                   bounce::obj_load_bytes(one.bytes, one.vertices, one.triangles);
    INFO("peak " << peak_one << " bytes with 2 triangles, " << peak_big << " with " << big.triangles
                 << "; the estimate adds " << estimate);
    CHECK(peak_big <= peak_one + estimate);
}

TEST_CASE("an address-space limit too small for a kernel build is refused, not a hang",
          "[robustness][limits][memory][cli]") {
    if (bounce::test::kUnderAsan) {
        WARN(bounce::test::kAsanSkip);
        return;
    }
    // Under ulimit -v 450000 PoCL's LLVM runs out of memory while building, then aborts or
    // deadlocks in its own lock; the build is refused first. `timeout -s KILL` bounds a hang.
    TempDir dir;
    const auto start = std::chrono::steady_clock::now();
    const auto r = run("render --width 16 --height 16 --spp 1 -o " + dir / "x.exr",
                       "ulimit -v 450000; timeout -s KILL 120");
    const double s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    INFO(r.output);
    CHECK(r.code == 3);
    CHECK(contains(r.output, "the address-space limit (ulimit -v) is 439 MiB, but building"));
    CHECK(contains(r.output, "(raise it with ulimit -v"));
    CHECK(s < 60);
    CHECK(dir.entries().empty());
}
