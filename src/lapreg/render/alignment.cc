#include "lapreg/render/alignment.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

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

size_t BestAligned(const Renderer& renderer, const std::vector<Mat4>& candidates,
                   const std::vector<float>& target, const std::vector<uint8_t>& visibility) {
  const int H = renderer.height(), W = renderer.width();
  const size_t obs_size = size_t(kNumChannels) * H * W;
  if (candidates.empty()) throw std::invalid_argument("BestAligned: no candidates");
  if (target.size() != obs_size) throw std::invalid_argument("BestAligned: target size");
  if (!visibility.empty() && visibility.size() != size_t(H) * W)
    throw std::invalid_argument("BestAligned: visibility size");
  const AlignmentTarget aligned(target.data(), H, W);
  constexpr size_t kChunk = 256;  // bounds memory: 256 observations at a time
  std::vector<float> renders;
  double best_cost = INFINITY;
  size_t best = 0;
  for (size_t start = 0; start < candidates.size(); start += kChunk) {
    const std::vector<Mat4> chunk(candidates.begin() + start,
                                  candidates.begin() + std::min(candidates.size(), start + kChunk));
    renders.resize(chunk.size() * obs_size);
    renderer.Observe(chunk, renders.data(), visibility.empty() ? nullptr : visibility.data());
    for (size_t k = 0; k < chunk.size(); ++k) {
      const double cost = aligned.Compare(renders.data() + k * obs_size).cost;
      if (cost < best_cost) best_cost = cost, best = start + k;
    }
  }
  return best;
}

}  // namespace lapreg
