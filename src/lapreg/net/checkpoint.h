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

/// A checkpoint opened once (a resumed run reads its header, weights and tensors; opening the
/// archive is the costly part): the header is checked on opening, the rest read on demand.
class CheckpointReader {
 public:
  /// InputError naming the file when it is not a lapreg checkpoint, of another format version,
  /// (with a non-empty `kind`) of another kind, or when its header's network has more weights
  /// than the file could hold (TrunkParameters, two bytes each: a damaged width must not build
  /// gigabytes of network).
  CheckpointReader(const std::filesystem::path& path, const std::string& kind);
  const CheckpointMeta& meta() const { return meta_; }
  const std::filesystem::path& path() const { return path_; }
  /// Loads weights (and the optimiser's state when given) into a model built from
  /// meta().config; InputError when they do not fit.
  void Load(torch::nn::Module& model, torch::optim::Optimizer* optimizer);
  /// The tensors saved with SaveCheckpoint (empty when there are none).
  TensorMap Tensors();

 private:
  std::filesystem::path path_;
  torch::serialize::InputArchive archive_;
  CheckpointMeta meta_;
};

/// The header alone: CheckpointReader(path, kind).meta().
CheckpointMeta ReadCheckpointMeta(const std::filesystem::path& path, const std::string& kind);

/// A policy for acting: the warm start from a pre-training checkpoint (kind "pose_regressor")
/// or a trained agent (kind "policy"), on `device`, in eval mode.
Policy LoadPolicy(const std::filesystem::path& checkpoint, const torch::Device& device);
/// The same from a checkpoint already open (its tensors can then be read without opening it
/// again).
Policy LoadPolicy(CheckpointReader& file, const torch::Device& device);

/// Moves a model and its Adam state to `device` (parameters move in place, so the optimiser
/// keeps them; its moment estimates must follow).
void MoveTraining(torch::nn::Module& model, torch::optim::Adam& optimizer,
                  const torch::Device& device);

}  // namespace lapreg
