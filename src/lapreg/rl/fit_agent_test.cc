#include "lapreg/rl/fit_agent.h"

#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <thread>

#include "lapreg/cli/commands.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/rl/agent.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

namespace fs = std::filesystem;

const testing::PhantomWithBank& Data() { return testing::SharedPhantom(); }

// A fit at the phantom's scale: a small bank, tiny pre-training steps validated often, tiny
// training updates. Its budget of seconds needs a larger reserve than an hour's 2 %: loading
// takes seconds whatever the budget, and tests run side by side slow it unpredictably.
FitAgentConfig TinyFit(double minutes) {
  FitAgentConfig c;
  c.minutes = minutes;
  c.reserve_share = 0.2;
  c.seed = 4;
  c.bank_candidates = 1500;
  c.pretrain.batch = 4;
  c.pretrain.val_pairs = 8;
  c.pretrain.val_every = 5;
  c.pretrain.checkpoint_every = 5;
  c.pretrain.device = "cpu";
  // Tiny updates, trained as fit-agent trains: imitation for a share of the time, the fusion
  // frozen.
  c.train = testing::TinyTraining();
  c.train.imitation_steps = 0;
  c.train.imitation_share = 0.6;
  c.train.freeze_fusion = true;
  return c;
}

double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Stopped (as Ctrl-C would) once pre-training has checkpointed, then resumed: every stage ends,
// the agent registers, and the budget holds over both sessions, each of which counts.
TEST(FitAgent, FitsWithinItsBudgetAcrossAnInterruption) {
  const auto& d = Data();
  testing::TempDir tmp;
  const fs::path out = tmp / "fit";
  FitAgentConfig cfg = TinyFit(0.6);
  cfg.pretrain_share = 0.4;  // time for a few updates of each of imitation and PPO
  cfg.train.imitation_share = 0.3;
  std::atomic<bool> stop{false};
  std::thread watcher([&] {
    while (!stop && !fs::exists(out / "encoder.pt"))
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    stop = true;
  });
  const auto t0 = std::chrono::steady_clock::now();
  const FitAgentResult first = FitAgent(d.patient, cfg, out, false, &stop);
  const double first_wall = SecondsSince(t0);
  stop = true;
  watcher.join();
  ASSERT_TRUE(first.interrupted);
  EXPECT_TRUE(first.report["bank"]["done"].get<bool>());
  EXPECT_FALSE(first.report["pretrain"]["done"].get<bool>());
  EXPECT_GT(first.report["pretrain"]["steps"].get<int64_t>(), 0);
  // The session's own time is what it says it spent.
  EXPECT_NEAR(first.report["seconds"].get<double>(), first_wall, 1.0);

  // A fit is not started twice, nor continued with other settings.
  testing::ExpectInputError([&] { FitAgent(d.patient, cfg, out, false, nullptr); },
                            "already holds a fit");
  FitAgentConfig other = cfg;
  other.pretrain.batch = 8;
  testing::ExpectInputError([&] { FitAgent(d.patient, other, out, true, nullptr); },
                            "/pretrain/batch differs");

  const auto t1 = std::chrono::steady_clock::now();
  const FitAgentResult r = FitAgent(d.patient, cfg, out, true, nullptr);
  const double second_wall = SecondsSince(t1);
  ASSERT_FALSE(r.interrupted);
  const nlohmann::json& j = r.report;
  for (const char* stage : {"bank", "pretrain", "train"})
    EXPECT_TRUE(j[stage]["done"].get<bool>()) << stage;
  EXPECT_GT(j["bank"]["poses"].get<int>(), 100);
  EXPECT_GT(j["pretrain"]["steps"].get<int64_t>(), first.report["pretrain"]["steps"]);
  EXPECT_EQ(j["pretrain"]["stopped"], "minutes");  // the tiny encoder reaches no early stop
  EXPECT_TRUE(std::isfinite(j["pretrain"]["val_rmse_mm"].get<double>()));
  EXPECT_GT(j["train"]["steps"].get<int64_t>(), 0);
  EXPECT_EQ(j["train"]["eval"]["pairs"], 6);
  // Both sessions count, and together they keep the budget: pre-training ends at its share,
  // training at the whole less the reserve, which the closing evaluation and loading fit in.
  const double budget = 60 * cfg.minutes;
  EXPECT_NEAR(j["seconds"].get<double>(), first_wall + second_wall, 2.0);
  EXPECT_LE(j["seconds"].get<double>(), 1.05 * budget);
  // Not much less either: the reserve and the update that training does not start for lack of
  // time at most are left.
  EXPECT_GE(j["seconds"].get<double>(), (1 - cfg.reserve_share - 0.1) * budget);
  EXPECT_LE(j["bank"]["seconds"].get<double>() + j["pretrain"]["seconds"].get<double>(),
            cfg.pretrain_share * budget + 1.0);
  // Training's window, 40 % here, less its closing evaluation's predicted time and the update
  // it had no time for: seconds each at this scale.
  EXPECT_GE(j["train"]["seconds"].get<double>(), 0.1 * budget);
  EXPECT_EQ(nlohmann::json::parse(ReadFileOrFail(out / "fit.json")), j);

  // The folder is an agent: it registers, and its log shows imitation, then PPO.
  Policy agent = LoadPolicy(cli::AgentCheckpoint(out), torch::kCPU);
  EXPECT_TRUE(agent);
  std::ifstream metrics(out / "metrics.jsonl");
  std::vector<std::string> phases;
  for (std::string line; std::getline(metrics, line);)
    phases.push_back(nlohmann::json::parse(line)["charts/phase"]);
  ASSERT_GE(phases.size(), 2u);
  EXPECT_EQ(phases.front(), "imitation");
  EXPECT_EQ(phases.back(), "ppo");
  EXPECT_TRUE(std::is_sorted(phases.begin(), phases.end()));  // "imitation" < "ppo": one switch
}

