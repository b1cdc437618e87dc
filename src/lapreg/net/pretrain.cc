#include "lapreg/net/pretrain.h"

#include <cstdio>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>

#include "lapreg/env/moves.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/render/observation.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/seeding.h"
#include "lapreg/util/stats.h"

namespace lapreg {
namespace {

struct Batch {
  torch::Tensor current, target;  // [B, 6, S, S]
  torch::Tensor delta;            // [B, 3, 4] true correction
  torch::Tensor mean, second;     // [B, 3], [B, 3, 3]: liver moments in the current camera frame
  std::vector<Mat4> cur, tgt;
};

// `models` renders the targets when given (deformed copies, augment.h), else `renderer` does.
Batch MakeBatch(const Renderer& renderer, const PointMoments& liver, const std::vector<Mat4>& poses,
                const std::vector<int>& split, int B, std::mt19937_64& rng,
                const AugmentConfig* augment, const PretrainConfig* near,
                const TargetModels* models = nullptr) {
  Batch b;
  std::uniform_real_distribution<double> u01;
  for (int i = 0; i < B; ++i) {
    const auto [x, y] = DistinctPair(split.size(), rng);
    b.tgt.push_back(poses[split[x]]);
    // Only drawn when asked for, so that runs without near pairs keep their pairs.
    if (near && near->near_share > 0 && u01(rng) < near->near_share)
      b.cur.push_back(NearPose(b.tgt.back(), liver.mean, near->near_deg, near->near_mm, rng));
    else
      b.cur.push_back(poses[split[y]]);
  }
  const int64_t S = renderer.height();
  b.current = torch::empty({B, kNumChannels, S, S});
  b.target = torch::empty({B, kNumChannels, S, S});
  // Rendering draws nothing from rng, so the generators may be made first.
  std::vector<std::mt19937_64> gens;
  std::vector<std::mt19937_64*> ptrs;
  if (augment) {
    for (int i = 0; i < B; ++i) gens.emplace_back(rng());
    for (auto& g : gens) ptrs.push_back(&g);
  }
  renderer.Observe(b.cur, b.current.data_ptr<float>());
  if (models && augment)
    models->Observe(renderer, b.tgt, ptrs, b.target.data_ptr<float>(), nullptr);
  else
    renderer.Observe(b.tgt, b.target.data_ptr<float>());
  if (augment) AugmentTargets(b.target, *augment, ptrs);
  b.delta = torch::empty({B, 3, 4}, torch::kFloat64);
  b.mean = torch::empty({B, 3}, torch::kFloat64);
  b.second = torch::empty({B, 3, 3}, torch::kFloat64);
  auto D = b.delta.accessor<double, 3>();
  auto M = b.mean.accessor<double, 2>();
  auto Q = b.second.accessor<double, 3>();
  for (int i = 0; i < B; ++i) {
    const Mat4 delta = b.tgt[i] * Se3Inverse(b.cur[i]);
    const Mat3 R = b.cur[i].topLeftCorner<3, 3>();
    const Vec3 t = b.cur[i].topRightCorner<3, 1>();
    const Vec3 mu = R * liver.mean + t;
    const Mat3 S2 = R * liver.second * R.transpose() + R * liver.mean * t.transpose() +
                    t * liver.mean.transpose() * R.transpose() + t * t.transpose();
    for (int r = 0; r < 3; ++r) {
      M[i][r] = mu[r];
      for (int c = 0; c < 4; ++c) D[i][r][c] = delta(r, c);
      for (int c = 0; c < 3; ++c) Q[i][r][c] = S2(r, c);
    }
  }
  b.delta = b.delta.to(torch::kFloat32);
  b.mean = b.mean.to(torch::kFloat32);
  b.second = b.second.to(torch::kFloat32);
  return b;
}

Mat4 ToMat4(const torch::Tensor& row) {  // [3, 4]
  Mat4 T = Mat4::Identity();
  auto a = row.accessor<float, 2>();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) T(r, c) = a[r][c];
  return T;
}

}  // namespace

