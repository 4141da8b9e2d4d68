// The NumPy peer of `bounce bench reflect`: bench/numpy_peer.py (embedded in the program at build
// time) run by a Python interpreter that can import numpy, its JSON read back. Where there is none,
// the peer is a skip with the reason.
#pragma once

#include <cstddef>
#include <ostream>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "peers.hpp"
#include "timing.hpp"

namespace bounce::bench {

struct NumpyPeer {
    std::string skip_reason;  // empty when it ran
    std::string interpreter, python_version, numpy_version;
    std::vector<std::string> tried;   // "<interpreter>: <why not>" for interpreters that failed
    std::vector<PeerResult> results;  // name "numpy", note: the form that was fastest
    std::string forms;                // the forms timed, "name: code; ..."
    std::string accuracy_form;        // the form that reflected the accuracy inputs
    std::vector<float> accuracy_out;  // R of the accuracy inputs, packed xyz; empty if not asked
};

// The interpreters tried, in order: $BOUNCE_PYTHON when set, /usr/bin/python3, python3 (PATH).
std::vector<std::string> python_candidates();

// Times NumPy's formula at each of `sizes` (float32 (n, 3) arrays, one process for all sizes) and,
// when `accuracy_d` is not empty, reflects accuracy_d about accuracy_n with the form it reports
// (through raw float32 files in a temporary directory).
NumpyPeer run_numpy_peer(std::span<const std::size_t> sizes, const TimingOptions& timing,
                         std::span<const float> accuracy_d, std::span<const float> accuracy_n,
                         std::ostream& log);

// bench/numpy_peer.py, as embedded.
std::string_view numpy_peer_script();

}  // namespace bounce::bench
