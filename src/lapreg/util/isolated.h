// Third-party decoders run in a child process. VTK's mesh readers and OpenCV's image and
// storage parsers trust their input: scripts/fuzz found malformed files on which they crash,
// throw past their own error handling or ask for gigabytes. In a forked child with bounded memory
// and time, any of that becomes one InputError naming the file, and lapreg itself goes on.
//
// The child runs `decode`, whose result (bytes) comes back through a pipe; an InputError thrown
// there comes back as itself. The child never returns into the caller's code: it _exits. Only
// the decoder and the packing of its result belong in `decode`; lapreg's own checks run in the
// parent, where the fuzzing build's sanitizers see them.
#pragma once

#include <cstddef>
#include <filesystem>
#include <functional>
#include <string>

namespace lapreg {

struct IsolationLimits {
  size_t memory_bytes = size_t(2) << 30;  // address space the child may add to the parent's
  int seconds = 60;                       // time before the child is killed
};

/// Runs `decode` in a child process; InputError naming `file` when it crashes, runs out of its
/// limits, or throws (an InputError keeps its message).
std::string RunIsolated(const std::filesystem::path& file,
                        const std::function<std::string()>& decode,
                        const IsolationLimits& limits = {});

}  // namespace lapreg
