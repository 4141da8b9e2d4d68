// Robustness (docs/ROBUSTNESS.md): the limits and their errors, outputs that survive a failed or
// interrupted run byte for byte, a device that runs out of memory mid-batch (simulated with an
// allocation budget), a kernel that fails to build, and a missing device.
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "bounce/core/aligned.hpp"
#include "bounce/core/error.hpp"
#include "bounce/io/atomic_file.hpp"
#include "bounce/io/exr_io.hpp"
#include "bounce/io/image_out.hpp"
#include "bounce/geometry/intersect.hpp"
#include "bounce/core/limits.hpp"
#include "bounce/io/npy.hpp"
#include "bounce/reflect/reflect.hpp"
#include "bounce/render/render.hpp"
#include "bounce/geometry/scene.hpp"
#include "bounce/geometry/scene_gen.hpp"
#include "support.hpp"

extern char** environ;

namespace fs = std::filesystem;

using bounce::Error;
using bounce::Exit;
using bounce::test::run;
using bounce::test::TempDir;

namespace {

std::string read_bytes(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), {});
}

void write_bytes(const std::string& path, const std::string& bytes) {
    std::ofstream(path, std::ios::binary) << bytes;
}

bool contains(const std::string& text, const std::string& part) {
    return text.find(part) != std::string::npos;
}

// Seeded directions and unit normals, 3 floats a ray.
void random_rays(std::size_t rays, std::uint64_t seed, std::vector<float>& d,
                 std::vector<float>& n) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<float> g;
    d.resize(3 * rays);
    n.resize(3 * rays);
    for (std::size_t i = 0; i < rays; ++i) {
        float x = g(rng), y = g(rng), z = g(rng);
        const float s = 1 / std::sqrt(x * x + y * y + z * z);
        for (int c = 0; c < 3; ++c) d[3 * i + c] = g(rng);
        n[3 * i] = x * s, n[3 * i + 1] = y * s, n[3 * i + 2] = z * s;
    }
}

// A fresh runtime of the device under test, not the one the other tests share: an allocation
// budget set on it stays with it.
std::shared_ptr<bounce::Runtime> own_runtime() {
    return std::make_shared<bounce::Runtime>(bounce::select_device(""));
}

// Whether every buffer made under `rt`'s budget went back to it. PoCL runs the destructor
// callbacks that return them from its worker threads, possibly just after the call returned, so
// wait for them (bounded: 5 s).
bool budget_returned(const bounce::Runtime& rt) {
    for (int i = 0; i < 500 && rt.allocated_bytes() != 0; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    return rt.allocated_bytes() == 0;
}

// The result of a child `bounce` that was sent `sig` once its first progress line appeared on
// stderr (BOUNCE_PROGRESS=1 makes it print them into a pipe). Bounded: a child that neither prints
// nor ends within `limit` is killed and the result says so.
struct Interrupted {
    int code = -1;           // exit code, -1 if it did not exit normally
    bool signalled = false;  // the signal was sent (the child printed progress first)
    bool timed_out = false;
    std::string stderr_text;
};

// Starts `bounce <args>` with `env` (VAR=value) set over this environment and BOUNCE_PROGRESS=1,
// stdout to /dev/null and stderr into a pipe whose reading end `stderr_fd` receives.
pid_t spawn_bounce(const std::vector<std::string>& args, const std::vector<std::string>& env,
                   int& stderr_fd) {
    int fds[2];
    REQUIRE(::pipe(fds) == 0);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fds[1], STDERR_FILENO);
    posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addclose(&fa, fds[0]);
    posix_spawn_file_actions_addclose(&fa, fds[1]);
    std::vector<std::string> env_text = env;
    env_text.emplace_back("BOUNCE_PROGRESS=1");
    const auto overridden = [&](const char* e) {
        for (const auto& mine : env_text)
            if (std::strncmp(e, mine.c_str(), mine.find('=') + 1) == 0) return true;
        return false;
    };
    for (char** e = environ; *e; ++e)
        if (!overridden(*e)) env_text.emplace_back(*e);
    std::vector<char*> envp, argv;
    for (auto& e : env_text) envp.push_back(e.data());
    envp.push_back(nullptr);
    std::vector<std::string> all{BOUNCE_CLI};
    all.insert(all.end(), args.begin(), args.end());
    for (auto& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_t pid = -1;
    const int spawned = posix_spawn(&pid, BOUNCE_CLI, &fa, nullptr, argv.data(), envp.data());
    posix_spawn_file_actions_destroy(&fa);
    ::close(fds[1]);
    REQUIRE(spawned == 0);
    stderr_fd = fds[0];
    return pid;
}

// Runs `bounce <args>` (spawn_bounce) and sends it `sig` once `now(pid, stderr so far)` says so,
// asked every few milliseconds until then. Bounded: a child that neither ends nor is signalled
// within `limit` is killed and the result says so.
// `act`, when given, is done in place of sending the signal.
Interrupted signal_when(const std::vector<std::string>& args, const std::vector<std::string>& env,
                        int sig, const std::function<bool(pid_t, const std::string&)>& now,
                        std::chrono::seconds limit = std::chrono::seconds(240),
                        const std::function<void()>& act = {}) {
    Interrupted r;
    int fd = -1;
    const pid_t pid = spawn_bounce(args, env, fd);
    const auto deadline = std::chrono::steady_clock::now() + limit;
    for (;;) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
                              deadline - std::chrono::steady_clock::now())
                              .count();
        if (left <= 0) {
            r.timed_out = true;
            ::kill(pid, SIGKILL);
            break;
        }
        if (!r.signalled && now(pid, r.stderr_text)) {
            if (act)
                act();
            else
                ::kill(pid, sig);
            r.signalled = true;
        }
        pollfd p{fd, POLLIN, 0};
        if (::poll(&p, 1, int(std::min<long long>(left, r.signalled ? 1000 : 2))) <= 0) continue;
        char buf[4096];
        const ssize_t got = ::read(fd, buf, sizeof buf);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) break;  // EOF: the child is done with stderr
        r.stderr_text.append(buf, std::size_t(got));
    }
    ::close(fd);
    int status = 0;
    REQUIRE(::waitpid(pid, &status, 0) == pid);
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return r;
}

// The child sent `sig` once its first progress line (`marker`) appeared on stderr.
// `act`, when given, is done in place of sending the signal.
Interrupted interrupt_after_progress(const std::vector<std::string>& args,
                                     const std::string& marker, int sig = SIGINT,
                                     std::chrono::seconds limit = std::chrono::seconds(240),
                                     const std::function<void()>& act = {}) {
    return signal_when(
        args, {}, sig, [&](pid_t, const std::string& text) { return contains(text, marker); },
        limit, act);
}

// Whether `pid` has taken SIGINT over (blocked or caught it): it has reached main(), where bounce
// does so first.
bool took_sigint(pid_t pid) {
    std::ifstream in("/proc/" + std::to_string(pid) + "/status");
    for (std::string line; std::getline(in, line);)
        if (line.rfind("SigBlk:", 0) == 0 || line.rfind("SigCgt:", 0) == 0)
            if ((std::stoull(line.substr(7), nullptr, 16) >> (SIGINT - 1)) & 1) return true;
    return false;
}

// The render of the interrupt tests: long enough (256 passes) that no machine finishes it
// between its first progress line and the signal.
const std::vector<std::string> kLongRender = {"--width", "512", "--height",    "512",
                                              "--spp",   "256", "--max-depth", "4"};

// The inputs of a reflect (d.npy, n.npy: 2^20 rays) and an intersect (r6.npy: 2^18 rays against
// scene.json) that take seconds in 16-ray chunks, and a previous out.npy, whose bytes it returns.
std::string write_long_npy_runs(const TempDir& dir) {
    std::vector<float> d, n;
    const std::size_t rays = 1 << 20;
    random_rays(rays, bounce::test::seed(), d, n);
    bounce::write_npy_f32(dir / "d.npy", d, rays, 3);
    bounce::write_npy_f32(dir / "n.npy", n, rays, 3);
    std::vector<float> r6(6 * (rays / 4));
    for (std::size_t i = 0; i < rays / 4; ++i)
        for (int c = 0; c < 3; ++c) r6[6 * i + c] = d[3 * i + c], r6[6 * i + 3 + c] = n[3 * i + c];
    bounce::write_npy_f32(dir / "r6.npy", r6, rays / 4, 6);
    write_bytes(dir / "scene.json",
                R"({"shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 0.5}]})");
    const std::string previous = "previous output: must survive";
    write_bytes(dir / "out.npy", previous);
    return previous;
}

}  // namespace

