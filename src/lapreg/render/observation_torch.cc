#include "lapreg/render/observation_torch.h"

namespace lapreg {

torch::Tensor ObserveTensor(const Renderer& renderer, const std::vector<Mat4>& poses,
                            const torch::Tensor& visibility) {
  const int64_t H = renderer.height(), W = renderer.width();
  torch::Tensor out = torch::empty({int64_t(poses.size()), kNumChannels, H, W}, torch::kFloat32);
  torch::Tensor vis;
  if (visibility.defined()) {
    TORCH_CHECK(visibility.dim() == 2 && visibility.size(0) == H && visibility.size(1) == W,
                "visibility must be [", H, ", ", W, "]");
    vis = visibility.to(torch::kCPU, torch::kUInt8).contiguous();
  }
  renderer.Observe(poses, out.data_ptr<float>(), vis.defined() ? vis.data_ptr<uint8_t>() : nullptr);
  return out;
}

}  // namespace lapreg
