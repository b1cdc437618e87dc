// Mixed precision for the networks: bfloat16 matrix products and convolutions, float32 weights,
// gradients and outputs. On CPUs with AVX512-BF16 (Zen 4, Sapphire Rapids) the lite networks
// train about twice as fast (BENCHMARKS.md); elsewhere bfloat16 is emulated and slower.
#pragma once

#include <torch/torch.h>

namespace lapreg {

/// Autocast to bfloat16 on `device` for the scope when `enabled` (else nothing): the operations
/// autocast lists (convolutions, linear layers) run in bfloat16, the rest as their inputs are.
/// The previous state is restored on exit; leaving the outermost scope drops the bfloat16
/// copies of the weights that autocast caches, so that an optimiser step between two scopes is
/// seen by the next. Backward passes belong outside the scope, as with PyTorch's autocast.
class Bf16Scope {
 public:
  Bf16Scope(bool enabled, const torch::Device& device);
  ~Bf16Scope();
  Bf16Scope(const Bf16Scope&) = delete;
  Bf16Scope& operator=(const Bf16Scope&) = delete;

 private:
  bool enabled_;
  c10::DeviceType type_;
  bool was_enabled_ = false;
  at::ScalarType was_dtype_ = at::kFloat;
};

}  // namespace lapreg
