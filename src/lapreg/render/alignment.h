// Image-space agreement of two observations (observation.h layout), without any pose: how well a
// render covers a target. It scores --init search's candidate starts and is the CMA-ES
// baseline's cost; eval-frames reports its terms.
//
// Cost = (1 - IoU of the liver masks) + the mean, over the landmark channels (ligament, ridges,
// silhouette) that either image has, of the symmetric chamfer distance between them divided by
// the image width; a channel that only one image has counts 1. Pixels are "on" above 0.5.
#pragma once

#include <array>
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "lapreg/geometry/se3.h"

namespace lapreg {

struct Alignment {
  double iou = 0;                 // liver masks; 1 when both are empty
  std::array<double, 4> chamfer;  // px per landmark channel; < 0 when neither image has it
  double cost = 0;
};

/// One target compared with many renders (a search, an optimiser): the target's distance
/// transforms are computed once. Keeps a pointer to `target` ([6, H, W]), which must outlive it.
class AlignmentTarget {
 public:
  AlignmentTarget(const float* target, int height, int width);
  Alignment Compare(const float* render) const;

 private:
  const float* target_;
  int height_, width_;
  std::array<cv::Mat, 4> distance_;  // to the target's landmark pixels; empty when it has none
};

/// Mean distance (px) from the on-pixels of `from` to the nearest on-pixel of `to`, both [H, W]
/// planes: < 0 when `from` has none, H + W when `to` has none. eval-frames' contour distance.
double MeanDistanceBetween(const float* from, const float* to, int height, int width);

/// Compares [6, H, W] observations `render` and `target`.
Alignment CompareObservations(const float* render, const float* target, int height, int width);

class Renderer;

/// Index of the pose among `candidates` (not empty) whose render by `renderer` best matches
/// `target` ([6, H, W] at the renderer's size) by the cost above; `visibility` (H*W bytes, or
/// empty) hides the same pixels of every render. --init search's start among the pose bank, and
/// the agent's fallback among the states it visited.
size_t BestAligned(const Renderer& renderer, const std::vector<Mat4>& candidates,
                   const std::vector<float>& target, const std::vector<uint8_t>& visibility);

}  // namespace lapreg
