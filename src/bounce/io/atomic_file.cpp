#include "bounce/io/atomic_file.hpp"

#include <fcntl.h>
#include <limits.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <random>
#include <string>
#include <string_view>
#include <system_error>

#include "bounce/core/error.hpp"
#include "bounce/io/input_file.hpp"

namespace bounce {

namespace {

// Six random characters, as mkstemp uses. mkstemp itself is avoided because it creates the file
// with mode 0600, and restoring the usual 0666 & ~umask would mean reading the umask, which cannot
// be done without briefly changing it for every thread in the process.
std::string random_suffix() {
    static constexpr std::string_view alphabet =
        "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789";
    thread_local std::mt19937_64 rng{std::random_device{}() ^ (std::uint64_t(::getpid()) << 32)};
    std::string s(6, ' ');
    for (char& c : s) c = alphabet[rng() % alphabet.size()];
    return s;
}

std::filesystem::path directory_of(const std::filesystem::path& target) {
    const auto dir = target.parent_path();
    return dir.empty() ? std::filesystem::path(".") : dir;
}

// Makes the rename itself durable. Best effort: some file systems refuse fsync on a directory, and
// the data is already in place by the time this runs.
void sync_directory(const std::filesystem::path& dir) {
    const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0) return;
    ::fsync(fd);
    ::close(fd);
}

// The temporaries remove_temporary_files() unlinks: fixed slots, claimed and released with atomic
// operations only, so that a signal handler can read them at any moment.
struct TempSlot {
    std::atomic<int> state{0};  // 0 free, 1 being filled, 2 holds a temporary's path
    char path[PATH_MAX];
};
constexpr int kTempSlots = 64;
TempSlot g_temp_slots[kTempSlots];
static_assert(std::atomic<int>::is_always_lock_free);

int register_temporary(const std::filesystem::path& temp) {
    const std::string& s = temp.native();
    if (s.size() >= PATH_MAX) return -1;
    for (int i = 0; i < kTempSlots; ++i) {
        int free = 0;
        if (!g_temp_slots[i].state.compare_exchange_strong(free, 1)) continue;
        std::memcpy(g_temp_slots[i].path, s.c_str(), s.size() + 1);
        g_temp_slots[i].state.store(2);
        return i;
    }
    return -1;
}

void release_temporary(int& slot) {
    if (slot >= 0) g_temp_slots[slot].state.store(0);
    slot = -1;
}

thread_local OutputSet* t_open_set = nullptr;

// What identifies the file `path` names: its device and inode where it exists (hard links and other
// spellings agree), else its absolute, normalized path with links in its directories resolved.
std::string same_file_key(const std::filesystem::path& path) {
    struct stat st {};
    if (::lstat(path.c_str(), &st) == 0)
        return "inode " + std::to_string(st.st_dev) + ":" + std::to_string(st.st_ino);
    std::error_code ec;
    const auto canonical = std::filesystem::weakly_canonical(std::filesystem::absolute(path), ec);
    return "path " + (ec ? path.lexically_normal().string() : canonical.string());
}

}  // namespace

