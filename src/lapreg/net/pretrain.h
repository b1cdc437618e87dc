// Supervised pre-training of the encoder (the paper's warm start, its ref. [17]): the pose
// regressor of networks.h learns, from pairs of renders drawn from the pose bank's training
// split, the correction Delta that takes the current pose to the target's. The loss is the
// point RMSE of the paper's Eq. 2 between the predicted and the true corrections, over the liver's
// vertices in the current camera frame (exact, from their moments).
//
// Step k draws its pairs and augmentations from a generator seeded by (seed, k), so a resumed
// run continues exactly as an uninterrupted one: the checkpoint holds the weights, Adam's state
// and k.
#pragma once

#include <atomic>
#include <filesystem>
#include <nlohmann/json_fwd.hpp>

#include "lapreg/env/augment.h"
#include "lapreg/env/pose_bank.h"
#include "lapreg/net/networks.h"

namespace lapreg {

struct PretrainConfig {
  std::string preset = "lite";  // network preset (networks.h), fixing the render size
  std::string net_config;       // a JSON NetConfig file instead of the preset (other widths)
  int64_t steps = 2000;         // optimisation steps in all (a resumed run stops here too)
  double minutes = 0;           // wall-clock budget; 0 = none. Stops at whichever comes first
  int batch = 32;               // pose pairs per step
  double lr = 3e-4;             // Adam learning rate
  int val_pairs = 256;          // held-out pairs (evaluation split) for the validation RMSE
  int val_every = 100;          // steps between validations
  int checkpoint_every = 100;   // steps between checkpoints
  uint64_t seed = 0;            // initialisation, pairs, augmentation
  // Share of pairs whose current pose is the target's moved by a small random motion (rotation
  // about the liver's centroid up to near_deg, translation up to near_mm) instead of another bank
  // pose: bank pairs are tens of mm apart, while the agent must tell poses apart to a few mm
  // where it ends, so the regressor needs close pairs as well.
  double near_share = 0;
  double near_deg = 15;
  double near_mm = 30;
  // Early stop, by the held-out RMSE after one regression step (the median of the validation
  // every `val_every` steps): at or below `stop_rmse` mm, or once it has gained less than the share
  // `plateau_gain` over the last `plateau_steps` steps (the best so far against the best of that
  // many steps before). 0 = never. fit-agent splits its budget by them.
  double stop_rmse = 0;
  double plateau_gain = 0;
  int64_t plateau_steps = 1000;
  std::string device = "auto";              // "cpu", "cuda", or "auto" (CUDA when LibTorch has it)
  std::string progress_label = "pretrain";  // the progress line's (not a hyper-parameter)
  bool bf16 = false;            // bfloat16 compute (precision.h): about 2x on CPUs with AVX512-BF16
  AugmentConfig augment = [] {  // augmentation of the targets
    AugmentConfig a;
    a.enabled = true;
    return a;
  }();

  nlohmann::json ToJson() const;
  /// InputError naming the flag of the first bad field.
  void Validate() const;
};

/// One held-out validation: the step, and the median point RMSE (mm) after one regression step.
struct HeldOutRmse {
  int64_t step = 0;
  double rmse = 0;
};

/// Why pre-training stops early by `config`'s rules after the validations `history` (in step
/// order): "rmse", "plateau", or "" to go on.
std::string EarlyStop(const PretrainConfig& config, const std::vector<HeldOutRmse>& history);

/// Held-out point RMSE (mm) of pairs before and after one regression step.
struct RegressionEval {
  std::vector<double> before, after;
  double MedianBefore() const;
  double MedianAfter() const;
};

struct PretrainResult {
  int64_t steps = 0;
  double seconds = 0;         // this session's wall-clock
  double seconds_in_all = 0;  // over every session of the checkpoint
  bool interrupted = false;
  // Why it stopped: "steps", "minutes", "interrupted", or EarlyStop's "rmse" / "plateau".
  std::string stopped;
  std::vector<HeldOutRmse> history;  // every validation of the checkpoint, resumed ones included
  RegressionEval eval;
};

/// Trains (or resumes from `out` when `resume`), checkpointing to `out`; stops early when
/// `*stop` becomes true (Ctrl-C), saving first. Prints its progress to stderr.
PretrainResult Pretrain(const Patient& patient, const PoseBank& bank, const PretrainConfig& config,
                        const std::filesystem::path& out, bool resume,
                        const std::atomic<bool>* stop);

/// Eq. 2 between predicted and true corrections ([B, 3, 4] each): the mean of |A q + b|^2 over
/// points q with mean `mean` [B, 3] and second moment `second` [B, 3, 3], A = R_pred - R_true,
/// b = t_pred - t_true. [B], mm^2.
torch::Tensor CorrectionPointError(const torch::Tensor& pred, const torch::Tensor& truth,
                                   const torch::Tensor& mean, const torch::Tensor& second);

/// The held-out evaluation of a trained regressor (on the model's device).
RegressionEval EvaluateRegressor(PoseRegressor& model, const Patient& patient, const PoseBank& bank,
                                 int pairs, uint64_t seed);

/// "cpu", "cuda" or "auto"; InputError naming `flag` for others, or for "cuda" without CUDA.
torch::Device ResolveDevice(const std::string& name, const std::string& flag);

}  // namespace lapreg