// ---- limits -------------------------------------------------------------------------------------

TEST_CASE(
    "limits: render refuses an image, a depth or a memory footprint over its limit, naming "
    "the option that raises it",
    "[robustness][limits][cli]") {
    TempDir dir;
    write_bytes(dir / "keep.exr", "previous output");
    struct Case {
        std::string args, must_mention, option;
    };
    const std::vector<Case> cases{
        {"--width 9000 --height 8000", "9000 x 8000 = 72000000 pixels, over the limit of 67108864",
         ""},
        {"--width 9000 --height 8000 --max-pixels 50000000",
         "9000 x 8000 = 72000000 pixels, over the limit of 50000000",
         "--max-pixels N, at most 67108864"},
        {"--width 64 --height 64 --max-pixels 4095",
         "64 x 64 = 4096 pixels, over the limit of 4095", "--max-pixels"},
        {"--max-depth 101", "--max-depth 101 is over the limit of 100 mirror bounces",
         "--max-depth-limit"},
        {"--max-depth 7 --max-depth-limit 6", "--max-depth 7 is over the limit of 6",
         "--max-depth-limit"},
        {"--width 1920 --height 1080 --max-buffer-mb 64", "over the limit of 64 MiB",
         "--max-buffer-mb"},
    };
    for (const auto& c : cases) {
        auto r = run("render -o " + dir / "keep.exr" + " " + c.args);
        INFO(c.args << ": " << r.output);
        CHECK(r.code == 3);
        CHECK(contains(r.output, c.must_mention));
        CHECK(contains(r.output, c.option.empty() ? "(the renderer's own ceiling)"
                                                  : "raise the limit with " + c.option));
    }
    // Raised, the same requests render.
    auto ok = run("render -o " + dir / "ok.exr" +
                  " --width 16 --height 8 --max-depth 101 --max-depth-limit 101 --max-pixels 128");
    INFO(ok.output);
    CHECK(ok.code == 0);
    CHECK(read_bytes(dir / "keep.exr") == "previous output");
    CHECK(dir.entries() == std::vector<std::string>{"keep.exr", "ok.exr"});
}

TEST_CASE("limits: an EXR ray buffer over the pixel or the buffer limit is refused from its header",
          "[robustness][limits][exr][cli]") {
    TempDir dir;
    const int w = 512, h = 512;  // 3 MiB of float vectors an image
    const std::vector<float> xyz(3 * std::size_t(w) * h, 0.5f);
    bounce::write_exr_vectors(dir / "d.exr", "D", w, h, xyz);
    bounce::write_exr_vectors(dir / "n.exr", "N", w, h, xyz);
    const std::string files =
        "reflect --dirs " + dir / "d.exr" + " --normals " + dir / "n.exr" + " -o " + dir / "r.exr";
    struct Case {
        std::string limit, must_mention, option;
    };
    const std::vector<Case> cases{
        {"--max-pixels 262143", "512 x 512 = 262144 pixels; expected at most 262143",
         "--max-pixels"},
        {"--max-buffer-mb 2", "d.exr: the 512 x 512 vectors of layer 'D' needs 3.00 MiB",
         "--max-buffer-mb"},
        // D fits alone; D, N and R together do not.
        {"--max-buffer-mb 8", "D, N and R of 512 x 512 pixels needs 9.00 MiB", "--max-buffer-mb"},
    };
    for (const auto& c : cases) {
        auto r = run(files + " " + c.limit);
        INFO(c.limit << ": " << r.output);
        CHECK(r.code == 3);
        CHECK(contains(r.output, c.must_mention));
        CHECK(contains(r.output, "raise the limit with " + c.option));
    }
    CHECK(!fs::exists(dir / "r.exr"));
    auto ok = run(files + " --max-pixels 262144 --max-buffer-mb 9");
    INFO(ok.output);
    CHECK(ok.code == 0);
}

TEST_CASE("limits: library EXR reads apply both limits before allocating",
          "[robustness][limits][exr]") {
    TempDir dir;
    const std::vector<float> xyz(3 * 64 * 64, 1.0f);
    bounce::write_exr_vectors(dir / "v.exr", "D", 64, 64, xyz);
    bounce::ResourceLimits lim;
    CHECK(bounce::read_exr_vectors(dir / "v.exr", "D", lim).xyz == xyz);
    lim.max_buffer_bytes = 64 * 64 * 12 - 1;
    try {
        bounce::read_exr_vectors(dir / "v.exr", "D", lim);
        FAIL("no error");
    } catch (const Error& e) {
        CHECK(e.code() == Exit::bad_input);
        CHECK_THAT(e.what(), Catch::Contains("the 64 x 64 vectors of layer 'D' needs") &&
                                 Catch::Contains("--max-buffer-mb"));
    }
    CHECK(bounce::kDefaultMaxExrPixels == bounce::ResourceLimits{}.max_pixels);
}

TEST_CASE("limits: scenes over the triangle limit or the scene file's share of the buffer limit",
          "[robustness][limits][scene][cli]") {
    TempDir dir;
    write_bytes(dir / "quad.obj", "v 0 0 5\nv 1 0 5\nv 1 1 5\nv 0 1 5\nf 1 2 3 4\n");
    write_bytes(dir / "mesh.json", R"({"shapes": [{"type": "mesh", "obj": "quad.obj"}]})");
    // The renderer's scenes name their camera.
    write_bytes(dir / "rmesh.json", R"({"camera": {"position": [0, 0, 0], "look_at": [0, 0, 1]},
        "shapes": [{"type": "mesh", "obj": "quad.obj"}]})");
    // 17 KiB of white space: over 1/64 of 1 MiB.
    write_bytes(dir / "big.json", R"({"shapes": [)" + std::string(17 << 10, ' ') + "]}");
    const std::vector<float> rays{0.5f, 0.5f, 0, 0, 0, 1};
    bounce::write_npy_f32(dir / "r.npy", rays, 1, 6);
    write_bytes(dir / "keep.npy", "previous output");
    const std::string tail = " --rays " + dir / "r.npy" + " -o " + dir / "keep.npy";

    auto tri = run("intersect --scene " + dir / "mesh.json" + tail + " --max-triangles 1");
    INFO(tri.output);
    CHECK(tri.code == 3);
    CHECK(contains(tri.output, "quad.obj"));
    CHECK(contains(tri.output, "raise the limit with --max-triangles"));

    auto big = run("intersect --scene " + dir / "big.json" + tail + " --max-buffer-mb 1");
    INFO(big.output);
    CHECK(big.code == 3);
    CHECK(contains(big.output, "big.json: larger than the limit of 16384 bytes"));
    CHECK(contains(big.output, "raise the limit with --max-buffer-mb"));

    // An OBJ over half of 1 MiB: 600 kB of comments before its one face.
    write_bytes(dir / "big.obj",
                std::string(600'000, '#') + "\nv 0 0 5\nv 1 0 5\nv 1 1 5\nf 1 2 3\n");
    write_bytes(dir / "bigobj.json", R"({"shapes": [{"type": "mesh", "obj": "big.obj"}]})");
    auto bigobj = run("intersect --scene " + dir / "bigobj.json" + tail + " --max-buffer-mb 1");
    INFO(bigobj.output);
    CHECK(bigobj.code == 3);
    CHECK(contains(bigobj.output,
                   "big.obj: larger than the limit of 524288 bytes for a Wavefront OBJ"));
    CHECK(contains(bigobj.output, "raise the limit with --max-buffer-mb"));

    auto rtri = run("render " + dir / "rmesh.json" + " -o " + dir / "keep.exr --max-triangles 1");
    INFO(rtri.output);
    CHECK(rtri.code == 3);
    CHECK(contains(rtri.output, "raise the limit with --max-triangles"));

    // The refused runs left the old output; within the limit the run replaces it.
    CHECK(read_bytes(dir / "keep.npy") == "previous output");
    auto ok = run("intersect --scene " + dir / "mesh.json" + tail + " --max-triangles 2");
    INFO(ok.output);
    CHECK(ok.code == 0);
    CHECK(read_bytes(dir / "keep.npy") != "previous output");
}

TEST_CASE("limits: an environment map over the pixel limit is refused from its header",
          "[robustness][limits][render][cli]") {
    TempDir dir;
    // An RGB(A) EXR of 64 x 32 pixels, as the renderer writes them.
    auto made = run("render --width 64 --height 32 -o " + dir / "env.exr");
    INFO(made.output);
    REQUIRE(made.code == 0);
    write_bytes(dir / "env.json", R"({"camera": {"position": [0, 0, 0], "look_at": [0, 0, -1]},
        "background": {"type": "envmap", "exr": "env.exr"},
        "shapes": [{"type": "sphere", "center": [0, 0, -3], "radius": 1}]})");
    auto r = run("render " + dir / "env.json" + " -o " + dir / "out.exr --max-pixels 2047");
    INFO(r.output);
    CHECK(r.code == 3);
    CHECK(contains(r.output, "background.exr could not be read as an RGB environment map"));
    CHECK(contains(r.output, "64 x 32 = 2048 pixels; expected at most 2047"));
    CHECK(contains(r.output, "--max-pixels"));
    CHECK(!fs::exists(dir / "out.exr"));
    auto ok = run("render " + dir / "env.json" + " -o " +
                  dir /
                      "out.exr --width 32 --height 16 "
                      "--max-pixels 2048");
    INFO(ok.output);
    CHECK(ok.code == 0);
}

