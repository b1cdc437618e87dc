// A one-line progress meter on stderr: done/total, rate, ETA, and a caller's note; redrawn at
// most five times a second, and as plain lines when stderr is not a terminal.
#pragma once

#include <chrono>
#include <cmath>
#include <cstdint>
#include <string>

namespace lapreg {

/// Rate and ETA of `done` of `total` items when `start` of them were done before the clock
/// started (a resumed run) and `seconds` have passed since. With a time budget (seconds from the
/// clock's start: --minutes) the ETA is whichever ends the run first, the items or the budget.
struct ProgressRate {
  double per_second = 0;      // items done since the start, per second
  double eta_seconds = NAN;   // NaN until a rate is known (or a budget binds)
  bool budget_binds = false;  // the time budget ends the run before the items do
};
ProgressRate MeasureRate(int64_t start, int64_t done, int64_t total, double seconds,
                         double budget_seconds = INFINITY);

/// A total that only a time budget ends (fit-agent's stages): shown as a count alone.
constexpr int64_t kNoTotal = INT64_MAX;

class Progress {
 public:
  /// `start`: items already done before this run (a resumed one), so that they count towards
  /// done/total but not towards the rate.
  Progress(std::string label, int64_t total, std::string unit = "", int64_t start = 0);
  /// A wall-clock budget, `seconds` from this meter's start (<= 0 or infinite: none): the ETA
  /// then shows when the run will stop, "(budget)" marking that the budget binds.
  void SetTimeBudget(double seconds) { budget_ = seconds > 0 ? seconds : INFINITY; }
  /// Reports `done` items so far (absolute, not an increment).
  void Update(int64_t done, const std::string& note = "");
  /// Prints the final line, with the last count reported.
  void Finish(const std::string& note = "");
  double Seconds() const;

 private:
  void Print(int64_t done, const std::string& note, bool final);
  std::string label_, unit_;
  int64_t total_, start_done_;
  std::chrono::steady_clock::time_point start_, last_;
  bool tty_;
  int64_t done_ = 0;
  double budget_ = INFINITY;
};

/// "1h02m", "3m05s", "12s".
std::string FormatDuration(double seconds);

}  // namespace lapreg
