#include "lapreg/render/alignment.h"

#include <opencv2/imgproc.hpp>

#include "lapreg/render/observation.h"

namespace lapreg {
namespace {

// Distance (px) of every pixel to the nearest on-pixel of a channel; empty Mat when it has none.
cv::Mat DistanceTo(const float* channel, int H, int W) {
  cv::Mat off(H, W, CV_8U);
  bool any = false;
  for (int i = 0; i < H * W; ++i) {
    const bool on = channel[i] > 0.5f;
    off.data[i] = on ? 0 : 255;
    any |= on;
  }
  if (!any) return {};
  cv::Mat dist;
  cv::distanceTransform(off, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  return dist;
}

// Mean of `dist` over the on-pixels of `channel`; -1 when there are none.
double MeanOver(const float* channel, const cv::Mat& dist, int n) {
  double sum = 0;
  int count = 0;
  for (int i = 0; i < n; ++i)
    if (channel[i] > 0.5f) sum += dist.ptr<float>()[i], ++count;
  return count ? sum / count : -1;
}

}  // namespace

double MeanDistance(const float* from, const float* to, int channel, int H, int W) {
  const size_t plane = size_t(H) * W;
  const float* f = from + channel * plane;
  const cv::Mat dist = DistanceTo(to + channel * plane, H, W);
  if (dist.empty()) return ChannelPixels(from, channel, H * W) ? double(H + W) : -1;
  return MeanOver(f, dist, H * W);
}

Alignment CompareObservations(const float* render, const float* target, int H, int W) {
  const size_t plane = size_t(H) * W;
  Alignment a;
  int inter = 0, uni = 0;
  const float* mr = render + kChMask * plane;
  const float* mt = target + kChMask * plane;
  for (size_t i = 0; i < plane; ++i) {
    const bool r = mr[i] > 0.5f, t = mt[i] > 0.5f;
    inter += r && t;
    uni += r || t;
  }
  a.iou = uni ? double(inter) / uni : 1.0;
  double landmark_sum = 0;
  int landmarks = 0;
  for (int c = 0; c < 4; ++c) {
    const double rt = MeanDistance(render, target, c, H, W);
    const double tr = MeanDistance(target, render, c, H, W);
    if (rt < 0 && tr < 0) {
      a.chamfer[c] = -1;
      continue;
    }
    a.chamfer[c] = (rt < 0 || tr < 0) ? double(H + W) : 0.5 * (rt + tr);
    landmark_sum += (rt < 0 || tr < 0) ? 1.0 : std::min(1.0, a.chamfer[c] / W);
    ++landmarks;
  }
  a.cost = (1 - a.iou) + (landmarks ? landmark_sum / landmarks : 0.0);
  return a;
}

}  // namespace lapreg
