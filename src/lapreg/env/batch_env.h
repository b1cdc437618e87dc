// N registration environments stepped as one batch (paper, Environment design, Episode
// construction and termination).
//
// An episode draws two poses of one split of the pose bank: the target, rendered (and, in
// training, augmented) once and cached, and the initial pose. Each step applies one move per
// environment (moves.h) and renders all current views into one batch tensor. Rewards follow
// reward.h. An episode ends on success (m < success_m), at max_steps, or when the policy
// terminates; the final reward then adds FinalReward.
//
// Empty views: a move after which the liver covers at most `empty_pixels` pixels is undone (the
// pose reverts, so the observation and m stay) and rewarded as a worsening step; the episode
// goes on. The paper's code ends such episodes; undoing keeps the agent learning from near the
// edge of the view, and the step limit still bounds the episode.
//
// Auto-reset: an environment whose episode ended in a Step() starts its next episode within the
// same call. After Step(), `done[i]`, `m[i]`, `steps[i]` and `end_reason[i]` describe the ended
// episode, while `obs[i]` and `target[i]` already show the new one.
//
// Environment i draws from its own generator seeded seed + i: the same seed reproduces a run bit
// for bit.
#pragma once

#include <torch/types.h>

#include <random>
#include <string>
#include <vector>

#include "lapreg/env/augment.h"
#include "lapreg/env/moves.h"
#include "lapreg/env/pose_bank.h"
#include "lapreg/env/reward.h"
#include "lapreg/render/observation.h"

namespace lapreg {

enum class EndReason : int8_t { kNone = 0, kSuccess = 1, kStepLimit = 2, kTerminated = 3 };

struct EnvConfig {
  int num_envs = 16;                    // environments in the batch
  uint64_t seed = 0;                    // environment i uses seed + i
  int size = 64;                        // observation size, px (square)
  StepSizes steps;                      // coarse and fine step sizes
  Pivot pivot = Pivot::kLiverCentroid;  // rotation centre (moves.h)
  int max_steps = 256;                  // step limit of an episode
  double success_m = 10.0;  // mm^2; an episode succeeds below it (the curriculum lowers it)
  int empty_pixels = 0;     // a view with at most this many liver pixels is empty
  RewardConfig reward;
  AugmentConfig augment;        // applied to targets (enable for training); its deformed copies
                                // are made from `seed`
  Split split = Split::kTrain;  // which half of the pose bank episodes draw from

  void Validate() const;
};

/// Everything that decides an environment batch's future: restoring it continues a run exactly
/// (training checkpoints). The current views are not part of it; they are re-rendered.
struct EnvState {
  std::vector<Mat4> cur, tgt;
  std::vector<int> step_count;
  std::vector<std::string> rngs;  // each generator's state, as its operator<< writes it
  torch::Tensor target;           // [N, 6, H, W] cached (augmented) targets
  torch::Tensor m0;               // [N] float64
};

struct Action {
  int move = 0;  // 0..11, see MoveName
  StepMode mode = StepMode::kCoarse;
  bool terminate = false;  // ends the episode instead of moving
};

class BatchEnv {
 public:
  /// `bank` may be empty when episodes are only started with StartEpisode.
  BatchEnv(const Patient& patient, const PoseBank& bank, const EnvConfig& config);

  /// Starts a new episode in every environment.
  void Reset();
  /// One action per environment; fills the tensors below.
  void Step(const std::vector<Action>& actions);
  /// Starts environment i's episode at given poses instead of drawn ones (tests, registration).
  void StartEpisode(int i, const Mat4& target, const Mat4& start);
  /// Starts environment i at `start` against a given target observation ([6, H, W] floats, a
  /// real frame's) whose pose is unknown: m is NaN and steps are rewarded 0.
  void StartEpisode(int i, const float* target_observation, const Mat4& start);
  /// Pixels hidden in every view from now on (a real frame's instruments): H*W bytes, 1 =
  /// visible, as the frame's target has them; empty = all visible.
  void SetVisibility(std::vector<uint8_t> visible);

  /// The state to resume from, and its restoration (InputError when it does not fit this batch).
  EnvState State() const;
  void Restore(const EnvState& state);

  const EnvConfig& config() const { return config_; }
  int size() const { return config_.num_envs; }
  void set_success_m(double m) { config_.success_m = m; }
  const Mat4& pose(int i) const { return cur_[i]; }
  const Mat4& target_pose(int i) const { return tgt_[i]; }  // meaningless when unknown
  bool target_pose_known(int i) const { return known_[i]; }
  const PointMoments& liver_moments() const { return moments_; }
  const Vec3& liver_centroid() const { return moments_.mean; }
  double CurrentM(int i) const;  // NaN when the target's pose is unknown

  torch::Tensor obs;         // [N, 6, H, W] float32, current views
  torch::Tensor target;      // [N, 6, H, W] float32, cached targets
  torch::Tensor reward;      // [N] float32, of the last step
  torch::Tensor done;        // [N] bool, the last step ended the episode
  torch::Tensor m;           // [N] float64, mm^2 after the last step (final m when done)
  torch::Tensor m0;          // [N] float64, m at the start of the current episode
  torch::Tensor steps;       // [N] int32, steps taken (the ended episode's when done)
  torch::Tensor end_reason;  // [N] int8, EndReason of the last step
  torch::Tensor undone;      // [N] bool, the last move emptied the view and was undone

 private:
  void StartEpisodes(const std::vector<int>& envs);  // draws poses, then renders
  void RenderEpisodeStarts(const std::vector<int>& envs);
  const uint8_t* Visibility() const { return visibility_.empty() ? nullptr : visibility_.data(); }
  int LiverPixels(int i) const;

  EnvConfig config_;
  Renderer renderer_;
  TargetModels target_models_;  // targets: renderer_ or its deformed copies (augment.h)
  PointMoments moments_;
  std::vector<Mat4> bank_poses_;  // of the split
  std::vector<std::mt19937_64> rngs_;
  std::vector<Mat4> cur_, tgt_;
  std::vector<char> known_;  // whether tgt_[i] is the target's pose
  std::vector<int> step_count_;
  std::vector<uint8_t> visibility_;  // empty: all visible
};

}  // namespace lapreg
