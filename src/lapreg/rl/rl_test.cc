#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "lapreg/cli/commands.h"
#include "lapreg/cli/frame_validation.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/render/alignment.h"
#include "lapreg/rl/agent.h"
#include "lapreg/rl/train.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

const testing::PhantomWithBank& Data() { return testing::SharedPhantom(); }

using testing::UntrainedEncoder;

std::vector<nlohmann::json> ReadJsonLines(const std::filesystem::path& path) {
  std::vector<nlohmann::json> lines;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
  return lines;
}

TEST(Register, TheOracleBringsMBelowTenIn95PercentOf200PhantomPairs) {
  const auto& d = Data();
  RegisterConfig rc;
  rc.batch = 16;
  const auto pairs = HeldOutPairs(d.bank, 200, 7);
  std::vector<int64_t> done;  // what a progress meter would be told
  rc.on_progress = [&](int64_t steps, int64_t total) {
    EXPECT_EQ(total, 200 * (rc.max_steps + 1));
    done.push_back(steps);
  };
  const auto oracle = Register(Controller::kOracle, nullptr, d.patient, d.bank, {}, pairs, rc);
  // Once a batched step, rising strictly to the total.
  int64_t longest = 0;
  for (const Registration& r : oracle) longest = std::max<int64_t>(longest, r.steps);
  EXPECT_GE(int64_t(done.size()), longest);
  EXPECT_GT(done.front(), 0);
  EXPECT_TRUE(std::is_sorted(done.begin(), done.end()) &&
              std::adjacent_find(done.begin(), done.end()) == done.end());
  EXPECT_EQ(done.back(), 200 * (rc.max_steps + 1));
  rc.on_progress = nullptr;
  const RegistrationSummary s = Summarise(oracle, 10.0);
  EXPECT_EQ(s.count, 200);
  EXPECT_GE(s.success_rate, 0.95);
  for (size_t k = 0; k < oracle.size(); ++k) {
    const Registration& r = oracle[k];
    EXPECT_LE(r.steps, rc.max_steps);
    ASSERT_EQ(int(r.m.size()), r.steps + 1);
    // m is the true pose error of the returned pose, and the oracle only ever improves it.
    EXPECT_NEAR(
        r.m_final(),
        PoseError(RelativePose(*pairs[k].target_pose, r.cam_from_model), d.patient.liver_moments),
        1e-6);
    for (size_t t = 1; t < r.m.size(); ++t) EXPECT_LT(r.m[t], r.m[t - 1]);
  }
  rc.max_steps = 64;
  const auto random = Register(Controller::kRandom, nullptr, d.patient, d.bank, {},
                               HeldOutPairs(d.bank, 32, 7), rc);
  EXPECT_LT(Summarise(random, 10.0).success_rate, 0.2);
  for (const Registration& r : random) EXPECT_EQ(r.steps, 64);
}

TEST(Register, TheAgentStopsOnItsThresholdOrReturnsItsMostConfidentState) {
  const auto& d = Data();
  testing::TempDir tmp;
  Policy policy = LoadPolicy(UntrainedEncoder(tmp), torch::kCPU);
  RegisterConfig rc;
  rc.max_steps = 12;
  rc.batch = 3;
  const auto pairs = HeldOutPairs(d.bank, 5, 1);
  rc.threshold = 1.0;  // never reached: every registration runs to the step limit
  const auto regs = Register(Controller::kAgent, &policy, d.patient, d.bank, {}, pairs, rc);
  for (const Registration& r : regs) {
    EXPECT_FALSE(r.confident);
    EXPECT_EQ(r.steps, 12);
    ASSERT_EQ(r.p_terminate.size(), 13u);
    const auto best = std::max_element(r.p_terminate.begin(), r.p_terminate.end());
    EXPECT_EQ(r.chosen, best - r.p_terminate.begin());
  }
  // The same inputs give the same registrations; batching does not change them.
  rc.batch = 5;
  const auto again = Register(Controller::kAgent, &policy, d.patient, d.bank, {}, pairs, rc);
  for (size_t k = 0; k < regs.size(); ++k) {
    EXPECT_EQ(regs[k].m, again[k].m);
    EXPECT_TRUE(regs[k].cam_from_model.isApprox(again[k].cam_from_model, 1e-9));
  }
  rc.threshold = 1e-6;  // any probability exceeds it: stop at the start
  for (const Registration& r :
       Register(Controller::kAgent, &policy, d.patient, d.bank, {}, pairs, rc)) {
    EXPECT_TRUE(r.confident);
    EXPECT_EQ(r.steps, 0);
  }
}

