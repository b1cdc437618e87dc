#include "lapreg/net/networks.h"

#include <nlohmann/json.hpp>

#include "lapreg/net/onednn_trunk.h"
#include "lapreg/net/precision.h"
#include "lapreg/util/errors.h"

namespace lapreg {

namespace nn = torch::nn;

namespace {
// Where a network computes: its modules move together, so its first weight tells (O(1), unlike
// walking every parameter on each forward call).
torch::Device DeviceOf(const Encoder& encoder) { return encoder->stem->weight.device(); }

// Bf16InferencePolicy's layout, of its weights and its activations alike: bfloat16, and
// channels-last for 4-D tensors (convolution weights, images), which its convolutions keep end
// to end. `copy`: a new tensor even where `x` already has that layout.
torch::Tensor InBf16Layout(const torch::Tensor& x, const torch::Device& device, bool copy) {
  return x.to(device, torch::kBFloat16, /*non_blocking=*/false, copy,
              x.dim() == 4 ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous);
}

// An input as the weights compute: as it is for float32 weights, else in InBf16Layout.
torch::Tensor LikeWeights(const torch::Tensor& x, const Encoder& encoder) {
  const torch::Tensor& w = encoder->stem->weight;
  return w.scalar_type() == torch::kBFloat16 ? InBf16Layout(x, w.device(), /*copy=*/false) : x;
}
}  // namespace

NetConfig NetConfig::Preset(const std::string& name) {
  NetConfig c;
  if (name == "paper") {
    c.preset = "paper";
    c.input_size = 128;
    c.c1 = 64, c.c2 = 128, c.c3 = 512, c.aux_hidden = 256;
  } else if (name != "lite") {
    FailInput("--preset", "expected lite or paper, got '" + name + "'");
  }
  return c;
}

nlohmann::json NetConfig::ToJson() const {
  return {{"preset", preset}, {"input_size", input_size}, {"c1", c1}, {"c2", c2},
          {"c3", c3},         {"aux_hidden", aux_hidden}};
}

NetConfig NetConfig::FromJson(const nlohmann::json& j, const std::string& what) {
  NetConfig c;
  // Integers within bounds, checked before any conversion: a damaged checkpoint's header must
  // not ask for a network of a billion channels (or a float cast out of range).
  auto integer = [&](const char* key, int max) {
    const auto it = j.find(key);
    if (it == j.end() || !it->is_number_integer())
      FailInput(what, std::string("bad network config: no integer \"") + key + "\"");
    const int64_t v = it->get<int64_t>();
    if (v < 1 || v > max)
      FailInput(what, std::string("bad network config: \"") + key + "\" must lie in 1.." +
                          std::to_string(max));
    return int(v);
  };
  if (!j.is_object() || !j.contains("preset") || !j["preset"].is_string())
    FailInput(what, "bad network config: no \"preset\" name");
  c.preset = j["preset"];
  c.input_size = integer("input_size", 1024);
  c.c1 = integer("c1", 4096);
  c.c2 = integer("c2", 4096);
  c.c3 = integer("c3", 4096);
  c.aux_hidden = integer("aux_hidden", 4096);
  if (c.input_size < 16 || c.input_size % 8)
    FailInput(what, "network config needs an input size divisible by 8, at least 16");
  return c;
}

namespace {
nn::Conv2d Conv(int in, int out, int k, int stride) {
  return nn::Conv2d(nn::Conv2dOptions(in, out, k).stride(stride).padding(k / 2));
}

nn::Sequential Mlp(std::vector<int> widths) {
  nn::Sequential s;
  for (size_t i = 0; i + 1 < widths.size(); ++i) {
    s->push_back(nn::Linear(widths[i], widths[i + 1]));
    if (i + 2 < widths.size()) s->push_back(nn::ReLU());
  }
  return s;
}

// Orthogonal weights (gain sqrt 2 for ReLU layers), zero biases, as CleanRL's PPO does.
void OrthogonalInit(nn::Module& m, double gain) {
  for (auto& child : m.modules(/*include_self=*/true))
    if (auto* lin = child->as<nn::Linear>()) {
      nn::init::orthogonal_(lin->weight, gain);
      nn::init::zeros_(lin->bias);
    }
}

void LastLayerGain(nn::Sequential& s, double gain) {
  auto* lin = s->ptr(s->size() - 1)->as<nn::Linear>();
  nn::init::orthogonal_(lin->weight, gain);
  nn::init::zeros_(lin->bias);
}
}  // namespace

BasicBlockImpl::BasicBlockImpl(int ch) {
  conv1 = register_module("conv1", Conv(ch, ch, 3, 1));
  conv2 = register_module("conv2", Conv(ch, ch, 3, 1));
}

torch::Tensor BasicBlockImpl::forward(const torch::Tensor& x) {
  return torch::relu(x + conv2(torch::relu(conv1(x))));
}

EncoderImpl::EncoderImpl(const NetConfig& c) {
  stem = register_module("stem", Conv(6, c.c1, 7, 2));
  down = register_module("down", Conv(c.c1, c.c2, 3, 2));
  block1 = register_module("block1", BasicBlock(c.c2));
  block2 = register_module("block2", BasicBlock(c.c2));
}

torch::Tensor EncoderImpl::forward(const torch::Tensor& obs) {
  return block2(block1(torch::relu(down(torch::relu(stem(obs))))));
}

FusionImpl::FusionImpl(const NetConfig& c) {
  block1 = register_module("block1", BasicBlock(2 * c.c2));
  block2 = register_module("block2", BasicBlock(2 * c.c2));
  down = register_module("down", Conv(2 * c.c2, c.c3, 3, 2));
  block3 = register_module("block3", BasicBlock(c.c3));
  block4 = register_module("block4", BasicBlock(c.c3));
}

torch::Tensor FusionImpl::forward(const torch::Tensor& current, const torch::Tensor& target) {
  torch::Tensor x = block2(block1(torch::cat({current, target}, 1)));
  x = block4(block3(torch::relu(down(x))));
  return x.mean({2, 3});
}

int64_t TrunkParameters(const NetConfig& c) {
  auto conv = [](int64_t in, int64_t out, int64_t k) { return in * out * k * k + out; };
  auto block = [&](int64_t ch) { return 2 * conv(ch, ch, 3); };
  const int64_t encoder = conv(6, c.c1, 7) + conv(c.c1, c.c2, 3) + 2 * block(c.c2);
  const int64_t fusion = 2 * block(2 * c.c2) + conv(2 * c.c2, c.c3, 3) + 2 * block(c.c3);
  return encoder + fusion;
}

torch::Tensor RotationFrom6d(const torch::Tensor& r6) {
  const torch::Tensor a = r6.slice(1, 0, 3), b = r6.slice(1, 3, 6);
  const torch::Tensor x = torch::nn::functional::normalize(
      a, torch::nn::functional::NormalizeFuncOptions().dim(1).eps(1e-8));
  const torch::Tensor y = torch::nn::functional::normalize(
      b - (x * b).sum(1, true) * x, torch::nn::functional::NormalizeFuncOptions().dim(1).eps(1e-8));
  const torch::Tensor z = torch::cross(x, y, 1);
  return torch::stack({x, y, z}, 2);  // columns
}

PoseRegressorImpl::PoseRegressorImpl(const NetConfig& c) : config(c) {
  encoder = register_module("encoder", Encoder(c));
  fusion = register_module("fusion", Fusion(c));
  hidden = register_module("hidden", nn::Linear(c.c3, c.c3));
  out = register_module("out", nn::Linear(c.c3, 9));
  torch::NoGradGuard no_grad;
  out->weight.mul_(0.01);
  out->bias.copy_(torch::tensor({0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f, 0.f}));  // Delta = I
}

torch::Tensor PoseRegressorImpl::Predict(const torch::Tensor& cur, const torch::Tensor& tgt) {
  torch::Tensor y;
  {
    Bf16Scope scope(bf16, DeviceOf(encoder));
    y = out(torch::relu(hidden(fusion(cur, tgt)))).to(torch::kFloat);
  }
  const torch::Tensor t = y.slice(1, 0, 3) * kTranslationScale;
  const torch::Tensor R = RotationFrom6d(y.slice(1, 3, 9));
  return torch::cat({R, t.unsqueeze(2)}, 2);
}

torch::Tensor PoseRegressorImpl::forward(const torch::Tensor& current,
                                         const torch::Tensor& target) {
  Bf16Scope scope(bf16, DeviceOf(encoder));
  return Predict(encoder(current), encoder(target));
}

PolicyImpl::PolicyImpl(const NetConfig& c) : config(c) {
  encoder = register_module("encoder", Encoder(c));
  fusion = register_module("fusion", Fusion(c));
  projector = register_module("projector", nn::Linear(c.c3, c.c3));
  actor = register_module("actor", Mlp({c.c3, c.c3, c.c3, 12}));
  critic = register_module("critic", Mlp({c.c3, c.c3, c.c3, 1}));
  step_head = register_module("step_head", Mlp({c.c3, c.aux_hidden, 1}));
  terminate_head = register_module("terminate_head", Mlp({c.c3, c.aux_hidden, 1}));
  torch::NoGradGuard no_grad;
  for (nn::Module* m : std::initializer_list<nn::Module*>{
           projector.get(), actor.get(), critic.get(), step_head.get(), terminate_head.get()})
    OrthogonalInit(*m, std::sqrt(2.0));
  LastLayerGain(actor, 0.01);
  LastLayerGain(critic, 1.0);
  for (auto& p : encoder->parameters()) p.set_requires_grad(false);  // frozen warm start
}

torch::Tensor PolicyImpl::Encode(const torch::Tensor& obs) {
  torch::NoGradGuard no_grad;
  if (trunk) return trunk->Encode(LikeWeights(obs, encoder)).to(torch::kFloat);
  Bf16Scope scope(bf16, DeviceOf(encoder));
  return encoder(LikeWeights(obs, encoder)).to(torch::kFloat);
}

torch::Tensor PolicyImpl::Embed(const torch::Tensor& cur, const torch::Tensor& tgt) {
  if (trunk)
    return trunk->Fuse(LikeWeights(cur, encoder), LikeWeights(tgt, encoder)).to(torch::kFloat);
  Bf16Scope scope(bf16, DeviceOf(encoder));
  return fusion(LikeWeights(cur, encoder), LikeWeights(tgt, encoder)).to(torch::kFloat);
}

PolicyOutput PolicyImpl::forward(const torch::Tensor& cur, const torch::Tensor& tgt) {
  return Heads(Embed(cur, tgt));
}

void PolicyImpl::WarmStart(PoseRegressor& regressor) {
  torch::NoGradGuard no_grad;
  auto copy = [](nn::Module& from, nn::Module& to) {
    const auto src = from.named_parameters();
    for (auto& p : to.named_parameters()) p.value().copy_(src[p.key()]);
  };
  copy(*regressor->encoder, *encoder);
  copy(*regressor->fusion, *fusion);
}

Policy Bf16InferencePolicy(Policy& policy) {
  const torch::Device device = DeviceOf(policy->encoder);
  Policy copy(policy->config);
  torch::NoGradGuard no_grad;
  const auto from = policy->named_parameters();
  for (auto& p : copy->named_parameters()) {
    p.value().set_data(InBf16Layout(from[p.key()], device, /*copy=*/true));
    p.value().set_requires_grad(false);
  }
  copy->eval();
  copy->trunk = OnednnTrunk::Make(copy->config, copy->encoder, copy->fusion);
  return copy;
}

PolicyOutput PolicyImpl::Heads(const torch::Tensor& embedding) {
  Bf16Scope scope(bf16, DeviceOf(encoder));
  const torch::Tensor h = torch::relu(projector(LikeWeights(embedding, encoder)));
  auto f = [](const torch::Tensor& x) { return x.to(torch::kFloat); };
  return {f(actor->forward(h)), f(critic->forward(h).squeeze(1)),
          f(step_head->forward(h).squeeze(1)), f(terminate_head->forward(h).squeeze(1))};
}

}  // namespace lapreg
