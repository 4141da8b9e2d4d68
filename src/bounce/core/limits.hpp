// Limits against exhaustion: the largest image, the largest buffer held in memory, the deepest
// mirror recursion and the most triangles. One struct, filled by the CLI's shared options
// (--max-pixels, --max-buffer-mb, --max-depth-limit, --max-triangles; src/cli/limits_options.cpp)
// and read by every reader before it allocates, so that a forged or mistaken input gets an error
// naming the limit, the value asked for and how to raise it, instead of exhausting the machine.
// docs/ROBUSTNESS.md lists where each limit applies.
#pragma once

#include <sys/resource.h>

#include <cstdint>
#include <cstdio>
#include <string>
#include <string_view>

#include "bounce/core/error.hpp"

namespace bounce {

struct ResourceLimits {
    // Pixels of an image read (EXR ray buffers, environment maps) or rendered: 2^28 (16384 x
    // 16384, 3 GiB of float vectors). A render has its own ceiling below it, kMaxRenderPixels.
    std::uint64_t max_pixels = std::uint64_t(1) << 28;
    // Bytes one command may hold in host memory for a decoded image, a render's image and
    // wavefront buffers, a generated ray buffer, or the text of a scene or mesh file. Memory-mapped
    // .npy buffers stream through in bounded blocks and do not count.
    std::uint64_t max_buffer_bytes = std::uint64_t(4) << 30;
    // Mirror bounces of a render (`--max-depth`); the renderer's own ceiling is 1000.
    int max_depth = 100;
    // Triangles of all meshes of a scene together.
    std::uint64_t max_triangles = 50'000'000;

    // A parsed JSON document takes many times its text in memory (a 16-byte node per value plus
    // the containers' overhead), so a scene file may hold a 64th of the buffer limit: 64 MiB at
    // the default.
    std::uint64_t max_json_bytes() const { return max_buffer_bytes / 64; }
    // An OBJ file is held as text while tinyobjloader parses it into arrays of about half its
    // size: half the buffer limit each.
    std::uint64_t max_obj_bytes() const { return max_buffer_bytes / 2; }
};

// The host memory that reading an OBJ file takes at its peak: its text, tinyobjloader's records of
// each face while it parses (a face_t and its vertex list's heap block, the arrays' growth) and the
// arrays it returns, per triangle and per vertex; then the mesh, the BVH and the device's copies,
// which take less. Measured with /usr/bin/time -v on meshes of 0.3M to 3M triangles, 170 - 215
// bytes a triangle beyond the text (docs/ROBUSTNESS.md, "Limits"), with a margin.
inline constexpr std::uint64_t kObjBytesPerTriangle = 256;
inline constexpr std::uint64_t kObjBytesPerVertex = 48;
inline std::uint64_t obj_load_bytes(std::uint64_t text_bytes, std::uint64_t vertices,
                                    std::uint64_t triangles) {
    return text_bytes + kObjBytesPerVertex * vertices + kObjBytesPerTriangle * triangles;
}

// The renderer's own ceiling on an image (src/bounce/render/render.cpp checks it too).
inline constexpr std::uint64_t kMaxRenderPixels = std::uint64_t(1) << 26;

// What every limit error ends with: the option that raises it.
inline std::string raise_hint(std::string_view option) {
    return " (raise the limit with " + std::string(option) + ")";
}

inline std::string mib_text(std::uint64_t bytes) {
    const double mib = double(bytes) / double(1 << 20);
    char buf[48];
    std::snprintf(buf, sizeof buf, mib < 10 ? "%.2f MiB" : "%.0f MiB", mib);
    return buf;
}

// The address space (`ulimit -v`, RLIMIT_AS) that building the kernels with PoCL takes: LLVM's
// compiler, and for each compute unit a worker thread's stack and malloc arena. Below it PoCL
// aborts or deadlocks on its error path, so Runtime::program refuses first. Builds here passed at
// 683 MiB with 2 compute units and failed at 440 MiB.
inline constexpr std::uint64_t kKernelBuildAddressBytes = std::uint64_t(768) << 20;
inline constexpr std::uint64_t kAddressBytesPerComputeUnit = std::uint64_t(72) << 20;

// Throws Error(Exit::bad_input) when the soft address-space limit is below `need` bytes for `what`.
inline void check_address_space(std::string_view what, std::uint64_t need) {
    rlimit lim{};
    if (getrlimit(RLIMIT_AS, &lim) != 0 || lim.rlim_cur == RLIM_INFINITY || lim.rlim_cur >= need)
        return;
    bad_input("the address-space limit (ulimit -v) is " + mib_text(lim.rlim_cur) + ", but " +
              std::string(what) + " needs at least " + mib_text(need) +
              " (raise it with ulimit -v " + std::to_string((need + 1023) / 1024) + ")");
}

// Throws Error(Exit::bad_input) when `what`, an image of width x height, is over max_pixels.
inline void check_pixels(std::string_view what, std::uint64_t width, std::uint64_t height,
                         const ResourceLimits& limits,
                         const std::string& hint = raise_hint("--max-pixels N")) {
    // Each factor is below 2^32 wherever this is called, so the product cannot overflow.
    if (width * height > limits.max_pixels)
        bad_input(std::string(what) + " is " + std::to_string(width) + " x " +
                  std::to_string(height) + " = " + std::to_string(width * height) +
                  " pixels, over the limit of " + std::to_string(limits.max_pixels) + " pixels" +
                  hint);
}

// Throws Error(Exit::bad_input) when `what` would hold more than max_buffer_bytes.
inline void check_buffer(std::string_view what, std::uint64_t bytes, const ResourceLimits& limits) {
    if (bytes > limits.max_buffer_bytes)
        bad_input(std::string(what) + " needs " + mib_text(bytes) +
                  " of memory, over the limit of " + mib_text(limits.max_buffer_bytes) +
                  raise_hint("--max-buffer-mb N"));
}

}  // namespace bounce
