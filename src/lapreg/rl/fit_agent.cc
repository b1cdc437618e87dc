#include "lapreg/rl/fit_agent.h"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include "lapreg/env/pose_bank.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/progress.h"

namespace fs = std::filesystem;

namespace lapreg {

void FitAgentConfig::Validate() const {
  if (!(minutes > 0)) FailInput("--minutes", "must be > 0");
  if (bank_candidates < 100) FailInput("--bank", "must be >= 100");
  if (!(pretrain_share > 0 && pretrain_share < 1))
    FailInput("--pretrain-share", "must lie in (0, 1)");
  if (!(reserve_share >= 0 && pretrain_share + reserve_share < 1))
    FailInput("--reserve-share", "must be >= 0 and leave training a share beside --pretrain-share");
  PretrainConfig p = pretrain;
  p.minutes = minutes;
  p.Validate();
  TrainConfig t = train;
  t.minutes = minutes;
  t.Validate();
}

namespace {

// What a resumed fit must share with the fit it continues: all but the budget and the compute
// choices (device, bfloat16), which a later session may change.
nlohmann::json Settings(const FitAgentConfig& c) {
  nlohmann::json p = c.pretrain.ToJson(), t = c.train.ToJson();
  for (const char* k : {"minutes", "steps", "seed", "bf16", "device"}) {
    p.erase(k);
    t.erase(k);
  }
  return {{"seed", c.seed},
          {"bank_candidates", c.bank_candidates},
          {"pretrain_share", c.pretrain_share},
          {"reserve_share", c.reserve_share},
          {"pretrain", p},
          {"train", t}};
}

// The wall-clock a checkpoint's stage has spent over its sessions (0 when there is none yet).
double CheckpointSeconds(const fs::path& path, const std::string& kind) {
  if (!fs::exists(path)) return 0;
  const CheckpointMeta meta = ReadCheckpointMeta(path, kind);
  const auto it = meta.extra.find("seconds");
  return it != meta.extra.end() && it->is_number() ? it->get<double>() : 0;
}

}  // namespace

FitAgentResult FitAgent(const Patient& patient, const FitAgentConfig& config, const fs::path& out,
                        bool resume, const std::atomic<bool>* stop) {
  config.Validate();
  const fs::path fit_path = out / "fit.json", bank_path = out / "poses.bank",
                 encoder = out / "encoder.pt", agent = out / "agent.pt";
  nlohmann::json state;
  if (resume) {
    if (!fs::exists(fit_path)) FailInput("--resume", "no fit to continue at " + fit_path.string());
    state = nlohmann::json::parse(ReadFileOrFail(fit_path), nullptr, false);
    auto stage_ok = [&](const char* k) {
      return state.contains(k) && state[k].is_object() && state[k].contains("done") &&
             state[k]["done"].is_boolean() && state[k].contains("seconds") &&
             state[k]["seconds"].is_number();
    };
    if (state.is_discarded() || !state.is_object() || !state.contains("settings") ||
        !stage_ok("bank") || !stage_ok("pretrain") || !stage_ok("train") ||
        !state.contains("other_seconds") || !state["other_seconds"].is_number())
      FailInput(fit_path, "not a fit-agent state file");
    const nlohmann::json diff = nlohmann::json::diff(state["settings"], Settings(config));
    if (!diff.empty())
      FailInput("--resume", "the fit in " + out.string() + " was made with other settings (" +
                                diff[0].value("path", std::string("?")) +
                                " differs); give the same ones, or another --out");
  } else {
    if (fs::exists(fit_path))
      FailInput("--out", out.string() + " already holds a fit; continue it with --resume");
    fs::create_directories(out);
    state = {{"settings", Settings(config)},
             {"bank", {{"done", false}, {"seconds", 0.0}}},
             {"pretrain", {{"done", false}, {"seconds", 0.0}}},
             {"train", {{"done", false}, {"seconds", 0.0}}},
             {"other_seconds", 0.0}};
  }
  state["minutes"] = config.minutes;  // a resumed fit may be given another budget

  // Time: each stage's own from its checkpoint (so that a fit killed outright still counts what
  // its checkpoints hold), the rest (loading, evaluations) measured here and kept in fit.json.
  const auto t0 = std::chrono::steady_clock::now();
  auto session = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };
  auto stage_seconds = [&] {
    return state["bank"]["seconds"].get<double>() + state["pretrain"]["seconds"].get<double>() +
           state["train"]["seconds"].get<double>();
  };
  state["pretrain"]["seconds"] = CheckpointSeconds(encoder, "pose_regressor");
  state["train"]["seconds"] = CheckpointSeconds(agent, "policy");
  const double other_before = state["other_seconds"], stages_before = stage_seconds();
  auto spent = [&] { return other_before + stages_before + session(); };
  auto save = [&] {
    state["other_seconds"] = other_before + session() - (stage_seconds() - stages_before);
    state["seconds"] = stage_seconds() + state["other_seconds"].get<double>();
    WriteFileAtomic(fit_path, state.dump(2) + "\n");
  };
  const double budget = 60 * config.minutes;
  FitAgentResult result;
  auto finish = [&](bool interrupted) {
    save();
    result.interrupted = interrupted;
    result.report = state;
    return result;
  };
  auto announce = [&](const char* stage, double at_most) {
    std::fprintf(stderr, "fit-agent: %s for at most %s (%s of the %s budget left)\n", stage,
                 FormatDuration(at_most).c_str(),
                 FormatDuration(std::max(0.0, budget - spent())).c_str(),
                 FormatDuration(budget).c_str());
  };