TEST(BatchEnv, RestoringItsStateContinuesExactly) {
  const auto& d = Data();
  EnvConfig c;
  c.num_envs = 4;
  c.max_steps = 3;  // episodes end and restart within the test
  c.augment.enabled = true;
  BatchEnv a(d.patient, d.bank, c);
  a.Reset();
  std::vector<Action> act(4, Action{0, StepMode::kCoarse, false});
  for (int k = 0; k < 4; ++k) a.Step(act);
  const EnvState s = a.State();
  BatchEnv b(d.patient, d.bank, c);
  b.Restore(s);
  EXPECT_TRUE(torch::equal(a.obs, b.obs));
  for (int k = 0; k < 5; ++k) {
    for (int i = 0; i < 4; ++i) act[i].move = (k + i) % kNumMoves;
    a.Step(act);
    b.Step(act);
    EXPECT_TRUE(torch::equal(a.obs, b.obs));
    EXPECT_TRUE(torch::equal(a.target, b.target));
    EXPECT_TRUE(torch::equal(a.reward, b.reward));
  }
  EnvConfig other = c;
  other.num_envs = 3;
  BatchEnv wrong(d.patient, d.bank, other);
  EXPECT_THROW(wrong.Restore(s), InputError);
}

using testing::TinyTraining;

TEST(Train, TheSimToRealSettingsAreSavedAndOlderRunsReadWithout) {
  TrainConfig c;
  c.augment.deformed_models = 5;
  c.augment.deformation.magnitude = 0.08;
  c.augment.p_annotation = 0.7;
  c.augment.p_instruments = 0.4;
  c.augment.p_depth_style = 0.3;
  nlohmann::json j = c.ToJson();
  const TrainConfig back = TrainConfig::FromJson(j, "x");
  EXPECT_EQ(back.augment.deformed_models, 5);
  EXPECT_EQ(back.augment.deformation.magnitude, 0.08);
  EXPECT_EQ(back.augment.p_annotation, 0.7);
  EXPECT_EQ(back.augment.p_instruments, 0.4);
  EXPECT_EQ(back.augment.p_depth_style, 0.3);
  EXPECT_TRUE(back.augment.enabled);
  j.erase("sim_to_real");  // a run from before them
  const TrainConfig old = TrainConfig::FromJson(j, "x");
  EXPECT_EQ(old.augment.deformed_models, 0);
  EXPECT_EQ(old.augment.p_annotation, 0);
  c.augment.p_instruments = 2;
  testing::ExpectInputError([&] { c.Validate(); }, "must lie in [0, 1]");
}

TEST(Train, ATinyRunLogsCheckpointsAndEvaluates) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  const TrainResult r =
      Train(d.patient, d.bank, encoder, TinyTraining(), tmp / "run", false, nullptr);
  EXPECT_FALSE(r.interrupted);
  EXPECT_EQ(r.steps, 192);
  EXPECT_EQ(r.updates, 3);
  EXPECT_EQ(r.eval.count, 6);
  const auto lines = ReadJsonLines(tmp / "run" / "metrics.jsonl");
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_EQ(lines[0]["charts/phase"], "imitation");
  EXPECT_EQ(lines[1]["charts/phase"], "ppo");
  // The first imitation rollout follows the expert.
  EXPECT_DOUBLE_EQ(lines[0]["charts/expert_agreement"].get<double>(), 1.0);
  EXPECT_TRUE(lines[0]["losses/imitation_ce"].is_number());
  for (const char* k : {"losses/policy", "losses/value", "losses/entropy", "losses/step_bce",
                        "losses/term_bce", "losses/approx_kl", "charts/sps"})
    EXPECT_TRUE(lines[2][k].is_number()) << k;
  // The entropy bonus anneals towards zero over the PPO steps.
  EXPECT_GT(lines[1]["charts/ent_coef"].get<double>(), lines[2]["charts/ent_coef"].get<double>());
  const auto config = nlohmann::json::parse(ReadFileOrFail(tmp / "run" / "config.json"));
  EXPECT_EQ(config["hyper_parameters"]["rollout"], 64);
  const CheckpointMeta meta = ReadCheckpointMeta(tmp / "run" / "agent.pt", "policy");
  EXPECT_EQ(meta.extra["update"], 3);
  const auto eval = nlohmann::json::parse(ReadFileOrFail(tmp / "run" / "eval.json"));
  EXPECT_EQ(eval["pairs"], 6);

  // The encoder stayed frozen: its weights are the pre-trained ones.
  Policy trained = LoadPolicy(tmp / "run" / "agent.pt", torch::kCPU);
  Policy start = LoadPolicy(encoder, torch::kCPU);
  EXPECT_TRUE(testing::SameParameters(*trained->encoder, *start->encoder));
  EXPECT_FALSE(testing::SameParameters(*trained->fusion, *start->fusion));  // the fusion moved
}