TEST_CASE("limits: a generated reflect buffer over the buffer limit", "[robustness][limits][cli]") {
    auto r = run("reflect --rays 1e8 --max-buffer-mb 1000");
    INFO(r.output);
    CHECK(r.code == 3);
    CHECK(contains(r.output, "100000000 generated rays (aos) needs 3433 MiB"));
    CHECK(contains(r.output, "raise the limit with --max-buffer-mb"));
    auto soa = run("reflect --rays 1e7 --layout soa --max-buffer-mb 600");
    INFO(soa.output);
    CHECK(soa.code == 3);
    CHECK(contains(soa.output, "(soa) needs 687 MiB"));
}

// ---- device out of memory -----------------------------------------------------------------------

TEST_CASE("device out of memory mid-batch: reflect retries in halved chunks, bit for bit",
          "[robustness][device][reflect]") {
    std::vector<float> d, n;
    const std::size_t rays = 100'003;  // not a multiple of any chunk
    random_rays(rays, bounce::test::seed(), d, n);
    INFO(bounce::test::seed_text());
    struct Case {
        const char* variant;
        bounce::Layout layout;
        bool zero_copy;
    };
    const Case c =
        GENERATE(Case{"f32", bounce::Layout::aos, false}, Case{"f32", bounce::Layout::aos, true},
                 Case{"f32", bounce::Layout::soa, false}, Case{"f16", bounce::Layout::aos, false});
    INFO("variant " << c.variant << ", " << bounce::layout_name(c.layout)
                    << (c.zero_copy ? ", in place" : ", copied"));
    bounce::ReflectOptions opt;
    opt.chunk_rays = 65536;
    opt.zero_copy = c.zero_copy;

    // Planes for SoA, packed xyz for AoS, in 128-byte aligned storage (in place needs it).
    auto reflect_with = [&](std::shared_ptr<bounce::Runtime> rt, bounce::ReflectStats& stats) {
        bounce::Reflector reflector(rt, c.variant, opt);
        bounce::aligned_vector<float> dd(d.begin(), d.end()), nn(n.begin(), n.end()), rr(3 * rays);
        if (c.layout == bounce::Layout::aos) {
            stats = reflector.reflect(dd, nn, rr);
            return std::vector<float>(rr.begin(), rr.end());
        }
        bounce::aligned_vector<float> dp(3 * rays), np(3 * rays);
        for (std::size_t i = 0; i < rays; ++i)
            for (int k = 0; k < 3; ++k)
                dp[k * rays + i] = d[3 * i + k], np[k * rays + i] = n[3 * i + k];
        auto cpl = [&](bounce::aligned_vector<float>& v) {
            return bounce::ConstPlanes{
                {v.data(), rays}, {v.data() + rays, rays}, {v.data() + 2 * rays, rays}};
        };
        stats = reflector.reflect(
            cpl(dp), cpl(np),
            bounce::Planes{
                {rr.data(), rays}, {rr.data() + rays, rays}, {rr.data() + 2 * rays, rays}});
        return std::vector<float>(rr.begin(), rr.end());
    };

    bounce::ReflectStats free_stats, tight_stats;
    const std::vector<float> want = reflect_with(own_runtime(), free_stats);
    CHECK(free_stats.retries == 0);

    // 1 MB: one 65536-ray plane (786 kB for f32) fits, the three or six buffers of two chunks in
    // flight do not, so the first attempt fails part way and the driver halves until they fit.
    auto tight = own_runtime();
    tight->set_alloc_budget(1'000'000);
    CHECK(tight->info().max_alloc_bytes == 1'000'000);
    const std::vector<float> got = reflect_with(tight, tight_stats);
    CHECK(tight_stats.retries > 0);
    CHECK(tight_stats.chunk_rays < opt.chunk_rays);
    CHECK(tight_stats.rays == rays);
    CHECK(tight_stats.non_finite == free_stats.non_finite);
    REQUIRE(got.size() == want.size());
    std::size_t differ = 0, first = 0;
    for (std::size_t i = 0; i < got.size(); ++i)
        if (std::memcmp(&got[i], &want[i], sizeof(float)) != 0 && differ++ == 0) first = i;
    INFO("first differing float " << first);
    CHECK(differ == 0);
    // Every buffer went back to the budget with its attempt.
    CHECK(budget_returned(*tight));
}