  // ---- 1/3: the pose bank ----------------------------------------------------------------------
  PoseBank bank;
  if (!state["bank"]["done"].get<bool>()) {
    PoseBankParams params;
    params.candidates = config.bank_candidates;
    params.seed = config.seed;
    const auto b0 = std::chrono::steady_clock::now();
    bank = GeneratePoseBankShown(patient, params, "fit-agent 1/3 poses", "--bank", "draw more");
    WritePoseBank(bank_path, bank);
    state["bank"] = {
        {"done", true},
        {"poses", bank.poses.size()},
        {"seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - b0).count()}};
    save();
  } else {
    bank = ReadPoseBank(bank_path, patient);
  }
  if (stop && *stop) return finish(true);

  // ---- 2/3: pre-training, until its early stops or its share of the budget -----------------
  // A budget too small for a stage still gets its first step (pre-training) or update
  // (training): the fit always ends with an agent, and fit.json says how long it took.
  if (!state["pretrain"]["done"].get<bool>()) {
    const double left = config.pretrain_share * budget - spent();
    if (left > 0 || !fs::exists(encoder)) {
      announce("[2/3] pre-training", std::max(0.0, left));
      PretrainConfig pc = config.pretrain;
      pc.steps = kNoTotal;
      pc.minutes = std::max(left, 1.0) / 60;
      pc.seed = config.seed;
      pc.progress_label = "fit-agent 2/3 pretrain";
      const PretrainResult r = Pretrain(patient, bank, pc, encoder, fs::exists(encoder), stop);
      state["pretrain"]["seconds"] = r.seconds_in_all;
      state["pretrain"]["steps"] = r.steps;
      state["pretrain"]["stopped"] = r.stopped;
      state["pretrain"]["val_rmse_mm"] = r.eval.MedianAfter();
      if (r.interrupted) return finish(true);
    }
    state["pretrain"]["done"] = true;
    save();
  }

  // ---- 3/3: imitation, then PPO, for what is left; the closing held-out evaluation ----------
  if (!state["train"]["done"].get<bool>()) {
    // Train's budget is over all its sessions: the whole budget but the reserve, less what the
    // other stages have spent.
    const double train_budget =
        (1 - config.reserve_share) * budget - (spent() - state["train"]["seconds"].get<double>());
    announce("[3/3] training",
             std::max(0.0, train_budget - state["train"]["seconds"].get<double>()));
    TrainConfig tc = config.train;
    tc.steps = kNoTotal;
    tc.minutes = std::max(train_budget, 1.0) / 60;
    tc.seed = config.seed;
    tc.progress_label = "fit-agent 3/3 train";
    const TrainResult r = Train(patient, bank, encoder, tc, out, fs::exists(agent), stop);
    state["train"]["seconds"] = r.seconds;
    state["train"]["steps"] = r.steps;
    state["train"]["updates"] = r.updates;
    state["train"]["curriculum_stage"] = r.stage;
    if (r.interrupted) return finish(true);
    state["train"]["done"] = true;
    if (r.eval.count > 0)
      state["train"]["eval"] = {{"pairs", r.eval.count},
                                {"success_rate", r.eval.success_rate},
                                {"median_final_m", r.eval.median_final_m},
                                {"median_steps", r.eval.median_steps}};
  }
  return finish(false);
}

}  // namespace lapreg
