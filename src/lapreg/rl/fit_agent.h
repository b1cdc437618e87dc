// An agent from a patient's files within one wall-clock budget (fit-agent): a pose bank, the
// encoder's pre-training, then imitation and PPO, and the closing held-out evaluation. The
// budget is split by measurement: pre-training, which bounds the agent (BENCHMARKS.md, "What
// bounds the agent"), goes on until its held-out RMSE is good enough, stops improving at a rate
// that pays, or has spent its share; training gets the rest, whatever pre-training left.
//
// Layout of the run's folder: poses.bank, encoder.pt (pretrain's checkpoint), the training run
// itself (agent.pt, config.json, metrics.jsonl, eval.json: what --agent reads), and fit.json, the
// fit's own state and report. Every stage resumes from its checkpoint; a resumed fit counts the
// time of its earlier sessions against the budget.
#pragma once

#include <atomic>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "lapreg/model/patient.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/rl/train.h"

namespace lapreg {

struct FitAgentConfig {
  double minutes = 60;              // the whole budget, over every session of the fit
  uint64_t seed = 0;                // the pose bank's, pre-training's and training's
  int64_t bank_candidates = 20000;  // pose candidates drawn (poses --count)
  // The largest share of the budget that pre-training may take. runF and runG spent 71-75 % of
  // their time pre-training (BENCHMARKS.md); the training after needs the rest.
  double pretrain_share = 0.7;
  // Kept for what no stage predicts: loading, and the closing evaluation's misprediction (train
  // holds its predicted time within its own budget).
  double reserve_share = 0.02;
  // Pre-training's own settings; its steps, minutes and seed are set here. The recipe's early
  // stops: an encoder at runF's held-out RMSE (5.0 mm after one step) gave 81 % success, runG's
  // (5.1 mm) 79 %: below 4.5 mm more pre-training buys less than training does. A gain under
  // 2 % in 1,000 steps is a plateau (runF's encoder still gained 6 % a thousand steps at 14,000).
  PretrainConfig pretrain = [] {
    PretrainConfig p;
    p.stop_rmse = 4.5;
    p.plateau_gain = 0.02;
    p.plateau_steps = 1000;
    return p;
  }();
  // Training's settings; steps, minutes, seed and the imitation are set here: imitation for 60 %
  // of the training time (runF imitated for 35 of its 60 minutes), with the fusion frozen (the
  // CPU's fast path: only the heads learn).
  TrainConfig train = [] {
    TrainConfig t;
    t.freeze_fusion = true;
    t.imitation_share = 0.6;
    return t;
  }();

  /// InputError naming the flag of the first bad field.
  void Validate() const;
};

struct FitAgentResult {
  bool interrupted = false;
  // fit.json as written last: "config", the stages' "bank", "pretrain" and "train" (each with
  // "done" and "seconds"; pre-training's "steps", "stopped" and held-out "val_rmse_mm";
  // training's "steps" and its closing evaluation "eval"), "other_seconds" (loading, the
  // evaluations) and "seconds", the fit's wall-clock over every session.
  nlohmann::json report;
};

/// Fits an agent into `out` (a folder), or resumes the fit there; stops early when `*stop`
/// becomes true, every stage checkpointed. Writes out/fit.json after each stage. Prints its
/// progress to stderr as one sequence of stages.
FitAgentResult FitAgent(const Patient& patient, const FitAgentConfig& config,
                        const std::filesystem::path& out, bool resume,
                        const std::atomic<bool>* stop);

}  // namespace lapreg