TEST_CASE("device out of memory mid-batch: intersect retries in halved chunks, bit for bit",
          "[robustness][device][intersect]") {
    // Spheres, a plane and a closed mesh: every primitive type's code runs.
    bounce::Scene scene;
    std::mt19937_64 rng(bounce::test::seed());
    INFO(bounce::test::seed_text());
    std::uniform_real_distribution<float> u(-1, 1);
    for (int k = 0; k < 20; ++k) {
        const bounce::Float3 c{u(rng), u(rng), u(rng)};  // braces: evaluated in order
        scene.add_sphere(c, 0.1f + 0.1f * (u(rng) + 1));
    }
    scene.add_plane({0, -1.5f, 0}, {0, 1, 0});
    scene.add_mesh(bounce::gen::icosphere_mesh(3));
    const std::size_t count = 100'003;  // not a multiple of any chunk
    bounce::aligned_vector<bounce::Ray> rays(count);
    for (auto& r : rays) {
        r = {{3 * u(rng), 3 * u(rng), 3 * u(rng)},
             0,
             {u(rng), u(rng), u(rng)},
             std::numeric_limits<float>::infinity()};
    }
    const bool copied = GENERATE(false, true);  // unaligned output: through device buffers
    INFO((copied ? "copied" : "in place"));
    bounce::IntersectOptions opt;
    opt.chunk_rays = 65536;
    auto trace = [&](std::shared_ptr<bounce::Runtime> rt, bounce::IntersectStats& st) {
        bounce::Intersector isect(rt, scene, opt);
        bounce::aligned_vector<bounce::Hit> hits(count + 1);
        std::span<bounce::Hit> out(hits.data() + (copied ? 1 : 0), count);
        st = isect.intersect(rays, out);
        return std::vector<bounce::Hit>(out.begin(), out.end());
    };
    bounce::IntersectStats free_stats, tight_stats;
    const auto want = trace(own_runtime(), free_stats);
    CHECK(free_stats.retries == 0);
    // 2 MB: one 65536-ray chunk's rays (2 MiB) alone are over it, so the driver halves until a
    // chunk's rays and hits fit.
    auto tight = own_runtime();
    tight->set_alloc_budget(2'000'000);
    const auto got = trace(tight, tight_stats);
    CHECK(tight_stats.retries > 0);
    CHECK(tight_stats.chunk_rays < opt.chunk_rays);
    CHECK(tight_stats.chunk_rays % 16 == 0);
    CHECK(tight_stats.hits == free_stats.hits);
    REQUIRE(got.size() == want.size());
    std::size_t differ = 0, first = 0;
    for (std::size_t i = 0; i < got.size(); ++i)
        if (std::memcmp(&got[i], &want[i], sizeof(bounce::Hit)) != 0 && differ++ == 0) first = i;
    INFO("first differing hit: ray " << first);
    CHECK(differ == 0);
    CHECK(budget_returned(*tight));

    // Below the smallest chunk: a device fault that names the budget.
    tight->set_alloc_budget(10'000);  // less than 1024 rays (32 kB)
    bounce::IntersectStats st;
    try {
        trace(tight, st);
        FAIL("no error");
    } catch (const Error& e) {
        INFO(e.what());
        CHECK(e.code() == Exit::device_fault);
        CHECK_THAT(e.what(),
                   Catch::Contains("the device ran out of memory intersecting 100003 rays") &&
                       Catch::Contains("BOUNCE_MAX_ALLOC_BYTES"));
    }
}

TEST_CASE("device out of memory below the smallest chunk is a device fault naming the budget",
          "[robustness][device][reflect]") {
    std::vector<float> d, n;
    random_rays(5000, bounce::test::seed(), d, n);
    std::vector<float> r(d.size());
    auto rt = own_runtime();
    rt->set_alloc_budget(10'000);  // less than one 1024-ray plane (12288 bytes)
    bounce::ReflectOptions opt;
    opt.zero_copy = false;
    bounce::Reflector reflector(rt, "f32", opt);
    try {
        reflector.reflect(d, n, r);
        FAIL("no error");
    } catch (const Error& e) {
        INFO(e.what());
        CHECK(e.code() == Exit::device_fault);
        CHECK_THAT(e.what(), Catch::Contains("the device ran out of memory") &&
                                 Catch::Contains("CL_MEM_OBJECT_ALLOCATION_FAILURE") &&
                                 Catch::Contains("BOUNCE_MAX_ALLOC_BYTES"));
    }
    CHECK(budget_returned(*rt));
}

TEST_CASE(
    "bounce reflect under BOUNCE_MAX_ALLOC_BYTES: the same bytes, or exit 4 and the old "
    "output kept",
    "[robustness][device][cli][npy]") {
    TempDir dir;
    std::vector<float> d, n;
    const std::size_t rays = 200'000;
    random_rays(rays, bounce::test::seed(), d, n);
    INFO(bounce::test::seed_text());
    bounce::write_npy_f32(dir / "d.npy", d, rays, 3);
    bounce::write_npy_f32(dir / "n.npy", n, rays, 3);
    const std::string files =
        "reflect --chunk 65536 --dirs " + dir / "d.npy" + " --normals " + dir / "n.npy" + " -o ";
    auto free_run = run(files + dir / "free.npy");
    INFO(free_run.output);
    REQUIRE(free_run.code == 0);
    auto tight = run(files + dir / "tight.npy", "BOUNCE_MAX_ALLOC_BYTES=1000000");
    INFO(tight.output);
    CHECK(tight.code == 0);
    CHECK(contains(tight.output, "the device ran out of memory"));
    CHECK(contains(tight.output, "chunk halvings"));
    CHECK(read_bytes(dir / "tight.npy") == read_bytes(dir / "free.npy"));

    // Too small for any chunk: exit 4, and the previous output stays as it was.
    const std::string previous = read_bytes(dir / "free.npy");
    auto none = run(files + dir / "free.npy", "BOUNCE_MAX_ALLOC_BYTES=10000");
    INFO(none.output);
    CHECK(none.code == 4);
    CHECK(contains(none.output, "the device ran out of memory"));
    CHECK(read_bytes(dir / "free.npy") == previous);
    CHECK(dir.entries() == std::vector<std::string>{"d.npy", "free.npy", "n.npy", "tight.npy"});

    auto bad = run("reflect --rays 10", "BOUNCE_MAX_ALLOC_BYTES=lots");
    INFO(bad.output);
    CHECK(bad.code == 3);
    CHECK(contains(bad.output, "BOUNCE_MAX_ALLOC_BYTES='lots': expected a positive number"));
}

// ---- nothing lost -------------------------------------------------------------------------------

TEST_CASE("a failed run leaves every previous output byte for byte and no temporary file",
          "[robustness][atomic][cli]") {
    TempDir dir;
    const std::vector<float> v(3 * 8, 0.5f), rays(6 * 8, 0.25f);
    bounce::write_npy_f32(dir / "d.npy", v, 8, 3);
    bounce::write_npy_f32(dir / "d4.npy", std::vector<float>(12, 0.5f), 4, 3);
    bounce::write_npy_f32(dir / "rays.npy", rays, 8, 6);
    bounce::write_exr_vectors(dir / "d.exr", "D", 4, 2, v);
    write_bytes(dir / "scene.json",
                R"({"shapes": [{"type": "sphere", "center": [0, 0, 5], "radius": 1}]})");
    fs::create_directory(dir / "kernels");
    fs::copy(BOUNCE_SOURCE_DIR "/kernels", dir.path / "kernels", fs::copy_options::recursive);
    // A syntax error in the render kernels only: the other families still build.
    std::ofstream(dir / "kernels/render.cl", std::ios::app) << "\n__kernel void oops( {\n";
    const std::string previous = "previous output: must survive";
    struct Case {
        std::string name, args, env, output;
        int code;
    };
    const std::vector<Case> cases{
        {"reflect npy: normals of another length",
         "reflect --dirs " + dir / "d.npy" + " --normals " + dir / "d4.npy" + " -o ", "", "r.npy",
         3},
        {"reflect npy: device out of memory mid-run",
         "reflect --dirs " + dir / "d.npy" + " --normals " + dir / "d.npy" + " -o ",
         "BOUNCE_MAX_ALLOC_BYTES=100", "r.npy", 4},
        {"reflect exr: missing layer",
         "reflect --dirs " + dir / "d.exr" + " --normals " + dir / "d.exr" +
             " --normal-layer Q -o ",
         "", "r.exr", 3},
        {"intersect: no such device",
         "intersect --device no-such-device --scene " + dir / "scene.json" + " --rays " +
             dir / "rays.npy" + " -o ",
         "", "h.npy", 2},
        {"render: no OpenCL platform", "render --width 8 --height 8 -o ",
         "OCL_ICD_VENDORS=" + dir / "kernels", "out.exr", 2},
        {"render: a kernel that fails to build", "render --width 8 --height 8 -o ",
         "BOUNCE_KERNEL_DIR=" + dir / "kernels", "out.exr", 4},
        {"render: over a limit", "render --width 8 --height 8 --max-pixels 63 -o ", "", "out.exr",
         3},
    };
    for (const auto& c : cases) {
        write_bytes(dir / c.output, previous);
        const auto before = dir.entries();
        auto r = run(c.args + dir / c.output, c.env);
        INFO(c.name << ": " << r.output);
        CHECK(r.code == c.code);
        CHECK(read_bytes(dir / c.output) == previous);
        CHECK(dir.entries() == before);  // no .<name>.tmp-XXXXXX left
        if (c.code == 4 && contains(c.env, "KERNEL_DIR")) {
            // The kernel file, the build options and the compiler's own lines.
            CHECK(contains(r.output, dir / "kernels/render.cl"));
            CHECK(contains(r.output, "build log"));
            CHECK(contains(r.output, "error:"));
        }
        fs::remove(dir / c.output);
    }
}

TEST_CASE("an unwritable output is an io error (exit 5) and leaves nothing",
          "[robustness][atomic][cli]") {
    TempDir dir;
    fs::create_directory(dir / "out.exr");  // a directory where the file should go
    auto r = run("render --width 8 --height 8 -o " + dir / "out.exr");
    INFO(r.output);
    CHECK(r.code == 5);
    CHECK(contains(r.output, "is a directory"));
    auto nodir = run("render --width 8 --height 8 -o " + dir / "no/such/dir/out.exr");
    INFO(nodir.output);
    CHECK(nodir.code == 5);
    CHECK(contains(nodir.output, "cannot create a temporary file"));
    auto png = run("render --width 8 --height 8 -o " + dir / "ok.exr --png " + dir / "no/x.png");
    INFO(png.output);
    CHECK(png.code == 5);
    // Every output is checked before any work: the EXR is not written either.
    CHECK(dir.entries() == std::vector<std::string>{"out.exr"});
    bounce::write_npy_f32(dir / "d.npy", std::vector<float>(3, 0.5f), 1, 3);
    bounce::write_npy_f32(dir / "r.npy", std::vector<float>(6, 0.5f), 1, 6);
    write_bytes(dir / "s.json", R"({"shapes": []})");
    auto refl = run("reflect --dirs " + dir / "d.npy" + " --normals " + dir / "d.npy" + " -o " +
                    dir / "no/r.npy");
    INFO(refl.output);
    CHECK(refl.code == 5);
    auto isect = run("intersect --scene " + dir / "s.json" + " --rays " + dir / "r.npy" + " -o " +
                     dir / "out.exr");
    INFO(isect.output);
    CHECK(isect.code == 5);
    CHECK(contains(isect.output, "is a directory"));
    CHECK(dir.entries() == std::vector<std::string>{"d.npy", "out.exr", "r.npy", "s.json"});
}

TEST_CASE("the outputs of a run: each checked before any is replaced, never one file twice",
          "[robustness][atomic][cli]") {
    TempDir dir;
    const std::string render = "render --width 8 --height 8 --spp 1 -o ";
    write_bytes(dir / "a.exr", "previous a");
    auto nodir = run(render + dir / "a.exr --png " + dir / "nodir/a.png");
    INFO(nodir.output);
    CHECK(nodir.code == 5);
    CHECK(read_bytes(dir / "a.exr") == "previous a");
    // Two outputs naming one file, through the same name, another spelling or a hard link.
    fs::create_hard_link(dir / "a.exr", dir / "link.png");
    for (const std::string& png :
         {dir / "a.exr", dir / "./a.exr", dir / "../" + dir.path.filename().string() + "/a.exr",
          dir / "link.png"}) {
        auto same = run(render + dir / "a.exr --png " + png);
        INFO(png << ": " << same.output);
        CHECK(same.code == 3);
        CHECK(contains(same.output, "name the same file"));
        CHECK(read_bytes(dir / "a.exr") == "previous a");
    }
    // An output replaces only a regular file: not a FIFO (it would block), a socket or a link. (No
    // device: a build that renamed over /dev/null would replace it for the whole machine.)
    REQUIRE(::mkfifo((dir / "fifo.npy").c_str(), 0644) == 0);
    const int sock = ::socket(AF_UNIX, SOCK_STREAM, 0);
    REQUIRE(sock >= 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, (dir / "sock.png").c_str(), sizeof addr.sun_path - 1);
    REQUIRE(::bind(sock, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0);
    ::close(sock);
    fs::create_symlink(dir / "a.exr", dir / "sym.npy");
    bounce::write_npy_f32(dir / "d.npy", std::vector<float>(3, 0.5f), 1, 3);
    bounce::write_npy_f32(dir / "r.npy", std::vector<float>(6, 0.5f), 1, 6);
    write_bytes(dir / "s.json", R"({"shapes": []})");
    const auto before = dir.entries();
    const std::string reflect = "reflect --dirs " + dir / "d.npy" + " --normals " + dir / "d.npy";
    const std::string intersect =
        "intersect --scene " + dir / "s.json" + " --rays " + dir / "r.npy";
    for (const auto& [args, expected] :
         {std::pair{reflect + " -o " + dir / "fifo.npy", "is a FIFO"},
          std::pair{intersect + " -o " + dir / "sym.npy", "is a symbolic link"},
          std::pair{render + dir / "b.exr --png " + dir / "sock.png", "is a socket"},
          std::pair{std::string("bench reflect --sizes 1e3 --json ") + dir / "fifo.npy",
                    "is a FIFO"}}) {
        auto r = run(args);
        INFO(args << ": " << r.output);
        CHECK(r.code == 5);
        CHECK(contains(r.output, expected));
    }
    CHECK(read_bytes(dir / "a.exr") == "previous a");
    CHECK(fs::is_symlink(dir / "sym.npy"));
    CHECK(dir.entries() == before);
}

TEST_CASE("OutputSet: nothing is renamed until every output is complete", "[robustness][atomic]") {
    TempDir dir;
    write_bytes(dir / "a.bin", "previous a");
    const auto write = [](const std::string& path, const std::string& text) {
        bounce::AtomicFile f(path);
        f.write(std::as_bytes(std::span(text)));
        f.commit();
    };
    try {
        bounce::OutputSet outputs({{"-o", dir / "a.bin"}, {"--png", dir / "b.bin"}});
        write(dir / "a.bin", "new a");
        CHECK(read_bytes(dir / "a.bin") == "previous a");  // written, not yet renamed
        throw Error(Exit::io, "the second output fails");
    } catch (const Error&) {
    }
    CHECK(read_bytes(dir / "a.bin") == "previous a");
    CHECK(dir.entries() == std::vector<std::string>{"a.bin"});
    {
        bounce::OutputSet outputs({{"-o", dir / "a.bin"}, {"--png", dir / "b.bin"}});
        write(dir / "a.bin", "new a");
        write(dir / "b.bin", "new b");
        outputs.commit();
    }
    CHECK(read_bytes(dir / "a.bin") == "new a");
    CHECK(read_bytes(dir / "b.bin") == "new b");
    CHECK(dir.entries() == std::vector<std::string>{"a.bin", "b.bin"});
}

// ---- interrupts ---------------------------------------------------------------------------------

TEST_CASE("SIGINT during bounce render: exit 130, how far it got, the previous output intact",
          "[robustness][interrupt][cli]") {
    TempDir dir;
    const std::string previous = "previous render: must survive";
    write_bytes(dir / "out.exr", previous);
    std::vector<std::string> args{"render", "-o", dir / "out.exr"};
    args.insert(args.end(), kLongRender.begin(), kLongRender.end());
    const Interrupted r = interrupt_after_progress(args, "render ");
    INFO(r.stderr_text);
    REQUIRE(!r.timed_out);
    REQUIRE(r.signalled);
    CHECK(r.code == 130);
    CHECK(contains(r.stderr_text, "render interrupted by SIGINT at "));
    CHECK(contains(r.stderr_text, "of 256 sample passes done"));
    CHECK(contains(r.stderr_text, "keeps its previous contents"));
    CHECK(read_bytes(dir / "out.exr") == previous);
    CHECK(dir.entries() == std::vector<std::string>{"out.exr"});
}

TEST_CASE("SIGTERM during bounce render: exit 143 and nothing written",
          "[robustness][interrupt][cli]") {
    TempDir dir;
    std::vector<std::string> args{"render", "-o", dir / "out.exr", "--png", dir / "out.png"};
    args.insert(args.end(), kLongRender.begin(), kLongRender.end());
    const Interrupted r = interrupt_after_progress(args, "render ", SIGTERM);
    INFO(r.stderr_text);
    REQUIRE(!r.timed_out);
    REQUIRE(r.signalled);
    CHECK(r.code == 143);
    CHECK(contains(r.stderr_text, "render interrupted by SIGTERM"));
    CHECK(contains(r.stderr_text, "was not written"));
    CHECK(dir.entries().empty());
}

TEST_CASE("SIGINT during bounce reflect and bounce intersect of .npy files: exit 130, no output",
          "[robustness][interrupt][cli][npy]") {
    TempDir dir;
    const std::string previous = write_long_npy_runs(dir);
    const auto before = dir.entries();
    SECTION("reflect") {
        // 16-ray chunks: 65536 of them, seconds of work on any machine.
        const Interrupted r =
            interrupt_after_progress({"reflect", "--chunk", "16", "--dirs", dir / "d.npy",
                                      "--normals", dir / "n.npy", "-o", dir / "out.npy"},
                                     "reflect ");
        INFO(r.stderr_text);
        REQUIRE(!r.timed_out);
        REQUIRE(r.signalled);
        CHECK(r.code == 130);
        CHECK(contains(r.stderr_text, "reflect interrupted by SIGINT after "));
        CHECK(contains(r.stderr_text, " of 1048576 rays ("));
        CHECK(contains(r.stderr_text, "keeps its previous contents"));
    }
    SECTION("intersect") {
        const Interrupted r =
            interrupt_after_progress({"intersect", "--chunk", "16", "--scene", dir / "scene.json",
                                      "--rays", dir / "r6.npy", "-o", dir / "out.npy"},
                                     "intersect ");
        INFO(r.stderr_text);
        REQUIRE(!r.timed_out);
        REQUIRE(r.signalled);
        CHECK(r.code == 130);
        CHECK(contains(r.stderr_text, "intersect interrupted by SIGINT after "));
        CHECK(contains(r.stderr_text, " of 262144 rays"));
    }
    CHECK(read_bytes(dir / "out.npy") == previous);
    CHECK(dir.entries() == before);
}

TEST_CASE("an .npy input truncated while it is read: exit 3 naming it, no temporary, output kept",
          "[robustness][inputs][cli][npy]") {
    // The input is mapped; pages past the new end fault (SIGBUS) when touched, in the main thread
    // (intersect converts its rays) or in an OpenCL worker (reflect reads them in place).
    TempDir dir;
    const std::string previous = write_long_npy_runs(dir);
    std::string input;
    const auto shorten = [&input] { REQUIRE(::truncate(input.c_str(), 4096) == 0); };
    Interrupted r;
    SECTION("reflect") {
        input = dir / "d.npy";
        r = interrupt_after_progress({"reflect", "--chunk", "16", "--dirs", input, "--normals",
                                      dir / "n.npy", "-o", dir / "out.npy"},
                                     "reflect ", SIGINT, std::chrono::seconds(240), shorten);
    }
    SECTION("intersect") {
        input = dir / "r6.npy";
        r = interrupt_after_progress({"intersect", "--chunk", "16", "--scene", dir / "scene.json",
                                      "--rays", input, "-o", dir / "out.npy"},
                                     "intersect ", SIGINT, std::chrono::seconds(240), shorten);
    }
    INFO(r.stderr_text);
    REQUIRE(!r.timed_out);
    REQUIRE(r.signalled);
    CHECK(r.code == 3);
    CHECK(contains(r.stderr_text, "bounce: error: " + input + ": "));
    CHECK(contains(r.stderr_text, "while it was being read"));
    CHECK(read_bytes(dir / "out.npy") == previous);
    for (const auto& e : fs::directory_iterator(dir.path))
        CHECK(e.path().filename().string().find(".tmp-") == std::string::npos);
}

TEST_CASE("an .npy input changed within its last page while read: exit 3, the output kept",
          "[robustness][inputs][npy]") {
    // Shortened by less than a page, a mapping reads zeros instead of faulting; the size is
    // compared again after the pass.
    TempDir dir;
    std::vector<float> d(3 * 1000, 1.0f);
    bounce::write_npy_f32(dir / "d.npy", d, 1000, 3);
    bounce::MappedNpy npy = bounce::open_npy_f32(dir / "d.npy", 3);
    npy.require_unchanged();
    REQUIRE(::truncate((dir / "d.npy").c_str(), 128 + 4 * 2990) == 0);
    bounce::test::require_bad_input([&] { npy.require_unchanged(); },
                                    {dir / "d.npy", "changed while it was being read",
                                     "it had 12128 bytes when opened and has 12088 now"});
}

TEST_CASE("a FIFO or a device named as any input is refused at once: exit 3 naming it",
          "[robustness][inputs][cli]") {
    // Each run is bounded: without the check, opening a FIFO blocks until a writer comes.
    TempDir dir;
    for (const char* f : {"f.npy", "f.exr", "f.json", "f.obj"})
        REQUIRE(::mkfifo((dir / f).c_str(), 0600) == 0);
    std::vector<float> d(3 * 16, 0.5f), r6(6 * 16, 0.5f);
    bounce::write_npy_f32(dir / "n.npy", d, 16, 3);
    bounce::write_npy_f32(dir / "r6.npy", r6, 16, 6);
    write_bytes(dir / "s.json",
                R"({"shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 0.5}]})");
    write_bytes(dir / "m.json", R"({"shapes": [{"type": "mesh", "obj": "f.obj"}]})");
    write_bytes(dir / "env.json", R"({"camera": {"position": [0, 0, 0], "look_at": [0, 0, -1]},
                                      "background": {"type": "envmap", "exr": "f.exr"},
                                      "shapes": []})");
    fs::create_symlink("/dev/zero", dir.path / "zero.npy");
    write_bytes(dir / "out.npy", "previous");
    struct Case {
        std::string args, message;
    };
    const std::string fifo = ": is a FIFO, not a regular file; expected ";
    const std::vector<Case> cases{
        {"reflect --dirs " + dir / "f.npy" + " --normals " + dir / "n.npy" + " -o " +
             dir / "out.npy",
         dir / "f.npy" + fifo + "a .npy file"},
        {"reflect --dirs " + dir / "n.npy" + " --normals " + dir / "f.npy" + " -o " +
             dir / "out.npy",
         dir / "f.npy" + fifo + "a .npy file"},
        {"reflect --dirs " + dir / "f.exr" + " --normals " + dir / "f.exr" + " -o " +
             dir / "out.exr",
         dir / "f.exr" + fifo + "an OpenEXR file"},
        {"intersect --scene " + dir / "s.json" + " --rays " + dir / "f.npy" + " -o " +
             dir / "out.npy",
         dir / "f.npy" + fifo + "a .npy file"},
        {"intersect --scene " + dir / "f.json" + " --rays " + dir / "r6.npy",
         dir / "f.json" + fifo + "a JSON scene file"},
        {"intersect --scene " + dir / "m.json" + " --rays " + dir / "r6.npy",
         dir / "f.obj" + fifo + "a Wavefront OBJ file"},
        {"render " + dir / "f.json" + " -o " + dir / "out.exr",
         dir / "f.json" + fifo + "a JSON scene file"},
        {"render " + dir / "env.json" + " -o " + dir / "out.exr",
         "background.exr could not be read as an RGB environment map: " + dir / "f.exr" + fifo +
             "an OpenEXR file"},
        {"intersect --scene " + dir / "s.json" + " --rays " + dir / "zero.npy",
         dir / "zero.npy: is a character device, not a regular file; expected a .npy file"},
    };
    for (const auto& c : cases) {
        const auto r = run(c.args, "timeout -s KILL 60");
        INFO(c.args << ": " << r.output);
        CHECK(r.code == 3);
        CHECK(contains(r.output, c.message));
    }
    CHECK(read_bytes(dir / "out.npy") == "previous");
    CHECK(!fs::exists(dir / "out.exr"));
}