torch::Tensor CorrectionPointError(const torch::Tensor& pred, const torch::Tensor& truth,
                                   const torch::Tensor& mean, const torch::Tensor& second) {
  const torch::Tensor A = pred.slice(2, 0, 3) - truth.slice(2, 0, 3);
  const torch::Tensor d = pred.select(2, 3) - truth.select(2, 3);
  const torch::Tensor quad = (A.bmm(second) * A).sum({1, 2});
  const torch::Tensor cross = 2 * (d * A.bmm(mean.unsqueeze(2)).squeeze(2)).sum(1);
  return (quad + cross + d.square().sum(1)).clamp_min(0);
}

nlohmann::json PretrainConfig::ToJson() const {
  return {{"preset", preset},
          {"net_config", net_config},
          {"steps", steps},
          {"minutes", minutes},
          {"batch", batch},
          {"lr", lr},
          {"val_pairs", val_pairs},
          {"val_every", val_every},
          {"checkpoint_every", checkpoint_every},
          {"seed", seed},
          {"near_share", near_share},
          {"near_deg", near_deg},
          {"near_mm", near_mm},
          {"stop_rmse", stop_rmse},
          {"plateau_gain", plateau_gain},
          {"plateau_steps", plateau_steps},
          {"augment", augment.enabled},
          {"sim_to_real", augment.SimToRealJson()},
          {"bf16", bf16}};
}

void PretrainConfig::Validate() const {
  if (steps < 1) FailInput("--steps", "must be >= 1");
  if (!(minutes >= 0)) FailInput("--minutes", "must be >= 0");
  if (batch < 1) FailInput("--batch", "must be >= 1");
  if (!(near_share >= 0 && near_share <= 1)) FailInput("--near-share", "must lie in [0, 1]");
  if (!(near_deg >= 0)) FailInput("--near-deg", "must be >= 0");
  if (!(near_mm >= 0)) FailInput("--near-mm", "must be >= 0");
  if (!(stop_rmse >= 0)) FailInput("--stop-rmse", "must be >= 0");
  if (!(plateau_gain >= 0 && plateau_gain < 1)) FailInput("--plateau-gain", "must lie in [0, 1)");
  if (plateau_steps < 1) FailInput("--plateau-steps", "must be >= 1");
  augment.Validate();
}

std::string EarlyStop(const PretrainConfig& config, const std::vector<HeldOutRmse>& history) {
  if (history.empty()) return "";
  if (config.stop_rmse > 0 && history.back().rmse <= config.stop_rmse) return "rmse";
  if (config.plateau_gain <= 0) return "";
  // The best so far against the best of plateau_steps before: a single validation's dip or
  // bump does not decide, and nothing does before a whole window has been seen.
  const int64_t then = history.back().step - config.plateau_steps;
  if (then < history.front().step) return "";
  double best_then = INFINITY, best_now = INFINITY;
  for (const HeldOutRmse& v : history) {
    if (v.step <= then) best_then = std::min(best_then, v.rmse);
    best_now = std::min(best_now, v.rmse);
  }
  return best_now > (1 - config.plateau_gain) * best_then ? "plateau" : "";
}

torch::Device ResolveDevice(const std::string& name, const std::string& flag) {
  if (name == "cpu") return torch::kCPU;
  if (name == "cuda" || name == "auto") {
    if (torch::cuda::is_available()) return torch::kCUDA;
    if (name == "auto") return torch::kCPU;
    FailInput(flag, "CUDA is not available in this build of LibTorch or on this machine");
  }
  FailInput(flag, "expected cpu, cuda or auto, got '" + name + "'");
}

double RegressionEval::MedianBefore() const { return Median(before); }
double RegressionEval::MedianAfter() const { return Median(after); }

