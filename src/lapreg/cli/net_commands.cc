// Subcommands that train networks: pretrain (the warm start), train (the agent), fit-agent (both
// within one budget, from the patient alone) and export-agent (a trained agent's weights alone,
// as models/ ships them).
#include <atomic>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "lapreg/cli/commands.h"
#include "lapreg/cli/frame_validation.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/rl/fit_agent.h"
#include "lapreg/rl/train.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/stats.h"

namespace lapreg::cli {
namespace {

std::atomic<bool> g_stop{false};
extern "C" void OnInterrupt(int) { g_stop = true; }

// Runs `work` with Ctrl-C setting g_stop instead of killing the process.
template <typename F>
auto WithStopOnInterrupt(F work) {
  g_stop = false;
  auto previous = std::signal(SIGINT, OnInterrupt);
  auto result = work(&g_stop);
  std::signal(SIGINT, previous);
  return result;
}

}  // namespace

namespace {
// pretrain's early stops (net/pretrain.h), for pretrain and fit-agent alike.
void AddEarlyStopOptions(CLI::App* cmd, PretrainConfig& c) {
  cmd->add_option("--stop-rmse", c.stop_rmse,
                  "Pre-training stops once its held-out RMSE after one regression step is at or "
                  "below this, mm (0 = never)")
      ->capture_default_str();
  cmd->add_option("--plateau-gain", c.plateau_gain,
                  "... or once that RMSE has gained less than this share over --plateau-steps "
                  "(0 = never)")
      ->capture_default_str();
  cmd->add_option("--plateau-steps", c.plateau_steps, "Window of --plateau-gain, steps")
      ->capture_default_str();
}

void AddTrainCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("train", "Train the registration agent (PPO) on a patient");
  struct Args {
    std::string patient, poses, encoder, preset = "lite", out;
    TrainConfig cfg;
    bool resume = false;
    int threads = 0;
  };
  auto a = std::make_shared<Args>();
  TrainConfig& c = a->cfg;
  cmd->add_option("--patient", a->patient, "Patient folder")->required();
  cmd->add_option("--poses", a->poses, "Pose bank file")->required();
  cmd->add_option("--encoder", a->encoder, "Pre-trained encoder (lapreg pretrain --out)");
  cmd->add_option("--preset", a->preset, "lite or paper; must be the encoder's")
      ->capture_default_str();
  cmd->add_option("--out", a->out, "Run directory")->required();
  cmd->add_option("--steps", c.steps, "Environment steps in all")->capture_default_str();
  cmd->add_option("--minutes", c.minutes, "Stop after this long in all (0 = no limit)")
      ->capture_default_str();
  cmd->add_flag("--resume", a->resume, "Continue the run in --out");
  cmd->add_option("--seed", c.seed, "Seed")->capture_default_str();
  cmd->add_option("--imitation-steps", c.imitation_steps,
                  "Steps of imitation of the greedy oracle (DAgger) before PPO")
      ->capture_default_str();
  cmd->add_option("--imitation-share", c.imitation_share,
                  "Instead of --imitation-steps: imitate for this share of --minutes")
      ->capture_default_str();
  cmd->add_option("--imitation-epochs", c.imitation_epochs, "Passes over each imitation rollout")
      ->capture_default_str();
  cmd->add_option("--imitation-lr", c.imitation_lr, "Learning rate while imitating")
      ->capture_default_str();
  cmd->add_flag("--freeze-fusion", c.freeze_fusion,
                "Keep the pre-trained fusion frozen; only the heads learn (fast on CPUs)");
  cmd->add_option("--envs", c.num_envs, "Environments stepped together")->capture_default_str();
  cmd->add_option("--rollout", c.rollout, "Environment steps per update")->capture_default_str();
  cmd->add_option("--epochs", c.epochs, "PPO epochs per update")->capture_default_str();
  cmd->add_option("--minibatch", c.minibatch, "Minibatch size")->capture_default_str();
  cmd->add_option("--lr", c.lr, "Adam learning rate")->capture_default_str();
  cmd->add_option("--max-steps", c.max_steps, "Step limit of an episode")->capture_default_str();
  cmd->add_option("--advance-window", c.advance_window,
                  "Episodes over which the curriculum's success rate is taken")
      ->capture_default_str();
  cmd->add_option("--checkpoint-every", c.checkpoint_every, "Updates between checkpoints")
      ->capture_default_str();
  AddSimToRealOptions(cmd, c.augment);
  cmd->add_option("--eval-pairs", c.eval_pairs, "Held-out pairs evaluated at the end")
      ->capture_default_str();
  cmd->add_option("--val-frames", c.val_frames,
                  "Folder of annotated frames (eval-frames' layout) to score the agent on; the "
                  "best-scoring agent is kept as RUN_DIR/best.pt");
  cmd->add_option("--val-every", c.val_every, "Updates between validations on --val-frames")
      ->capture_default_str();
  cmd->add_option("--val-inits", c.val_inits, "Random starts per frame of --val-frames")
      ->capture_default_str();
  AddComputeOptions(cmd, &c.device, &c.bf16);
  cmd->add_option("--threads", a->threads, "CPU threads (0 = all)")->capture_default_str();
  cmd->callback([=] {
    SetTorchThreads(a->threads);
    a->cfg.Validate();
    if (!a->resume) {
      if (a->encoder.empty()) FailInput("--encoder", "needed to start a run (or give --resume)");
      const std::string enc_preset = ReadCheckpointMeta(a->encoder, "pose_regressor").config.preset;
      NetConfig::Preset(a->preset);  // validates the name
      if (enc_preset != a->preset)
        FailInput("--preset",
                  "is " + a->preset + " but " + a->encoder + " was pre-trained as " + enc_preset);
      if (std::filesystem::exists(std::filesystem::path(a->out) / "agent.pt"))
        FailInput("--out", a->out + " already holds a run; continue it with --resume");
    }
    const Patient patient = LoadPatientWithReference(a->patient);
    const PoseBank bank = ReadPoseBank(a->poses, patient);
    const TrainResult r = WithStopOnInterrupt([&](const std::atomic<bool>* stop) {
      return Train(patient, bank, a->encoder, a->cfg, a->out, a->resume, stop,
                   FrameValidator(patient, bank));
    });
    std::printf("%s at %lld environment steps (%lld updates, curriculum stage %d) in %s. ",
                r.interrupted ? "interrupted" : "trained", (long long)r.steps, (long long)r.updates,
                r.stage, FormatDuration(r.seconds).c_str());
    if (r.eval.count > 0)
      std::printf(
          "Held-out: %d pairs, success (m < 50 mm^2) %.1f%%, final m median %.1f mm^2, "
          "median steps %.0f. ",
          r.eval.count, 100 * r.eval.success_rate, r.eval.median_final_m, r.eval.median_steps);
    if (r.best_val_update >= 0)
      std::printf("Best on the validation frames: update %lld (cost %.3f), in best.pt. ",
                  (long long)r.best_val_update, r.best_val_cost);
    std::printf("Run in %s%s\n", a->out.c_str(), r.interrupted ? " (continue with --resume)" : "");
  });
}

// The user's one command from a patient to an agent: rl/fit_agent.h, the recipe of runF and runG
// (lite preset, imitation then PPO with the fusion frozen) fitted to a wall-clock budget.
void AddFitAgentCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "fit-agent", "Pose bank, pre-training and training of an agent within one time budget");
  struct Args {
    std::string patient, out;
    FitAgentConfig cfg;
    bool resume = false, bf16 = false;
    int threads = 0;
    std::string device = "auto";
  };
  auto a = std::make_shared<Args>();
  FitAgentConfig& c = a->cfg;
  cmd->add_option("--patient", a->patient, "Patient folder")->required();
  cmd->add_option("--minutes", c.minutes, "The whole budget, over every session")
      ->capture_default_str();
  cmd->add_option("--out", a->out, "Run directory (the agent: --agent RUN_DIR)")->required();
  cmd->add_flag("--resume", a->resume, "Continue the fit in --out (--minutes may change)");
  cmd->add_option("--seed", c.seed, "Seed")->capture_default_str();
  cmd->add_option("--bank", c.bank_candidates, "Pose candidates drawn for the pose bank")
      ->capture_default_str();
  cmd->add_option("--preset", c.pretrain.preset, "lite (64 px) or paper (128 px)")
      ->capture_default_str();
  cmd->add_option("--pretrain-share", c.pretrain_share,
                  "Largest share of the budget that pre-training takes")
      ->capture_default_str();
  cmd->add_option("--reserve-share", c.reserve_share,
                  "Share kept for the closing evaluation and loading")
      ->capture_default_str();
  AddEarlyStopOptions(cmd, c.pretrain);
  cmd->add_option("--batch", c.pretrain.batch, "Pre-training's pose pairs per step")
      ->capture_default_str();
  cmd->add_option("--imitation-share", c.train.imitation_share,
                  "Share of the training time spent imitating the greedy oracle before PPO")
      ->capture_default_str();
  cmd->add_option("--envs", c.train.num_envs, "Training's environments stepped together")
      ->capture_default_str();
  cmd->add_option("--rollout", c.train.rollout, "Training's environment steps per update")
      ->capture_default_str();
  cmd->add_option("--minibatch", c.train.minibatch, "Training's minibatch size")
      ->capture_default_str();
  cmd->add_option("--max-steps", c.train.max_steps, "Step limit of an episode")
      ->capture_default_str();
  cmd->add_option("--eval-pairs", c.train.eval_pairs, "Held-out pairs evaluated at the end")
      ->capture_default_str();
  AddComputeOptions(cmd, &a->device, &a->bf16);
  cmd->add_option("--threads", a->threads, "CPU threads (0 = all)")->capture_default_str();
  cmd->callback([=] {
    SetTorchThreads(a->threads);
    a->cfg.pretrain.device = a->cfg.train.device = a->device;
    a->cfg.pretrain.bf16 = a->cfg.train.bf16 = a->bf16;
    a->cfg.Validate();
    NetConfig::Preset(a->cfg.pretrain.preset);  // validates the name
    const Patient patient = LoadPatientWithReference(a->patient);
    const FitAgentResult r = WithStopOnInterrupt([&](const std::atomic<bool>* stop) {
      return FitAgent(patient, a->cfg, a->out, a->resume, stop);
    });
    const nlohmann::json& j = r.report;
    const nlohmann::json &p = j.at("pretrain"), &t = j.at("train");
    std::printf(
        "%s in %s of the %s budget: a bank of %lld poses (%s); pre-training %lld steps "
        "in %s (held-out RMSE after one step %.2f mm, stopped by %s); training %lld "
        "steps in %s. ",
        r.interrupted ? "Interrupted" : "Fitted", FormatDuration(j.value("seconds", 0.0)).c_str(),
        FormatDuration(60 * j.value("minutes", 0.0)).c_str(),
        (long long)j.at("bank").value("poses", int64_t{0}),
        FormatDuration(j.at("bank").value("seconds", 0.0)).c_str(),
        (long long)p.value("steps", int64_t{0}), FormatDuration(p.value("seconds", 0.0)).c_str(),
        p.value("val_rmse_mm", NAN), p.value("stopped", std::string("-")).c_str(),
        (long long)t.value("steps", int64_t{0}), FormatDuration(t.value("seconds", 0.0)).c_str());
    if (t.contains("eval"))
      std::printf("Held-out: %d pairs, success (m < 50 mm^2) %.1f%%, final m median %.1f mm^2. ",
                  t.at("eval").value("pairs", 0), 100 * t.at("eval").value("success_rate", 0.0),
                  t.at("eval").value("median_final_m", NAN));
    std::printf("%s %s%s\n", r.interrupted ? "Fit in" : "Agent in", a->out.c_str(),
                r.interrupted ? " (continue with --resume)" : " (register --agent)");
  });
}

