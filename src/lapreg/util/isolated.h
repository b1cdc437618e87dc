// Third-party decoders run in a child process. VTK's mesh readers and OpenCV's image and
// storage parsers trust their input: scripts/fuzz found malformed files on which they crash,
// throw past their own error handling or ask for gigabytes. In a forked child with bounded memory
// and time, any of that becomes one InputError naming the file, and lapreg itself goes on.
//
// The child runs `decode`, whose result (bytes) comes back through a socket; an InputError thrown
// there comes back as itself. The child never returns into the caller's code: it _exits. Only
// the decoder and the packing of its result belong in `decode`; lapreg's own checks run in the
// parent, where the fuzzing build's sanitizers see them.
//   RunIsolated      one call, one child: `decode` may capture anything.
//   IsolatedDecoder  one child for many calls (a video's frames: forking a process that holds a
//                    pose bank and LibTorch costs 40-100 ms, decoding a frame's mask a few): the
//                    child is forked at the first call and again after a call that ended it, so
//                    `decode` reads its request and nothing that changes after that first call.
#pragma once

#include <sys/types.h>

#include <cstddef>
#include <filesystem>
#include <functional>
#include <mutex>
#include <string>

namespace lapreg {

struct IsolationLimits {
  size_t memory_bytes = size_t(2) << 30;  // address space the child may add to the parent's
  // Time a call may take before the child is killed: decoding any of lapreg's inputs takes well
  // under a second here (a 1080p frame's PNG 20 ms, patient 4's liver 50 ms), and OpenCV's YAML
  // parser loops forever on some files (fuzz/corpus/intrinsics_yaml/); below scripts/fuzz's hang
  // limit of 10 s, so that a refused hang is not a finding.
  int seconds = 8;
};

class IsolatedDecoder {
 public:
  using Decode = std::function<std::string(const std::string& request)>;
  explicit IsolatedDecoder(Decode decode, IsolationLimits limits = {});
  ~IsolatedDecoder();  // ends the child
  IsolatedDecoder(const IsolatedDecoder&) = delete;
  IsolatedDecoder& operator=(const IsolatedDecoder&) = delete;

  /// decode(request) in the child; InputError naming `file` when it crashes, runs out of its
  /// limits, or throws (an InputError keeps its message). Calls from several threads take turns.
  std::string Run(const std::filesystem::path& file, const std::string& request);

 private:
  void Start(const std::filesystem::path& file);
  int Stop();  // closes the socket, reaps the child; its wait status

  Decode decode_;
  IsolationLimits limits_;
  std::mutex mutex_;
  pid_t pid_ = -1;
  int socket_ = -1;
};

/// Runs `decode` in a child process of its own; errors as IsolatedDecoder::Run.
std::string RunIsolated(const std::filesystem::path& file,
                        const std::function<std::string()>& decode,
                        const IsolationLimits& limits = {});

}  // namespace lapreg
