#include "lapreg/render/alignment.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "lapreg/render/observation.h"
#include "lapreg/util/errors.h"

namespace lapreg {
namespace {}  // namespace

cv::Mat DistanceToMask(const cv::Mat& on, int mask_size) {
  if (cv::countNonZero(on) == 0) return {};
  cv::Mat dist;
  cv::distanceTransform(255 - on, dist, cv::DIST_L2, mask_size);
  return dist;
}

double MeanOverMask(const cv::Mat& on, const cv::Mat& dist, double tau) {
  double sum = 0;
  int count = 0;
  for (int y = 0; y < on.rows; ++y) {
    const uint8_t* o = on.ptr<uint8_t>(y);
    const float* d = dist.ptr<float>(y);
    for (int x = 0; x < on.cols; ++x)
      if (o[x]) sum += std::min(double(d[x]), tau), ++count;
  }
  return count ? sum / count : -1;
}

namespace {

bool MergedSlot(int s, const AlignmentSettings& a) { return a.merge_ridges && s == kChRidgeLeft; }

double Weight(int s, const AlignmentSettings& a) {
  switch (s) {
    case kChLigament:
      return a.ligament_weight;
    case kChSilhouette:
      return a.silhouette_weight;
    default:
      return a.merge_ridges ? a.ridge_weight : 0.5 * a.ridge_weight;
  }
}

}  // namespace

cv::Mat StructureMask(const float* obs, int c, bool merged_ridges, int H, int W) {
  const size_t plane = size_t(H) * W;
  cv::Mat on(H, W, CV_8U);
  const float* a = obs + c * plane;
  const float* b = merged_ridges && c == kChRidgeRight ? obs + kChRidgeLeft * plane : a;
  for (size_t i = 0; i < plane; ++i) on.data[i] = (a[i] > 0.5f || b[i] > 0.5f) ? 255 : 0;
  return on;
}

AlignmentSettings AlignmentSettings::Annotated(bool ridges_merged) {
  AlignmentSettings s;
  s.merge_ridges = ridges_merged;
  s.complete_target = false;
  return s;
}

void AlignmentSettings::Validate() const {
  for (double w : {mask_weight, ligament_weight, ridge_weight, silhouette_weight})
    if (!(w >= 0) || !std::isfinite(w))
      FailInput("--align-weights", "weights must be finite and >= 0");
  if (!(truncation > 0 && truncation <= 1))
    FailInput("--search-coarse-truncation / --search-fine-truncation", "must lie in (0, 1]");
}

AlignmentTarget::AlignmentTarget(const float* target, int H, int W,
                                 const AlignmentSettings& settings)
    : target_(target), height_(H), width_(W), settings_(settings) {
  settings_.Validate();
  tau_ = settings_.truncation * std::hypot(double(H), double(W));
  for (int s = 0; s < 4; ++s) {
    if (MergedSlot(s, settings_)) continue;
    target_pixels_[s] = StructureMask(target, s, settings_.merge_ridges, H, W);
    distance_[s] = DistanceToMask(target_pixels_[s], cv::DIST_MASK_PRECISE);
    if (!distance_[s].empty()) {
      // Render pixels farther than tau from every target pixel cost the same wherever they
      // are: the render's distances are needed within tau of the target's bounding box only.
      const int margin = int(std::ceil(tau_)) + 1;
      const cv::Rect box = cv::boundingRect(target_pixels_[s]);
      near_target_[s] = cv::Rect(box.x - margin, box.y - margin, box.width + 2 * margin,
                                 box.height + 2 * margin) &
                        cv::Rect(0, 0, W, H);
    }
  }
}

Alignment AlignmentTarget::Compare(const float* render) const {
  const int H = height_, W = width_;
  const size_t plane = size_t(H) * W;
  Alignment a;
  a.dice = MaskDice(render + kChMask * plane, target_ + kChMask * plane, plane);
  a.merged_ridges = settings_.merge_ridges;
  a.cost = settings_.mask_weight * (1 - a.dice);
  for (int s = 0; s < 4; ++s) {
    if (MergedSlot(s, settings_)) continue;
    const cv::Mat rendered = StructureMask(render, s, settings_.merge_ridges, H, W);
    const bool in_render = cv::countNonZero(rendered) > 0, in_target = !distance_[s].empty();
    if (!in_target && (!in_render || !settings_.complete_target)) continue;
    if (!in_target || !in_render) {
      a.distance[s] = 1;
    } else {
      // The render's distances are needed at the target's pixels only, within tau, and are
      // taken by the 3x3 chamfer mask (within 8 % of Euclidean, the fastest): the target's
      // distances, computed once, are exact. Beyond near_target_ a render pixel is over tau
      // from every target pixel.
      const cv::Mat near = rendered(near_target_[s]);
      const cv::Mat to_rendered = DistanceToMask(near, cv::DIST_MASK_3);
      const double to_render =
          to_rendered.empty() ? tau_
                              : MeanOverMask(target_pixels_[s](near_target_[s]), to_rendered, tau_);
      // An annotation's silhouette is the part of the outline that its annotator drew: the render's
      // outline elsewhere (at the image border, along the lobes the annotator left out) is no
      // error, and the mask's Dice weighs it already. Only its coverage counts.
      a.distance[s] = (s == kChSilhouette && !settings_.complete_target)
                          ? to_render / tau_
                          : 0.5 * (MeanOverMask(rendered, distance_[s], tau_) + to_render) / tau_;
    }
    a.cost += Weight(s, settings_) * a.distance[s];
  }
  return a;
}

double MaskDice(const float* a, const float* b, size_t n) {
  int64_t both = 0, sum = 0;
  for (size_t i = 0; i < n; ++i) {
    const bool x = a[i] > 0.5f, y = b[i] > 0.5f;
    both += x && y;
    sum += int(x) + int(y);
  }
  return sum ? 2.0 * double(both) / double(sum) : 1.0;
}

Alignment CompareObservations(const float* render, const float* target, int H, int W,
                              const AlignmentSettings& settings) {
  return AlignmentTarget(target, H, W, settings).Compare(render);
}

std::vector<size_t> RankAligned(const Renderer& renderer, const std::vector<Mat4>& candidates,
                                const std::vector<float>& target,
                                const std::vector<uint8_t>& visibility,
                                const AlignmentSettings& settings, size_t count) {
  const int H = renderer.height(), W = renderer.width();
  const size_t obs_size = size_t(kNumChannels) * H * W;
  if (candidates.empty()) throw std::invalid_argument("RankAligned: no candidates");
  if (target.size() != obs_size) throw std::invalid_argument("RankAligned: target size");
  if (!visibility.empty() && visibility.size() != size_t(H) * W)
    throw std::invalid_argument("RankAligned: visibility size");
  const AlignmentTarget aligned(target.data(), H, W, settings);
  constexpr size_t kChunk = 256;  // bounds memory: 256 observations at a time
  std::vector<float> renders;
  std::vector<double> cost(candidates.size());
  for (size_t start = 0; start < candidates.size(); start += kChunk) {
    const std::vector<Mat4> chunk(candidates.begin() + start,
                                  candidates.begin() + std::min(candidates.size(), start + kChunk));
    renders.resize(chunk.size() * obs_size);
    renderer.Observe(chunk, renders.data(), visibility.empty() ? nullptr : visibility.data());
#pragma omp parallel for schedule(dynamic)
    for (int k = 0; k < int(chunk.size()); ++k)
      cost[start + k] = aligned.Compare(renders.data() + k * obs_size).cost;
  }
  std::vector<size_t> order(candidates.size());
  std::iota(order.begin(), order.end(), size_t(0));
  count = std::min(count, order.size());
  std::partial_sort(order.begin(), order.begin() + count, order.end(), [&](size_t i, size_t j) {
    return cost[i] < cost[j] || (cost[i] == cost[j] && i < j);
  });
  order.resize(count);
  return order;
}

size_t BestAligned(const Renderer& renderer, const std::vector<Mat4>& candidates,
                   const std::vector<float>& target, const std::vector<uint8_t>& visibility,
                   const AlignmentSettings& settings) {
  return RankAligned(renderer, candidates, target, visibility, settings, 1)[0];
}

}  // namespace lapreg
