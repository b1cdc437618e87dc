// Augmentation of simulated targets during training (paper, Observation space), so that the
// agent copes with what real frames do: imperfect masks, instruments hiding landmarks, partial
// depth, the laparoscope's circular field of view. Each augmentation fires with its probability;
// all draws come from the environment's own generator, so a seed reproduces them.
#pragma once

#include <torch/types.h>

#include <random>
#include <vector>

namespace lapreg {

struct AugmentConfig {
  bool enabled = false;            // off for evaluation, on for training
  double p_morphology = 0.5;       // 3x3 dilation or erosion (even odds) of channels 1-4 and 6
  double p_erase = 0.5;            // 1-3 rectangles (10-30% of each side) erased in channels 1-4
  double p_depth_occlusion = 0.3;  // an ellipse removed from channel 5, which is renormalised
  double p_fov = 0.3;              // a circular field of view (radius 50-75% of the width)
};

/// Augments `targets` ([B, 6, H, W] float32, CPU) in place; row b draws from *rngs[b].
void AugmentTargets(torch::Tensor targets, const AugmentConfig& config,
                    const std::vector<std::mt19937_64*>& rngs);

}  // namespace lapreg
