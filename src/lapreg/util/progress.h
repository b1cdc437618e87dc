// A one-line progress meter on stderr: done/total, rate, ETA, and a caller's note; redrawn at
// most five times a second, and as plain lines when stderr is not a terminal.
#pragma once

#include <chrono>
#include <string>

namespace lapreg {

class Progress {
 public:
  Progress(std::string label, int64_t total, std::string unit = "");
  /// Reports `done` items so far (absolute, not an increment).
  void Update(int64_t done, const std::string& note = "");
  /// Prints the final line, with the last count reported.
  void Finish(const std::string& note = "");
  double Seconds() const;

 private:
  void Print(int64_t done, const std::string& note, bool final);
  std::string label_, unit_;
  int64_t total_;
  std::chrono::steady_clock::time_point start_, last_;
  bool tty_;
  int64_t done_ = 0;
};

/// "1h02m", "3m05s", "12s".
std::string FormatDuration(double seconds);

}  // namespace lapreg
