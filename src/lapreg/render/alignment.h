// Image-space agreement of two observations (observation.h layout), without any pose: how well a
// render covers a target. It scores --init search's candidate starts and is the CMA-ES
// baseline's cost; eval-frames reports its terms.
//
// Cost = (1 - IoU of the liver masks) + the mean, over the landmark channels (ligament, ridges,
// silhouette) that either image has, of the symmetric chamfer distance between them divided by
// the image width; a channel that only one image has counts 1. Pixels are "on" above 0.5.
#pragma once

#include <array>

namespace lapreg {

struct Alignment {
  double iou = 0;                 // liver masks; 1 when both are empty
  std::array<double, 4> chamfer;  // px per landmark channel; < 0 when neither image has it
  double cost = 0;
};

/// Compares [6, H, W] observations `render` and `target`.
Alignment CompareObservations(const float* render, const float* target, int height, int width);

/// Mean distance (px) from the on-pixels of channel `channel` of `from` to the nearest on-pixel
/// of the same channel of `to`; < 0 when `from` has none, `height + width` when only `to` lacks
/// them.
double MeanDistance(const float* from, const float* to, int channel, int height, int width);

}  // namespace lapreg