RegressionEval EvaluateRegressor(PoseRegressor& model, const Patient& patient, const PoseBank& bank,
                                 int pairs, uint64_t seed) {
  torch::NoGradGuard no_grad;
  model->eval();
  const Renderer renderer(patient, ObservationSettings::Square(model->config.input_size));
  const std::vector<int> split = bank.Indices(Split::kEval);
  if (split.size() < 2) FailInput("pose bank", "needs at least two evaluation poses");
  std::mt19937_64 rng(SplitMix64(seed ^ 0xe7a1ull));  // apart from training's streams
  RegressionEval eval;
  for (int start = 0; start < pairs; start += 64) {
    const int n = std::min(64, pairs - start);
    const Batch b =
        MakeBatch(renderer, patient.liver_moments, bank.poses, split, n, rng, nullptr, nullptr);
    const torch::Device device = model->parameters().front().device();
    const torch::Tensor pred = model->forward(b.current.to(device), b.target.to(device)).cpu();
    for (int i = 0; i < n; ++i) {
      const Mat4 corrected = Orthonormalize(Mat4(ToMat4(pred[i]) * b.cur[i]));
      eval.before.push_back(
          std::sqrt(PoseError(RelativePose(b.tgt[i], b.cur[i]), patient.liver_moments)));
      eval.after.push_back(
          std::sqrt(PoseError(RelativePose(b.tgt[i], corrected), patient.liver_moments)));
    }
  }
  model->train();
  return eval;
}

