#include "lapreg/eval/plots.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>

#include "lapreg/util/stats.h"

namespace lapreg {
namespace {

const cv::Scalar kBlack(0, 0, 0), kGrey(200, 200, 200), kFill(230, 190, 150), kRed(40, 40, 220),
    kBlue(200, 90, 30);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

void Text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.45,
          bool centred = false) {
  int base = 0;
  const cv::Size sz = cv::getTextSize(s, kFont, scale, 1, &base);
  if (centred) at.x -= sz.width / 2;
  cv::putText(img, s, at, kFont, scale, kBlack, 1, cv::LINE_AA);
}

std::string Tick(double v, bool log_scale) {
  char buf[32];
  const double x = log_scale ? std::pow(10.0, v) : v;
  std::snprintf(buf, sizeof buf, std::abs(x) >= 100 || x == std::floor(x) ? "%.0f" : "%.2g", x);
  return buf;
}

// Finite values, as log10 on a log scale (values below 0.01 drawn at 0.01).
std::vector<double> Finite(const std::vector<double>& v, bool log_scale) {
  std::vector<double> out;
  for (double x : v)
    if (std::isfinite(x)) out.push_back(log_scale ? std::log10(std::max(x, 0.01)) : x);
  return out;
}

}  // namespace

cv::Mat ViolinPlot(const std::string& title, const std::string& axis,
                   const std::vector<PlotGroup>& groups, bool log_scale) {
  const int col = 140, left = 80, top = 40, plot_h = 360, bottom = 50;
  const int W = left + col * std::max<int>(1, int(groups.size())) + 20, H = top + plot_h + bottom;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  std::vector<std::vector<double>> vals;
  double lo = INFINITY, hi = -INFINITY;
  for (const PlotGroup& g : groups) {
    vals.push_back(Finite(g.values, log_scale));
    for (double x : vals.back()) lo = std::min(lo, x), hi = std::max(hi, x);
  }
  if (!std::isfinite(lo)) lo = 0, hi = 1;
  if (log_scale) lo = std::floor(lo), hi = std::ceil(hi);
  if (hi - lo < 1e-9) lo -= 0.5, hi += 0.5;
  auto y_of = [&](double v) { return top + int(std::lround((hi - v) / (hi - lo) * plot_h)); };
  // Axis with ticks: every decade on a log scale, five steps otherwise.
  const int ticks = log_scale ? int(hi - lo) : 5;
  for (int k = 0; k <= ticks; ++k) {
    const double v = lo + (hi - lo) * k / ticks;
    cv::line(img, {left, y_of(v)}, {W - 20, y_of(v)}, kGrey);
    Text(img, Tick(v, log_scale), {8, y_of(v) + 5});
  }
  cv::line(img, {left, top}, {left, top + plot_h}, kBlack);
  Text(img, title, {W / 2, 24}, 0.55, true);
  Text(img, axis + (log_scale ? " (log scale)" : ""), {left, H - 10});
  for (size_t g = 0; g < groups.size(); ++g) {
    const int cx = left + col * int(g) + col / 2;
    Text(img, groups[g].label, {cx, top + plot_h + 20}, 0.45, true);
    const std::vector<double>& v = vals[g];
    if (v.empty()) continue;
    // Kernel density on a grid of rows; Silverman's rule for the bandwidth.
    const double n = double(v.size());
    const double mean = Mean(v);
    double var = 0;
    for (double x : v) var += (x - mean) * (x - mean);
    const double sd = std::sqrt(var / std::max(1.0, n - 1));
    const double iqr = Quantile(v, 0.75) - Quantile(v, 0.25);
    double bw = 0.9 * std::min(sd, iqr > 0 ? iqr / 1.34 : sd) * std::pow(n, -0.2);
    if (!(bw > 0)) bw = (hi - lo) / 100;
    const double vmin = *std::min_element(v.begin(), v.end());
    const double vmax = *std::max_element(v.begin(), v.end());
    std::vector<double> density(plot_h + 1, 0.0);
    double peak = 0;
    for (int r = 0; r <= plot_h; ++r) {
      const double y = hi - (hi - lo) * r / plot_h;
      if (y < vmin - bw || y > vmax + bw) continue;
      double d = 0;
      for (double x : v) d += std::exp(-0.5 * std::pow((y - x) / bw, 2));
      density[r] = d;
      peak = std::max(peak, d);
    }
    for (int r = 0; r <= plot_h; ++r) {
      const int half = int(std::lround(density[r] / peak * (col / 2 - 10)));
      if (half > 0) cv::line(img, {cx - half, top + r}, {cx + half, top + r}, kFill);
    }
    const double median = Quantile(v, 0.5);
    cv::line(img, {cx - col / 3, y_of(mean)}, {cx + col / 3, y_of(mean)}, kRed, 2);
    cv::line(img, {cx - col / 3, y_of(median)}, {cx + col / 3, y_of(median)}, kBlue, 2);
  }
  cv::line(img, {W - 200, 12}, {W - 185, 12}, kRed, 2);
  Text(img, "mean", {W - 180, 16}, 0.4);
  cv::line(img, {W - 120, 12}, {W - 105, 12}, kBlue, 2);
  Text(img, "median", {W - 100, 16}, 0.4);
  return img;
}

cv::Mat HistogramPlot(const std::string& title, const std::string& axis,
                      const std::vector<PlotGroup>& groups, double lo, double hi, int bins) {
  const int left = 120, top = 40, row = 110, plot_w = 600, bottom = 40;
  const int n = std::max<int>(1, int(groups.size()));
  const int W = left + plot_w + 20, H = top + row * n + bottom;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  Text(img, title, {W / 2, 24}, 0.55, true);
  if (!(hi > lo)) hi = lo + 1;
  bins = std::max(1, bins);
  for (size_t g = 0; g < groups.size(); ++g) {
    const int y0 = top + row * int(g), base = y0 + row - 20;
    std::vector<int> count(bins, 0);
    for (double x : groups[g].values)
      if (std::isfinite(x)) ++count[std::clamp(int((x - lo) / (hi - lo) * bins), 0, bins - 1)];
    const int peak = std::max(1, *std::max_element(count.begin(), count.end()));
    for (int b = 0; b < bins; ++b) {
      const int x0 = left + plot_w * b / bins, x1 = left + plot_w * (b + 1) / bins - 1;
      const int h = (row - 30) * count[b] / peak;
      if (h > 0) cv::rectangle(img, {x0, base - h}, {x1, base}, kFill, cv::FILLED);
    }
    cv::line(img, {left, base}, {left + plot_w, base}, kBlack);
    Text(img, groups[g].label, {8, y0 + row / 2});
    Text(img, std::to_string(peak), {left - 30, base - (row - 30) + 10}, 0.35);
  }
  for (int k = 0; k <= 4; ++k) {
    const double v = lo + (hi - lo) * k / 4;
    Text(img, Tick(v, false), {left + plot_w * k / 4, H - 22}, 0.4, true);
  }
  Text(img, axis, {left + plot_w / 2, H - 6}, 0.45, true);
  return img;
}

}  // namespace lapreg
