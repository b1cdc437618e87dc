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

// Mean distance from the on-pixels of `from` to those `dist` measures: < 0 when `from` has none,
// H + W when `dist` is empty (the other image lacks them).
double MeanDistance(const float* from, const cv::Mat& dist, int H, int W) {
  double sum = 0;
  int count = 0;
  for (int i = 0; i < H * W; ++i)
    if (from[i] > 0.5f) {
      if (!dist.empty()) sum += dist.ptr<float>()[i];
      ++count;
    }
  if (!count) return -1;
  return dist.empty() ? double(H + W) : sum / count;
}

}  // namespace

AlignmentTarget::AlignmentTarget(const float* target, int H, int W)
    : target_(target), height_(H), width_(W) {
  for (int c = 0; c < 4; ++c) distance_[c] = DistanceTo(target + size_t(c) * H * W, H, W);
}

Alignment AlignmentTarget::Compare(const float* render) const {
  const int H = height_, W = width_;
  const size_t plane = size_t(H) * W;
  Alignment a;
  int inter = 0, uni = 0;
  const float* mr = render + kChMask * plane;
  const float* mt = target_ + kChMask * plane;
  for (size_t i = 0; i < plane; ++i) {
    const bool r = mr[i] > 0.5f, t = mt[i] > 0.5f;
    inter += r && t;
    uni += r || t;
  }
  a.iou = uni ? double(inter) / uni : 1.0;
  double landmark_sum = 0;
  int landmarks = 0;
  for (int c = 0; c < 4; ++c) {
    const float* rc = render + c * plane;
    const double rt = MeanDistance(rc, distance_[c], H, W);
    const double tr = MeanDistanceBetween(target_ + c * plane, rc, H, W);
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

double MeanDistanceBetween(const float* from, const float* to, int H, int W) {
  return MeanDistance(from, DistanceTo(to, H, W), H, W);
}

Alignment CompareObservations(const float* render, const float* target, int H, int W) {
  return AlignmentTarget(target, H, W).Compare(render);
}

}  // namespace lapreg
