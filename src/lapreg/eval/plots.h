// Report figures drawn with OpenCV (no plotting library among our dependencies): a violin plot
// of one distribution per group (paper Fig. 2) and a histogram per group. White background, one
// group per column (violin) or row (histogram), axis ticks labelled.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace lapreg {

struct PlotGroup {
  std::string label;
  std::vector<double> values;  // non-finite values are left out
};

/// Violins (a Gaussian kernel density, Silverman's bandwidth, mirrored) with the mean as a red
/// line and the median as a blue one; `log_scale` draws log10 (values below 0.01 at 0.01).
cv::Mat ViolinPlot(const std::string& title, const std::string& axis,
                   const std::vector<PlotGroup>& groups, bool log_scale);

/// One histogram per group over a shared range [lo, hi] in `bins` bins, stacked vertically.
cv::Mat HistogramPlot(const std::string& title, const std::string& axis,
                      const std::vector<PlotGroup>& groups, double lo, double hi, int bins);

}  // namespace lapreg