TEST(Train, Bf16WithAFrozenFusionTrainsTheHeadsAlone) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  TrainConfig cfg = TinyTraining();
  cfg.bf16 = cfg.freeze_fusion = true;  // the encoder and fusion through OnednnTrunk, if built
  const TrainResult r = Train(d.patient, d.bank, encoder, cfg, tmp / "run", false, nullptr);
  EXPECT_EQ(r.updates, 3);
  EXPECT_EQ(r.eval.count, 6);
  const auto lines = ReadJsonLines(tmp / "run" / "metrics.jsonl");
  ASSERT_EQ(lines.size(), 3u);
  for (const char* k : {"losses/policy", "losses/value", "losses/term_bce"})
    EXPECT_TRUE(std::isfinite(lines[2][k].get<double>())) << k;
  Policy trained = LoadPolicy(tmp / "run" / "agent.pt", torch::kCPU);
  Policy start = LoadPolicy(encoder, torch::kCPU);
  EXPECT_TRUE(testing::SameParameters(*trained->encoder, *start->encoder));
  EXPECT_TRUE(testing::SameParameters(*trained->fusion, *start->fusion));
  EXPECT_FALSE(testing::SameParameters(*trained->actor, *start->actor));
  EXPECT_FALSE(trained->trunk);  // not saved: a loaded agent computes through its modules
}

// With imitation_share, imitation ends at the first update that starts past that share of the
// budget; the step is kept with the run, so that resuming with more time does not imitate again.
TEST(Train, ImitationEndsAtItsShareOfTheBudget) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  TrainConfig cfg = TinyTraining();
  cfg.steps = kNoTotal;
  cfg.imitation_steps = 0;
  cfg.imitation_share = 0.5;
  cfg.minutes = 0.3;  // updates of a second or two, more where tests run side by side
  cfg.eval_pairs = 0;
  cfg.freeze_fusion = true;  // as fit-agent trains: updates of the heads alone, fast
  testing::ExpectInputError(
      [&] {
        TrainConfig c = cfg;
        c.minutes = 0;
        c.Validate();
      },
      "--imitation-share");
  Train(d.patient, d.bank, encoder, cfg, tmp / "run", false, nullptr);
  const auto lines = ReadJsonLines(tmp / "run" / "metrics.jsonl");
  const double share_s = cfg.imitation_share * 60 * cfg.minutes;
  auto started = [](const nlohmann::json& l) {  // the update's start, seconds into the run
    return l["charts/seconds"].get<double>() - 64 / l["charts/sps"].get<double>();
  };
  size_t first_ppo = 0;
  while (first_ppo < lines.size() && lines[first_ppo]["charts/phase"] == "imitation") ++first_ppo;
  ASSERT_GE(first_ppo, 1u);
  ASSERT_LT(first_ppo, lines.size());
  for (size_t k = first_ppo; k < lines.size(); ++k) EXPECT_EQ(lines[k]["charts/phase"], "ppo");
  EXPECT_LT(started(lines[first_ppo - 1]), share_s);
  EXPECT_GE(started(lines[first_ppo]), share_s - 0.05);
  const int64_t end = lines[first_ppo - 1]["charts/global_step"];
  EXPECT_EQ(ReadCheckpointMeta(tmp / "run" / "agent.pt", "policy").extra["imitation_end"], end);
  cfg.minutes = 0.4;  // more time: PPO goes on, imitation does not come back
  Train(d.patient, d.bank, encoder, cfg, tmp / "run", true, nullptr);
  const auto more = ReadJsonLines(tmp / "run" / "metrics.jsonl");
  ASSERT_GT(more.size(), lines.size());
  for (size_t k = first_ppo; k < more.size(); ++k) EXPECT_EQ(more[k]["charts/phase"], "ppo");
}

