#include "lapreg/rl/agent.h"

#include <algorithm>
#include <climits>
#include <cmath>
#include <random>

#include "lapreg/env/oracle.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/seeding.h"
#include "lapreg/util/stats.h"

namespace lapreg {

Controller ParseController(const std::string& name, const std::string& flag) {
  if (name == "agent") return Controller::kAgent;
  if (name == "oracle") return Controller::kOracle;
  if (name == "random") return Controller::kRandom;
  FailInput(flag, "expected agent, oracle or random, got '" + name + "'");
}

std::vector<Mat4> RandomStarts(const PoseBank& bank, int k, uint64_t seed) {
  if (bank.poses.empty()) FailInput("--poses", "the pose bank holds no poses");
  std::mt19937_64 rng(StreamSeed(seed, 0x1417ull));
  std::uniform_int_distribution<size_t> pick(0, bank.poses.size() - 1);
  std::vector<Mat4> starts;
  for (int i = 0; i < k; ++i) starts.push_back(bank.poses[pick(rng)]);
  return starts;
}

std::vector<RegistrationTask> HeldOutPairs(const PoseBank& bank, int n, uint64_t seed) {
  const std::vector<int> split = bank.Indices(Split::kEval);
  if (split.size() < 2) FailInput("pose bank", "needs at least two evaluation poses");
  std::mt19937_64 rng(StreamSeed(seed, 0x4e1dull));
  std::vector<RegistrationTask> tasks;
  for (int k = 0; k < n; ++k) {
    const auto [a, b] = DistinctPair(split.size(), rng);
    tasks.push_back({bank.poses[split[b]], bank.poses[split[a]], {}});
  }
  return tasks;
}

std::vector<Registration> Register(Controller controller, Policy* policy, const Patient& patient,
                                   const PoseBank& bank, EnvConfig env,
                                   const std::vector<RegistrationTask>& pairs,
                                   const RegisterConfig& config) {
  if (controller == Controller::kAgent && !policy)
    throw std::invalid_argument("Register: the agent needs a policy");
  for (const RegistrationTask& task : pairs) {
    if (controller == Controller::kOracle && !task.target_pose)
      FailInput("--policy", "the oracle needs the target's pose");
    if (task.target_observation.empty() && !task.target_pose)
      throw std::invalid_argument("Register: a task needs a target pose or observation");
  }
  if (config.max_steps < 0) FailInput("--max-steps", "must be >= 0");
  if (!(config.threshold > 0 && config.threshold <= 1))
    FailInput("--threshold", "must lie in (0, 1]");
  std::vector<Registration> out(pairs.size());
  if (pairs.empty()) return out;
  // The controller ends registrations; the environment never does.
  env.num_envs = std::min<int>(std::max(1, config.batch), int(pairs.size()));
  env.success_m = 0;
  env.max_steps = INT_MAX;
  env.augment.enabled = false;
  env.split = Split::kEval;
  BatchEnv e(patient, bank, env);
  e.SetVisibility(config.visibility);
  const int N = e.size();
  const size_t obs_size = size_t(kNumChannels) * env.size * env.size;
  for (const RegistrationTask& task : pairs)
    if (!task.target_observation.empty() && task.target_observation.size() != obs_size)
      FailInput("target", "observation is not [6, " + std::to_string(env.size) + ", " +
                              std::to_string(env.size) + "], the agent's size");
  const torch::Device device =
      policy ? (*policy)->parameters().front().device() : torch::Device(torch::kCPU);
  torch::NoGradGuard no_grad;

  std::vector<int> slot_pair(N, -1);  // the pair each slot registers; -1 idle
  std::vector<Mat4> best_pose(N);
  std::vector<float> best_p(N);
  size_t next = 0;
  torch::Tensor target_enc;
  auto start = [&](std::vector<int> slots) {
    std::vector<int64_t> started;
    for (int i : slots) {
      slot_pair[i] = -1;
      if (next >= pairs.size()) continue;
      slot_pair[i] = int(next);
      const RegistrationTask& task = pairs[next];
      if (!task.target_observation.empty())
        e.StartEpisode(i, task.target_observation.data(), task.start);
      else
        e.StartEpisode(i, *task.target_pose, task.start);
      best_p[i] = -1;
      started.push_back(i);
      ++next;
    }
    if (controller != Controller::kAgent || started.empty()) return;
    const torch::Tensor idx = torch::tensor(started);
    const torch::Tensor enc = (*policy)->Encode(e.target.index_select(0, idx).to(device));
    if (!target_enc.defined())
      target_enc = torch::zeros({N, enc.size(1), enc.size(2), enc.size(3)}, enc.options());
    target_enc.index_copy_(0, idx.to(device), enc);
  };
  std::vector<int> all(N);
  for (int i = 0; i < N; ++i) all[i] = i;
  start(all);

  std::mt19937_64 rng(StreamSeed(config.seed, 0x7a2dull));
  std::uniform_int_distribution<int> random_move(0, kNumMoves - 1), random_mode(0, 1);
  std::vector<Action> actions(N);
  int64_t finished_steps = 0;  // for on_progress
  while (true) {
    torch::Tensor p_term, move, fine;
    if (controller == Controller::kAgent) {
      const PolicyOutput o = (*policy)->forward((*policy)->Encode(e.obs.to(device)), target_enc);
      p_term = torch::sigmoid(o.terminate_logit).to(torch::kCPU);
      move = o.logits.argmax(1).to(torch::kCPU);
      fine = (o.fine_logit > 0).to(torch::kCPU);
    }
    std::vector<int> finished;
    bool any = false;
    for (int i = 0; i < N; ++i) {
      actions[i] = {0, StepMode::kCoarse, false};  // idle slots move harmlessly
      if (slot_pair[i] < 0) continue;
      any = true;
      Registration& r = out[slot_pair[i]];
      const RegistrationTask& task = pairs[slot_pair[i]];
      r.m.push_back(task.target_pose
                        ? PoseError(RelativePose(*task.target_pose, e.pose(i)), e.liver_moments())
                        : NAN);
      r.poses.push_back(e.pose(i));
      const int t = int(r.m.size()) - 1;  // moves made so far
      bool stop = t >= config.max_steps;
      switch (controller) {
        case Controller::kAgent: {
          const float p = p_term.data_ptr<float>()[i];
          r.p_terminate.push_back(p);
          if (p > best_p[i]) best_p[i] = p, best_pose[i] = e.pose(i), r.chosen = t;
          if (p > config.threshold) {
            r.confident = true;
            stop = true;
            r.chosen = t;
            best_pose[i] = e.pose(i);
          }
          actions[i].move = int(move.data_ptr<int64_t>()[i]);
          actions[i].mode =
              config.step_head && fine.data_ptr<bool>()[i] ? StepMode::kFine : StepMode::kCoarse;
          break;
        }
        case Controller::kOracle: {
          const OracleChoice c = GreedyOracle(e.pose(i), *task.target_pose, e.liver_moments(),
                                              env.steps, e.liver_centroid(), env.pivot);
          if (!c.improves) r.confident = stop = true;
          actions[i] = {c.move, config.step_head ? c.mode : StepMode::kCoarse, false};
          best_pose[i] = e.pose(i);
          r.chosen = t;
          break;
        }
        case Controller::kRandom:
          actions[i] = {random_move(rng), StepMode(random_mode(rng)), false};
          best_pose[i] = e.pose(i);
          r.chosen = t;
          break;
      }
      if (stop) {
        r.steps = t;
        r.cam_from_model = best_pose[i];
        finished.push_back(i);
      }
    }
    if (!any) break;
    // A finished slot's move is applied to its old pose and then replaced by the next pair.
    if (int(finished.size()) <
        std::count_if(slot_pair.begin(), slot_pair.end(), [](int p) { return p >= 0; }))
      e.Step(actions);
    finished_steps += int64_t(finished.size()) * (int64_t(config.max_steps) + 1);
    start(finished);
    if (config.on_progress) {
      int64_t active_steps = 0;  // states visited by the registrations still running
      for (int i = 0; i < N; ++i)
        if (slot_pair[i] >= 0) active_steps += int64_t(out[slot_pair[i]].m.size());
      config.on_progress(finished_steps + active_steps,
                         int64_t(pairs.size()) * (int64_t(config.max_steps) + 1));
    }
  }
  return out;
}

Registration StopAtThreshold(const Registration& run, double threshold) {
  if (run.p_terminate.empty() || run.poses.size() != run.p_terminate.size())
    throw std::invalid_argument("StopAtThreshold: needs an agent's run with its poses");
  Registration r = run;
  const int n = int(run.p_terminate.size());
  int stop = -1;
  for (int t = 0; t < n && stop < 0; ++t)
    if (run.p_terminate[t] > threshold) stop = t;
  r.confident = stop >= 0;
  if (r.confident) {
    r.chosen = r.steps = stop;
  } else {
    r.steps = n - 1;
    r.chosen = int(std::max_element(run.p_terminate.begin(), run.p_terminate.end()) -
                   run.p_terminate.begin());
  }
  r.p_terminate.resize(r.steps + 1);
  r.m.resize(r.steps + 1);
  r.poses.resize(r.steps + 1);
  r.cam_from_model = r.poses[r.chosen];
  return r;
}

size_t MostConfident(const std::vector<Registration>& regs) {
  size_t best = 0;
  for (size_t k = 1; k < regs.size(); ++k)
    if (regs[k].p_terminate[regs[k].chosen] > regs[best].p_terminate[regs[best].chosen]) best = k;
  return best;
}

RegistrationSummary Summarise(const std::vector<Registration>& regs, double success_m) {
  RegistrationSummary s;
  s.count = int(regs.size());
  if (regs.empty()) return s;
  std::vector<double> m, steps;
  int ok = 0, confident = 0;
  for (const Registration& r : regs) {
    m.push_back(r.m_final());
    steps.push_back(r.steps);
    ok += r.m_final() < success_m;
    confident += r.confident;
  }
  s.success_rate = double(ok) / s.count;
  s.confident_rate = double(confident) / s.count;
  s.median_final_m = Median(m);
  s.q25_final_m = Quantile(m, 0.25);
  s.q75_final_m = Quantile(m, 0.75);
  s.median_steps = Median(steps);
  return s;
}

}  // namespace lapreg
