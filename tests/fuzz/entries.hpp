// The fuzz targets' entry points, shared by the libFuzzer programs (fuzz_main.cpp) and the normal
// build's replay of their findings (tests/test_fuzz_regressions.cpp), so that both run exactly the
// same code on an input.
#pragma once

#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>

namespace bounce::fuzz {

// One per reader of untrusted files. Each writes the input bytes to a file in a per-process
// scratch directory and reads it the way the `bounce` program does:
//   scene       load_render_scene, then load_scene (the scene JSON, its OBJ meshes, its envmap)
//   obj         load_obj
//   exr_vectors read_exr_vectors (layer "D", then the unnamed layer) and read_exr_channels (R, G,
//   B) exr_envmap  load_render_scene of a fixed scene whose environment map is the input npy
//   MappedNpy (the general opener) and open_npy_f32 for 3, 6 and 8 columns
enum class Target { scene, obj, exr_vectors, exr_envmap, npy };

std::string_view target_name(Target t);
Target target_from_name(std::string_view name);  // throws std::invalid_argument

// How one input ended.
struct Outcome {
    bool accepted = false;  // the reader returned; otherwise it refused the input or broke down
    // "" when the reader accepted the input or refused it as its contract says: bounce::Error
    // with Exit::bad_input and a message naming the file it read. Otherwise what went wrong:
    // another exit code, another exception type, a message that does not name the file. (A
    // crash, a leak or a hang is the sanitizers' and libFuzzer's to catch.)
    std::string breach;
};

// Runs target `t` on `bytes`.
Outcome run_one(Target t, std::span<const std::uint8_t> bytes);

// The per-process scratch directory the inputs are written to (under /dev/shm when it exists, so
// that writing an input costs no disk I/O); created on first use, removed at exit.
const std::filesystem::path& scratch_dir();

}  // namespace bounce::fuzz
