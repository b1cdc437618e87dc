// The encoder and the fusion of a bfloat16 inference copy (Bf16InferencePolicy), computed through
// oneDNN's own API on the CPU: each convolution with its ReLU, and each basic block's residual add
// and ReLU, fused into the convolution (oneDNN post-ops). LibTorch 1.13 has no such fusion: there
// every ReLU and add is one more pass over the activations in memory, 40 % of a lite policy step
// (BENCHMARKS.md, Network forward cost).
//
// Activations are LibTorch tensors in the copy's layout (bfloat16, channels-last = oneDNN's nhwc),
// so the rest of the policy (concatenation, pooling, heads) stays in LibTorch. The same products in
// bfloat16 as the copy's, summed in float32; a fused post-op rounds once where the copy rounds
// after the convolution and again after the add.
//
// Built only where oneDNN 2.x is found (LAPREG_HAVE_ONEDNN); elsewhere Make returns nullptr.
#pragma once

#include <torch/torch.h>

#include <memory>

#include "lapreg/net/networks.h"

namespace lapreg {

class OnednnTrunk {
 public:
  /// A trunk computing `encoder` and `fusion` (their weights are copied; any dtype), or nullptr
  /// where it cannot run: built without oneDNN, weights not on the CPU, or a CPU on which oneDNN
  /// has no bfloat16 convolutions.
  static std::shared_ptr<OnednnTrunk> Make(const NetConfig& config, const Encoder& encoder,
                                           const Fusion& fusion);
  ~OnednnTrunk();

  /// [B, 6, S, S] (any dtype and layout) -> [B, c2, S/4, S/4] bfloat16 channels-last.
  torch::Tensor Encode(const torch::Tensor& obs);
  /// Encodings of the current and the target view ([B, c2, S/4, S/4]) -> [B, c3] bfloat16.
  torch::Tensor Fuse(const torch::Tensor& current, const torch::Tensor& target);

  struct Impl;

 private:
  explicit OnednnTrunk(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace lapreg