// ---- inputs that other tests do not reach ------------------------------------------------------

TEST_CASE("NaN and Inf in ray files: counted non-finite, NaN out, exit 0",
          "[robustness][nan][cli]") {
    TempDir dir;
    const float nan = std::numeric_limits<float>::quiet_NaN(),
                inf = std::numeric_limits<float>::infinity();
    // Ray 0 is finite, ray 1 has a NaN direction, ray 2 an infinite normal.
    const std::vector<float> d{1, -1, 0, nan, 0, 0, 1, -1, 0}, n{0, 1, 0, 0, 1, 0, 0, inf, 0};
    bounce::write_npy_f32(dir / "d.npy", d, 3, 3);
    bounce::write_npy_f32(dir / "n.npy", n, 3, 3);
    bounce::write_exr_vectors(dir / "d.exr", "D", 3, 1, d);
    bounce::write_exr_vectors(dir / "n.exr", "N", 3, 1, n);
    for (const std::string ext : {"npy", "exr"}) {
        auto r = run("reflect --dirs " + dir / ("d." + ext) + " --normals " + dir / ("n." + ext) +
                     " -o " + dir / ("r." + ext));
        INFO(ext << ": " << r.output);
        CHECK(r.code == 0);
        CHECK(contains(r.output, "non-finite rays: 2"));
        std::vector<float> out;
        if (ext == "npy") {
            const bounce::MappedNpy m = bounce::open_npy_f32(dir / "r.npy", 3);
            out.assign(m.floats().begin(), m.floats().end());
        } else {
            out = bounce::read_exr_vectors(dir / "r.exr", "R").xyz;
        }
        REQUIRE(out.size() == 9);
        CHECK((out[0] == 1 && out[1] == 1 && out[2] == 0));
        for (int ray = 1; ray < 3; ++ray) {
            INFO("ray " << ray);
            CHECK(!(std::isfinite(out[3 * ray]) && std::isfinite(out[3 * ray + 1]) &&
                    std::isfinite(out[3 * ray + 2])));
        }
    }
    // Intersect: a ray with a NaN origin and one with an infinite direction miss; the call returns.
    const std::vector<float> rays{0, 0, 0, 0, 0, 1, nan, 0, 0, 0, 0, 1, 0, 0, 0, inf, 0, 1};
    bounce::write_npy_f32(dir / "rays.npy", rays, 3, 6);
    write_bytes(dir / "scene.json",
                R"({"shapes": [{"type": "sphere", "center": [0, 0, 5], "radius": 1}]})");
    auto r = run("intersect --scene " + dir / "scene.json" + " --rays " + dir / "rays.npy" +
                 " -o " + dir / "h.npy");
    INFO(r.output);
    CHECK(r.code == 0);
    CHECK(contains(r.output, "hits: 1 of 3"));
}

