// The networks on a CUDA device against the same weights on the CPU: forward passes, bfloat16
// autocast, the bfloat16 inference copy and gradients. Skipped where LibTorch has no CUDA or the
// machine no GPU; scripts/device-check runs them on the GPU machine.
#include <gtest/gtest.h>

#include "lapreg/net/networks.h"

namespace lapreg {
namespace {

// Largest difference relative to the reference's largest magnitude.
double RelativeError(const torch::Tensor& x, const torch::Tensor& reference) {
  const torch::Tensor r = reference.to(torch::kCPU);
  return (x.to(torch::kCPU) - r).abs().max().item<double>() / (r.abs().max().item<double>() + 1e-6);
}

// cuDNN computes float32 convolutions in TF32 by default (10-bit mantissa) on Ampere and later.
constexpr double kFloat32Tolerance = 1e-2;
// As Precision.Bf16NetworksAndTheInferenceCopyReturnFloatAndAgreeWithFloat32.
constexpr double kBf16Tolerance = 0.03;

#define LAPREG_REQUIRE_CUDA() \
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (or LibTorch without CUDA)"

TEST(NetworksDevice, ForwardOnCudaMatchesTheCpuInFloat32AndBfloat16) {
  LAPREG_REQUIRE_CUDA();
  torch::manual_seed(5);
  for (const char* preset : {"lite", "paper"}) {
    const NetConfig c = NetConfig::Preset(preset);
    PoseRegressor reg(c);
    Policy policy(c);
    policy->WarmStart(reg);
    const int S = c.input_size;
    const torch::Tensor cur = torch::rand({8, 6, S, S}), tgt = torch::rand({8, 6, S, S});
    torch::NoGradGuard no_grad;
    const torch::Tensor delta = reg->forward(cur, tgt);
    const PolicyOutput out = policy->forward(policy->Encode(cur), policy->Encode(tgt));

    reg->to(torch::kCUDA);
    policy->to(torch::kCUDA);
    const torch::Tensor cur_d = cur.to(torch::kCUDA), tgt_d = tgt.to(torch::kCUDA);
    for (bool bf16 : {false, true}) {
      reg->bf16 = policy->bf16 = bf16;
      const double tolerance = bf16 ? kBf16Tolerance : kFloat32Tolerance;
      const torch::Tensor delta_d = reg->forward(cur_d, tgt_d);
      const PolicyOutput out_d = policy->forward(policy->Encode(cur_d), policy->Encode(tgt_d));
      EXPECT_TRUE(delta_d.is_cuda()) << preset;
      EXPECT_EQ(out_d.logits.scalar_type(), torch::kFloat) << preset;
      EXPECT_LE(RelativeError(delta_d, delta), tolerance) << preset << " bf16 " << bf16;
      EXPECT_LE(RelativeError(out_d.logits, out.logits), tolerance) << preset << " bf16 " << bf16;
      EXPECT_LE(RelativeError(out_d.value, out.value), tolerance) << preset << " bf16 " << bf16;
      EXPECT_LE(RelativeError(out_d.terminate_logit, out.terminate_logit), tolerance)
          << preset << " bf16 " << bf16;
    }
    Policy inference = Bf16InferencePolicy(policy);  // on CUDA, as LoadAgent makes it there
    const PolicyOutput out_i =
        inference->forward(inference->Encode(cur_d), inference->Encode(tgt_d));
    EXPECT_TRUE(out_i.logits.is_cuda()) << preset;
    EXPECT_LE(RelativeError(out_i.logits, out.logits), kBf16Tolerance) << preset;
    EXPECT_LE(RelativeError(out_i.value, out.value), kBf16Tolerance) << preset;
    EXPECT_LE(RelativeError(out_i.terminate_logit, out.terminate_logit), kBf16Tolerance) << preset;
  }
}

TEST(NetworksDevice, GradientsOnCudaMatchTheCpu) {
  LAPREG_REQUIRE_CUDA();
  torch::manual_seed(6);
  const NetConfig c = NetConfig::Preset("lite");
  Policy cpu(c), cuda(c);
  {
    torch::NoGradGuard no_grad;
    const auto src = cpu->named_parameters();
    for (auto& p : cuda->named_parameters()) p.value().copy_(src[p.key()]);
  }
  cuda->to(torch::kCUDA);
  const torch::Tensor cur = torch::rand({16, 6, 64, 64}), tgt = torch::rand({16, 6, 64, 64});
  const torch::Tensor moves = torch::randint(0, 12, {16}, torch::kLong);
  // A loss of the shape PPO's has: the chosen moves' log-probabilities, the value, both heads.
  auto loss = [&](Policy& p, const torch::Device& device) {
    const PolicyOutput o = p->forward(p->Encode(cur.to(device)), p->Encode(tgt.to(device)));
    const torch::Tensor logp =
        torch::log_softmax(o.logits, 1).gather(1, moves.to(device).unsqueeze(1)).squeeze(1);
    return -logp.mean() + o.value.pow(2).mean() + o.fine_logit.sigmoid().mean() +
           o.terminate_logit.sigmoid().mean();
  };
  loss(cpu, torch::kCPU).backward();
  loss(cuda, torch::kCUDA).backward();
  const auto grads = cpu->named_parameters();
  int compared = 0;
  for (const auto& p : cuda->named_parameters()) {
    if (!p.value().requires_grad()) continue;  // the frozen encoder
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_LE(RelativeError(p.value().grad(), grads[p.key()].grad()), kFloat32Tolerance) << p.key();
    ++compared;
  }
  EXPECT_GT(compared, 10);
}

}  // namespace
}  // namespace lapreg
