#include "lapreg/env/augment.h"

#include <ATen/ATen.h>

#include <opencv2/imgproc.hpp>

#include "lapreg/env/real_target.h"
#include "lapreg/render/alignment.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/seeding.h"

namespace lapreg {

void AugmentConfig::Validate() const {
  for (double p : {p_morphology, p_erase, p_depth_occlusion, p_fov, p_annotation, p_instruments,
                   p_depth_style})
    if (!(p >= 0 && p <= 1))
      FailInput("--annotation-style / --instruments / --depth-style", "must lie in [0, 1]");
  if (deformed_models < 0 || deformed_models > 256) FailInput("--deform", "must lie in 0..256");
  deformation.Validate();
  annotation.Validate("--annotation-style");
  instruments.Validate("--instruments");
  depth.Validate("--depth-style");
}

nlohmann::json AugmentConfig::SimToRealJson() const {
  return {{"deformed_models", deformed_models}, {"deform_magnitude", deformation.magnitude},
          {"deform_bumps", deformation.bumps},  {"deform_sigma", deformation.sigma},
          {"p_annotation", p_annotation},       {"p_merge_ridges", annotation.p_merge_ridges},
          {"p_instruments", p_instruments},     {"p_depth_style", p_depth_style}};
}

void AugmentConfig::ReadSimToReal(const nlohmann::json& j) {
  deformed_models = j.value("deformed_models", deformed_models);
  deformation.magnitude = j.value("deform_magnitude", deformation.magnitude);
  deformation.bumps = j.value("deform_bumps", deformation.bumps);
  deformation.sigma = j.value("deform_sigma", deformation.sigma);
  p_annotation = j.value("p_annotation", p_annotation);
  annotation.p_merge_ridges = j.value("p_merge_ridges", annotation.p_merge_ridges);
  p_instruments = j.value("p_instruments", p_instruments);
  p_depth_style = j.value("p_depth_style", p_depth_style);
}

TargetModels::TargetModels(const Patient& patient, const ObservationSettings& settings,
                           const AugmentConfig& config, uint64_t seed) {
  config.Validate();
  for (int k = 0; config.enabled && k < config.deformed_models; ++k)
    copies_.emplace_back(DeformPatient(patient, config.deformation, StreamSeed(seed, k)).patient,
                         settings);
}

void TargetModels::Observe(const Renderer& original, const std::vector<Mat4>& targets,
                           const std::vector<std::mt19937_64*>& rngs, float* out,
                           const uint8_t* visibility) const {
  if (copies_.empty()) return original.Observe(targets, out, visibility);
  const size_t plane = size_t(kNumChannels) * original.height() * original.width();
  std::uniform_int_distribution<size_t> pick(0, copies_.size());  // 0: the original
  for (size_t i = 0; i < targets.size(); ++i) {
    const size_t k = pick(*rngs[i]);
    (k == 0 ? original : copies_[k - 1]).Observe({targets[i]}, out + i * plane, visibility);
  }
}

namespace {

// Channel 5 divided again by its 95th percentile over the remaining liver, clipped to 1.
void Renormalise(at::Tensor depth) {
  const at::Tensor values = depth.masked_select(depth > 0);
  if (values.numel() == 0) return;
  const at::Tensor sorted = std::get<0>(values.sort());
  const float p95 = sorted[int64_t(0.95 * double(values.numel() - 1))].item<float>();
  if (p95 > 0) depth.div_(p95).clamp_(0.0, 1.0);
}

// The sim-to-real augmentations of one target t ([6, H, W], contiguous), in place.
void SimToReal(at::Tensor t, const AugmentConfig& cfg, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const int H = int(t.size(1)), W = int(t.size(2));
  float* base = t.data_ptr<float>();
  auto plane = [&](int c) { return cv::Mat(H, W, CV_32F, base + size_t(c) * H * W); };
  auto bytes = [&](int c) { return cv::Mat(StructureMask(base, c, false, H, W) / 255); };
  auto put = [&](int c, const cv::Mat& on) { on.convertTo(plane(c), CV_32F); };
  const cv::Mat liver = bytes(kChMask);
  if (cfg.p_annotation > 0 && u(rng) < cfg.p_annotation) {
    Strokes s = DrawStrokes({bytes(kChLigament), bytes(kChRidgeRight), bytes(kChRidgeLeft),
                             bytes(kChSilhouette), false},
                            cfg.annotation, rng);
    // As a real frame's target is made (real_target.h): the outline's stroke and its 3x3
    // neighbours outside the liver; merged ridges split by the ligament's line.
    cv::dilate(s.silhouette, s.silhouette, cv::Mat::ones(3, 3, CV_8U));
    s.silhouette &= (liver == 0) / 255;
    if (s.ridges_merged)
      SplitMergedRidge(s.ridge_right, s.ridge_left, s.ligament, liver, RightLobe::kAuto);
    put(kChLigament, s.ligament);
    put(kChRidgeRight, s.ridge_right);
    put(kChRidgeLeft, s.ridge_left);
    put(kChSilhouette, s.silhouette);
  }
  if (cfg.p_instruments > 0 && u(rng) < cfg.p_instruments) {
    InstrumentStyle style = cfg.instruments;
    style.p = 1;
    const cv::Mat tools = DrawInstruments(H, W, style, rng);
    for (int c = 0; c < kNumChannels; ++c) plane(c).setTo(0, tools);
    Renormalise(t[kChDepth]);
  }
  if (cfg.p_depth_style > 0 && u(rng) < cfg.p_depth_style) {
    cv::Mat depth = plane(kChDepth);
    StyleDepth(depth, bytes(kChMask), cfg.depth, rng);
    cv::min(depth, 1.0, depth);
  }
}

}  // namespace

void AugmentTargets(torch::Tensor targets, const AugmentConfig& cfg,
                    const std::vector<std::mt19937_64*>& rngs) {
  if (!cfg.enabled) return;
  TORCH_CHECK(targets.is_contiguous(), "AugmentTargets: targets must be contiguous");
  torch::NoGradGuard no_grad;
  const int64_t B = targets.size(0), H = targets.size(2), W = targets.size(3);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const at::Tensor ys = torch::arange(H, torch::kFloat32).view({H, 1}).expand({H, W});
  const at::Tensor xs = torch::arange(W, torch::kFloat32).view({1, W}).expand({H, W});
  const std::vector<int64_t> masks = {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette,
                                      kChMask};
  const at::Tensor mask_channels = torch::tensor(masks, torch::kLong);
  for (int64_t b = 0; b < B; ++b) {
    std::mt19937_64& rng = *rngs[b];
    at::Tensor t = targets[b];
    SimToReal(t, cfg, rng);
    if (u(rng) < cfg.p_morphology) {
      const bool dilate = u(rng) < 0.5;
      at::Tensor m = t.index_select(0, mask_channels).unsqueeze(0);
      m = dilate ? at::max_pool2d(m, {3, 3}, {1, 1}, {1, 1})
                 : -at::max_pool2d(-m, {3, 3}, {1, 1}, {1, 1});
      t.index_copy_(0, mask_channels, m.squeeze(0));
      t[kChDepth].mul_(t[kChMask]);  // no depth outside the new mask
    }
    if (u(rng) < cfg.p_erase) {
      const int n = 1 + int(u(rng) * 3) % 3;
      for (int k = 0; k < n; ++k) {
        const int64_t h = std::max<int64_t>(1, int64_t((0.1 + 0.2 * u(rng)) * H));
        const int64_t w = std::max<int64_t>(1, int64_t((0.1 + 0.2 * u(rng)) * W));
        const int64_t y = int64_t(u(rng) * (H - h + 1)), x = int64_t(u(rng) * (W - w + 1));
        t.slice(0, 0, 4).slice(1, y, y + h).slice(2, x, x + w).zero_();
      }
    }
    if (u(rng) < cfg.p_depth_occlusion) {
      const double cy = u(rng) * H, cx = u(rng) * W;
      const double ry = (0.1 + 0.2 * u(rng)) * H, rx = (0.1 + 0.2 * u(rng)) * W;
      const at::Tensor inside = ((ys - cy) / ry).square() + ((xs - cx) / rx).square() < 1.0;
      at::Tensor depth = t[kChDepth];
      depth.masked_fill_(inside, 0.0);
      Renormalise(depth);
    }
    if (u(rng) < cfg.p_fov) {
      const double cy = (0.5 + 0.1 * (u(rng) - 0.5)) * H, cx = (0.5 + 0.1 * (u(rng) - 0.5)) * W;
      const double r = (0.5 + 0.25 * u(rng)) * W;
      const at::Tensor outside = (ys - cy).square() + (xs - cx).square() > r * r;
      t.masked_fill_(outside.unsqueeze(0), 0.0);
    }
  }
}

}  // namespace lapreg
