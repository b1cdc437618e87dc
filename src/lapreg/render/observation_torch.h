// Observations as LibTorch tensors, the form the networks take.
#pragma once

#include <torch/types.h>

#include "lapreg/render/observation.h"

namespace lapreg {

/// [B, 6, H, W] float32 CPU tensor of the observations at `cam_from_model`, written in place by
/// the renderer (no copy). `visibility`, when defined, is an [H, W] bool or uint8 tensor.
torch::Tensor ObserveTensor(const Renderer& renderer, const std::vector<Mat4>& cam_from_model,
                            const torch::Tensor& visibility = {});

}  // namespace lapreg
