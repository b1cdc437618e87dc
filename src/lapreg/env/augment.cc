#include "lapreg/env/augment.h"

#include <ATen/ATen.h>

#include "lapreg/render/observation.h"

namespace lapreg {
namespace {

// Channel 5 divided again by its 95th percentile over the remaining liver, clipped to 1.
void Renormalise(at::Tensor depth) {
  const at::Tensor values = depth.masked_select(depth > 0);
  if (values.numel() == 0) return;
  const at::Tensor sorted = std::get<0>(values.sort());
  const float p95 = sorted[int64_t(0.95 * double(values.numel() - 1))].item<float>();
  if (p95 > 0) depth.div_(p95).clamp_(0.0, 1.0);
}

}  // namespace

void AugmentTargets(torch::Tensor targets, const AugmentConfig& cfg,
                    const std::vector<std::mt19937_64*>& rngs) {
  if (!cfg.enabled) return;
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