// An encoder good enough ends pre-training at once: training gets all the time it leaves.
TEST(FitAgent, AnEarlyStopOfPretrainingGivesTrainingTheRest) {
  const auto& d = Data();
  testing::TempDir tmp;
  FitAgentConfig cfg = TinyFit(0.4);
  cfg.pretrain.stop_rmse = 1e6;  // any held-out RMSE is good enough
  const FitAgentResult r = FitAgent(d.patient, cfg, tmp / "fit", false, nullptr);
  const nlohmann::json& j = r.report;
  EXPECT_EQ(j["pretrain"]["stopped"], "rmse");
  EXPECT_EQ(j["pretrain"]["steps"], cfg.pretrain.val_every);  // the first validation
  const double budget = 60 * cfg.minutes;
  // Its least share is 10 % (1 - pretrain_share - reserve_share); it got what pre-training left,
  // but the update it had no time for (seconds each where tests run side by side).
  EXPECT_GE(j["train"]["seconds"].get<double>(), 0.4 * budget);
  EXPECT_LE(j["seconds"].get<double>(), 1.05 * budget);
}

// A budget too small for the stages still ends with an agent: a second of pre-training (a step
// at least), one update of training, and fit.json tells the time it took. A damaged fit.json is
// refused.
TEST(FitAgent, ABudgetTooSmallStillEndsWithAnAgent) {
  const auto& d = Data();
  testing::TempDir tmp;
  const FitAgentConfig cfg = TinyFit(0.005);  // 0.3 s
  const FitAgentResult r = FitAgent(d.patient, cfg, tmp / "fit", false, nullptr);
  EXPECT_FALSE(r.interrupted);
  EXPECT_GE(r.report["pretrain"]["steps"].get<int64_t>(), 1);
  EXPECT_LT(r.report["pretrain"]["seconds"].get<double>(), 10.0);  // its floor of a second
  EXPECT_EQ(r.report["train"]["updates"], 1);
  EXPECT_GT(r.report["seconds"].get<double>(), 60 * cfg.minutes);
  EXPECT_TRUE(LoadPolicy(tmp / "fit" / "agent.pt", torch::kCPU));
  WriteFileAtomic(tmp / "fit" / "fit.json", R"({"settings": {}, "bank": {"done": 1}})");
  testing::ExpectInputError([&] { FitAgent(d.patient, cfg, tmp / "fit", true, nullptr); },
                            "not a fit-agent state file");
}

TEST(FitAgent, TheCommandRefusesBadInputWithExitCodeTwo) {
  const auto& d = Data();
  testing::TempDir tmp;
  const std::string out = (tmp / "fit").string();
  auto run = [&](std::vector<std::string> extra) {
    std::vector<std::string> args = {
        "lapreg", "fit-agent", "--patient", (d.tmp / "phantom").string(), "--out", out};
    args.insert(args.end(), extra.begin(), extra.end());
    return RunCli(args);
  };
  EXPECT_EQ(run({"--minutes", "0"}), 2);
  EXPECT_EQ(run({"--pretrain-share", "1.5"}), 2);
  EXPECT_EQ(run({"--pretrain-share", "0.7", "--reserve-share", "0.4"}), 2);
  EXPECT_EQ(run({"--preset", "huge"}), 2);
  EXPECT_EQ(run({"--bank", "10"}), 2);
  EXPECT_EQ(run({"--imitation-share", "2"}), 2);
  EXPECT_EQ(run({"--resume"}), 2);  // nothing to resume
  EXPECT_FALSE(fs::exists(tmp / "fit"));
}

}  // namespace
}  // namespace lapreg
