// The networks of the paper (Network architecture) in LibTorch, after the published code: the
// RefineNet backbone of FoundationPose without batch-norm.
//
//   Encoder (shared by both views, "Siamese"):
//     conv 6->c1 7x7/2 + ReLU, conv c1->c2 3x3/2 + ReLU, 2 basic blocks at c2
//   Fusion of the two encodings:
//     concat (2 c2) -> 2 blocks -> conv 2c2->c3 3x3/2 + ReLU -> 2 blocks at c3 -> global average
//   A basic block: 3x3 conv, ReLU, 3x3 conv, identity skip, ReLU.
//
// Presets: "paper" (128 px; c1, c2, c3 = 64, 128, 512; heads 512 wide) and "lite" (64 px,
// every width halved). Shapes: observations [B, 6, S, S] -> encodings [B, c2, S/4, S/4] ->
// fused embedding [B, c3].
#pragma once

#include <torch/torch.h>

#include <nlohmann/json_fwd.hpp>
#include <string>

namespace lapreg {

class OnednnTrunk;

struct NetConfig {
  std::string preset = "lite";
  int input_size = 64;   // observation size, px
  int c1 = 32;           // stem width
  int c2 = 64;           // encoder width
  int c3 = 256;          // fusion output width = embedding size
  int aux_hidden = 128;  // hidden width of the step-mode and terminate heads

  /// "paper" or "lite"; InputError otherwise.
  static NetConfig Preset(const std::string& name);
  nlohmann::json ToJson() const;
  /// InputError naming `what` when fields are missing or not positive.
  static NetConfig FromJson(const nlohmann::json& j, const std::string& what);
};

struct BasicBlockImpl : torch::nn::Module {
  explicit BasicBlockImpl(int channels);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
};
TORCH_MODULE(BasicBlock);

struct EncoderImpl : torch::nn::Module {
  explicit EncoderImpl(const NetConfig& c);
  torch::Tensor forward(const torch::Tensor& obs);  // [B, 6, S, S] -> [B, c2, S/4, S/4]
  torch::nn::Conv2d stem{nullptr}, down{nullptr};
  BasicBlock block1{nullptr}, block2{nullptr};
};
TORCH_MODULE(Encoder);

struct FusionImpl : torch::nn::Module {
  explicit FusionImpl(const NetConfig& c);
  /// Encodings of the current and the target view -> [B, c3].
  torch::Tensor forward(const torch::Tensor& current, const torch::Tensor& target);
  BasicBlock block1{nullptr}, block2{nullptr}, block3{nullptr}, block4{nullptr};
  torch::nn::Conv2d down{nullptr};
};
TORCH_MODULE(Fusion);

/// The encoder's and the fusion's parameters, which every network kind holds.
int64_t TrunkParameters(const NetConfig& c);

/// The warm start (paper's ref. [17]): encoder and fusion with a head regressing the camera-frame
/// correction Delta that takes the current pose to the target's, T_tgt = Delta * T_cur, as a
/// translation (in units of `kTranslationScale` mm) and a rotation in the 6D representation
/// (two columns of R, Gram-Schmidt). The head starts at Delta = I.
struct PoseRegressorImpl : torch::nn::Module {
  static constexpr double kTranslationScale = 50.0;  // mm
  explicit PoseRegressorImpl(const NetConfig& c);
  /// [B, 6, S, S] x 2 -> [B, 3, 4] predicted [R | t] of Delta (mm).
  torch::Tensor forward(const torch::Tensor& current, const torch::Tensor& target);
  torch::Tensor Predict(const torch::Tensor& current_enc, const torch::Tensor& target_enc);
  NetConfig config;
  bool bf16 = false;  // compute in bfloat16 (precision.h); outputs float32; not saved
  Encoder encoder{nullptr};
  Fusion fusion{nullptr};
  torch::nn::Linear hidden{nullptr}, out{nullptr};
};
TORCH_MODULE(PoseRegressor);

/// Rotation matrices [B, 3, 3] from 6D vectors [B, 6] (Zhou et al.: Gram-Schmidt on two columns).
torch::Tensor RotationFrom6d(const torch::Tensor& r6);

/// The actor-critic of the paper: a frozen encoder, the fusion, a projector and four heads.
/// The target's encoding is computed once per episode (EncodeTarget) and reused at every step.
struct PolicyOutput {
  torch::Tensor logits;           // [B, 12] move logits
  torch::Tensor value;            // [B]
  torch::Tensor fine_logit;       // [B] step mode: > 0 means fine
  torch::Tensor terminate_logit;  // [B]
};

struct PolicyImpl : torch::nn::Module {
  explicit PolicyImpl(const NetConfig& c);
  torch::Tensor Encode(const torch::Tensor& obs);  // the frozen encoder, no gradient
  PolicyOutput forward(const torch::Tensor& current_enc, const torch::Tensor& target_enc);
  /// forward() in two parts: the fusion's embedding [B, c3], and the heads on it.
  torch::Tensor Embed(const torch::Tensor& current_enc, const torch::Tensor& target_enc);
  PolicyOutput Heads(const torch::Tensor& embedding);
  /// The warm start: encoder and fusion weights copied from a pre-trained pose regressor.
  void WarmStart(PoseRegressor& regressor);
  NetConfig config;
  bool bf16 = false;  // compute in bfloat16 (precision.h); outputs float32; not saved
  // Set by Bf16InferencePolicy where oneDNN runs it: computes the encoder and the fusion in place
  // of their modules (onednn_trunk.h). Not saved; null computes through the modules.
  std::shared_ptr<OnednnTrunk> trunk;
  Encoder encoder{nullptr};
  Fusion fusion{nullptr};
  torch::nn::Linear projector{nullptr};
  torch::nn::Sequential actor{nullptr}, critic{nullptr}, step_head{nullptr},
      terminate_head{nullptr};
};
TORCH_MODULE(Policy);

/// A copy of `policy` for inference only (no gradient: registration, evaluation): its weights in
/// bfloat16, the convolutions' in channels-last layout. Autocast (`bf16`) converts weights and
/// activations between layouts and precisions on every call; this copy's kernels take them as
/// they are, with the same bfloat16 products (BENCHMARKS.md, Network forward cost). Inputs and
/// outputs of Encode, Embed, Heads and forward stay float32. The copy does not train. On a CPU
/// where oneDNN computes bfloat16, its encoder and fusion run through OnednnTrunk.
Policy Bf16InferencePolicy(Policy& policy);

}  // namespace lapreg