TEST_CASE("bad command-line arguments: exit 3 naming the option, nothing written",
          "[robustness][cli][args]") {
    TempDir dir;
    struct Case {
        std::string args, must_mention;
    };
    const std::vector<Case> cases{
        {"render --width -5 -o " + dir / "o.exr", "--width"},
        {"render --width 0 -o " + dir / "o.exr", "--width"},
        {"render --width 20000 -o " + dir / "o.exr", "--width"},
        {"render --spp 0 -o " + dir / "o.exr", "--spp"},
        {"render --max-depth -1 -o " + dir / "o.exr", "--max-depth"},
        {"render --width nan -o " + dir / "o.exr", "--width"},
        {"render --max-pixels 0 -o " + dir / "o.exr", "--max-pixels"},
        {"render --max-buffer-mb -1 -o " + dir / "o.exr", "--max-buffer-mb"},
        {"render --max-depth-limit 1001 -o " + dir / "o.exr", "--max-depth-limit"},
        {"render --exposure inf -o " + dir / "o.exr", "--exposure"},
        {"render --exposure nan -o " + dir / "o.exr", "--exposure: a finite number is expected"},
        {"render --exposure -nan -o " + dir / "o.exr", "--exposure: a finite number is expected"},
        // Unsigned options: CLI11 alone would read -1 as 2^64 - 1.
        {"render --seed -1 -o " + dir / "o.exr", "--seed: a non-negative integer is expected"},
        {"reflect --seed -1", "--seed: a non-negative integer is expected, got -1"},
        {"check --seed -1", "--seed: a non-negative integer is expected"},
        {"bench intersect --seed -1", "--seed: a non-negative integer is expected"},
        {"bench render --seed -1", "--seed: a non-negative integer is expected"},
        {"bench reflect --seed -1", "--seed: a non-negative integer is expected"},
        {"reflect --chunk -1", "--chunk"},
        {"intersect --scene s.json --rays r.npy --chunk -1", "--chunk"},
        {"render --max-triangles -1 -o " + dir / "o.exr", "--max-triangles"},
        {"render", "--output"},
        {"reflect --rays -1", "--rays must be between 1 and 1e9"},
        {"reflect --rays nan", "--rays must be between 1 and 1e9"},
        {"reflect --rays 1e12", "--rays must be between 1 and 1e9"},
        {"reflect --chunk 0", "--chunk"},
        {"reflect --dirs " + dir / "d.npy", "go together"},
        {"intersect --rays " + dir / "r.npy", "--scene"},
        {"intersect --scene s.json --rays r.npy --chunk 0", "--chunk"},
        {"intersect --scene s.json --rays r.npy --chunk 15", "--chunk"},
        {"reflect --no-such-option", "--no-such-option"},
        {"no-such-command", "A subcommand is required"},
    };
    for (const auto& c : cases) {
        auto r = run(c.args);
        INFO(c.args << ": " << r.output);
        CHECK(r.code == 3);
        CHECK(contains(r.output, c.must_mention));
    }
    CHECK(dir.entries().empty());
    auto help = run("render --help");
    CHECK(help.code == 0);
    CHECK(contains(help.output, "--max-buffer-mb"));
}

