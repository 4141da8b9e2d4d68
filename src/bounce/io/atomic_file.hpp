// Output files that appear whole or not at all: the data is written to a temporary file beside the
// target and renamed over it only once complete, so a failed or interrupted write never leaves a
// truncated output (or destroys the previous one).
#pragma once

#include <cstddef>
#include <filesystem>
#include <functional>
#include <span>

namespace bounce {

class AtomicFile {
  public:
    // Creates `.<name>.tmp-XXXXXX` in the target's directory (a rename is atomic only within one
    // file system), opened read-write so it can also be memory-mapped. Throws Error(Exit::io).
    explicit AtomicFile(std::filesystem::path target);
    // Removes the temporary file unless commit() succeeded.
    ~AtomicFile();

    AtomicFile(AtomicFile&& other) noexcept;
    AtomicFile& operator=(AtomicFile&&) = delete;
    AtomicFile(const AtomicFile&) = delete;
    AtomicFile& operator=(const AtomicFile&) = delete;

    // Writes all of `bytes` at the current offset; a short write (disk full) is an Error(Exit::io).
    void write(std::span<const std::byte> bytes);

    // Flushes the data to disk, renames the temporary over the target and flushes the directory.
    // After a failed commit the target is untouched and the temporary is removed by the destructor.
    void commit();

    int fd() const { return fd_; }
    bool committed() const { return committed_; }
    const std::filesystem::path& target() const { return target_; }
    const std::filesystem::path& temp_path() const { return temp_; }

  private:
    [[noreturn]] void fail(const std::string& what, int err) const;

    std::filesystem::path target_;
    std::filesystem::path temp_;
    int fd_ = -1;
    int slot_ = -1;  // where temp_ is registered for remove_temporary_files(), -1 for nowhere
    bool committed_ = false;
};

// Unlinks every temporary file that an AtomicFile or an OutputSet of this process holds now, for a
// process about to end without unwinding: a fatal signal's handler (it is async-signal-safe) or a
// second interrupt. The objects that held them must not be used afterwards. Up to 64 temporaries
// at once are known to it (a run has at most a few outputs open).
void remove_temporary_files() noexcept;

// For writers that insist on opening a file by name (OpenEXR): `write(temp)` writes the temporary
// path, in place (truncating, not replacing it), then the result is committed over `target`. If
// `write` throws, the temporary is removed and the target is left as it was.
void write_atomically(const std::filesystem::path& target,
                      const std::function<void(const std::filesystem::path& temp)>& write);

}  // namespace bounce
