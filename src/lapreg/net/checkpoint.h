// Checkpoints: one LibTorch archive holding the weights, the optimiser's state (when training)
// and a JSON header "lapreg_meta": {"format": "lapreg-checkpoint", "version": 1, "kind": ...,
// "config": NetConfig, "step": ..., "extra": {...}}. Written to a temporary name and renamed, so
// an interrupted save never leaves a broken file.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "lapreg/net/networks.h"

namespace lapreg {

struct CheckpointMeta {
  std::string kind;  // "pose_regressor", "policy"
  NetConfig config;
  int64_t step = 0;                                 // optimisation steps done
  nlohmann::json extra = nlohmann::json::object();  // hyper-parameters, metrics
};

/// Named tensors stored beside the weights (a training run's environment state).
using TensorMap = std::map<std::string, torch::Tensor>;

void SaveCheckpoint(const std::filesystem::path& path, const CheckpointMeta& meta,
                    torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                    const TensorMap& tensors = {});
/// The bytes SaveCheckpoint writes, for a run that keeps its last consistent state in memory.
std::string SerializeCheckpoint(const CheckpointMeta& meta, torch::nn::Module& model,
                                torch::optim::Optimizer* optimizer, const TensorMap& tensors = {});

/// The header alone; InputError naming the file when it is not a lapreg checkpoint, of another
/// format version, or (with a non-empty `kind`) of another kind.
CheckpointMeta ReadCheckpointMeta(const std::filesystem::path& path, const std::string& kind);

/// Loads weights (and the optimiser's state when given) into a model built from the file's
/// config; InputError when they do not fit.
void LoadCheckpoint(const std::filesystem::path& path, torch::nn::Module& model,
                    torch::optim::Optimizer* optimizer);

/// Moves a model and its Adam state to `device` (parameters move in place, so the optimiser
/// keeps them; its moment estimates must follow).
void MoveTraining(torch::nn::Module& model, torch::optim::Adam& optimizer,
                  const torch::Device& device);

/// The tensors saved with SaveCheckpoint (empty when there are none).
TensorMap ReadCheckpointTensors(const std::filesystem::path& path);

}  // namespace lapreg
