#include "bounce/io/input_file.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <climits>
#include <cstring>
#include <mutex>

#include "bounce/core/error.hpp"
#include "bounce/io/atomic_file.hpp"

namespace bounce {

namespace {

// Mappings the SIGBUS handler knows, each with its message written out in advance: the handler
// may only call async-signal-safe functions, so it formats nothing.
struct MappingSlot {
    std::atomic<bool> used{false};
    std::atomic<std::uintptr_t> begin{0}, end{0};  // end == 0: not (yet, or any more) a mapping
    char message[PATH_MAX + 160];
    std::size_t message_bytes = 0;
};
constexpr int kMappingSlots = 16;
MappingSlot g_mappings[kMappingSlots];
struct sigaction g_previous_sigbus {};

extern "C" void on_sigbus(int sig, siginfo_t* info, void*) {
    const auto addr = reinterpret_cast<std::uintptr_t>(info->si_addr);
    for (auto& m : g_mappings) {
        // si_code > 0: a fault the kernel raised, whose si_addr is the address touched (a SIGBUS
        // sent with kill(2) carries none).
        if (info->si_code > 0 && addr >= m.begin.load() && addr < m.end.load()) {
            remove_temporary_files();
            for (std::size_t done = 0; done < m.message_bytes;) {
                const ssize_t n = ::write(STDERR_FILENO, m.message + done, m.message_bytes - done);
                if (n <= 0) break;
                done += std::size_t(n);
            }
            ::_exit(int(Exit::bad_input));
        }
    }
    // Not a mapping of ours: put back what was there and raise the signal again; it is delivered
    // with that action as the handler returns (by default, the process ends with SIGBUS).
    ::sigaction(sig, &g_previous_sigbus, nullptr);
    ::raise(sig);
}

void install_sigbus_handler() {
    static std::once_flag once;
    std::call_once(once, [] {
        struct sigaction sa {};
        sa.sa_sigaction = on_sigbus;
        sigemptyset(&sa.sa_mask);
        sa.sa_flags = SA_SIGINFO;
        ::sigaction(SIGBUS, &sa, &g_previous_sigbus);
    });
}

}  // namespace

int register_input_mapping(const void* begin, std::size_t bytes,
                           const std::filesystem::path& path) {
    const std::string message = "bounce: error: " + path.string() +
                                ": truncated while it was being read (another process shortened "
                                "it); no output was written\n";
    if (message.size() > sizeof(MappingSlot::message)) return -1;
    install_sigbus_handler();
    for (int i = 0; i < kMappingSlots; ++i) {
        bool expected = false;
        auto& m = g_mappings[i];
        if (!m.used.compare_exchange_strong(expected, true)) continue;
        std::memcpy(m.message, message.data(), message.size());
        m.message_bytes = message.size();
        const auto b = reinterpret_cast<std::uintptr_t>(begin);
        m.begin.store(b);
        m.end.store(b + bytes);
        return i;
    }
    return -1;
}

void unregister_input_mapping(int handle) noexcept {
    if (handle < 0 || handle >= kMappingSlots) return;
    g_mappings[handle].end.store(0);
    g_mappings[handle].begin.store(0);
    g_mappings[handle].used.store(false);
}

std::string file_kind(mode_t mode) {
    if (S_ISREG(mode)) return "a regular file";
    if (S_ISDIR(mode)) return "a directory";
    if (S_ISFIFO(mode)) return "a FIFO";
    if (S_ISCHR(mode)) return "a character device";
    if (S_ISBLK(mode)) return "a block device";
    if (S_ISSOCK(mode)) return "a socket";
    return "a file of an unknown type";
}

InputFile::InputFile(const std::filesystem::path& path, std::string_view what) : path_(path) {
    const std::string name = path.string();
    // O_NONBLOCK: opening a FIFO for reading returns at once instead of waiting for a writer;
    // O_NOCTTY: a terminal named as input does not become the controlling terminal.
    fd_ = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    if (fd_ < 0) bad_input(name + ": cannot open (" + std::strerror(errno) + ")");
    try {
        if (::fstat(fd_, &stat_) != 0)
            bad_input(name + ": cannot stat (" + std::strerror(errno) + ")");
        if (S_ISDIR(stat_.st_mode))
            bad_input(name + ": is a directory; expected " + std::string(what));
        if (!S_ISREG(stat_.st_mode))
            bad_input(name + ": is " + file_kind(stat_.st_mode) +
                      ", not a regular file; expected " + std::string(what));
        // Reads of a regular file never block; the flag is cleared all the same, so that the
        // descriptor behaves as any other.
        const int flags = ::fcntl(fd_, F_GETFL);
        if (flags < 0 || ::fcntl(fd_, F_SETFL, flags & ~O_NONBLOCK) != 0)
            bad_input(name + ": cannot open (" + std::strerror(errno) + ")");
    } catch (...) {
        ::close(fd_);
        throw;
    }
}

InputFile::InputFile(InputFile&& other) noexcept
    : path_(std::move(other.path_)), fd_(other.fd_), stat_(other.stat_) {
    other.fd_ = -1;
}

InputFile::~InputFile() {
    if (fd_ >= 0) ::close(fd_);
}

void InputFile::require_unchanged() const {
    struct stat now {};
    if (::fstat(fd_, &now) != 0)
        bad_input(path_.string() + ": cannot stat (" + std::strerror(errno) + ")");
    if (now.st_size != stat_.st_size)
        bad_input(path_.string() + ": changed while it was being read: it had " +
                  std::to_string(stat_.st_size) + " bytes when opened and has " +
                  std::to_string(now.st_size) + " now");
    if (now.st_mtim.tv_sec != stat_.st_mtim.tv_sec || now.st_mtim.tv_nsec != stat_.st_mtim.tv_nsec)
        bad_input(path_.string() +
                  ": changed while it was being read (modified by another process)");
}

}  // namespace bounce