PretrainResult Pretrain(const Patient& patient, const PoseBank& bank, const PretrainConfig& cfg,
                        const std::filesystem::path& out, bool resume,
                        const std::atomic<bool>* stop) {
  const auto t0 = std::chrono::steady_clock::now();  // --minutes counts the setup too
  cfg.Validate();
  NetConfig net = NetConfig::Preset(cfg.preset);
  if (!cfg.net_config.empty()) {
    const auto j = nlohmann::json::parse(ReadFileOrFail(cfg.net_config), nullptr, false);
    if (j.is_discarded()) FailInput(cfg.net_config, "not valid JSON");
    net = NetConfig::FromJson(j, cfg.net_config);
  }
  CheckpointMeta meta;
  std::optional<CheckpointReader> resumed;
  if (resume) {
    resumed.emplace(out, "pose_regressor");
    meta = resumed->meta();
    net = meta.config;
  }
  const torch::Device device = ResolveDevice(cfg.device, "--device");
  torch::manual_seed(cfg.seed);
  PoseRegressor model(net);
  model->bf16 = cfg.bf16;
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(cfg.lr));
  if (resume) {
    resumed->Load(*model, &optimizer);
    resumed.reset();  // its archive holds the whole file
    std::fprintf(stderr, "resuming %s at step %lld\n", out.c_str(), (long long)meta.step);
  }
  MoveTraining(*model, optimizer, device);
  meta.kind = "pose_regressor";
  meta.config = net;
  meta.extra["hyper_parameters"] = cfg.ToJson();
  std::fprintf(stderr, "pretrain hyper-parameters: %s\nnetwork: %s\n", cfg.ToJson().dump().c_str(),
               net.ToJson().dump().c_str());

  const Renderer renderer(patient, ObservationSettings::Square(net.input_size));
  const TargetModels models(patient, renderer.settings(), cfg.augment, cfg.seed);
  const std::vector<int> train = bank.Indices(Split::kTrain);
  if (train.size() < 2) FailInput("pose bank", "needs at least two training poses");

  PretrainResult result;
  Progress progress(cfg.progress_label, cfg.steps, "steps", meta.step);
  progress.SetTimeBudget(60 * cfg.minutes);  // this session's, as the loop below stops
  // A resumed run shows its checkpoint's last validation until it measures its own.
  auto saved = [&](const char* key) {
    const auto it = meta.extra.find(key);
    return it != meta.extra.end() && it->is_number() ? it->get<double>() : NAN;
  };
  double loss_avg = NAN, val_before = saved("val_rmse_median_before"),
         val_after = saved("val_rmse_median_after");
  const double earlier_seconds = std::isnan(saved("seconds")) ? 0 : saved("seconds");
  if (const auto it = meta.extra.find("val_history"); it != meta.extra.end()) {
    if (!it->is_array()) FailInput(out.string(), "val_history is not a list");
    for (const auto& v : *it) {
      if (!v.is_array() || v.size() != 2 || !v[0].is_number_integer() || !v[1].is_number())
        FailInput(out.string(), "val_history holds an entry that is not [step, RMSE]");
      result.history.push_back({v[0].get<int64_t>(), v[1].get<double>()});
    }
  }
  auto elapsed_min = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / 60.0;
  };
  auto save = [&](int64_t step) {
    meta.step = step;
    meta.extra["val_rmse_median_before"] = val_before;
    meta.extra["val_rmse_median_after"] = val_after;
    meta.extra["seconds"] = earlier_seconds + 60 * elapsed_min();
    nlohmann::json history = nlohmann::json::array();
    for (const HeldOutRmse& v : result.history) history.push_back({v.step, v.rmse});
    meta.extra["val_history"] = history;
    SaveCheckpoint(out, meta, *model, &optimizer);
  };
  int64_t step = meta.step;
  const int64_t first_step = step;
  model->train();
  result.stopped = EarlyStop(cfg, result.history);  // a resumed run that had already stopped
  while (result.stopped.empty()) {
    if (step >= cfg.steps) {
      result.stopped = "steps";
    } else if (stop && *stop) {
      result.stopped = "interrupted";
      result.interrupted = true;
    } else if (cfg.minutes > 0 && step > 0 && elapsed_min() >= cfg.minutes) {  // one step at least
      result.stopped = "minutes";
    }
    if (!result.stopped.empty()) break;
    std::mt19937_64 rng(StreamSeed(cfg.seed, uint64_t(step)));
    const Batch b = MakeBatch(renderer, patient.liver_moments, bank.poses, train, cfg.batch, rng,
                              &cfg.augment, &cfg, &models);
    const torch::Tensor pred = model->forward(b.current.to(device), b.target.to(device));
    const torch::Tensor err =
        CorrectionPointError(pred, b.delta.to(device), b.mean.to(device), b.second.to(device));
    const torch::Tensor loss = (err + 1.0).sqrt().mean();  // point RMSE, mm
    optimizer.zero_grad();
    loss.backward();
    optimizer.step();
    ++step;
    const double l = loss.item<double>();
    loss_avg = std::isnan(loss_avg) ? l : 0.95 * loss_avg + 0.05 * l;
    if (step % cfg.val_every == 0 || step == cfg.steps) {
      const RegressionEval e = EvaluateRegressor(model, patient, bank, cfg.val_pairs, cfg.seed);
      val_before = e.MedianBefore();
      val_after = e.MedianAfter();
      result.history.push_back({step, val_after});
      result.stopped = EarlyStop(cfg, result.history);
    }
    if (step % cfg.checkpoint_every == 0) save(step);
    // Before the first held-out evaluation there is no RMSE to show: say when it comes.
    char val[64], note[256];
    if (std::isnan(val_after))
      std::snprintf(val, sizeof val, "val RMSE at step %lld",
                    static_cast<long long>(std::min<int64_t>(cfg.val_every, cfg.steps)));
    else
      std::snprintf(val, sizeof val, "val RMSE %.2f -> %.2f mm", val_before, val_after);
    std::snprintf(
        note, sizeof note, "loss %.2f mm  %s  %.1f samples/s%s", loss_avg, val,
        double(step - first_step) * cfg.batch / std::max(1e-9, elapsed_min() * 60),
        cfg.minutes > 0
            ? ("  time left " + FormatDuration(60 * (cfg.minutes - elapsed_min()))).c_str()
            : "");
    progress.Update(step, note);
  }
  save(step);
  progress.Finish(result.stopped == "rmse" || result.stopped == "plateau"
                      ? "  stopped early: held-out RMSE " + std::string(result.stopped)
                      : "");
  result.steps = step;
  result.seconds = elapsed_min() * 60;
  result.seconds_in_all = meta.extra["seconds"];  // as saved, so that a resumed run adds to it
  result.eval = EvaluateRegressor(model, patient, bank, cfg.val_pairs, cfg.seed);
  return result;
}

}  // namespace lapreg