void check_output_target(const std::filesystem::path& target) {
    const std::string name = target.string();
    struct stat st {};
    if (::lstat(target.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) {
        if (S_ISDIR(st.st_mode))
            throw Error(Exit::io, name + ": is a directory; expected a file name to write");
        if (S_ISLNK(st.st_mode))
            throw Error(Exit::io,
                        name +
                            ": is a symbolic link; an output replaces only a regular file "
                            "(name the file it points to, or remove the link)");
        throw Error(Exit::io, name + ": is " + file_kind(st.st_mode) +
                                  "; an output replaces only a regular file");
    }
    const auto dir = directory_of(target);
    struct stat dst {};
    int err = 0;
    if (::stat(dir.c_str(), &dst) != 0)
        err = errno;
    else if (!S_ISDIR(dst.st_mode))
        err = ENOTDIR;
    else if (::access(dir.c_str(), W_OK | X_OK) != 0)
        err = errno;
    if (err)
        throw Error(Exit::io, name + ": cannot create a temporary file in " + dir.string() + " (" +
                                  std::strerror(err) + ")");
}

OutputSet::OutputSet(const std::vector<Output>& outputs) {
    std::vector<const Output*> named;
    for (const auto& out : outputs) {
        if (out.path.empty()) continue;
        const std::string key = same_file_key(out.path);
        for (std::size_t i = 0; i < keys_.size(); ++i)
            if (keys_[i] == key)
                throw Error(Exit::bad_input, named[i]->option + " " + named[i]->path.string() +
                                                 " and " + out.option + " " + out.path.string() +
                                                 " name the same file; each output needs a file "
                                                 "of its own");
        keys_.push_back(key);
        named.push_back(&out);
    }
    for (const auto* out : named) check_output_target(out->path);
    outer_ = t_open_set;
    t_open_set = this;
}

OutputSet::~OutputSet() {
    t_open_set = outer_;
    for (auto& p : pending_) {
        ::unlink(p.temp.c_str());
        release_temporary(p.slot);
    }
}

bool OutputSet::take(AtomicFile& file) {
    const std::string key = same_file_key(file.target_);
    bool ours = false;
    for (const auto& k : keys_) ours = ours || k == key;
    if (!ours) return false;
    pending_.push_back({file.temp_, file.target_, file.slot_});
    file.slot_ = -1;
    file.temp_.clear();
    file.committed_ = true;
    return true;
}

void OutputSet::commit() {
    std::vector<std::filesystem::path> dirs;
    while (!pending_.empty()) {
        Pending& p = pending_.front();
        if (::rename(p.temp.c_str(), p.target.c_str()) != 0)
            throw Error(Exit::io, p.target.string() + ": cannot rename " + p.temp.string() +
                                      " over it (" + std::strerror(errno) + ")");
        release_temporary(p.slot);
        dirs.push_back(directory_of(p.target));
        pending_.erase(pending_.begin());
    }
    for (const auto& dir : dirs) sync_directory(dir);
}

void remove_temporary_files() noexcept {
    for (auto& slot : g_temp_slots)
        if (slot.state.load() == 2) ::unlink(slot.path);
}

AtomicFile::AtomicFile(std::filesystem::path target) : target_(std::move(target)) {
    check_output_target(target_);
    const auto dir = directory_of(target_);
    // The name copies the target's, cut so that the whole fits NAME_MAX: a target name of 250
    // bytes is valid, and so must its temporary be.
    static constexpr std::string_view tmp = ".tmp-";
    constexpr std::size_t fixed = 1 + tmp.size() + 6;
    // Built by appending: GCC 12 warns falsely (-Wrestrict, bug 105329) on "literal" + string&&.
    std::string stem = ".";
    stem += target_.filename().string().substr(0, NAME_MAX - fixed);
    stem += tmp;
    for (int attempt = 0; attempt < 100; ++attempt) {
        temp_ = dir / (stem + random_suffix());
        fd_ = ::open(temp_.c_str(), O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd_ >= 0) {
            slot_ = register_temporary(temp_);
            return;
        }
        if (errno != EEXIST) break;
    }
    const int err = errno;
    temp_.clear();
    fail("cannot create a temporary file in " + dir.string(), err);
}

AtomicFile::AtomicFile(AtomicFile&& other) noexcept
    : target_(std::move(other.target_)),
      temp_(std::move(other.temp_)),
      fd_(other.fd_),
      slot_(other.slot_),
      committed_(other.committed_) {
    other.fd_ = -1;
    other.slot_ = -1;
    other.temp_.clear();
}

AtomicFile::~AtomicFile() {
    if (fd_ >= 0) ::close(fd_);
    if (!committed_ && !temp_.empty()) ::unlink(temp_.c_str());
    release_temporary(slot_);
}

void AtomicFile::fail(const std::string& what, int err) const {
    throw Error(Exit::io, target_.string() + ": " + what + " (" + std::strerror(err) + ")");
}

void AtomicFile::write(std::span<const std::byte> bytes) {
    const auto* p = bytes.data();
    std::size_t left = bytes.size();
    while (left > 0) {
        const ssize_t n = ::write(fd_, p, left);
        if (n < 0 && errno == EINTR) continue;
        // write() returns a short count, then ENOSPC, when the disk fills.
        if (n <= 0) fail("cannot write " + temp_.string(), n < 0 ? errno : ENOSPC);
        p += n;
        left -= std::size_t(n);
    }
}

void AtomicFile::commit() {
    if (committed_) return;
    // A writer given temp_path() must have written this very file; had it unlinked and re-created
    // the name, fsync below would flush an orphan and the rename would publish unsynced data.
    struct stat ours {
    }, named{};
    if (::fstat(fd_, &ours) != 0) fail("cannot stat " + temp_.string(), errno);
    if (::stat(temp_.c_str(), &named) != 0)
        fail("temporary file " + temp_.string() + " vanished", errno);
    if (ours.st_dev != named.st_dev || ours.st_ino != named.st_ino)
        fail("temporary file " + temp_.string() + " was replaced while being written", EEXIST);

    if (::fsync(fd_) != 0) fail("cannot flush " + temp_.string() + " to disk", errno);
    const int fd = fd_;
    fd_ = -1;
    // close() reports deferred write errors on some file systems (NFS).
    if (::close(fd) != 0) fail("cannot close " + temp_.string(), errno);
    if (t_open_set && t_open_set->take(*this)) return;
    if (::rename(temp_.c_str(), target_.c_str()) != 0)
        fail("cannot rename " + temp_.string() + " over it", errno);
    committed_ = true;
    release_temporary(slot_);
    sync_directory(directory_of(target_));
}

void write_atomically(const std::filesystem::path& target,
                      const std::function<void(const std::filesystem::path& temp)>& write) {
    AtomicFile file(target);
    write(file.temp_path());
    file.commit();
}

}  // namespace bounce
