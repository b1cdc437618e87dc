#include "lapreg/rl/train.h"

#include <algorithm>
#include <cstdio>
#include <deque>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numeric>
#include <optional>
#include <random>

#include "lapreg/env/oracle.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/net/onednn_trunk.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/json.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/seeding.h"
#include "lapreg/util/stats.h"

namespace fs = std::filesystem;
namespace F = torch::nn::functional;

namespace lapreg {

void TrainConfig::Validate() const {
  if (steps < 1) FailInput("--steps", "must be >= 1");
  if (minutes < 0) FailInput("--minutes", "must be >= 0");
  augment.Validate();
  if (num_envs < 1) FailInput("--envs", "must be >= 1");
  if (rollout < num_envs || rollout % num_envs)
    FailInput("--rollout", "must be a positive multiple of --envs");
  if (max_steps < 1) FailInput("--max-steps", "must be >= 1");
  if (epochs < 1 || imitation_epochs < 1) FailInput("--epochs", "must be >= 1");
  if (minibatch < 1 || minibatch > rollout) FailInput("--minibatch", "must lie in 1..--rollout");
  if (!(lr > 0)) FailInput("--lr", "must be > 0");
  if (!(imitation_lr > 0)) FailInput("--imitation-lr", "must be > 0");
  if (!(gamma >= 0 && gamma <= 1 && gae_lambda >= 0 && gae_lambda <= 1))
    FailInput("--gamma", "gamma and lambda must lie in [0, 1]");
  if (!(clip > 0)) FailInput("--clip", "must be > 0");
  if (curriculum.empty()) FailInput("--curriculum", "needs at least one stage");
  for (double m : curriculum)
    if (!(m > 0)) FailInput("--curriculum", "thresholds must be > 0 mm^2");
  if (!(advance_rate > 0 && advance_rate <= 1)) FailInput("--advance-rate", "must lie in (0, 1]");
  if (advance_window < 1) FailInput("--advance-window", "must be >= 1");
  if (imitation_steps < 0) FailInput("--imitation-steps", "must be >= 0");
  if (!(imitation_share >= 0 && imitation_share <= 1))
    FailInput("--imitation-share", "must lie in [0, 1]");
  if (imitation_share > 0 && imitation_steps > 0)
    FailInput("--imitation-share", "replaces --imitation-steps; give one of them");
  if (imitation_share > 0 && minutes <= 0)
    FailInput("--imitation-share", "is a share of --minutes, which is not set");
  if (checkpoint_every < 1) FailInput("--checkpoint-every", "must be >= 1");
  if (eval_pairs < 0) FailInput("--eval-pairs", "must be >= 0");
  if (val_every < 1) FailInput("--val-every", "must be >= 1");
  if (val_inits < 1) FailInput("--val-inits", "must be >= 1");
}

// clang-format off
#define LAPREG_TRAIN_FIELDS(X)                                                                  \
  X(steps) X(minutes) X(seed) X(device) X(num_envs) X(rollout) X(max_steps) X(epochs)           \
  X(minibatch) X(lr) X(gamma) X(gae_lambda) X(clip) X(vf_coef) X(ent_coef) X(max_grad_norm)    \
  X(aux_coef) X(term_pos_weight) X(freeze_fusion) X(curriculum) X(advance_rate)                \
  X(advance_window) X(heads_from_stage) X(term_threshold) X(imitation_steps)                   \
  X(imitation_epochs) X(imitation_lr) X(checkpoint_every) X(eval_pairs)
// clang-format on

nlohmann::json TrainConfig::ToJson() const {
  nlohmann::json j;
#define X(f) j[#f] = f;
  LAPREG_TRAIN_FIELDS(X)
#undef X
  j["bf16"] = bf16;  // not read back: a run-time choice, as the device is
  j["imitation_share"] = imitation_share;
  j["sim_to_real"] = augment.SimToRealJson();
  j["validation"] = {{"frames", val_frames}, {"every", val_every}, {"inits", val_inits}};
  return j;
}

TrainConfig TrainConfig::FromJson(const nlohmann::json& j, const std::string& what) {
  TrainConfig c;
  try {
#define X(f) j.at(#f).get_to(c.f);
    LAPREG_TRAIN_FIELDS(X)
#undef X
    if (j.contains("imitation_share")) j.at("imitation_share").get_to(c.imitation_share);
    // Runs from before the sim-to-real augmentations have none.
    if (j.contains("sim_to_real")) c.augment.ReadSimToReal(j.at("sim_to_real"));
    if (j.contains("validation")) {  // nor validation
      const nlohmann::json& v = j.at("validation");
      v.at("frames").get_to(c.val_frames);
      v.at("every").get_to(c.val_every);
      v.at("inits").get_to(c.val_inits);
    }
  } catch (const nlohmann::json::exception& e) {
    FailInput(what, std::string("bad training config: ") + e.what());
  }
  return c;
}

namespace {

// One rollout: T steps of N environments. Encodings (or, with a frozen fusion, embeddings) are
// stored so that an update never re-encodes an observation.
struct RolloutBuffer {
  torch::Tensor cur, tgt;      // [T, N, ...] encodings; with frozen fusion cur holds
                               // embeddings [T, N, c3] and tgt is unused
  torch::Tensor move, expert;  // [T, N] int64: move taken, greedy oracle's move
  torch::Tensor logp, value;   // [T, N] float32, under the rollout's policy
  torch::Tensor reward, done;  // [T, N] float32, of the step taken
  torch::Tensor m;             // [T, N] float32, m of the observed state (auxiliary labels)
};

torch::Tensor PosesToTensor(const std::vector<Mat4>& poses) {
  torch::Tensor t = torch::empty({int64_t(poses.size()), 4, 4}, torch::kFloat64);
  for (size_t i = 0; i < poses.size(); ++i)
    std::copy(poses[i].data(), poses[i].data() + 16, t.data_ptr<double>() + 16 * i);
  return t;
}

std::vector<Mat4> TensorToPoses(const torch::Tensor& t) {
  const torch::Tensor c = t.to(torch::kFloat64).contiguous();
  std::vector<Mat4> poses(c.size(0));
  for (size_t i = 0; i < poses.size(); ++i)
    std::copy(c.data_ptr<double>() + 16 * i, c.data_ptr<double>() + 16 * (i + 1), poses[i].data());
  return poses;
}

// Everything of a run that is not weights: the counters, the curriculum and the environments.
struct RunState {
  int64_t step = 0, update = 0, imitation_updates = 0;
  int stage = 0;
  double seconds = 0;            // wall-clock of earlier sessions
  std::deque<int> window;        // successes of the current stage's latest episodes
  std::vector<double> returns;   // running return of each environment's episode
  int64_t best_val_update = -1;  // the update of best.pt; -1 before any validation
  double best_val_cost = NAN;
  int64_t imitation_end = -1;  // the step where imitation ended by imitation_share; -1: not yet
};

}  // namespace

TrainResult Train(const Patient& patient, const PoseBank& bank, const fs::path& encoder,
                  const TrainConfig& config_in, const fs::path& run_dir, bool resume,
                  const std::atomic<bool>* stop, const MakeValidator& make_validator) {
  // ---- Setup: hyper-parameters, network, optimiser, environments -----------------------------
  // The wall-clock budget counts the setup too: --minutes is the command's time.
  const auto t0 = std::chrono::steady_clock::now();
  const fs::path ckpt = run_dir / "agent.pt", metrics_path = run_dir / "metrics.jsonl",
                 best_path = run_dir / "best.pt";
  TrainConfig cfg = config_in;
  CheckpointMeta meta;
  TensorMap saved;  // the resumed run's environment state and target encodings
  RunState run;
  std::optional<CheckpointReader> resumed;
  if (resume) {
    if (!fs::exists(ckpt)) FailInput("--resume", "no checkpoint at " + ckpt.string());
    resumed.emplace(ckpt, "policy");
    meta = resumed->meta();
    cfg = TrainConfig::FromJson(meta.extra.at("config"), ckpt.string());
    cfg.steps = config_in.steps;  // the budget may be raised; all else is the run's
    cfg.minutes = config_in.minutes;
    cfg.device = config_in.device;
    cfg.bf16 = config_in.bf16;
    cfg.progress_label = config_in.progress_label;
  } else {
    meta = ReadCheckpointMeta(encoder, "pose_regressor");
    meta.extra = nlohmann::json::object();
    meta.step = 0;
  }
  cfg.Validate();
  const NetConfig net = meta.config;
  Validator validate;
  if (!cfg.val_frames.empty()) {
    if (!make_validator) FailInput("--val-frames", "this caller of Train validates on no frames");
    validate = make_validator(cfg, net.input_size);  // reads the frames: bad ones fail here
  }
  const torch::Device device = ResolveDevice(cfg.device, "--device");
  torch::manual_seed(cfg.seed);  // the heads' initialisation
  Policy policy = resume ? Policy(net) : LoadPolicy(encoder, torch::kCPU);
  policy->train();
  policy->bf16 = cfg.bf16;
  if (cfg.freeze_fusion)
    for (auto& p : policy->fusion->parameters()) p.set_requires_grad(false);
  std::vector<torch::Tensor> params;
  for (auto& p : policy->parameters())
    if (p.requires_grad()) params.push_back(p);
  torch::optim::Adam optimizer(params, torch::optim::AdamOptions(cfg.lr));
  if (resume) resumed->Load(*policy, &optimizer);
  MoveTraining(*policy, optimizer, device);
  // Frozen, the encoder and the fusion need no gradient: under --bf16 they compute as
  // registration's inference copy does, through oneDNN's fused convolutions where they run
  // (onednn_trunk.h; on the CPU only). Only the heads train, in autocast.
  if (cfg.bf16 && cfg.freeze_fusion)
    policy->trunk = OnednnTrunk::Make(net, policy->encoder, policy->fusion);

  EnvConfig ec;
  ec.num_envs = cfg.num_envs;
  ec.seed = cfg.seed;
  ec.size = net.input_size;
  ec.max_steps = cfg.max_steps;
  ec.augment = cfg.augment;
  ec.split = Split::kTrain;
  BatchEnv env(patient, bank, ec);
  const int N = env.size(), T = cfg.rollout / cfg.num_envs;

  if (resume) {
    const nlohmann::json& x = meta.extra;
    run.step = x.at("global_step");
    run.update = x.at("update");
    run.imitation_updates = x.at("imitation_updates");
    run.stage = x.at("stage");
    run.seconds = x.at("seconds");
    for (int s : x.at("window")) run.window.push_back(s);
    run.returns = x.at("returns").get<std::vector<double>>();
    if (x.contains("imitation_end")) run.imitation_end = x.at("imitation_end");
    if (x.contains("best_val_update")) {
      run.best_val_update = x.at("best_val_update");
      run.best_val_cost = x.at("best_val_cost");
    }
    saved = resumed->Tensors();
    resumed.reset();  // its archive holds the whole file
    const TensorMap& t = saved;
    EnvState s;
    s.cur = TensorToPoses(t.at("env/cur"));
    s.tgt = TensorToPoses(t.at("env/tgt"));
    const torch::Tensor sc = t.at("env/step_count").to(torch::kInt32).contiguous();
    s.step_count.assign(sc.data_ptr<int32_t>(), sc.data_ptr<int32_t>() + sc.numel());
    s.rngs = x.at("env_rngs").get<std::vector<std::string>>();
    s.target = t.at("env/target");
    s.m0 = t.at("env/m0");
    env.Restore(s);
    // Metrics logged after the checkpoint belong to work that is now redone.
    std::string kept, line;
    std::ifstream in(metrics_path);
    while (std::getline(in, line)) {
      const auto j = nlohmann::json::parse(line, nullptr, false);
      if (!j.is_discarded() && j.value("update", int64_t{1} << 62) <= run.update)
        kept += line + "\n";
    }
    WriteFileAtomic(metrics_path, kept);
    std::fprintf(stderr, "resuming %s at update %lld, step %lld\n", ckpt.c_str(),
                 (long long)run.update, (long long)run.step);
  } else {
    fs::create_directories(run_dir);
    env.Reset();
    run.returns.assign(N, 0.0);
    const nlohmann::json config_json = {{"hyper_parameters", cfg.ToJson()},
                                        {"network", net.ToJson()},
                                        {"encoder", fs::absolute(encoder).string()},
                                        {"patient", patient.name},
                                        {"pose_bank_poses", bank.poses.size()}};
    WriteFileAtomic(run_dir / "config.json", config_json.dump(2) + "\n");
    WriteFileAtomic(metrics_path, "");
  }
  env.set_success_m(cfg.curriculum[run.stage]);
  std::fprintf(stderr, "train hyper-parameters: %s\nnetwork: %s\n", cfg.ToJson().dump().c_str(),
               net.ToJson().dump().c_str());

  // Saved with the run rather than recomputed on resuming: an encoding depends, in its last
  // bits, on the batch it was computed in, and a resumed run must continue bit for bit.
  torch::Tensor target_enc;
  if (resume)
    target_enc = saved.at("target_enc").to(device);
  else
    target_enc = policy->Encode(env.target.to(device));
  auto seconds = [&] {
    return run.seconds +
           std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  };

  // The checkpoint of the last update boundary, kept in memory so that Ctrl-C in the middle of
  // an update can still save a state that resumes exactly.
  std::string boundary;
  bool boundary_saved = true;
  auto snapshot = [&] {
    const EnvState s = env.State();
    meta.kind = "policy";
    meta.step = run.step;
    meta.extra["config"] = cfg.ToJson();
    meta.extra["global_step"] = run.step;
    meta.extra["update"] = run.update;
    meta.extra["imitation_updates"] = run.imitation_updates;
    meta.extra["stage"] = run.stage;
    meta.extra["imitation_end"] = run.imitation_end;
    meta.extra["seconds"] = seconds();
    meta.extra["window"] = std::vector<int>(run.window.begin(), run.window.end());
    meta.extra["returns"] = run.returns;
    if (run.best_val_update >= 0) {
      meta.extra["best_val_update"] = run.best_val_update;
      meta.extra["best_val_cost"] = run.best_val_cost;
    }
    meta.extra["env_rngs"] = s.rngs;
    std::vector<int32_t> sc(s.step_count.begin(), s.step_count.end());
    const TensorMap tensors = {{"env/cur", PosesToTensor(s.cur)},
                               {"env/tgt", PosesToTensor(s.tgt)},
                               {"env/step_count", torch::tensor(sc)},
                               {"env/target", s.target},
                               {"env/m0", s.m0},
                               {"target_enc", target_enc.to(torch::kCPU)}};
    MoveTraining(*policy, optimizer, torch::kCPU);  // a checkpoint loads anywhere
    boundary = SerializeCheckpoint(meta, *policy, &optimizer, tensors);
    MoveTraining(*policy, optimizer, device);
    boundary_saved = false;
  };
  auto save = [&] {
    if (!boundary_saved) WriteFileAtomic(ckpt, boundary);
    boundary_saved = true;
  };
  snapshot();

  Progress progress(cfg.progress_label, cfg.steps, "steps", run.step);
  if (cfg.minutes > 0) progress.SetTimeBudget(60 * cfg.minutes - seconds());  // over all sessions
  TrainResult result;
  std::vector<Action> actions(N);
  double last_update_seconds = 0;
  // The closing evaluation's time, predicted from the last rollout: its pairs at the rollout's
  // rate of environment steps (an evaluation step costs what a rollout's does: an encoding, the
  // heads, a render; the oracle is analytic), each as long as the training episodes once the
  // heads end them, the step limit before. The budget holds it too.
  double eval_estimate = 0;
  const auto stopped = [&] { return stop && stop->load(); };

  // ---- Updates --------------------------------------------------------------------------------
  while (run.step < cfg.steps) {
    if (stopped()) {
      result.interrupted = true;
      break;
    }
    // Do not start an update that the wall-clock budget cannot hold with the closing evaluation;
    // but a run does one at least.
    if (cfg.minutes > 0 && run.update > 0 &&
        seconds() + last_update_seconds + eval_estimate > 60 * cfg.minutes)
      break;
    const double update_start = seconds();
    if (cfg.imitation_share > 0 && run.imitation_end < 0 &&
        seconds() >= cfg.imitation_share * 60 * cfg.minutes)
      run.imitation_end = run.step;
    const int64_t imitation_end = cfg.imitation_share > 0
                                      ? (run.imitation_end < 0 ? cfg.steps : run.imitation_end)
                                      : cfg.imitation_steps;
    const bool imitation = run.step < imitation_end;
    const bool heads_act = run.stage >= cfg.heads_from_stage;
    const bool expert_drives = imitation && run.imitation_updates == 0;
    for (auto& group : optimizer.param_groups())
      static_cast<torch::optim::AdamOptions&>(group.options())
          .lr(imitation ? cfg.imitation_lr : cfg.lr);
    std::mt19937_64 rng(StreamSeed(cfg.seed, uint64_t(run.update)));
    std::uniform_real_distribution<double> uniform(0.0, 1.0);

    // ---- Rollout: T steps of N environments, storing encodings, never re-encoding ----
    RolloutBuffer buf;
    buf.move = torch::empty({T, N}, torch::kInt64);
    buf.expert = torch::empty({T, N}, torch::kInt64);
    buf.logp = torch::empty({T, N});
    buf.value = torch::empty({T, N});
    buf.reward = torch::empty({T, N});
    buf.done = torch::empty({T, N});
    buf.m = torch::empty({T, N});
    std::vector<double> ep_returns, ep_lengths, ep_final_m, ep_success;
    int64_t agree = 0;
    const double rollout_start = seconds();
    bool abandoned = false;
    for (int t = 0; t < T && !abandoned; ++t) {
      torch::Tensor logits, value, fine_logit, term_logit;
      {
        torch::NoGradGuard no_grad;
        const torch::Tensor enc = policy->Encode(env.obs.to(device));
        torch::Tensor stored = enc;
        PolicyOutput o;
        if (cfg.freeze_fusion) {
          stored = policy->Embed(enc, target_enc);
          o = policy->Heads(stored);
        } else {
          o = policy->forward(enc, target_enc);
        }
        if (!buf.cur.defined()) {
          std::vector<int64_t> shape = {T, N};
          for (int64_t d : stored.sizes().slice(1)) shape.push_back(d);
          buf.cur = torch::empty(shape, stored.options());
          if (!cfg.freeze_fusion) buf.tgt = torch::empty(shape, stored.options());
        }
        buf.cur[t].copy_(stored);
        if (!cfg.freeze_fusion) buf.tgt[t].copy_(target_enc);
        logits = F::log_softmax(o.logits, 1).to(torch::kCPU);
        value = o.value.to(torch::kCPU);
        fine_logit = o.fine_logit.to(torch::kCPU);
        term_logit = o.terminate_logit.to(torch::kCPU);
      }
      const auto lp = logits.accessor<float, 2>();
      const float* fine = fine_logit.data_ptr<float>();
      const float* term = term_logit.data_ptr<float>();
      auto acc_move = buf.move.accessor<int64_t, 2>(),
           acc_expert = buf.expert.accessor<int64_t, 2>();
      auto acc_logp = buf.logp.accessor<float, 2>(), acc_value = buf.value.accessor<float, 2>(),
           acc_m = buf.m.accessor<float, 2>();
      for (int i = 0; i < N; ++i) {
        const double m = env.CurrentM(i);
        const OracleChoice expert =
            GreedyOracle(env.pose(i), env.target_pose(i), env.liver_moments(), ec.steps,
                         env.liver_centroid(), ec.pivot);
        int move = 0;  // sampled from the policy
        double u = uniform(rng), cum = 0;
        for (move = 0; move < kNumMoves - 1; ++move)
          if ((cum += std::exp(lp[i][move])) > u) break;
        // DAgger: the first imitation rollout follows the expert, later ones the policy.
        if (expert_drives) move = expert.move;
        agree += move == expert.move;
        acc_move[t][i] = move;
        acc_expert[t][i] = expert.move;
        acc_logp[t][i] = lp[i][move];
        acc_value[t][i] = value.data_ptr<float>()[i];
        acc_m[t][i] = float(m);
        actions[i].move = move;
        actions[i].mode =
            heads_act ? (fine[i] > 0 ? StepMode::kFine : StepMode::kCoarse) : LabelledStepMode(m);
        actions[i].terminate = heads_act && 1 / (1 + std::exp(-term[i])) > cfg.term_threshold;
      }
      env.Step(actions);
      std::vector<int64_t> ended;
      auto acc_reward = buf.reward.accessor<float, 2>(), acc_done = buf.done.accessor<float, 2>();
      for (int i = 0; i < N; ++i) {
        const double r = env.reward.data_ptr<float>()[i];
        acc_reward[t][i] = float(r);
        run.returns[i] += r;
        const bool d = env.done.data_ptr<bool>()[i];
        acc_done[t][i] = d ? 1.f : 0.f;
        if (!d) continue;
        ended.push_back(i);
        const double final_m = env.m.data_ptr<double>()[i];
        const bool success = env.end_reason.data_ptr<int8_t>()[i] == int8_t(EndReason::kSuccess);
        ep_returns.push_back(run.returns[i]);
        ep_lengths.push_back(env.steps.data_ptr<int32_t>()[i]);
        ep_final_m.push_back(final_m);
        ep_success.push_back(final_m < kTerminateBelowM);
        run.returns[i] = 0;
        // Curriculum: advance when the stage's recent episodes succeed often enough (the
        // policy's episodes: the expert's say nothing about it).
        if (expert_drives) continue;
        run.window.push_back(success);
        if (int(run.window.size()) > cfg.advance_window) run.window.pop_front();
        const double rate = Mean(std::vector<double>(run.window.begin(), run.window.end()));
        if (int(run.window.size()) == cfg.advance_window && rate >= cfg.advance_rate &&
            run.stage + 1 < int(cfg.curriculum.size())) {
          ++run.stage;
          run.window.clear();
          env.set_success_m(cfg.curriculum[run.stage]);
        }
      }
      if (!ended.empty()) {  // new episodes: encode their targets once
        torch::NoGradGuard no_grad;
        const torch::Tensor idx = torch::tensor(ended);
        target_enc.index_copy_(0, idx.to(device),
                               policy->Encode(env.target.index_select(0, idx).to(device)));
      }
      if (stopped()) abandoned = true;
      progress.Update(run.step + int64_t(t + 1) * N);
    }
    if (abandoned) {
      result.interrupted = true;
      break;
    }
    {
      const double rate = double(T) * N / std::max(1e-9, seconds() - rollout_start);
      const double episode = heads_act && !ep_lengths.empty()
                                 ? std::min<double>(cfg.max_steps, Mean(ep_lengths))
                                 : cfg.max_steps;
      eval_estimate = cfg.eval_pairs * (episode + 1) / rate;
    }

    // ---- Advantages (GAE), bootstrapped from the value of the last observations ----
    torch::Tensor next_value;
    {
      torch::NoGradGuard no_grad;
      next_value =
          policy->forward(policy->Encode(env.obs.to(device)), target_enc).value.to(torch::kCPU);
    }
    torch::Tensor adv = torch::zeros({T, N});
    torch::Tensor last = torch::zeros({N});
    for (int t = T - 1; t >= 0; --t) {
      const torch::Tensor nonterminal = 1 - buf.done[t];
      const torch::Tensor next_v = t == T - 1 ? next_value : buf.value[t + 1];
      const torch::Tensor delta = buf.reward[t] + cfg.gamma * next_v * nonterminal - buf.value[t];
      last = delta + cfg.gamma * cfg.gae_lambda * nonterminal * last;
      adv[t] = last;
    }
    const torch::Tensor ret = adv + buf.value;

    // ---- Optimisation: PPO (or imitation) epochs over shuffled minibatches ----
    const int64_t B = int64_t(T) * N;
    auto flat = [&](const torch::Tensor& x) {
      std::vector<int64_t> shape = {B};
      for (int64_t d : x.sizes().slice(2)) shape.push_back(d);
      return x.reshape(shape).to(device);
    };
    const torch::Tensor b_cur = flat(buf.cur),
                        b_tgt = cfg.freeze_fusion ? torch::Tensor() : flat(buf.tgt);
    const torch::Tensor b_move = flat(buf.move), b_expert = flat(buf.expert),
                        b_logp = flat(buf.logp), b_value = flat(buf.value), b_adv = flat(adv),
                        b_ret = flat(ret), b_m = flat(buf.m);
    const double ppo_frac =
        cfg.steps > imitation_end
            ? std::max(0.0, double(run.step - imitation_end) / double(cfg.steps - imitation_end))
            : 1.0;
    const double time_frac = cfg.minutes > 0 ? seconds() / (60 * cfg.minutes) : 0.0;
    const double ent_coef = cfg.ent_coef * std::max(0.0, 1.0 - std::max(ppo_frac, time_frac));
    const torch::Tensor pos_weight = torch::full({1}, cfg.term_pos_weight, b_m.options());
    std::vector<double> l_pg, l_v, l_ent, l_step, l_term, l_ce, kls, clipfracs;
    std::vector<int64_t> order(B);
    const int epochs = imitation ? cfg.imitation_epochs : cfg.epochs;
    for (int epoch = 0; epoch < epochs && !abandoned; ++epoch) {
      std::iota(order.begin(), order.end(), 0);
      std::shuffle(order.begin(), order.end(), rng);
      for (int64_t s = 0; s < B && !abandoned; s += cfg.minibatch) {
        const int64_t e = std::min(B, s + cfg.minibatch);
        const torch::Tensor mb =
            torch::tensor(std::vector<int64_t>(order.begin() + s, order.begin() + e)).to(device);
        const PolicyOutput o = cfg.freeze_fusion ? policy->Heads(b_cur.index_select(0, mb))
                                                 : policy->forward(b_cur.index_select(0, mb),
                                                                   b_tgt.index_select(0, mb));
        const torch::Tensor logp_all = F::log_softmax(o.logits, 1);
        const torch::Tensor entropy = -(logp_all.exp() * logp_all).sum(1).mean();
        const torch::Tensor m = b_m.index_select(0, mb);
        const torch::Tensor step_bce = F::binary_cross_entropy_with_logits(
            o.fine_logit, (m <= kFineAtOrBelowM).to(torch::kFloat));
        const torch::Tensor term_bce = F::binary_cross_entropy_with_logits(
            o.terminate_logit, (m < kTerminateBelowM).to(torch::kFloat),
            F::BinaryCrossEntropyWithLogitsFuncOptions().pos_weight(pos_weight));
        const torch::Tensor ret_mb = b_ret.index_select(0, mb);
        const torch::Tensor old_v = b_value.index_select(0, mb);
        const torch::Tensor v_clipped = old_v + (o.value - old_v).clamp(-cfg.clip, cfg.clip);
        const torch::Tensor v_loss =
            0.5 * torch::max((o.value - ret_mb).square(), (v_clipped - ret_mb).square()).mean();
        torch::Tensor loss = cfg.vf_coef * v_loss + cfg.aux_coef * (step_bce + term_bce);
        if (imitation) {
          const torch::Tensor ce =
              F::nll_loss(logp_all, b_expert.index_select(0, mb));  // imitate the expert
          loss = loss + ce;
          l_ce.push_back(ce.item<double>());
        } else {
          const torch::Tensor logp =
              logp_all.gather(1, b_move.index_select(0, mb).unsqueeze(1)).squeeze(1);
          const torch::Tensor log_ratio = logp - b_logp.index_select(0, mb);
          const torch::Tensor ratio = log_ratio.exp();
          torch::Tensor a = b_adv.index_select(0, mb);
          a = (a - a.mean()) / (a.std(/*unbiased=*/true) + 1e-8);
          const torch::Tensor pg =
              torch::max(-a * ratio, -a * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean();
          loss = loss + pg - ent_coef * entropy;
          torch::NoGradGuard no_grad;
          kls.push_back(((ratio - 1) - log_ratio).mean().item<double>());
          clipfracs.push_back(
              ((ratio - 1).abs() > cfg.clip).to(torch::kFloat).mean().item<double>());
          l_pg.push_back(pg.item<double>());
        }
        optimizer.zero_grad();
        loss.backward();
        torch::nn::utils::clip_grad_norm_(params, cfg.max_grad_norm);
        optimizer.step();
        l_v.push_back(v_loss.item<double>());
        l_ent.push_back(entropy.item<double>());
        l_step.push_back(step_bce.item<double>());
        l_term.push_back(term_bce.item<double>());
        if (stopped()) abandoned = true;
      }
    }
    if (abandoned) {  // the weights moved mid-update: the boundary checkpoint is the state
      result.interrupted = true;
      break;
    }

    // ---- Bookkeeping: counters, metrics, checkpoint ----
    run.step += B;
    ++run.update;
    if (imitation) ++run.imitation_updates;
    last_update_seconds = seconds() - update_start;
    const double var_ret = b_ret.var().item<double>();
    const double explained =
        var_ret > 0 ? 1 - (b_ret - b_value).var().item<double>() / var_ret : NAN;
    nlohmann::json metrics = {
        {"update", run.update},
        {"charts/global_step", run.step},
        {"charts/seconds", seconds()},
        {"charts/sps", B / std::max(1e-9, last_update_seconds)},
        {"charts/closing_eval_s", eval_estimate},
        {"charts/phase", imitation ? "imitation" : "ppo"},
        {"charts/stage", run.stage},
        {"charts/m_succ", cfg.curriculum[run.stage]},
        {"charts/heads_act", heads_act},
        {"charts/ent_coef", ent_coef},
        {"charts/episodes", ep_returns.size()},
        {"charts/episodic_return", NumberOrNull(Mean(ep_returns))},
        {"charts/episode_length", NumberOrNull(Mean(ep_lengths))},
        {"charts/success50_rate", NumberOrNull(Mean(ep_success))},
        {"charts/median_final_m",
         ep_final_m.empty() ? nlohmann::json() : NumberOrNull(Median(ep_final_m))},
        {"charts/stage_success_rate",
         NumberOrNull(Mean(std::vector<double>(run.window.begin(), run.window.end())))},
        {"charts/expert_agreement", double(agree) / B},
        {"losses/policy", NumberOrNull(Mean(l_pg))},
        {"losses/value", NumberOrNull(Mean(l_v))},
        {"losses/entropy", NumberOrNull(Mean(l_ent))},
        {"losses/step_bce", NumberOrNull(Mean(l_step))},
        {"losses/term_bce", NumberOrNull(Mean(l_term))},
        {"losses/imitation_ce", NumberOrNull(Mean(l_ce))},
        {"losses/approx_kl", NumberOrNull(Mean(kls))},
        {"losses/clipfrac", NumberOrNull(Mean(clipfracs))},
        {"losses/explained_variance", NumberOrNull(explained)}};

    // ---- Validation on annotated frames: every val_every updates and at the step budget ----
    std::string val_note;
    if (validate && (run.update % cfg.val_every == 0 || run.step >= cfg.steps)) {
      policy->eval();
      Policy scored = cfg.bf16 ? Bf16InferencePolicy(policy) : policy;  // as `eval-frames --bf16`
      const Validation v = validate(scored);
      policy->train();
      for (const auto& [name, x] : v.metrics) metrics[name] = NumberOrNull(x);
      metrics["val/cost"] = NumberOrNull(v.cost);
      if (std::isfinite(v.cost) && (run.best_val_update < 0 || v.cost < run.best_val_cost)) {
        run.best_val_update = run.update;
        run.best_val_cost = v.cost;
        CheckpointMeta best = meta;  // the weights alone: what --agent needs
        best.kind = "policy";
        best.step = run.step;
        best.extra = {{"config", cfg.ToJson()},
                      {"update", run.update},
                      {"global_step", run.step},
                      {"metrics", metrics}};
        MoveTraining(*policy, optimizer, torch::kCPU);
        SaveCheckpoint(best_path, best, *policy, nullptr);
        MoveTraining(*policy, optimizer, device);
      }
      metrics["val/best_update"] = run.best_val_update;
      char buf[128];
      std::snprintf(buf, sizeof buf, " | val cost %.3f (best %.3f at update %lld)", v.cost,
                    run.best_val_cost, (long long)run.best_val_update);
      val_note = buf;
    }
    {
      std::ofstream log(metrics_path, std::ios::app);
      log << metrics.dump() << "\n";
    }
    snapshot();
    if (run.update % cfg.checkpoint_every == 0) save();
    char note[256];
    std::snprintf(note, sizeof note,
                  "%s stage m<%g | return %.1f | success(<50) %.0f%% | final m %.0f | "
                  "agree %.0f%% | v %.2f ent %.2f",
                  imitation ? "imitation" : "ppo", cfg.curriculum[run.stage], Mean(ep_returns),
                  100 * Mean(ep_success), ep_final_m.empty() ? NAN : Median(ep_final_m),
                  100.0 * agree / B, Mean(l_v), Mean(l_ent));
    progress.Update(run.step, note + val_note);
  }
  save();
  progress.Finish("");
  result.steps = run.step;
  result.updates = run.update;
  result.seconds = seconds();
  result.stage = run.stage;
  result.best_val_update = run.best_val_update;
  result.best_val_cost = run.best_val_cost;

  // ---- Held-out evaluation: the paper's inference on pairs never trained on ----
  if (!result.interrupted && cfg.eval_pairs > 0) {
    policy->eval();
    // As `eval --bf16` would register with the saved agent.
    Policy evaluated = cfg.bf16 ? Bf16InferencePolicy(policy) : policy;
    RegisterConfig rc;
    rc.max_steps = cfg.max_steps;
    rc.seed = cfg.seed;
    // An agent that never terminates takes every pair to the step limit: minutes on a CPU.
    Progress eval_progress(cfg.progress_label + " eval",
                           int64_t(cfg.eval_pairs) * (cfg.max_steps + 1), "steps");
    rc.on_progress = [&](int64_t done, int64_t) { eval_progress.Update(done); };
    const auto regs = Register(Controller::kAgent, &evaluated, patient, bank, ec,
                               HeldOutPairs(bank, cfg.eval_pairs, cfg.seed), rc);
    eval_progress.Finish();
    result.eval = Summarise(regs, kTerminateBelowM);
    const nlohmann::json j = {{"pairs", result.eval.count},
                              {"threshold", rc.threshold},
                              {"success_below_m", kTerminateBelowM},
                              {"success_rate", result.eval.success_rate},
                              {"median_final_m", result.eval.median_final_m},
                              {"q25_final_m", result.eval.q25_final_m},
                              {"q75_final_m", result.eval.q75_final_m},
                              {"median_steps", result.eval.median_steps},
                              {"confident_rate", result.eval.confident_rate},
                              {"train_steps", result.steps},
                              {"train_seconds", result.seconds}};
    WriteFileAtomic(run_dir / "eval.json", j.dump(2) + "\n");
  }
  return result;
}

}  // namespace lapreg