TEST(Train, AnInterruptedRunResumesExactly) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  TrainConfig cfg = TinyTraining();
  cfg.eval_pairs = 0;
  Train(d.patient, d.bank, encoder, cfg, tmp / "straight", false, nullptr);

  // Stop as Ctrl-C would, once the first update is logged: wherever the stop lands, the saved
  // state must continue as the uninterrupted run did.
  std::atomic<bool> stop{false};
  std::thread watcher([&] {
    while (!stop) {
      std::ifstream in(tmp / "cut" / "metrics.jsonl");
      std::string line;
      if (std::getline(in, line) && !line.empty()) stop = true;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  });
  const TrainResult first = Train(d.patient, d.bank, encoder, cfg, tmp / "cut", false, &stop);
  stop = true;
  watcher.join();
  EXPECT_TRUE(first.interrupted);
  EXPECT_LT(first.updates, 3);
  const TrainResult resumed = Train(d.patient, d.bank, encoder, cfg, tmp / "cut", true, nullptr);
  EXPECT_EQ(resumed.updates, 3);
  Policy a = LoadPolicy(tmp / "straight" / "agent.pt", torch::kCPU);
  Policy b = LoadPolicy(tmp / "cut" / "agent.pt", torch::kCPU);
  EXPECT_TRUE(testing::SameParameters(*a, *b));
  const auto la = ReadJsonLines(tmp / "straight" / "metrics.jsonl");
  const auto lb = ReadJsonLines(tmp / "cut" / "metrics.jsonl");
  ASSERT_EQ(la.size(), lb.size());
  for (size_t k = 0; k < la.size(); ++k)
    for (const char* key : {"losses/value", "losses/step_bce", "charts/episodic_return",
                            "charts/stage", "charts/expert_agreement"})
      EXPECT_EQ(la[k][key], lb[k][key]) << k << " " << key;
}

// Validation: every val_every updates and at the step budget, its metrics in that update's line,
// best.pt the policy of the lowest cost (not the last one's here), kept across a resume.
TEST(Train, ValidationKeepsTheBestScoringPolicy) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  TrainConfig cfg = TinyTraining();
  cfg.eval_pairs = 0;
  cfg.val_frames = "frames";  // named for the record; the validator below scores
  cfg.val_every = 2;          // updates 2 and 3 (the last)
  std::vector<std::vector<torch::Tensor>> scored;  // the weights each validation saw
  const std::vector<double> costs = {0.5, 0.7, 0.9};
  const MakeValidator make = [&](const TrainConfig& c, int input_size) -> Validator {
    EXPECT_EQ(c.val_frames, "frames");
    EXPECT_EQ(input_size, 64);
    return [&](Policy& p) {
      std::vector<torch::Tensor> w;
      for (const auto& t : p->parameters()) w.push_back(t.detach().clone());
      Validation v;
      v.cost = costs.at(scored.size());
      v.metrics = {{"val/dice", 0.1 * double(scored.size())}};
      scored.push_back(w);
      return v;
    };
  };
  testing::ExpectInputError(
      [&] { Train(d.patient, d.bank, encoder, cfg, tmp / "none", false, nullptr); },
      "--val-frames");
  const TrainResult r = Train(d.patient, d.bank, encoder, cfg, tmp / "run", false, nullptr, make);
  ASSERT_EQ(scored.size(), 2u);
  EXPECT_EQ(r.best_val_update, 2);
  EXPECT_EQ(r.best_val_cost, 0.5);
  const auto lines = ReadJsonLines(tmp / "run" / "metrics.jsonl");
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_FALSE(lines[0].contains("val/cost"));
  EXPECT_EQ(lines[1]["val/cost"], 0.5);
  EXPECT_EQ(lines[1]["val/dice"], 0.0);
  EXPECT_EQ(lines[2]["val/cost"], 0.7);
  EXPECT_EQ(lines[2]["val/best_update"], 2);
  Policy best = LoadPolicy(tmp / "run" / "best.pt", torch::kCPU);
  const auto params = best->parameters();
  ASSERT_EQ(params.size(), scored[0].size());
  for (size_t k = 0; k < params.size(); ++k) EXPECT_TRUE(torch::equal(params[k], scored[0][k]));
  Policy last = LoadPolicy(tmp / "run" / "agent.pt", torch::kCPU);
  EXPECT_FALSE(testing::SameParameters(*best, *last));
  EXPECT_EQ(ReadCheckpointMeta(tmp / "run" / "best.pt", "policy").extra["update"], 2);
  const auto config = nlohmann::json::parse(ReadFileOrFail(tmp / "run" / "config.json"));
  EXPECT_EQ(config["hyper_parameters"]["validation"]["every"], 2);
  // A resumed run with more steps knows its best: a worse cost leaves best.pt alone.
  cfg.steps = 256;
  const TrainResult more = Train(d.patient, d.bank, encoder, cfg, tmp / "run", true, nullptr, make);
  EXPECT_EQ(more.updates, 4);
  EXPECT_EQ(scored.size(), 3u);  // update 4: on schedule and the last
  EXPECT_EQ(more.best_val_update, 2);
  Policy still = LoadPolicy(tmp / "run" / "best.pt", torch::kCPU);
  EXPECT_TRUE(testing::SameParameters(*best, *still));
}

