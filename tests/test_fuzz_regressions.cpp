// The fuzzers' findings, replayed in the normal build: every input kept under
// tests/fuzz/regressions/<target>/ (and every seed of tests/fuzz/corpus/<target>/) goes through the
// same entry function as the libFuzzer program (tests/fuzz/entries.hpp), which requires that the
// reader either accepts it or refuses it with bounce::Error(Exit::bad_input) naming the file.
#include <malloc.h>

#include <algorithm>
#include <atomic>
#include <catch2/catch.hpp>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <new>
#include <string>
#include <vector>

#include "fuzz/entries.hpp"
#include "support.hpp"  // BOUNCE_TEST_ASAN

// The heap this process holds, and its peak, so that the out-of-memory findings are kept as tests
// that fail when a reader allocates by what a header claims, not only under a fuzzer's memory
// limit. OpenEXR's own allocations count too. Under AddressSanitizer its allocator hooks count
// (replacing operator new there trips its new/free pairing check); otherwise a replaced global
// operator new and delete.
namespace {
// Signed: blocks allocated before the hooks were installed are subtracted when freed.
std::atomic<long long> g_live{0}, g_peak{0};
void count_alloc(std::size_t n) {
    const long long live = g_live += (long long)(n);
    for (long long peak = g_peak; live > peak && !g_peak.compare_exchange_weak(peak, live);) {
    }
}
}  // namespace

#ifdef BOUNCE_TEST_ASAN
// From the sanitizer runtime (clang's sanitizer/allocator_interface.h, which GCC does not ship).
extern "C" {
int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*,
                                                                  std::size_t),
                                              void (*free_hook)(const volatile void*));
std::size_t __sanitizer_get_allocated_size(const volatile void* p);
}
namespace {
void on_malloc(const volatile void*, std::size_t n) { count_alloc(n); }
void on_free(const volatile void* p) { g_live -= (long long)(__sanitizer_get_allocated_size(p)); }
[[maybe_unused]] const int g_hooks = __sanitizer_install_malloc_and_free_hooks(on_malloc, on_free);
}  // namespace
#else
void* operator new(std::size_t n) {
    void* p = std::malloc(n ? n : 1);
    if (!p) throw std::bad_alloc();
    count_alloc(malloc_usable_size(p));
    return p;
}
void operator delete(void* p) noexcept {
    if (!p) return;
    g_live -= (long long)(malloc_usable_size(p));
    std::free(p);
}
void operator delete(void* p, std::size_t) noexcept { operator delete(p); }
#endif

namespace {

namespace fs = std::filesystem;

// The most heap one replay may add. Without their fixes, the kept OOM inputs make OpenEXR's C++
// reader allocate 1.9 GB (int-size-hides-string-1.9GB.exr, 380 bytes) and 5.1 GB
// (oom-huge-tiles.exr, 525 bytes); every kept input and seed needs under 12 MiB with them (the
// most under ASan, whose allocator hooks count requested bytes).
constexpr long long kMaxReplayHeap = 64ll << 20;
using bounce::fuzz::Target;

const Target kTargets[] = {Target::scene, Target::obj, Target::exr_vectors, Target::exr_envmap,
                           Target::npy};

std::vector<std::uint8_t> read_bytes(const fs::path& file) {
    std::ifstream in(file, std::ios::binary);
    REQUIRE(in);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// The files of tests/fuzz/<kind>/<target>/, sorted, so that a failure names the same file each run.
std::vector<fs::path> inputs(const char* kind, Target t) {
    const fs::path dir =
        fs::path(BOUNCE_SOURCE_DIR) / "tests/fuzz" / kind / bounce::fuzz::target_name(t);
    std::vector<fs::path> files;
    if (fs::is_directory(dir))
        for (const auto& e : fs::directory_iterator(dir))
            if (e.is_regular_file()) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    return files;
}

bounce::fuzz::Outcome replay(Target t, const fs::path& file) {
    INFO("target " << bounce::fuzz::target_name(t) << ", input " << file.string());
    const auto bytes = read_bytes(file);
    const long long before = g_live;
    g_peak = before;
    auto outcome = bounce::fuzz::run_one(t, bytes);
    const long long added = g_peak - before;
    CHECK(outcome.breach == "");
    INFO("peak heap added by the replay: " << added << " bytes");
    CHECK(added <= kMaxReplayHeap);
    return outcome;
}

}  // namespace

TEST_CASE("every kept fuzz finding is refused with a clear error, or read", "[fuzz]") {
    std::size_t replayed = 0;
    for (Target t : kTargets)
        for (const auto& file : inputs("regressions", t)) {
            replay(t, file);
            ++replayed;
        }
    // The findings are what this test exists for: an empty or misplaced directory is a failure.
    CHECK(replayed > 0);
}

TEST_CASE("every fuzz seed keeps the readers' error contract", "[fuzz]") {
    for (Target t : kTargets) {
        const auto files = inputs("corpus", t);
        CHECK(!files.empty());
        for (const auto& file : files) replay(t, file);
    }
}

TEST_CASE("the fuzz entries reach the readers: good seeds load, damaged ones are refused",
          "[fuzz]") {
    const fs::path corpus = fs::path(BOUNCE_SOURCE_DIR) / "tests/fuzz/corpus";
    // One seed per target that the reader must accept, so that an entry which stopped calling its
    // reader (or a scratch directory without the scene's meshes) cannot pass unnoticed.
    const std::pair<Target, const char*> good[] = {
        {Target::scene, "scene/default.json"},
        {Target::scene, "scene/mesh.json"},
        {Target::scene, "scene/chrome.json"},  // its envmap is the staged sky.exr
        {Target::scene, "scene/shapes-only.json"},
        {Target::obj, "obj/quad-vt-vn-negative.obj"},
        {Target::obj, "obj/bom-underflow.obj"},  // a byte order mark, a coordinate of 1e-400
        {Target::scene, "scene/bom-sphere.json"},
        {Target::exr_vectors, "exr_vectors/d-3x2-float-zip.exr"},
        {Target::exr_vectors, "exr_vectors/xyz-2x2-float-none.exr"},
        {Target::exr_envmap, "exr_envmap/rgb-4x2-half.exr"},
        {Target::npy, "npy/f4-2x3.npy"},
    };
    for (const auto& [t, name] : good) CHECK(replay(t, corpus / name).accepted);

    // The same bytes cut short are refused, within the contract.
    for (const auto& [t, name] : good) {
        auto bytes = read_bytes(corpus / name);
        bytes.resize(bytes.size() / 2);
        INFO("target " << bounce::fuzz::target_name(t) << ", first half of " << name);
        const auto outcome = bounce::fuzz::run_one(t, bytes);
        CHECK(!outcome.accepted);
        CHECK(outcome.breach == "");
    }
}
