// Training of the registration agent (paper, Training and Training schedule): PPO on the batched
// environment with the pre-trained encoder frozen, auxiliary BCE heads for step mode and
// termination, a curriculum on the success threshold, and (beyond the paper) an imitation warm
// start from the greedy oracle (DAgger). The loop itself reads top to bottom in train.cc.
//
// A run directory holds:
//   config.json    hyper-parameters, network, patient and inputs (written at start)
//   agent.pt       the policy, Adam's state and the environments' state (checkpoint.h), written
//                  atomically after every `checkpoint_every` updates and on exit, Ctrl-C included
//   metrics.jsonl  one JSON object per update; the metrics are documented in docs/training.md
//   eval.json      the held-out evaluation at the end of training
//   best.pt        with --val-frames: the policy (weights only) of the update whose validation on
//                  the annotated frames scored best so far (MakeValidator below)
// --resume continues from agent.pt exactly as the uninterrupted run would have gone on (same
// seeds, same episodes), given the same thread count.
#pragma once

#include <atomic>
#include <cmath>
#include <filesystem>
#include <functional>
#include <map>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "lapreg/env/augment.h"
#include "lapreg/env/pose_bank.h"
#include "lapreg/model/patient.h"
#include "lapreg/rl/agent.h"

namespace lapreg {

struct TrainConfig {
  // Run
  int64_t steps = 1'000'000;    // environment steps in all, imitation included
  double minutes = 0;           // wall-clock budget over all sessions of the run; 0 = none
  uint64_t seed = 0;            // heads' initialisation, episodes, actions, minibatches
  std::string device = "auto";  // "cpu", "cuda" or "auto"
  bool bf16 = false;    // bfloat16 compute (precision.h); like device, a resumed run takes it anew
  int num_envs = 64;    // environments stepped together
  int rollout = 4096;   // environment steps per update (num_envs x rollout length)
  int max_steps = 256;  // step limit of a training episode
  // PPO (paper, Training)
  int epochs = 4;              // optimisation passes over a rollout
  int minibatch = 128;         // samples per gradient step
  double lr = 1e-4;            // Adam learning rate
  double gamma = 0.98;         // discount
  double gae_lambda = 0.95;    // GAE parameter
  double clip = 0.3;           // PPO ratio clip, also the value clip
  double vf_coef = 0.3;        // value loss weight
  double ent_coef = 0.05;      // entropy bonus, annealed linearly to 0 over the PPO steps
  double max_grad_norm = 0.5;  // gradient-norm clip
  double aux_coef = 0.5;       // weight of the step-mode and terminate BCE losses
  double term_pos_weight = 2;  // BCE weight of positive (m < 50 mm^2) terminate labels
  bool freeze_fusion = false;  // keep the pre-trained fusion frozen too; rollouts then store
                               // embeddings and an update runs only the heads (fast on a CPU)
  // Curriculum (paper, Curriculum on the success threshold)
  std::vector<double> curriculum = {500, 300, 100, 10};  // m_succ per stage, mm^2
  double advance_rate = 0.8;    // success rate over the window that advances a stage
  int advance_window = 200;     // episodes of the current stage that the rate is taken over
  int heads_from_stage = 2;     // from this stage on the step and terminate heads act in training
  double term_threshold = 0.8;  // terminate probability that ends a training episode then
  // Imitation warm start (beyond the paper)
  int64_t imitation_steps = 0;  // DAgger environment steps before PPO; 0 = none
  // Instead, with `minutes`: imitate until this share of the budget is spent (the step where
  // imitation ended is kept with the run, so that a resumed run goes on as it would have).
  // Steps of imitation cost more than PPO's (the oracle labels every state), so a budget, not a
  // count of steps, is what a caller splitting wall-clock (fit-agent) knows. 0 = none.
  double imitation_share = 0;
  int imitation_epochs = 4;    // passes over each imitation rollout
  double imitation_lr = 1e-3;  // Adam learning rate while imitating (supervised, so larger)
  // Operation
  int checkpoint_every = 1;              // updates between checkpoints written to disk
  std::string progress_label = "train";  // the progress line's (not saved with the run)
  int eval_pairs = 200;                  // held-out pose pairs evaluated at the end (0 = none)
  // Validation on annotated frames (sim-to-real): with a folder, every `val_every` updates and
  // after the one that reaches `steps`, the policy registers each frame from `val_inits` random
  // starts (the validator of Train's caller); best.pt keeps the best-scoring policy.
  std::string val_frames;  // folder of annotated frames (eval-frames' layout); empty = none
  int val_every = 10;      // updates between validations
  int val_inits = 4;       // random starts per frame
  // Targets' augmentation (env/augment.h): the paper's, always on; the sim-to-real ones as set
  AugmentConfig augment = [] {
    AugmentConfig a;
    a.enabled = true;
    return a;
  }();

  void Validate() const;
  nlohmann::json ToJson() const;
  /// Reads what ToJson wrote (resuming); InputError naming `what` on bad fields.
  static TrainConfig FromJson(const nlohmann::json& j, const std::string& what);
};

/// A policy's score on held-out annotated frames: `cost` (lower is better) picks best.pt, and
/// `metrics` ("val/..." names) join that update's line of metrics.jsonl.
struct Validation {
  double cost = NAN;
  std::map<std::string, double> metrics;
};
using Validator = std::function<Validation(Policy& policy)>;
/// The validator of a run with `config.val_frames`, for a policy of `input_size` px renders:
/// made once the run's configuration is known (a resumed run keeps its own folder).
using MakeValidator = std::function<Validator(const TrainConfig& config, int input_size)>;

struct TrainResult {
  int64_t steps = 0;    // environment steps done
  int64_t updates = 0;  // imitation and PPO updates done
  double seconds = 0;   // wall-clock over all sessions
  bool interrupted = false;
  int stage = 0;                 // curriculum stage reached
  RegistrationSummary eval;      // held-out evaluation (when run)
  int64_t best_val_update = -1;  // the update best.pt holds (-1: no validation)
  double best_val_cost = NAN;
};

/// Trains into `run_dir` (created), from the pre-training checkpoint `encoder`, or resumes the
/// run there. Stops at `config.steps`, at `config.minutes`, or when `*stop` becomes true,
/// checkpointing first. Prints its progress to stderr. A run with `val_frames` needs
/// `make_validator` (InputError naming --val-frames otherwise).
TrainResult Train(const Patient& patient, const PoseBank& bank,
                  const std::filesystem::path& encoder, const TrainConfig& config,
                  const std::filesystem::path& run_dir, bool resume, const std::atomic<bool>* stop,
                  const MakeValidator& make_validator = {});

}  // namespace lapreg