// On annotated frames the validation is eval-frames' rl on the same starts: best.pt registered
// by `eval-frames --methods rl` gives the figures logged for its update.
TEST(Train, ValidationOnFramesIsWhatEvalFramesMeasures) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  const std::string patient = (d.tmp / "phantom").string(), poses = (d.tmp / "bank").string();
  const std::string frames = (tmp / "frames").string(), run = (tmp / "run").string();
  ASSERT_EQ(RunCli({"lapreg", "synth-frames", "--patient", patient, "--poses", poses, "--count",
                    "2", "--seed", "4", "--out", frames}),
            0);
  ASSERT_EQ(RunCli({"lapreg",
                    "train",
                    "--patient",
                    patient,
                    "--poses",
                    poses,
                    "--encoder",
                    encoder.string(),
                    "--envs",
                    "8",
                    "--rollout",
                    "32",
                    "--minibatch",
                    "16",
                    "--epochs",
                    "1",
                    "--max-steps",
                    "8",
                    "--steps",
                    "64",
                    "--imitation-steps",
                    "32",
                    "--eval-pairs",
                    "0",
                    "--val-frames",
                    frames,
                    "--val-every",
                    "1",
                    "--val-inits",
                    "2",
                    "--seed",
                    "6",
                    "--out",
                    run}),
            0);
  const auto lines = ReadJsonLines(tmp / "run" / "metrics.jsonl");
  ASSERT_EQ(lines.size(), 2u);
  const int best = lines[1]["val/best_update"];
  const nlohmann::json& logged = lines[best - 1];
  for (const auto& line : lines) {
    EXPECT_EQ(line["val/frames"], 2);
    EXPECT_GE(line["val/cost"].get<double>(), logged["val/cost"].get<double>());
  }
  ASSERT_EQ(RunCli({"lapreg",      "eval-frames", "--patient",   patient,
                    "--poses",     poses,         "--agent",     (tmp / "run" / "best.pt").string(),
                    "--frame-dir", frames,        "--methods",   "rl",
                    "--inits",     "2",           "--max-steps", "8",
                    "--seed",      "6",           "--out",       (tmp / "eval").string()}),
            0);
  const auto report = nlohmann::json::parse(ReadFileOrFail(tmp / "eval" / "report.json"));
  double dice = 0, silhouette = 0;
  for (const auto& f : report["frames"]) {
    dice += f["methods"][0]["dice"].get<double>() / 2;
    silhouette += f["methods"][0]["silhouette_px"].get<double>() / 2;
  }
  EXPECT_NEAR(dice, logged["val/dice"].get<double>(), 1e-12);
  EXPECT_NEAR(silhouette, logged["val/silhouette_px"].get<double>(), 1e-9);
  // A folder without frames fails before any training.
  EXPECT_EQ(RunCli({"lapreg", "train", "--patient", patient, "--poses", poses, "--encoder",
                    encoder.string(), "--val-frames", (tmp / "nothing").string(), "--out",
                    (tmp / "run2").string()}),
            2);
  EXPECT_FALSE(std::filesystem::exists(tmp / "run2" / "agent.pt"));
}

TEST(Train, TheCommandRefusesBadInputWithExitCodeTwo) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  const std::string patient = (d.tmp / "phantom").string(), poses = (d.tmp / "bank").string();
  const std::string out = (tmp / "run").string();
  auto run = [&](std::vector<std::string> extra) {
    std::vector<std::string> args = {"lapreg",  "train", "--patient", patient,
                                     "--poses", poses,   "--out",     out};
    args.insert(args.end(), extra.begin(), extra.end());
    return RunCli(args);
  };
  EXPECT_EQ(run({}), 2);                                                    // no encoder
  EXPECT_EQ(run({"--encoder", encoder.string(), "--preset", "paper"}), 2);  // other preset
  EXPECT_EQ(run({"--encoder", encoder.string(), "--rollout", "100", "--envs", "64"}), 2);
  EXPECT_EQ(run({"--resume"}), 2);  // nothing to resume
  EXPECT_EQ(run({"--encoder", encoder.string(), "--val-frames", out, "--val-every", "0"}), 2);
  EXPECT_FALSE(std::filesystem::exists(tmp / "run" / "agent.pt"));
}

}  // namespace
}  // namespace lapreg

