#include "lapreg/env/batch_env.h"

#include <cmath>
#include <sstream>

#include "lapreg/util/errors.h"

namespace lapreg {

void EnvConfig::Validate() const {
  if (num_envs < 1) FailInput("num_envs", "must be >= 1");
  if (size < 8 || size > 1024) FailInput("size", "must lie in 8..1024");
  if (max_steps < 1) FailInput("max_steps", "must be >= 1");
  if (!(success_m >= 0)) FailInput("success_m", "must be >= 0");
  if (empty_pixels < 0) FailInput("empty_pixels", "must be >= 0");
  if (!(steps.coarse_mm > 0 && steps.fine_mm > 0 && steps.coarse_deg > 0 && steps.fine_deg > 0))
    FailInput("step sizes", "must be positive");
  augment.Validate();
}

namespace {
ObservationSettings RenderSettings(const EnvConfig& c) {
  c.Validate();
  return ObservationSettings::Square(c.size);
}
}  // namespace

BatchEnv::BatchEnv(const Patient& patient, const PoseBank& bank, const EnvConfig& config)
    : config_(config),
      renderer_(patient, RenderSettings(config)),
      target_models_(patient, renderer_.settings(), config.augment, config.seed),
      moments_(patient.liver_moments) {
  for (int k : bank.Indices(config_.split)) bank_poses_.push_back(bank.poses[k]);
  const int N = config_.num_envs, H = config_.size;
  for (int i = 0; i < N; ++i) rngs_.emplace_back(config_.seed + uint64_t(i));
  cur_.resize(N);
  tgt_.resize(N);
  known_.assign(N, 1);
  step_count_.assign(N, 0);
  obs = torch::zeros({N, kNumChannels, H, H});
  target = torch::zeros({N, kNumChannels, H, H});
  reward = torch::zeros({N});
  done = torch::zeros({N}, torch::kBool);
  m = torch::zeros({N}, torch::kFloat64);
  m0 = torch::zeros({N}, torch::kFloat64);
  steps = torch::zeros({N}, torch::kInt32);
  end_reason = torch::zeros({N}, torch::kInt8);
  undone = torch::zeros({N}, torch::kBool);
}

double BatchEnv::CurrentM(int i) const {
  if (!known_[i]) return NAN;
  return PoseError(RelativePose(tgt_[i], cur_[i]), moments_);
}

int BatchEnv::LiverPixels(int i) const {
  const int npix = config_.size * config_.size;
  return ChannelPixels(obs.data_ptr<float>() + size_t(i) * kNumChannels * npix, kChMask, npix);
}

void BatchEnv::SetVisibility(std::vector<uint8_t> visible) {
  if (!visible.empty() && visible.size() != size_t(config_.size) * config_.size)
    throw std::invalid_argument("SetVisibility: one byte per pixel");
  visibility_ = std::move(visible);
}

void BatchEnv::StartEpisode(int i, const float* target_observation, const Mat4& start) {
  known_[i] = 0;
  tgt_[i] = start;
  cur_[i] = start;
  step_count_[i] = 0;
  m0.data_ptr<double>()[i] = NAN;
  m.data_ptr<double>()[i] = NAN;
  const int64_t H = config_.size;
  std::copy(target_observation, target_observation + kNumChannels * H * H,
            target.data_ptr<float>() + i * kNumChannels * H * H);
  renderer_.Observe({start}, obs.data_ptr<float>() + i * kNumChannels * H * H, Visibility());
}

void BatchEnv::StartEpisode(int i, const Mat4& target, const Mat4& start) {
  known_[i] = 1;
  tgt_[i] = target;
  cur_[i] = start;
  RenderEpisodeStarts({i});
  m.data_ptr<double>()[i] = m0.data_ptr<double>()[i];
}

void BatchEnv::StartEpisodes(const std::vector<int>& envs) {
  if (envs.empty()) return;
  if (bank_poses_.size() < 2)
    FailInput("pose bank",
              "needs at least two poses in the " +
                  std::string(config_.split == Split::kTrain ? "training" : "evaluation") +
                  " split");
  for (int i : envs) {
    const auto [a, b] = DistinctPair(bank_poses_.size(), rngs_[i]);
    known_[i] = 1;
    tgt_[i] = bank_poses_[a];
    cur_[i] = bank_poses_[b];
  }
  RenderEpisodeStarts(envs);
}

void BatchEnv::RenderEpisodeStarts(const std::vector<int>& envs) {
  if (envs.empty()) return;
  std::vector<Mat4> targets, starts;
  double* m0p = m0.data_ptr<double>();
  for (int i : envs) {
    step_count_[i] = 0;
    m0p[i] = CurrentM(i);
    targets.push_back(tgt_[i]);
    starts.push_back(cur_[i]);
  }
  const int64_t H = config_.size, K = int64_t(envs.size());
  torch::Tensor t = torch::empty({K, kNumChannels, H, H});
  torch::Tensor o = torch::empty({K, kNumChannels, H, H});
  std::vector<std::mt19937_64*> rngs;
  for (int i : envs) rngs.push_back(&rngs_[i]);
  target_models_.Observe(renderer_, targets, rngs, t.data_ptr<float>(), Visibility());
  renderer_.Observe(starts, o.data_ptr<float>(), Visibility());
  AugmentTargets(t, config_.augment, rngs);
  const torch::Tensor idx = torch::tensor(std::vector<int64_t>(envs.begin(), envs.end()));
  target.index_copy_(0, idx, t);
  obs.index_copy_(0, idx, o);
}

EnvState BatchEnv::State() const {
  EnvState s{cur_, tgt_, step_count_, {}, target.clone(), m0.clone()};
  for (const auto& g : rngs_) {
    std::ostringstream o;
    o << g;
    s.rngs.push_back(o.str());
  }
  return s;
}

void BatchEnv::Restore(const EnvState& s) {
  const int N = config_.num_envs;
  if (int(s.cur.size()) != N || int(s.tgt.size()) != N || int(s.step_count.size()) != N ||
      int(s.rngs.size()) != N || !s.target.defined() || s.target.sizes() != target.sizes() ||
      !s.m0.defined() || s.m0.numel() != N)
    FailInput("environment state", "does not fit this batch of " + std::to_string(N) +
                                       " environments at " + std::to_string(config_.size) + " px");
  cur_ = s.cur;
  tgt_ = s.tgt;
  step_count_ = s.step_count;
  for (int i = 0; i < N; ++i) {
    std::istringstream in(s.rngs[i]);
    in >> rngs_[i];
    if (!in) FailInput("environment state", "bad generator state");
  }
  target.copy_(s.target);
  m0.copy_(s.m0.to(torch::kFloat64));
  known_.assign(N, 1);
  renderer_.Observe(cur_, obs.data_ptr<float>(), Visibility());
  reward.zero_();
  done.zero_();
  undone.zero_();
  end_reason.zero_();
  for (int i = 0; i < N; ++i) {
    m.data_ptr<double>()[i] = CurrentM(i);
    steps.data_ptr<int32_t>()[i] = step_count_[i];
  }
}

void BatchEnv::Reset() {
  std::vector<int> all(config_.num_envs);
  for (int i = 0; i < config_.num_envs; ++i) all[i] = i;
  StartEpisodes(all);
  reward.zero_();
  done.zero_();
  undone.zero_();
  end_reason.zero_();
  steps.zero_();
  m.copy_(m0);
}

void BatchEnv::Step(const std::vector<Action>& actions) {
  const int N = config_.num_envs;
  if (int(actions.size()) != N)
    throw std::invalid_argument("Step needs one action per environment");
  std::vector<double> m_prev(N);
  std::vector<Mat4> prev = cur_;
  for (int i = 0; i < N; ++i) {
    m_prev[i] = CurrentM(i);
    if (!actions[i].terminate)
      cur_[i] = ApplyMove(cur_[i], actions[i].move, actions[i].mode, config_.steps, moments_.mean,
                          config_.pivot);
  }
  renderer_.Observe(cur_, obs.data_ptr<float>(), Visibility());

  float* rw = reward.data_ptr<float>();
  bool* dn = done.data_ptr<bool>();
  bool* ud = undone.data_ptr<bool>();
  double* mp = m.data_ptr<double>();
  int32_t* st = steps.data_ptr<int32_t>();
  int8_t* er = end_reason.data_ptr<int8_t>();
  std::vector<int> ended, rerender;
  for (int i = 0; i < N; ++i) {
    ud[i] = false;
    double r;
    if (!actions[i].terminate && LiverPixels(i) <= config_.empty_pixels) {
      cur_[i] = prev[i];  // undo: the view would be empty
      ud[i] = true;
      rerender.push_back(i);
    }
    const double m_now = ud[i] ? m_prev[i] : CurrentM(i);
    r = ud[i] ? config_.reward.worsen : StepReward(m_prev[i], m_now, config_.reward);
    ++step_count_[i];
    EndReason why = EndReason::kNone;
    if (actions[i].terminate)
      why = EndReason::kTerminated;
    else if (m_now < config_.success_m)
      why = EndReason::kSuccess;
    else if (step_count_[i] >= config_.max_steps)
      why = EndReason::kStepLimit;
    if (why != EndReason::kNone && known_[i])
      r += FinalReward(m0.data_ptr<double>()[i], m_now, m_now < config_.success_m, config_.reward);
    rw[i] = float(r);
    dn[i] = why != EndReason::kNone;
    mp[i] = m_now;
    st[i] = step_count_[i];
    er[i] = int8_t(why);
    if (dn[i]) ended.push_back(i);
  }
  if (!rerender.empty()) {
    std::vector<Mat4> poses;
    for (int i : rerender) poses.push_back(cur_[i]);
    torch::Tensor o =
        torch::empty({int64_t(poses.size()), kNumChannels, config_.size, config_.size});
    renderer_.Observe(poses, o.data_ptr<float>(), Visibility());
    obs.index_copy_(0, torch::tensor(std::vector<int64_t>(rerender.begin(), rerender.end())), o);
  }
  StartEpisodes(ended);
}

}  // namespace lapreg
