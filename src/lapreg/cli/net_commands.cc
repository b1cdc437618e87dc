// Subcommands of the networks: pretrain.
#include <atomic>
#include <csignal>
#include <iostream>

#include "lapreg/cli/commands.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/stats.h"

namespace lapreg::cli {
namespace {

std::atomic<bool> g_stop{false};
extern "C" void OnInterrupt(int) { g_stop = true; }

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
  cmd->add_option("--seed", a->cfg.seed, "Seed")->capture_default_str();
  cmd->add_option("--threads", a->threads, "CPU threads (0 = all)")->capture_default_str();
  cmd->add_option("--device", a->cfg.device, "cpu, cuda or auto")->capture_default_str();
  cmd->add_option("--out", a->out, "Checkpoint file (encoder.pt)")->required();
  cmd->add_flag("--resume", a->resume, "Continue the checkpoint at --out");
  cmd->callback([=] {
    if (a->threads > 0) torch::set_num_threads(a->threads);
    const Patient patient = LoadPatientWithReference(a->patient);
    const PoseBank bank = ReadPoseBank(a->poses, patient);
    if (a->resume && !std::filesystem::exists(a->out))
      FailInput("--resume", "no checkpoint at " + a->out + " to resume");
    g_stop = false;
    auto previous = std::signal(SIGINT, OnInterrupt);
    const PretrainResult r = Pretrain(patient, bank, a->cfg, a->out, a->resume, &g_stop);
    std::signal(SIGINT, previous);
    auto quartiles = [](const std::vector<double>& v) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "%.2f / %.2f / %.2f", Quantile(v, 0.25), Quantile(v, 0.5),
                    Quantile(v, 0.75));
      return std::string(buf);
    };
    std::cout << (r.interrupted ? "interrupted at step " : "trained to step ") << r.steps << " in "
              << r.seconds << " s. Held-out point RMSE (mm) over " << r.eval.before.size()
              << " pairs, quartiles 25 / 50 / 75 %: before " << quartiles(r.eval.before)
              << ", after one regression step " << quartiles(r.eval.after) << ". Wrote " << a->out
              << (r.interrupted ? " (continue with --resume)" : "") << "\n";
  });
}

}  // namespace lapreg::cli