namespace lapreg {
namespace {

TEST(Register, TheCommandWritesResultAndOverlayOrRefusesBadInput) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  const auto tasks = HeldOutPairs(d.bank, 1, 4);
  WritePoseFile(tmp / "target.json", *tasks[0].target_pose);
  WritePoseFile(tmp / "start.json", tasks[0].start);
  const std::string patient = (d.tmp / "phantom").string(), poses = (d.tmp / "bank").string();
  auto run = [&](std::vector<std::string> extra) {
    std::vector<std::string> args = {"lapreg",      "register",
                                     "--patient",   patient,
                                     "--agent",     encoder.string(),
                                     "--out",       (tmp / "r.json").string(),
                                     "--max-steps", "6"};
    args.insert(args.end(), extra.begin(), extra.end());
    return RunCli(args);
  };
  // Bad input: exit 2 and nothing written.
  EXPECT_EQ(run({"--init", (tmp / "start.json").string()}), 2);  // no target
  EXPECT_EQ(run({"--target-pose", (tmp / "target.json").string(), "--init", "search"}), 2);
  EXPECT_EQ(run({"--target-pose", (tmp / "target.json").string(), "--init",
                 (tmp / "missing.json").string()}),
            2);
  PoseBank empty = d.bank;
  empty.poses.clear();
  WritePoseBank(tmp / "empty.bank", empty);
  for (const std::vector<std::string>& init :
       {std::vector<std::string>{"--init", "search"}, {"--init-random", "2"}}) {
    std::vector<std::string> args = {"--target-pose", (tmp / "target.json").string(), "--poses",
                                     (tmp / "empty.bank").string()};
    args.insert(args.end(), init.begin(), init.end());
    EXPECT_EQ(run(args), 2) << init[0];  // no poses to start from
  }
  EXPECT_FALSE(std::filesystem::exists(tmp / "r.json"));

  ASSERT_EQ(
      run({"--target-pose", (tmp / "target.json").string(), "--init", (tmp / "start.json").string(),
           "--threshold", "1", "--overlay", (tmp / "o.png").string()}),
      0);
  const auto r = nlohmann::json::parse(ReadFileOrFail(tmp / "r.json"));
  EXPECT_EQ(r["steps"], 6);
  EXPECT_EQ(r["p_terminate"].size(), 7u);
  EXPECT_EQ(r["m"].size(), 7u);
  const double m0 =
      PoseError(RelativePose(*tasks[0].target_pose, tasks[0].start), d.patient.liver_moments);
  EXPECT_NEAR(r["m"][0].get<double>(), m0, 1e-6 * m0);
  EXPECT_FALSE(r["confident"]);
  const cv::Mat overlay = cv::imread((tmp / "o.png").string());
  EXPECT_EQ(overlay.cols, d.patient.intrinsics.width);

  // K random starts run as one batch; the result is the most confident of them.
  ASSERT_EQ(run({"--target-pose", (tmp / "target.json").string(), "--init-random", "3", "--poses",
                 poses}),
            0);
  const auto k3 = nlohmann::json::parse(ReadFileOrFail(tmp / "r.json"));
  ASSERT_EQ(k3["inits"].size(), 3u);
  double best = 0;
  for (const auto& init : k3["inits"]) best = std::max(best, init["p_terminate"].get<double>());
  EXPECT_EQ(k3["p_terminate"][k3["chosen_step"].get<int>()].get<double>(), best);
}

}  // namespace
}  // namespace lapreg

