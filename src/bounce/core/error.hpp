// bounce's one error type. Every failure that reaches a user is a bounce::Error carrying the exit
// code the CLI returns; OpenCL failures are translated into one at the seam
// (src/bounce/core/runtime.cpp).
#pragma once

#include <stdexcept>
#include <string>

namespace bounce {

enum class Exit : int {
    ok = 0,
    check_failed = 1,   // `bounce check`: a kernel broke its accuracy bound
    no_device = 2,      // no OpenCL platform or device, or the selector matched none
    bad_input = 3,      // a file or an argument the user gave cannot be used
    device_fault = 4,   // an OpenCL call or a kernel build failed
    io = 5,             // an output could not be written
    interrupted = 130,  // SIGINT or SIGTERM: stopped cleanly, no output written (128 + SIGINT)
};

class Error : public std::runtime_error {
  public:
    Error(Exit code, const std::string& message) : std::runtime_error(message), code_(code) {}
    Exit code() const { return code_; }

  private:
    Exit code_;
};

// Shorthand for the common case: an input file or field that is not what was expected.
[[noreturn]] inline void bad_input(const std::string& message) {
    throw Error(Exit::bad_input, message);
}

}  // namespace bounce
