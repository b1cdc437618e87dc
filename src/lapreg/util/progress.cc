#include "lapreg/util/progress.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace lapreg {

std::string FormatDuration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  char buf[32];
  const long t = std::lround(s);
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%ldh%02ldm", t / 3600, (t % 3600) / 60);
  else if (t >= 60)
    std::snprintf(buf, sizeof buf, "%ldm%02lds", t / 60, t % 60);
  else
    std::snprintf(buf, sizeof buf, "%lds", t);
  return buf;
}

ProgressRate MeasureRate(int64_t start, int64_t done, int64_t total, double seconds,
                         double budget_seconds) {
  ProgressRate r;
  if (seconds > 0) r.per_second = double(done - start) / seconds;
  if (r.per_second > 0) r.eta_seconds = double(total - done) / r.per_second;
  const double left = std::max(0.0, budget_seconds - seconds);
  if (std::isfinite(left) && !(r.eta_seconds <= left)) {
    r.eta_seconds = left;
    r.budget_binds = true;
  }
  return r;
}

Progress::Progress(std::string label, int64_t total, std::string unit, int64_t start)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      start_done_(start),
      start_(std::chrono::steady_clock::now()),
      last_(start_),
      tty_(::isatty(2)),
      done_(start) {}

double Progress::Seconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::Update(int64_t done, const std::string& note) {
  done_ = done;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_).count();
  if (since < (tty_ ? 0.2 : 10.0)) return;
  last_ = now;
  Print(done, note, false);
}

void Progress::Finish(const std::string& note) { Print(done_, note, true); }

void Progress::Print(int64_t done, const std::string& note, bool final) {
  const double s = Seconds();
  const ProgressRate rate = MeasureRate(start_done_, done, total_, s, budget_);
  // Slow items (registrations, pre-training steps) still show a rate: two significant digits.
  const int digits = rate.per_second >= 10 ? 0 : rate.per_second >= 1 ? 1 : 2;
  const std::string total = total_ == kNoTotal ? "" : "/" + std::to_string(total_);
  std::fprintf(
      stderr, "%s%s %lld%s %s  %.*f/s  %s %s%s  %s%s", tty_ ? "\r\033[K" : "", label_.c_str(),
      (long long)done, total.c_str(), unit_.c_str(), digits, rate.per_second,
      final ? "took" : "ETA", FormatDuration(final ? s : rate.eta_seconds).c_str(),
      !final && rate.budget_binds ? " (budget)" : "", note.c_str(), (final || !tty_) ? "\n" : "");
  std::fflush(stderr);
}

}  // namespace lapreg