namespace lapreg {
namespace {

// The demo's training pipeline, on a budget of seconds: every stage runs and the report is
// written. With ../shared/data, the demo first registers patient 4's real frames by the frame
// search, landmarks included; without it, it says so and goes on.
TEST(Demo, TrainingRunsEveryStageAndWritesItsReport) {
  testing::TempDir tmp;
  const std::optional<std::filesystem::path> data = testing::SharedData();
  ASSERT_EQ(
      RunCli({"lapreg", "demo", "--train", "--out", (tmp / "demo").string(), "--minutes", "0.05",
              "--pairs", "2", "--data", data ? data->string() : (tmp / "none").string()}),
      0);
  const std::string report = ReadFileOrFail(tmp / "demo" / "report.md");
  EXPECT_EQ(report.find("## Patient 4's real frames") != std::string::npos, data.has_value());
  if (data) {
    const auto frames = nlohmann::json::parse(ReadFileOrFail(tmp / "demo/frames/report.json"));
    ASSERT_EQ(frames["frames"].size(), 2u);
    for (const auto& f : frames["frames"]) {
      const auto& m = f["methods"][0];
      EXPECT_GT(m["dice"].get<double>(), 0.7) << f["frame"];
      // The landmarks land near the annotation (the agent alone misses them by 100-400 px).
      EXPECT_LT(m["ligament_px"].get<double>(), 60) << f["frame"];
      EXPECT_LT(m["ridge_px"].get<double>(), 60) << f["frame"];
      EXPECT_TRUE(std::filesystem::exists(tmp / "demo/frames" /
                                          f["methods"][0]["overlay"].get<std::string>()));
    }
  }
  for (const char* row : {"| agent |", "| greedy oracle", "| random moves |"})
    EXPECT_NE(report.find(row), std::string::npos) << row;
  EXPECT_TRUE(std::filesystem::exists(tmp / "demo" / "overlay_1.png"));
  EXPECT_TRUE(std::filesystem::exists(tmp / "demo" / "agent" / "metrics.jsonl"));
  // Seconds of training cannot give a working agent, and the demo says so.
  EXPECT_NE(report.find("Training did not converge"), std::string::npos);
}

}  // namespace
}  // namespace lapreg

