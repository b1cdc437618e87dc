// Validation of a training run on annotated frames (train --val-frames): the frames read once,
// then every validation registers each of them with the policy as `eval-frames --methods rl`
// does (the same random starts for the same seed and count) and scores the result.
//
// The score, val/cost, is the mean over the frames of the frame search's alignment cost at its
// fine size (optim/frame_search.h: the cost by which `register --method cmaes` picks its pose);
// beside it, the full-resolution measures of eval-frames averaged over the frames.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "lapreg/cli/commands.h"
#include "lapreg/rl/train.h"

namespace lapreg::cli {

class FrameValidation {
 public:
  /// The frames of `frames.dir` (all, as eval-frames lists them), `inits` random starts of
  /// `bank` each (seeded as eval-frames seeds them from `seed`), targets at `agent_size` px for
  /// the policy. InputError naming the folder or file when a frame is unreadable. Keeps
  /// references to `patient` and `bank`.
  FrameValidation(const Patient& patient, const PoseBank& bank, const FrameChoice& frames,
                  int inits, uint64_t seed, int agent_size, const FrameSearchConfig& search = {});
  ~FrameValidation();

  /// Registers every frame with `policy` (`config`: its inference, e.g. the step limit) and
  /// scores the poses: Validation::cost (val/cost), and as metrics val/dice, val/ligament_px,
  /// val/ridge_px, val/silhouette_px, val/reprojection_px (means over the frames that have the
  /// structure), val/confident_rate (share of frames whose pose passed the terminate threshold),
  /// val/seconds, val/frames.
  Validation Score(Policy& policy, const RegisterConfig& config) const;

 private:
  struct Frame;
  const Patient& patient_;
  const PoseBank& bank_;
  FrameSearchConfig search_;
  std::unique_ptr<Renderer> fine_;  // the search's fine renders
  std::vector<Frame> frames_;
};

/// The validator of train --val-frames: FrameValidation of `config.val_frames` with
/// `config.val_inits` starts and `config.seed`, scoring with the run's step limit.
MakeValidator FrameValidator(const Patient& patient, const PoseBank& bank);

}  // namespace lapreg::cli
