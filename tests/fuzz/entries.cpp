#include "entries.hpp"

#include <fcntl.h>
#include <stdlib.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <exception>
#include <stdexcept>
#include <system_error>

#include "bounce/core/error.hpp"
#include "bounce/io/exr_io.hpp"
#include "bounce/io/npy.hpp"
#include "bounce/render/render_scene.hpp"
#include "bounce/geometry/scene.hpp"

namespace bounce::fuzz {

namespace fs = std::filesystem;

namespace {

// The files a fuzzed scene may refer to by relative path, as scenes/ does: the example meshes,
// and a small environment map from the seed corpus.
void stage_scene_assets(const fs::path& dir) {
    const fs::path src = BOUNCE_SOURCE_DIR;
    fs::create_directories(dir / "meshes");
    for (const char* mesh : {"icosphere80.obj", "pyramid.obj", "panel.obj"})
        fs::copy_file(src / "scenes/meshes" / mesh, dir / "meshes" / mesh,
                      fs::copy_options::overwrite_existing);
    fs::copy_file(src / "tests/fuzz/corpus/exr_envmap/rgb-4x2-half.exr", dir / "sky.exr",
                  fs::copy_options::overwrite_existing);
}

struct Scratch {
    fs::path dir;
    Scratch() {
        const char* base = ::access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
        std::string tmpl = std::string(base) + "/bounce-fuzz-XXXXXX";
        if (!::mkdtemp(tmpl.data()))
            throw std::system_error(errno, std::generic_category(), "mkdtemp " + tmpl);
        dir = tmpl;
        stage_scene_assets(dir);
    }
    ~Scratch() {
        std::error_code ec;
        fs::remove_all(dir, ec);
    }
};

// Writes the input in one write(2): cheaper than a stream, and the fuzzers call it for every input.
fs::path stage(const std::string& name, std::span<const std::uint8_t> bytes) {
    fs::path path = scratch_dir() / name;
    const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    if (fd < 0) throw std::system_error(errno, std::generic_category(), "open " + path.string());
    std::size_t done = 0;
    while (done < bytes.size()) {
        const ssize_t k = ::write(fd, bytes.data() + done, bytes.size() - done);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) {
            ::close(fd);
            throw std::system_error(errno, std::generic_category(), "write " + path.string());
        }
        done += std::size_t(k);
    }
    ::close(fd);
    return path;
}

// Runs `read`, which reads `file`, and checks how it ended (see run_one).
template <typename F>
Outcome contract(const fs::path& file, F&& read) {
    try {
        read();
        return {true, ""};
    } catch (const Error& e) {
        const std::string what = e.what();
        if (e.code() != Exit::bad_input)
            return {false, "bounce::Error with exit code " + std::to_string(int(e.code())) +
                               " (expected " + std::to_string(int(Exit::bad_input)) +
                               ", bad input): " + what};
        if (what.find(file.string()) == std::string::npos)
            return {false, "the message does not name the file " + file.string() + ": " + what};
        return {false, ""};
    } catch (const std::exception& e) {
        return {false,
                std::string("an exception that is not a bounce::Error escaped: ") + e.what()};
    } catch (...) {
        return {false, "an exception that is not a std::exception escaped"};
    }
}

// Each of several reads must keep the contract; the input counts as accepted if any read took it.
Outcome both(const Outcome& a, const Outcome& b) {
    return {a.accepted || b.accepted, a.breach.empty() ? b.breach : a.breach};
}

Outcome run_scene(std::span<const std::uint8_t> bytes) {
    const fs::path file = stage("scene.json", bytes);
    const Outcome render = contract(file, [&] { (void)load_render_scene(file); });
    if (!render.breach.empty()) return render;
    return both(render, contract(file, [&] { (void)load_scene(file); }));
}

Outcome run_obj(std::span<const std::uint8_t> bytes) {
    const fs::path file = stage("mesh.obj", bytes);
    return contract(file, [&] { (void)load_obj(file); });
}

Outcome run_exr_vectors(std::span<const std::uint8_t> bytes) {
    const fs::path file = stage("rays.exr", bytes);
    Outcome out = contract(file, [&] { (void)read_exr_vectors(file, "D"); });
    // The unnamed layer and RGB reach the pixel reader for most images that have no D layer.
    if (out.breach.empty())
        out = both(out, contract(file, [&] { (void)read_exr_vectors(file, ""); }));
    if (out.breach.empty())
        out = both(out, contract(file, [&] { (void)read_exr_channels(file, {"R", "G", "B"}); }));
    return out;
}

Outcome run_exr_envmap(std::span<const std::uint8_t> bytes) {
    stage("envmap.exr", bytes);  // the scene below names it
    const std::string json = R"({"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0]},
  "background": {"type": "envmap", "exr": "envmap.exr", "scale": 1.5},
  "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1}]})";
    const fs::path file = stage("envmap-scene.json",
                                {reinterpret_cast<const std::uint8_t*>(json.data()), json.size()});
    // The messages name the scene file (the file the user gave) and the JSON path
    // (background.exr); those about the map's contents also quote the map's path.
    return contract(file, [&] { (void)load_render_scene(file); });
}

Outcome run_npy(std::span<const std::uint8_t> bytes) {
    const fs::path file = stage("rays.npy", bytes);
    Outcome out = contract(file, [&] {
        MappedNpy npy(file);  // the general opener: any dtype and shape
        (void)npy.data();
    });
    for (std::size_t cols : {3, 6, 8}) {
        if (!out.breach.empty()) break;
        out = both(out, contract(file, [&] {
                       MappedNpy npy = open_npy_f32(file, cols);
                       // Touch every value, as a reader of the rays would.
                       float sum = 0;
                       for (float v : npy.floats()) sum += v;
                       volatile float sink = sum;
                       (void)sink;
                       npy.release(0, npy.rows());
                   }));
    }
    return out;
}

}  // namespace

const fs::path& scratch_dir() {
    static const Scratch scratch;
    return scratch.dir;
}

std::string_view target_name(Target t) {
    switch (t) {
        case Target::scene:
            return "scene";
        case Target::obj:
            return "obj";
        case Target::exr_vectors:
            return "exr_vectors";
        case Target::exr_envmap:
            return "exr_envmap";
        case Target::npy:
            return "npy";
    }
    return "?";
}

Target target_from_name(std::string_view name) {
    for (Target t :
         {Target::scene, Target::obj, Target::exr_vectors, Target::exr_envmap, Target::npy})
        if (target_name(t) == name) return t;
    throw std::invalid_argument("no fuzz target named " + std::string(name));
}

Outcome run_one(Target t, std::span<const std::uint8_t> bytes) {
    switch (t) {
        case Target::scene:
            return run_scene(bytes);
        case Target::obj:
            return run_obj(bytes);
        case Target::exr_vectors:
            return run_exr_vectors(bytes);
        case Target::exr_envmap:
            return run_exr_envmap(bytes);
        case Target::npy:
            return run_npy(bytes);
    }
    return {false, "unknown target"};
}

}  // namespace bounce::fuzz
