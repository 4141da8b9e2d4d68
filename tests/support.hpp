// Helpers shared by the tests: the seed every random test prints, and the runtime they share.
#pragma once

#include <stdlib.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include "bounce/runtime.hpp"

namespace bounce::test {

// The seed of random tests: $BOUNCE_TEST_SEED when set, else a fixed default, so that every run is
// reproducible and a failure can be replayed with the seed it printed.
inline std::uint64_t seed() {
    if (const char* s = std::getenv("BOUNCE_TEST_SEED"); s && *s)
        return std::strtoull(s, nullptr, 0);
    return 0x5eed'b0a1'ce00'0001ULL;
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

}  // namespace bounce::test
