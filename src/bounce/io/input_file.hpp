// Every input file bounce reads is opened here: only a regular file is read, and asking never
// blocks. A FIFO opened for reading would wait in open() for a writer, and a device such as
// /dev/zero would read forever; both are refused by what they are, from the descriptor itself,
// so that a name swapped between a check and the open cannot slip through.
#pragma once

#include <sys/stat.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

namespace bounce {

// A file opened read-only that is known to be a regular file; closes its descriptor.
class InputFile {
  public:
    // Opens `path` without blocking (O_NONBLOCK, cleared once it is known to be a regular file)
    // and requires a regular file. `what` names what the caller expects ("a .npy file"); every
    // error is Error(Exit::bad_input) naming the file: "P: cannot open (No such file or
    // directory)", "P: is a FIFO, not a regular file; expected a .npy file".
    InputFile(const std::filesystem::path& path, std::string_view what);
    ~InputFile();
    InputFile(InputFile&& other) noexcept;
    InputFile& operator=(InputFile&&) = delete;
    InputFile(const InputFile&) = delete;
    InputFile& operator=(const InputFile&) = delete;

    int fd() const { return fd_; }
    std::uint64_t size() const { return std::uint64_t(stat_.st_size); }
    const std::filesystem::path& path() const { return path_; }

    // Throws Error(Exit::bad_input) if the file's size or modification time is no longer what it
    // was when opened: another process changed it while it was being read.
    void require_unchanged() const;

  private:
    std::filesystem::path path_;
    int fd_ = -1;
    struct stat stat_ {};
};

// Registers [begin, begin + bytes) as a mapping of the input file `path`. If another process
// truncates the file, touching a page past its new end raises SIGBUS, in whichever thread touched
// it (an OpenCL worker reading the buffer in place, say); the handler this installs (once, for the
// whole process) then removes every temporary output (remove_temporary_files), writes
// "bounce: error: PATH: truncated while it was being read ..." to stderr and ends the process with
// exit 3 (Exit::bad_input). A SIGBUS at any other address gets the action there was before.
// Returns a handle for unregister_input_mapping, or -1 if the fixed table (16) is full.
int register_input_mapping(const void* begin, std::size_t bytes, const std::filesystem::path& path);
void unregister_input_mapping(int handle) noexcept;

// "a FIFO", "a directory", "a character device", ...: what a file of this mode is, for messages.
std::string file_kind(mode_t mode);

}  // namespace bounce