namespace lapreg {
namespace {

// A real frame of patient 4 as the target: its pose is unknown, so m is null, and the
// instruments' pixels are hidden in every view the agent sees.
TEST(Register, RegistersARealFrameOfPatientFour) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  testing::TempDir tmp;
  const auto encoder = UntrainedEncoder(tmp);
  const std::filesystem::path P = data / "patient4";
  testing::InitPatient4(data, tmp / "p4");
  const Patient p4 = LoadPatient(tmp / "p4");
  ASSERT_TRUE(p4.reference_pose.has_value());
  WritePoseFile(tmp / "start.json", *p4.reference_pose);
  ASSERT_EQ(RunCli({"lapreg", "register", "--patient", (tmp / "p4").string(), "--agent",
                    encoder.string(), "--frame-dir", (P / "frames").string(), "--frame", "02",
                    "--init", (tmp / "start.json").string(), "--max-steps", "4", "--out",
                    (tmp / "r.json").string(), "--overlay", (tmp / "o.png").string()}),
            0);
  const auto r = nlohmann::json::parse(ReadFileOrFail(tmp / "r.json"));
  EXPECT_TRUE(r["m"].is_null());
  EXPECT_TRUE(r["m_final"].is_null());
  EXPECT_EQ(r["p_terminate"].size(), size_t(r["steps"].get<int>() + 1));
  EXPECT_EQ(cv::imread((tmp / "o.png").string()).cols, 1920);
}

// Out of the box the demo trains nothing: the phantom's held-out pairs are registered by the
// agent models/ ships, by CMA-ES where none is shipped, and the report says which.
TEST(Demo, RegistersByTheShippedAgentOrByCmaes) {
  namespace fs = std::filesystem;
  testing::TempDir tmp;
  auto run = [&](const fs::path& out, const fs::path& models) {
    return RunCli({"lapreg", "demo", "--out", out.string(), "--models", models.string(),
                   "--no-frames", "--pairs", "2", "--cmaes-pairs", "2", "--seed", "3"});
  };
  ASSERT_EQ(run(tmp / "a", tmp / "none"), 0);
  const std::string a = ReadFileOrFail(tmp / "a" / "report.md");
  EXPECT_NE(a.find("CMA-ES (no agent shipped in"), std::string::npos) << a;
  const auto pairs = nlohmann::json::parse(ReadFileOrFail(tmp / "a" / "pairs" / "report.json"));
  EXPECT_EQ(pairs["methods"][0]["method"], "cmaes");
  EXPECT_EQ(pairs["methods"][0]["count"], 2);
  // CMA-ES registers rendered pairs of the phantom (94.5 % of 200 below 50 mm², BENCHMARKS.md).
  EXPECT_LT(pairs["methods"][0]["m_median"].get<double>(), 50);
  for (const char* png : {"overlay_0.png", "overlay_1.png"})
    EXPECT_TRUE(fs::exists(tmp / "a" / png)) << png;
  EXPECT_FALSE(fs::exists(tmp / "a" / "encoder.pt"));  // nothing trained

  // A shipped phantom agent (an untrained one here) is the one that registers.
  fs::create_directories(tmp / "models" / "phantom");
  fs::copy_file(testing::UntrainedEncoder(tmp), tmp / "models" / "phantom" / "agent.pt");
  fs::create_directories(tmp / "b");
  fs::copy(tmp / "a" / "phantom", tmp / "b" / "phantom");  // reused, as the demo reuses them
  fs::copy_file(tmp / "a" / "poses.bank", tmp / "b" / "poses.bank");
  ASSERT_EQ(run(tmp / "b", tmp / "models"), 0);
  const std::string b = ReadFileOrFail(tmp / "b" / "report.md");
  EXPECT_NE(b.find("the shipped agent " + (tmp / "models" / "phantom").string()), std::string::npos)
      << b;
  const auto rl = nlohmann::json::parse(ReadFileOrFail(tmp / "b" / "pairs" / "report.json"));
  EXPECT_EQ(rl["methods"][0]["method"], "rl");
  EXPECT_EQ(rl["methods"][0]["count"], 2);
  EXPECT_TRUE(fs::exists(tmp / "b" / "overlay_1.png"));
}

// Every agent that models/ ships still loads and registers: a checkpoint format change that
// broke one fails here (regenerate or convert it in the same change). Rendered pairs of its
// patient (the phantom's, or patient 4's from ../shared/data), and patient 4's real frames.
TEST(ShippedModels, LoadAndRegister) {
  namespace fs = std::filesystem;
  const fs::path models = fs::path(LAPREG_SOURCE_DIR) / "models";
  std::vector<fs::path> agents;
  if (fs::is_directory(models))
    for (const auto& e : fs::directory_iterator(models))
      if (fs::exists(e.path() / "agent.pt")) agents.push_back(e.path());
  if (agents.empty()) GTEST_SKIP() << "no shipped agents in " << models;
  testing::TempDir tmp;
  const std::optional<fs::path> data = testing::SharedData();
  for (const fs::path& agent : agents) {
    const std::string name = agent.filename();
    SCOPED_TRACE(name);
    fs::path patient;
    if (name == "patient4") {
      if (!data) {
        std::cout << "patient4: ../shared/data is absent, its agent is not checked\n";
        continue;
      }
      patient = tmp / "patient4";
      testing::InitPatient4(*data, patient);
    } else {
      ASSERT_EQ(name, "phantom") << "a shipped agent this test does not know the patient of";
      patient = tmp / "phantom";
      ASSERT_EQ(RunCli({"lapreg", "phantom", "--out", patient.string()}), 0);
    }
    const fs::path bank = tmp / (name + ".bank"), report = tmp / (name + "_eval");
    ASSERT_EQ(RunCli({"lapreg", "poses", "--patient", patient.string(), "--count", "2000", "--seed",
                      "1", "--out", bank.string()}),
              0);
    ASSERT_EQ(RunCli({"lapreg", "eval", "--patient", patient.string(), "--poses", bank.string(),
                      "--agent", agent.string(), "--methods", "rl", "--thresholds", "0.8",
                      "--pairs", "10", "--seed", "1", "--out", report.string()}),
              0);
    const auto m = nlohmann::json::parse(ReadFileOrFail(report / "report.json"))["methods"][0];
    // Shipped at 80 % or more of 200 pairs; a broken checkpoint registers next to none.
    EXPECT_GE(m["below_50"].get<double>(), 0.5) << m;
    if (name != "patient4") continue;
    const fs::path frames = tmp / "p4_frames";
    ASSERT_EQ(
        RunCli({"lapreg", "eval-frames", "--patient", patient.string(), "--poses", bank.string(),
                "--agent", agent.string(), "--frame-dir", (*data / "patient4" / "frames").string(),
                "--methods", "rl", "--inits", "4", "--seed", "1", "--out", frames.string()}),
        0);
    for (const auto& f : nlohmann::json::parse(ReadFileOrFail(frames / "report.json"))["frames"])
      EXPECT_GT(f["methods"][0]["dice"].get<double>(), 0.6) << f["frame"];
  }
}

}  // namespace
}  // namespace lapreg
