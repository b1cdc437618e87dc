// Checkpoints: one LibTorch archive holding the weights, the optimiser's state (when training)
// and a JSON header "lapreg_meta": {"format": "lapreg-checkpoint", "version": 1, "kind": ...,
// "config": NetConfig, "step": ..., "extra": {...}}. Written to a temporary name and renamed, so
// an interrupted save never leaves a broken file.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "lapreg/net/networks.h"

namespace lapreg {

struct CheckpointMeta {
  std::string kind;  // "pose_regressor", "policy"
  NetConfig config;
  int64_t step = 0;                                 // optimisation steps done
  nlohmann::json extra = nlohmann::json::object();  // hyper-parameters, metrics
};

void SaveCheckpoint(const std::filesystem::path& path, const CheckpointMeta& meta,
                    torch::nn::Module& model, torch::optim::Optimizer* optimizer);

/// The header alone; InputError naming the file when it is not a lapreg checkpoint, of another
/// format version, or (with a non-empty `kind`) of another kind.
CheckpointMeta ReadCheckpointMeta(const std::filesystem::path& path, const std::string& kind);

/// Loads weights (and the optimiser's state when given) into a model built from the file's
/// config; InputError when they do not fit.
void LoadCheckpoint(const std::filesystem::path& path, torch::nn::Module& model,
                    torch::optim::Optimizer* optimizer);

}  // namespace lapreg
