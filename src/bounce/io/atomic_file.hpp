// Output files that appear whole or not at all: the data is written to a temporary file beside the
// target and renamed over it only once complete, so a failed or interrupted write never leaves a
// truncated output (or destroys the previous one).
#pragma once

#include <cstddef>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <vector>

namespace bounce {

// Refuses, with Error(Exit::io), a target that an output may not replace: an output replaces only a
// regular file or creates one, never a directory, FIFO, device, socket or symbolic link (a link is
// refused, not followed: name the file it points to); its directory must exist and be writable.
void check_output_target(const std::filesystem::path& target);

class AtomicFile {
  public:
    // Checks the target (check_output_target) and creates `.<name>.tmp-XXXXXX` in its directory (a
    // rename is atomic only within one file system), opened read-write so it can also be
    // memory-mapped. Throws Error(Exit::io).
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
    // While an OutputSet holding the target is open in this thread, the rename is left to it.
    void commit();

    int fd() const { return fd_; }
    bool committed() const { return committed_; }
    const std::filesystem::path& target() const { return target_; }
    const std::filesystem::path& temp_path() const { return temp_; }

  private:
    friend class OutputSet;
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

// The outputs of one run, published together. Made before any work, it checks every output
// (check_output_target) and refuses two that name one file (also through another spelling or a
// hard link), with Error(Exit::bad_input). While it lives, an AtomicFile of one of its targets
// committed in this thread is flushed and closed, and its rename left to commit(), which renames
// them all once every one is complete: a run that fails writing its second output has replaced
// none. Destroyed uncommitted, it removes the temporaries handed to it.
class OutputSet {
  public:
    struct Output {
        std::string option;          // how the user named it: "-o", "--png"
        std::filesystem::path path;  // "" for an output not asked for
    };
    explicit OutputSet(const std::vector<Output>& outputs);
    ~OutputSet();
    OutputSet(const OutputSet&) = delete;
    OutputSet& operator=(const OutputSet&) = delete;

    // Renames every completed temporary over its target, in the order given, and flushes the
    // directories. Throws Error(Exit::io).
    void commit();

  private:
    friend class AtomicFile;
    struct Pending {
        std::filesystem::path temp, target;
        int slot = -1;
    };
    // Takes over `file`'s flushed and closed temporary if its target is one of this set's.
    bool take(AtomicFile& file);

    std::vector<std::string> keys_;  // the file each output names, as same_file_key() gives it
    std::vector<Pending> pending_;
    OutputSet* outer_ = nullptr;  // the set open before this one in this thread
};

// For writers that insist on opening a file by name (OpenEXR): `write(temp)` writes the temporary
// path, in place (truncating, not replacing it), then the result is committed over `target`. If
// `write` throws, the temporary is removed and the target is left as it was.
void write_atomically(const std::filesystem::path& target,
                      const std::function<void(const std::filesystem::path& temp)>& write);

}  // namespace bounce