// A run's agent.pt holds Adam's state and the environments' beside the weights (three times
// their size); what --agent needs is the weights, the run's config.json and eval.json.
void AddExportAgentCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "export-agent", "Write a trained agent's weights alone, with its config and evaluation");
  struct Args {
    std::string agent, out;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--agent", a->agent, "RUN_DIR of lapreg train (or its agent.pt)")->required();
  cmd->add_option("--out", a->out, "Folder to write (agent.pt, config.json, eval.json)")
      ->required();
  cmd->callback([=] {
    namespace fs = std::filesystem;
    const fs::path from = AgentCheckpoint(a->agent);
    CheckpointReader file(from, "policy");
    const CheckpointMeta& meta = file.meta();
    Policy policy = LoadPolicy(file, torch::kCPU);
    // The header (hyper-parameters, step, curriculum) stays; the tensors of the environments'
    // state and Adam's do not.
    StagedPath out(a->out, StagedPath::Kind::kDirectory);
    SaveCheckpoint(out.path() / "agent.pt", meta, *policy, nullptr);
    const fs::path run = from.parent_path();  // the run's folder, as AgentCheckpoint found it
    for (const char* name : {"config.json", "eval.json"})
      if (fs::exists(run / name)) WriteFileAtomic(out.path() / name, ReadFileOrFail(run / name));
    out.Commit();
    std::printf("wrote %s: the policy of step %lld (%.1f MB, from %.1f MB)\n", a->out.c_str(),
                (long long)meta.step, fs::file_size(fs::path(a->out) / "agent.pt") / 1e6,
                fs::file_size(from) / 1e6);
  });
}

}  // namespace

