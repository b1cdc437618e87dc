// Summary statistics for reports.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

namespace lapreg {

/// The arithmetic mean; NaN when empty.
inline double Mean(const std::vector<double>& v) {
  if (v.empty()) return NAN;
  double s = 0;
  for (double x : v) s += x;
  return s / double(v.size());
}

/// The q-quantile (0 <= q <= 1) with linear interpolation between order statistics; NaN when
/// empty.
inline double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const double pos = q * double(v.size() - 1);
  const size_t lo = size_t(std::floor(pos));
  const size_t hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - double(lo)) * (v[hi] - v[lo]);
}

/// The median (the mean of the two middle values for an even count); NaN when empty.
inline double Median(std::vector<double> v) { return Quantile(std::move(v), 0.5); }

/// The share of values below `x`; NaN when empty.
inline double ShareBelow(const std::vector<double>& v, double x) {
  if (v.empty()) return NAN;
  return double(std::count_if(v.begin(), v.end(), [x](double y) { return y < x; })) / v.size();
}

}  // namespace lapreg
