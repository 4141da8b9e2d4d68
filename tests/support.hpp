// Helpers shared by the tests: the seed every random test prints, the runtime they share, temporary
// directories, the check of a bad-input error, and running the CLI.
#pragma once

#include <stdlib.h>
#include <sys/wait.h>

#include <algorithm>
#include <cinttypes>
#include <cstdio>
#include <catch2/catch.hpp>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include "bounce/core/error.hpp"
#include "bounce/core/runtime.hpp"

// BOUNCE_TEST_ASAN: defined where this translation unit (and so the whole BOUNCE_SANITIZE build,
// the CLI the tests run included) is built with AddressSanitizer.
#if defined(__SANITIZE_ADDRESS__)
#define BOUNCE_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define BOUNCE_TEST_ASAN 1
#endif
#endif

namespace bounce::test {

// Whether the processes under test run under AddressSanitizer, whose shadow memory (1/8 of the
// address space reserved up front, and of every page touched) makes resident-memory figures and
// address-space limits meaningless: the tests of those skip there with this reason.
#ifdef BOUNCE_TEST_ASAN
inline constexpr bool kUnderAsan = true;
#else
inline constexpr bool kUnderAsan = false;
#endif
inline constexpr const char* kAsanSkip =
    "skipped under AddressSanitizer: its shadow memory reserves terabytes of address space and "
    "adds to every resident page";

// The seed of random tests: $BOUNCE_TEST_SEED when set, else a fixed default, so that every run is
// reproducible and a failure can be replayed with the seed it printed.
inline std::uint64_t seed() {
    if (const char* s = std::getenv("BOUNCE_TEST_SEED"); s && *s)
        return std::strtoull(s, nullptr, 0);
    return 0x5eed'b0a1'ce00'0001ULL;
}

// What a failing random test prints so that it can be replayed.
inline std::string seed_text() {
    char buf[128];
    std::snprintf(buf, sizeof buf, "seed 0x%016" PRIx64 " (replay: BOUNCE_TEST_SEED=0x%016" PRIx64 ")",
                  seed(), seed());
    return buf;
}

// The device under test: $BOUNCE_DEVICE, or the first CPU device; opened once per process.
inline std::shared_ptr<Runtime> runtime() {
    static std::shared_ptr<Runtime> rt = Runtime::open();
    return rt;
}

// ../shared beside the project, or "" when it is absent (tests that need it then SKIP with the
// reason).
inline std::filesystem::path shared_dir() {
    std::filesystem::path p = BOUNCE_SHARED_DIR;
    return std::filesystem::is_directory(p) ? p : std::filesystem::path();
}

// A fresh directory under /tmp for one test, removed with everything in it. `dir / "name"` is the
// path of a file in it, as a string so that it also splices into command lines.
struct TempDir {
    std::filesystem::path path;
    TempDir() {
        char tmpl[] = "/tmp/bounce-test-XXXXXX";
        REQUIRE(mkdtemp(tmpl));
        path = tmpl;
    }
    ~TempDir() {
        std::error_code ec;
        std::filesystem::remove_all(path, ec);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    std::string operator/(const std::string& name) const { return (path / name).string(); }
    // The names of the entries, sorted: what a test checks to see that nothing was left behind.
    std::vector<std::string> entries() const {
        std::vector<std::string> names;
        for (const auto& e : std::filesystem::directory_iterator(path))
            names.push_back(e.path().filename().string());
        std::sort(names.begin(), names.end());
        return names;
    }
};

// Calls `f`, which must throw an Error of `code` whose message holds every one of `parts`.
template <class F>
void require_error(F&& f, Exit code, const std::vector<std::string>& parts) {
    try {
        f();
        FAIL("no error thrown");
    } catch (const Error& e) {
        INFO("message: " << e.what());
        CHECK(e.code() == code);
        for (const auto& p : parts) CHECK_THAT(e.what(), Catch::Contains(p));
    }
}
// The same for Error(Exit::bad_input).
template <class F>
void require_bad_input(F&& f, const std::vector<std::string>& parts) {
    require_error(f, Exit::bad_input, parts);
}

#ifdef BOUNCE_CLI
// What `bounce` printed and its exit code (-1 when it did not exit normally).
struct CliResult {
    int code = -1;
    std::string output;  // stdout and stderr together
};

// Runs `bounce <args>` (the program of this build: BOUNCE_CLI) with `env` prefixed (VAR=value ...),
// through the shell, as a user would.
inline CliResult run(const std::string& args, const std::string& env = "") {
    const std::string cmd = env + " '" BOUNCE_CLI "' " + args + " 2>&1";
    CliResult r;
    FILE* p = popen(cmd.c_str(), "r");
    REQUIRE(p);
    char buf[4096];
    while (std::size_t n = std::fread(buf, 1, sizeof buf, p)) r.output.append(buf, n);
    const int status = pclose(p);
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return r;
}
#endif

}  // namespace bounce::test