TEST_CASE("environment maps: missing, NaN texels, not RGB: exit 3 naming background.exr",
          "[robustness][render][cli]") {
    TempDir dir;
    bounce::RenderImage im;
    im.width = 4, im.height = 2;
    im.rgb.assign(3 * 8, 0.5f);
    im.rgb[5] = std::numeric_limits<float>::quiet_NaN();
    bounce::write_render_exr(dir / "nan.exr", im, bounce::ExrPixel::float32, false);
    im.rgb[5] = std::numeric_limits<float>::infinity();
    bounce::write_render_exr(dir / "inf.exr", im, bounce::ExrPixel::float32, false);
    bounce::write_exr_vectors(dir / "xyz.exr", "", 4, 2, std::vector<float>(24, 0.5f));
    im.width = 1, im.height = 2;
    im.rgb.assign(3 * 2, 0.5f);
    bounce::write_render_exr(dir / "tiny.exr", im, bounce::ExrPixel::float32, false);
    write_bytes(dir / "empty.exr", "");
    write_bytes(dir / "cut.exr", read_bytes(dir / "nan.exr").substr(0, 200));
    struct Case {
        std::string map, must_mention;
    };
    const std::vector<Case> cases{
        {"none.exr", "which is not a readable file"},
        {"empty.exr", "could not be read as an RGB environment map"},
        {"cut.exr", "could not be read as an RGB environment map"},
        {"nan.exr", "holds a texel that is negative, Inf or NaN"},
        {"inf.exr", "holds a texel that is negative, Inf or NaN"},
        {"xyz.exr", "could not be read as an RGB environment map"},
        {"tiny.exr", "must be at least 2 x 2 texels, got 1 x 2"},
    };
    for (const auto& c : cases) {
        write_bytes(dir / "env.json",
                    R"({"camera": {"position": [0, 0, 0], "look_at": [0, 0, -1]},
                        "background": {"type": "envmap", "exr": ")" +
                        c.map + R"("},
                        "shapes": []})");
        auto r = run("render " + dir / "env.json" + " -o " + dir / "out.exr");
        INFO(c.map << ": " << r.output);
        CHECK(r.code == 3);
        CHECK(contains(r.output, "env.json: background.exr"));
        CHECK(contains(r.output, c.must_mention));
        CHECK(!fs::exists(dir / "out.exr"));
    }
}

TEST_CASE("empty and truncated input files, EXR pairs of two sizes: exit 3 naming the file",
          "[robustness][cli][empty]") {
    TempDir dir;
    for (const std::string name : {"e.npy", "e.exr", "e.json", "e.obj"})
        write_bytes(dir / name, "");
    bounce::write_npy_f32(dir / "r.npy", std::vector<float>(6, 0.5f), 1, 6);
    write_bytes(dir / "m.json", R"({"shapes": [{"type": "mesh", "obj": "e.obj"}]})");
    write_bytes(dir / "t.json", R"({"shapes": [{"type": "sphere", "center": [0, 0)");
    write_bytes(dir / "t.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\nv 0 0");
    write_bytes(dir / "tm.json", R"({"shapes": [{"type": "mesh", "obj": "t.obj"}]})");
    bounce::write_exr_vectors(dir / "d42.exr", "D", 4, 2, std::vector<float>(24, 0.5f));
    bounce::write_exr_vectors(dir / "n24.exr", "N", 2, 4, std::vector<float>(24, 0.5f));
    const std::vector<std::pair<std::string, std::string>> cases{
        {"reflect --dirs " + dir / "e.npy" + " --normals " + dir / "e.npy" + " -o " + dir / "o.npy",
         "e.npy: file is empty"},
        {"reflect --dirs " + dir / "e.exr" + " --normals " + dir / "e.exr" + " -o " + dir / "o.exr",
         "e.exr: damaged or unreadable OpenEXR file"},
        {"intersect --scene " + dir / "e.json" + " --rays " + dir / "r.npy",
         "e.json:1:1: malformed JSON"},
        {"intersect --scene " + dir / "m.json" + " --rays " + dir / "r.npy", "e.obj: no faces"},
        {"render " + dir / "e.json" + " -o " + dir / "o.exr", "e.json:1:1: malformed JSON"},
        {"intersect --scene " + dir / "t.json" + " --rays " + dir / "r.npy", "t.json:1:"},
        {"intersect --scene " + dir / "tm.json" + " --rays " + dir / "r.npy",
         "t.obj:5: a vertex needs 3 coordinates, got 2"},
        {"reflect --dirs " + dir / "d42.exr" + " --normals " + dir / "n24.exr" + " -o " +
             dir / "o.exr",
         "n24.exr is 2x4 but --dirs " + dir / "d42.exr" + " is 4x2; expected the same size"},
    };
    for (const auto& [args, must] : cases) {
        auto r = run(args);
        INFO(args << ": " << r.output);
        CHECK(r.code == 3);
        CHECK(contains(r.output, must));
    }
    CHECK(!fs::exists(dir / "o.npy"));
    CHECK(!fs::exists(dir / "o.exr"));
}