void AddNetCommands(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "pretrain", "Pre-train the encoder by pose regression (the warm start of the agent)");
  struct Args {
    std::string patient, poses, out;
    PretrainConfig cfg;
    bool resume = false;
    int threads = 0;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--patient", a->patient, "Patient folder")->required();
  cmd->add_option("--poses", a->poses, "Pose bank file")->required();
  cmd->add_option("--preset", a->cfg.preset, "lite (64 px) or paper (128 px)")
      ->capture_default_str();
  cmd->add_option("--net-config", a->cfg.net_config,
                  "JSON network config (widths, input size) instead of the preset");
  cmd->add_option("--steps", a->cfg.steps, "Optimisation steps in all")->capture_default_str();
  cmd->add_option("--minutes", a->cfg.minutes, "Stop after this long (0 = no limit)")
      ->capture_default_str();
  cmd->add_option("--batch", a->cfg.batch, "Pose pairs per step")->capture_default_str();
  cmd->add_option("--lr", a->cfg.lr, "Adam learning rate")->capture_default_str();
  cmd->add_option("--near-share", a->cfg.near_share,
                  "Share of pairs made of a pose and a small random motion of it")
      ->capture_default_str();
  cmd->add_option("--near-deg", a->cfg.near_deg, "Largest rotation of those motions")
      ->capture_default_str();
  cmd->add_option("--near-mm", a->cfg.near_mm, "Largest translation of those motions")
      ->capture_default_str();
  AddEarlyStopOptions(cmd, a->cfg);
  cmd->add_option("--seed", a->cfg.seed, "Seed")->capture_default_str();
  AddSimToRealOptions(cmd, a->cfg.augment);
  cmd->add_option("--threads", a->threads, "CPU threads (0 = all)")->capture_default_str();
  AddComputeOptions(cmd, &a->cfg.device, &a->cfg.bf16);
  cmd->add_option("--out", a->out, "Checkpoint file (encoder.pt)")->required();
  cmd->add_flag("--resume", a->resume, "Continue the checkpoint at --out");
  cmd->callback([=] {
    SetTorchThreads(a->threads);
    const Patient patient = LoadPatientWithReference(a->patient);
    const PoseBank bank = ReadPoseBank(a->poses, patient);
    if (a->resume && !std::filesystem::exists(a->out))
      FailInput("--resume", "no checkpoint at " + a->out + " to resume");
    const PretrainResult r = WithStopOnInterrupt([&](const std::atomic<bool>* stop) {
      return Pretrain(patient, bank, a->cfg, a->out, a->resume, stop);
    });
    auto quartiles = [](const std::vector<double>& v) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "%.2f / %.2f / %.2f", Quantile(v, 0.25), Quantile(v, 0.5),
                    Quantile(v, 0.75));
      return std::string(buf);
    };
    const bool early = r.stopped == "rmse" || r.stopped == "plateau";
    std::cout << (r.interrupted ? "interrupted at step "
                  : early       ? "stopped early (held-out RMSE " + r.stopped + ") at step "
                                : std::string("trained to step "))
              << r.steps << " in " << r.seconds << " s. Held-out point RMSE (mm) over "
              << r.eval.before.size() << " pairs, quartiles 25 / 50 / 75 %: before "
              << quartiles(r.eval.before) << ", after one regression step "
              << quartiles(r.eval.after) << ". Wrote " << a->out
              << (r.interrupted ? " (continue with --resume)" : "") << "\n";
  });
  AddTrainCommand(app);
  AddFitAgentCommand(app);
  AddExportAgentCommand(app);
}

}  // namespace lapreg::cli
