#include "numpy_peer.hpp"

#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>

extern char** environ;

namespace bounce::bench {

extern const char* const kNumpyPeerScript;  // generated from numpy_peer.py (bench/CMakeLists.txt)

std::string_view numpy_peer_script() { return kNumpyPeerScript; }

namespace {

namespace fs = std::filesystem;

struct Child {
    int status = -1;    // exit status, -1 when it could not be started or died of a signal
    std::string error;  // why it could not be started
    std::string out;    // everything it wrote on stdout; its stderr goes to ours
};

// Runs argv[0] (searched in PATH when it has no slash) with the arguments, without a shell.
Child run_child(const std::vector<std::string>& args) {
    Child c;
    int fds[2];
    if (pipe(fds) != 0) {
        c.error = std::string("pipe: ") + std::strerror(errno);
        return c;
    }
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    posix_spawn_file_actions_addclose(&actions, fds[1]);
    std::vector<char*> argv;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    pid_t pid = 0;
    const int rc = posix_spawnp(&pid, argv[0], &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (rc != 0) {
        close(fds[0]);
        c.error = std::strerror(rc);
        return c;
    }
    char buf[65536];
    for (;;) {
        const ssize_t n = read(fds[0], buf, sizeof buf);
        if (n > 0) {
            c.out.append(buf, std::size_t(n));
        } else if (n < 0 && errno == EINTR) {
            continue;
        } else {
            break;
        }
    }
    close(fds[0]);
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    c.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return c;
}

// The last line of the output that parses as a JSON object, or null.
nlohmann::json last_json_line(const std::string& out) {
    std::size_t end = out.size();
    while (end > 0) {
        const std::size_t begin = out.rfind('\n', end - 1);
        const std::size_t b = begin == std::string::npos ? 0 : begin + 1;
        const std::string line = out.substr(b, end - b);
        if (!line.empty() && line.front() == '{') {
            auto j = nlohmann::json::parse(line, nullptr, false);
            if (!j.is_discarded() && j.is_object()) return j;
        }
        if (begin == std::string::npos) break;
        end = begin;
    }
    return nullptr;
}

struct TempDir {
    fs::path path;
    TempDir() {
        std::string tmpl = (fs::temp_directory_path() / "bounce-numpy-XXXXXX").string();
        if (!mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
        path = tmpl;
    }
    ~TempDir() {
        std::error_code ec;
        fs::remove_all(path, ec);
    }
};

void write_floats(const fs::path& p, std::span<const float> v) {
    std::ofstream f(p, std::ios::binary);
    f.write(reinterpret_cast<const char*>(v.data()), std::streamsize(v.size_bytes()));
    if (!f) throw std::runtime_error("cannot write " + p.string());
}

}  // namespace

std::vector<std::string> python_candidates() {
    std::vector<std::string> c;
    if (const char* p = std::getenv("BOUNCE_PYTHON"); p && *p) c.emplace_back(p);
    c.emplace_back("/usr/bin/python3");
    c.emplace_back("python3");
    return c;
}

NumpyPeer run_numpy_peer(std::span<const std::size_t> sizes, const TimingOptions& timing,
                         std::span<const float> accuracy_d, std::span<const float> accuracy_n,
                         std::ostream& log) {
    NumpyPeer peer;
    std::vector<std::string> args{"",
                                  "-c",
                                  std::string(numpy_peer_script()),
                                  "--target-time",
                                  std::to_string(timing.target_s),
                                  "--min-repeats",
                                  std::to_string(timing.min_repeats),
                                  "--max-repeats",
                                  std::to_string(timing.max_repeats),
                                  "--sizes"};
    for (std::size_t n : sizes) args.push_back(std::to_string(n));
    std::optional<TempDir> dir;
    fs::path r_path;
    if (!accuracy_d.empty()) {
        try {
            dir.emplace();
            write_floats(dir->path / "d.f32", accuracy_d);
            write_floats(dir->path / "n.f32", accuracy_n);
        } catch (const std::exception& e) {
            peer.skip_reason = std::string("cannot write its accuracy inputs: ") + e.what();
            return peer;
        }
        r_path = dir->path / "r.f32";
        args.push_back("--accuracy");
        for (const char* f : {"d.f32", "n.f32", "r.f32"}) args.push_back((dir->path / f).string());
    }
    for (const auto& python : python_candidates()) {
        args[0] = python;
        log << "peer numpy: trying " << python << "\n";
        const Child c = run_child(args);
        if (!c.error.empty()) {
            peer.tried.push_back(python + ": cannot run it (" + c.error + ")");
            continue;
        }
        const nlohmann::json j = last_json_line(c.out);
        if (j.is_null()) {
            peer.tried.push_back(python + ": exit status " + std::to_string(c.status) +
                                 ", no JSON on stdout");
            continue;
        }
        if (j.contains("error")) {
            peer.tried.push_back(python + ": " + j["error"].get<std::string>());
            continue;
        }
        if (c.status != 0) {
            peer.tried.push_back(python + ": exit status " + std::to_string(c.status));
            continue;
        }
        try {
            peer.interpreter = python;
            peer.python_version = j.at("python").get<std::string>();
            peer.numpy_version = j.at("numpy").get<std::string>();
            for (const auto& [name, code] : j.at("forms").items())
                peer.forms +=
                    (peer.forms.empty() ? "" : "; ") + name + ": " + code.get<std::string>();
            for (const auto& r : j.at("results")) {
                PeerResult p;
                p.name = "numpy";
                p.rays = r.at("rays").get<std::size_t>();
                p.seconds = r.at("median_s").get<double>();
                p.bytes = 36.0 * double(p.rays);
                p.repeats = r.at("repeats").get<std::size_t>();
                p.threads = 1;  // NumPy's ufuncs and einsum run on one thread
                p.note = r.at("form").get<std::string>();
                peer.results.push_back(p);
            }
            if (!accuracy_d.empty()) {
                peer.accuracy_form = j.at("accuracy_form").get<std::string>();
                peer.accuracy_out.resize(accuracy_d.size());
                std::ifstream f(r_path, std::ios::binary);
                f.read(reinterpret_cast<char*>(peer.accuracy_out.data()),
                       std::streamsize(peer.accuracy_out.size() * sizeof(float)));
                if (!f || f.gcount() != std::streamsize(accuracy_d.size() * sizeof(float)))
                    throw std::runtime_error("its accuracy output " + r_path.string() +
                                             " is short");
            }
        } catch (const std::exception& e) {
            peer = NumpyPeer{};
            peer.skip_reason =
                python + " ran the NumPy peer, but its output is unusable: " + e.what();
            return peer;
        }
        return peer;
    }
    peer.skip_reason = "no Python with numpy (install python3-numpy)";
    for (const auto& t : peer.tried) peer.skip_reason += "; " + t;
    return peer;
}

}  // namespace bounce::bench