TEST_CASE("a broken intersect kernel: exit 4 naming intersect.cl, the previous hits kept",
          "[robustness][device][cli]") {
    TempDir dir;
    fs::create_directory(dir / "kernels");
    fs::copy(BOUNCE_SOURCE_DIR "/kernels", dir.path / "kernels", fs::copy_options::recursive);
    std::ofstream(dir / "kernels/intersect.cl", std::ios::app) << "\nthis is not OpenCL C;\n";
    bounce::write_npy_f32(dir / "r.npy", std::vector<float>(6, 0.5f), 1, 6);
    write_bytes(dir / "s.json",
                R"({"shapes": [{"type": "sphere", "center": [0, 0, 5], "radius": 1}]})");
    write_bytes(dir / "h.npy", "previous hits");
    auto r = run(
        "intersect --scene " + dir / "s.json" + " --rays " + dir / "r.npy" + " -o " + dir / "h.npy",
        "BOUNCE_KERNEL_DIR=" + dir / "kernels");
    INFO(r.output);
    CHECK(r.code == 4);
    CHECK(contains(r.output, "kernel build failed: " + dir / "kernels/intersect.cl"));
    CHECK(contains(r.output, "build log"));
    CHECK(contains(r.output, "error:"));
    CHECK(read_bytes(dir / "h.npy") == "previous hits");
    auto missing = run("intersect --scene " + dir / "s.json" + " --rays " + dir / "r.npy",
                       "BOUNCE_KERNEL_DIR=" + dir / "nowhere");
    INFO(missing.output);
    CHECK(missing.code == 4);
    CHECK(contains(missing.output, "cannot read kernel file " + dir / "nowhere/intersect.cl"));
}

TEST_CASE("bench --json and --plot: an unwritable file is exit 5, a writable one appears whole",
          "[robustness][atomic][cli][bench]") {
    TempDir dir;
    const std::string quick =
        "bench reflect --sizes 1e3 --variant f32 --layout aos --no-peers "
        "--target-time 0.01 --accuracy-rays 4096";
    auto bad = run(quick + " --json " + dir / "no/b.json");
    INFO(bad.output);
    CHECK(bad.code == 5);
    CHECK(contains(bad.output, dir / "no/b.json"));
    write_bytes(dir / "b.json", "previous");
    write_bytes(dir / "b.svg", "previous");
    auto ok = run(quick + " --json " + dir / "b.json" + " --plot " + dir / "b.svg");
    INFO(ok.output);
    CHECK(ok.code == 0);
    CHECK(read_bytes(dir / "b.json").substr(0, 1) == "{");
    CHECK(contains(read_bytes(dir / "b.svg"), "<svg"));
    CHECK(dir.entries() == std::vector<std::string>{"b.json", "b.svg"});
}

TEST_CASE("an EXR whose data window has a negative size is refused naming the file",
          "[robustness][exr]") {
    TempDir dir;
    bounce::write_exr_vectors(dir / "v.exr", "D", 4, 4, std::vector<float>(48, 0.5f));
    std::string bytes = read_bytes(dir / "v.exr");
    const std::string key = std::string("dataWindow\0box2i\0", 17);
    const auto at = bytes.find(key);
    REQUIRE(at != std::string::npos);
    for (const std::array<std::int32_t, 4> box :
         {std::array<std::int32_t, 4>{0, 0, -5, 3}, std::array<std::int32_t, 4>{0, 3, 3, -2},
          std::array<std::int32_t, 4>{10, 10, 3, 3}}) {
        std::memcpy(&bytes[at + key.size() + 4], box.data(), sizeof box);
        write_bytes(dir / "neg.exr", bytes);
        INFO("data window (" << box[0] << ", " << box[1] << ") - (" << box[2] << ", " << box[3]
                             << ")");
        try {
            bounce::read_exr_vectors(dir / "neg.exr", "D");
            FAIL("no error");
        } catch (const Error& e) {
            INFO(e.what());
            CHECK(e.code() == Exit::bad_input);
            CHECK_THAT(e.what(), Catch::StartsWith(dir / "neg.exr: "));
        }
    }
}

// ---- signals ------------------------------------------------------------------------------------

namespace {

// d.npy and n.npy of `rays` seeded rays and a previous out.npy in `dir`; returns out.npy's bytes.
std::string reflect_files(const TempDir& dir, std::size_t rays) {
    std::vector<float> d, n;
    random_rays(rays, bounce::test::seed(), d, n);
    bounce::write_npy_f32(dir / "d.npy", d, rays, 3);
    bounce::write_npy_f32(dir / "n.npy", n, rays, 3);
    const std::string previous = "previous output: must survive";
    write_bytes(dir / "out.npy", previous);
    return previous;
}

}  // namespace

TEST_CASE("a signal during the kernel build: exit 128 + N, the previous output intact",
          "[robustness][interrupt][cli][npy]") {
    // PoCL's compiler (LLVM) writes temporary files into the kernel cache and would delete them
    // from a signal handler of its own; the signal is sent as the first of them appears in a
    // fresh cache directory, or 100 ms after bounce reached main() if none is seen.
    TempDir dir;
    const std::string previous = reflect_files(dir, 4096);
    const auto before = dir.entries();
    for (const int sig : {SIGINT, SIGTERM}) {
        TempDir cache;
        const std::string cache_dir = cache.path.string();
        std::chrono::steady_clock::time_point in_main{};
        const Interrupted r = signal_when(
            {"reflect", "--dirs", dir / "d.npy", "--normals", dir / "n.npy", "-o", dir / "out.npy"},
            {"POCL_CACHE_DIR=" + cache_dir}, sig, [&](pid_t pid, const std::string&) {
                if (in_main == std::chrono::steady_clock::time_point{}) {
                    if (took_sigint(pid)) in_main = std::chrono::steady_clock::now();
                    return false;
                }
                std::error_code ec;
                for (const auto& e : fs::directory_iterator(cache_dir, ec))
                    if (e.path().extension() == ".tmp") return true;
                return std::chrono::steady_clock::now() - in_main > std::chrono::milliseconds(100);
            });
        INFO(sig << ": " << r.stderr_text);
        REQUIRE(!r.timed_out);
        REQUIRE(r.signalled);
        CHECK(r.code == 128 + sig);
        CHECK(!contains(r.stderr_text, "kernel build failed"));
        CHECK(read_bytes(dir / "out.npy") == previous);
        CHECK(dir.entries() == before);
    }
}

TEST_CASE("SIGHUP, SIGQUIT and SIGPIPE stop a run as SIGINT does: exit 128 + N, no output",
          "[robustness][interrupt][cli][npy]") {
    TempDir dir;
    const std::string previous = reflect_files(dir, 1 << 18);
    const auto before = dir.entries();
    for (const auto& [sig, name] : {std::pair{SIGHUP, "SIGHUP"}, std::pair{SIGQUIT, "SIGQUIT"},
                                    std::pair{SIGPIPE, "SIGPIPE"}}) {
        // 16-ray chunks: 16384 of them, seconds of work on any machine.
        const Interrupted r =
            interrupt_after_progress({"reflect", "--chunk", "16", "--dirs", dir / "d.npy",
                                      "--normals", dir / "n.npy", "-o", dir / "out.npy"},
                                     "reflect ", sig);
        INFO(name << ": " << r.stderr_text);
        REQUIRE(!r.timed_out);
        REQUIRE(r.signalled);
        CHECK(r.code == 128 + sig);
        CHECK(contains(r.stderr_text, std::string("reflect interrupted by ") + name + " after "));
        CHECK(read_bytes(dir / "out.npy") == previous);
        CHECK(dir.entries() == before);
    }
}

TEST_CASE("a kernel cache PoCL cannot write is named, not taken for a missing PoCL or a bad kernel",
          "[robustness][device][cli]") {
    TempDir dir;
    write_bytes(dir / "file", "not a directory");
    // PoCL then refuses to load at all (as with a read-only $HOME) ...
    auto platform = run("devices", "POCL_CACHE_DIR=" + dir / "file/kcache");
    INFO(platform.output);
    CHECK(platform.code == 2);
    CHECK(contains(platform.output, "PoCL cannot write its kernel cache " + dir / "file/kcache"));
    CHECK(contains(platform.output, "set POCL_CACHE_DIR to a writable directory"));
    CHECK(!contains(platform.output, "apt-get install"));
    // ... or fails every build with an empty log.
    auto build = run("reflect --rays 1000", "POCL_CACHE_DIR=" + dir / "file");
    INFO(build.output);
    CHECK(build.code == 4);
    CHECK(contains(build.output, "PoCL cannot write its kernel cache " + dir / "file" +
                                     ": it is not a directory"));
}
