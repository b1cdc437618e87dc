#include <gtest/gtest.h>

#include <fstream>
#include <random>

#include "lapreg/cli/commands.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/net/networks.h"
#include "lapreg/net/onednn_trunk.h"
#include "lapreg/net/precision.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

namespace fs = std::filesystem;

TEST(Networks, ShapesOfBothPresets) {
  torch::manual_seed(0);
  for (const char* name : {"lite", "paper"}) {
    const NetConfig c = NetConfig::Preset(name);
    const int S = c.input_size;
    Encoder enc(c);
    const torch::Tensor obs = torch::rand({2, 6, S, S});
    const torch::Tensor e = enc(obs);
    EXPECT_EQ(e.sizes(), (std::vector<int64_t>{2, c.c2, S / 4, S / 4})) << name;
    Fusion fusion(c);
    EXPECT_EQ(fusion(e, e).sizes(), (std::vector<int64_t>{2, c.c3})) << name;
    Policy policy(c);
    const PolicyOutput out = policy(policy->Encode(obs), policy->Encode(obs));
    EXPECT_EQ(out.logits.sizes(), (std::vector<int64_t>{2, 12}));
    EXPECT_EQ(out.value.sizes(), (std::vector<int64_t>{2}));
    EXPECT_EQ(out.fine_logit.sizes(), (std::vector<int64_t>{2}));
    EXPECT_EQ(out.terminate_logit.sizes(), (std::vector<int64_t>{2}));
    // The actor starts nearly uniform (gain 0.01), the encoder is frozen.
    EXPECT_LT(out.logits.abs().max().item<float>(), 0.1f);
    for (const auto& p : policy->encoder->parameters()) EXPECT_FALSE(p.requires_grad());
    for (const auto& p : policy->fusion->parameters()) EXPECT_TRUE(p.requires_grad());
  }
  const NetConfig paper = NetConfig::Preset("paper");
  EXPECT_EQ(paper.c1, 64);
  EXPECT_EQ(paper.c2, 128);
  EXPECT_EQ(paper.c3, 512);
  EXPECT_THROW(NetConfig::Preset("huge"), InputError);
}

TEST(Networks, SixDRotationsAreRotationsAndTheRegressorStartsAtIdentity) {
  torch::manual_seed(1);
  const torch::Tensor R = RotationFrom6d(torch::randn({16, 6}));
  const torch::Tensor I = torch::eye(3).expand({16, 3, 3});
  EXPECT_TRUE(torch::allclose(R.bmm(R.transpose(1, 2)), I, 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(torch::det(R), torch::ones({16}), 1e-5, 1e-5));
  PoseRegressor model(NetConfig::Preset("lite"));
  const torch::Tensor d = model->forward(torch::rand({4, 6, 64, 64}), torch::rand({4, 6, 64, 64}));
  EXPECT_LT((d.slice(2, 0, 3) - torch::eye(3)).abs().max().item<float>(), 0.05f);
  EXPECT_LT(d.select(2, 3).abs().max().item<float>(), 0.05f * 50);
}

TEST(Pretrain, PointErrorIsEquationTwo) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  std::vector<Eigen::Vector3f> pts;
  for (int i = 0; i < 300; ++i) pts.emplace_back(60 * n(rng), 40 * n(rng), 30 * n(rng) + 10);
  const PointMoments mom = PointMoments::Of(pts);
  const Mat4 cur = Se3Exp((Vec6() << 5, -3, 200, 0.2, -0.1, 0.3).finished());
  const Mat4 truth = Se3Exp((Vec6() << 10, 4, -6, 0.05, 0.1, -0.02).finished());
  const Mat4 pred = Se3Exp((Vec6() << 8, 1, -2, 0.02, 0.12, 0.0).finished());
  auto rows = [](const Mat4& T) {
    torch::Tensor t = torch::empty({1, 3, 4});
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) t[0][r][c] = T(r, c);
    return t;
  };
  const Mat3 Rc = cur.topLeftCorner<3, 3>();
  const Vec3 tc = cur.topRightCorner<3, 1>();
  const Vec3 mu = Rc * mom.mean + tc;
  const Mat3 S2 = Rc * mom.second * Rc.transpose() + Rc * mom.mean * tc.transpose() +
                  tc * mom.mean.transpose() * Rc.transpose() + tc * tc.transpose();
  torch::Tensor mean = torch::empty({1, 3}), second = torch::empty({1, 3, 3});
  for (int r = 0; r < 3; ++r) {
    mean[0][r] = mu[r];
    for (int c = 0; c < 3; ++c) second[0][r][c] = S2(r, c);
  }
  const double e = CorrectionPointError(rows(pred), rows(truth), mean, second).item<double>();
  // The same as m between the corrected pose and the target pose (Eq. 2).
  const double m = PoseError(RelativePose(truth * cur, pred * cur), mom);
  EXPECT_NEAR(e, m, 1e-3 * m);
}

const testing::PhantomWithBank& Data() { return testing::SharedPhantom(); }

// A pre-training of a few tiny steps that validates and checkpoints every other step.
PretrainConfig TinyPretraining(int64_t steps) {
  PretrainConfig cfg;
  cfg.batch = 4;
  cfg.val_pairs = 8;
  cfg.val_every = 2;
  cfg.checkpoint_every = 2;
  cfg.steps = steps;
  return cfg;
}

TEST(Pretrain, ResumingContinuesExactlyAndCheckpointsAreChecked) {
  const testing::PhantomWithBank& d = Data();
  testing::TempDir tmp;
  PretrainConfig cfg = TinyPretraining(4);
  const PretrainResult straight = Pretrain(d.patient, d.bank, cfg, tmp / "a.pt", false, nullptr);
  EXPECT_EQ(straight.steps, 4);
  cfg.steps = 2;
  Pretrain(d.patient, d.bank, cfg, tmp / "b.pt", false, nullptr);
  cfg.steps = 4;
  const PretrainResult resumed = Pretrain(d.patient, d.bank, cfg, tmp / "b.pt", true, nullptr);
  EXPECT_EQ(resumed.steps, 4);
  const CheckpointMeta meta = ReadCheckpointMeta(tmp / "b.pt", "pose_regressor");
  EXPECT_EQ(meta.step, 4);
  PoseRegressor a(meta.config), b(meta.config);
  CheckpointReader(tmp / "a.pt", "").Load(*a, nullptr);
  CheckpointReader(tmp / "b.pt", "").Load(*b, nullptr);
  EXPECT_TRUE(testing::SameParameters(*a, *b));
  EXPECT_EQ(straight.eval.after, resumed.eval.after);

  // Corrupt, foreign and mismatched files are refused with a clear error.
  std::ofstream(tmp / "junk.pt") << "not a checkpoint";
  EXPECT_THROW(ReadCheckpointMeta(tmp / "junk.pt", ""), InputError);
  EXPECT_THROW(ReadCheckpointMeta(tmp / "a.pt", "policy"), InputError);
  NetConfig other = meta.config;
  other.c2 = 48;
  PoseRegressor wrong(other);
  EXPECT_THROW(CheckpointReader(tmp / "a.pt", "").Load(*wrong, nullptr), InputError);
  EXPECT_THROW(ReadCheckpointMeta(tmp / "missing.pt", ""), InputError);
}

// Pre-training on sim-to-real targets: the settings are recorded, the same seed reproduces the
// weights, and the targets differ from plain ones (the weights do too).
TEST(Pretrain, SimToRealTargetsAreRecordedAndSeeded) {
  const testing::PhantomWithBank& d = Data();
  testing::TempDir tmp;
  PretrainConfig cfg = TinyPretraining(2);
  Pretrain(d.patient, d.bank, cfg, tmp / "plain.pt", false, nullptr);
  cfg.augment.deformed_models = 3;
  cfg.augment.p_annotation = cfg.augment.p_instruments = cfg.augment.p_depth_style = 1;
  Pretrain(d.patient, d.bank, cfg, tmp / "a.pt", false, nullptr);
  Pretrain(d.patient, d.bank, cfg, tmp / "b.pt", false, nullptr);
  const CheckpointMeta meta = ReadCheckpointMeta(tmp / "a.pt", "pose_regressor");
  const nlohmann::json& sim = meta.extra.at("hyper_parameters").at("sim_to_real");
  EXPECT_EQ(sim.at("deformed_models").get<int>(), 3);
  EXPECT_EQ(sim.at("p_instruments").get<double>(), 1.0);
  PoseRegressor plain(meta.config), a(meta.config), b(meta.config);
  CheckpointReader(tmp / "plain.pt", "").Load(*plain, nullptr);
  CheckpointReader(tmp / "a.pt", "").Load(*a, nullptr);
  CheckpointReader(tmp / "b.pt", "").Load(*b, nullptr);
  EXPECT_TRUE(testing::SameParameters(*a, *b));
  EXPECT_FALSE(testing::SameParameters(*a, *plain));
}

TEST(Pretrain, AStopRequestSavesAResumableCheckpoint) {
  const testing::PhantomWithBank& d = Data();
  testing::TempDir tmp;
  PretrainConfig cfg;
  cfg.batch = 2;
  cfg.val_pairs = 4;
  cfg.steps = 50;
  const std::atomic<bool> stop{true};  // as after Ctrl-C
  const PretrainResult r = Pretrain(d.patient, d.bank, cfg, tmp / "c.pt", false, &stop);
  EXPECT_TRUE(r.interrupted);
  EXPECT_EQ(r.steps, 0);
  EXPECT_EQ(ReadCheckpointMeta(tmp / "c.pt", "pose_regressor").step, 0);
  cfg.steps = 1;
  EXPECT_EQ(Pretrain(d.patient, d.bank, cfg, tmp / "c.pt", true, nullptr).steps, 1);
}

// The early stops, on histories of held-out RMSE: the threshold on the last validation; the
// plateau on the best so far against the best a window before, never before a whole window.
TEST(Pretrain, EarlyStopsByThresholdAndPlateau) {
  PretrainConfig cfg;
  EXPECT_EQ(EarlyStop(cfg, {{100, 1.0}, {200, 1.0}}), "");  // both off
  cfg.stop_rmse = 5;
  EXPECT_EQ(EarlyStop(cfg, {}), "");
  EXPECT_EQ(EarlyStop(cfg, {{100, 4.0}, {200, 5.5}}), "");  // the last one decides
  EXPECT_EQ(EarlyStop(cfg, {{100, 6.0}, {200, 5.0}}), "rmse");
  cfg.stop_rmse = 0;
  cfg.plateau_gain = 0.02;
  cfg.plateau_steps = 300;
  EXPECT_EQ(EarlyStop(cfg, {{100, 10.0}, {200, 10.0}, {300, 10.0}}), "");  // no whole window
  EXPECT_EQ(EarlyStop(cfg, {{100, 10.0}, {200, 10.0}, {300, 10.0}, {400, 9.9}}), "plateau");
  EXPECT_EQ(EarlyStop(cfg, {{100, 10.0}, {200, 10.0}, {300, 10.0}, {400, 9.7}}), "");  // 3 %
  // A bump after a gain is not a plateau: the best so far counts, not the last value.
  EXPECT_EQ(EarlyStop(cfg, {{100, 10.0}, {200, 9.0}, {300, 9.5}, {400, 9.6}}), "");
  // A lucky validation a window ago that nothing since has beaten: a plateau.
  EXPECT_EQ(EarlyStop(cfg, {{100, 7.0}, {200, 10.0}, {300, 10.0}, {400, 9.0}}), "plateau");
}

// Stopped early, a checkpoint says so: resuming it takes no step, and its history and time
// over the sessions are kept.
TEST(Pretrain, AnEarlyStopIsKeptByItsCheckpoint) {
  const testing::PhantomWithBank& d = Data();
  testing::TempDir tmp;
  PretrainConfig cfg = TinyPretraining(20);
  cfg.stop_rmse = 1e6;  // met by the first validation
  const PretrainResult r = Pretrain(d.patient, d.bank, cfg, tmp / "e.pt", false, nullptr);
  EXPECT_EQ(r.stopped, "rmse");
  EXPECT_EQ(r.steps, cfg.val_every);
  ASSERT_EQ(r.history.size(), 1u);
  EXPECT_EQ(r.history[0].step, cfg.val_every);
  EXPECT_GT(r.seconds_in_all, 0);
  const CheckpointMeta meta = ReadCheckpointMeta(tmp / "e.pt", "pose_regressor");
  EXPECT_EQ(meta.step, cfg.val_every);
  EXPECT_EQ(meta.extra["val_history"].size(), 1u);
  const PretrainResult again = Pretrain(d.patient, d.bank, cfg, tmp / "e.pt", true, nullptr);
  EXPECT_EQ(again.stopped, "rmse");
  EXPECT_EQ(again.steps, cfg.val_every);
  EXPECT_EQ(again.history.size(), 1u);
  EXPECT_GE(again.seconds_in_all, r.seconds_in_all);
  cfg.stop_rmse = 0;  // without the stop it goes on to its steps
  const PretrainResult on = Pretrain(d.patient, d.bank, cfg, tmp / "e.pt", true, nullptr);
  EXPECT_EQ(on.stopped, "steps");
  EXPECT_EQ(on.steps, 20);
  EXPECT_EQ(on.history.size(), 10u);
  cfg.plateau_gain = 1.5;
  testing::ExpectInputError([&] { cfg.Validate(); }, "--plateau-gain");
}

TEST(Precision, Bf16ScopeCastsInsideRestoresOutsideAndSeesUpdatedWeights) {
  const torch::Tensor a = torch::rand({8, 8}), b = torch::rand({8, 8});
  {
    Bf16Scope off(false, torch::kCPU);
    EXPECT_EQ(torch::matmul(a, b).scalar_type(), torch::kFloat);
  }
  {
    Bf16Scope outer(true, torch::kCPU);
    EXPECT_EQ(torch::matmul(a, b).scalar_type(), torch::kBFloat16);
    {
      Bf16Scope inner(true, torch::kCPU);
      EXPECT_EQ(torch::matmul(a, b).scalar_type(), torch::kBFloat16);
    }
    EXPECT_EQ(torch::matmul(a, b).scalar_type(), torch::kBFloat16);  // still the outer's
  }
  EXPECT_EQ(torch::matmul(a, b).scalar_type(), torch::kFloat);
  // Autocast caches the bfloat16 copy of a weight within a scope; an update between scopes
  // (an optimiser step) must reach the next one.
  torch::nn::Linear lin(8, 8);
  const torch::Tensor x = torch::rand({4, 8});
  torch::Tensor before;
  {
    Bf16Scope s(true, torch::kCPU);
    before = lin(x).to(torch::kFloat);
  }
  {
    torch::NoGradGuard no_grad;
    lin->weight.add_(1.0);
  }
  torch::Tensor after;
  {
    Bf16Scope s(true, torch::kCPU);
    after = lin(x).to(torch::kFloat);
  }
  const torch::Tensor expected = before + x.sum(1, true);  // each output gains sum(x)
  EXPECT_LT((after - expected).abs().max().item<double>(), 0.05);
}

// The largest difference of x from y, relative to y's largest magnitude.
double Spread(const torch::Tensor& x, const torch::Tensor& y) {
  return (x - y).abs().max().item<double>() / (y.abs().max().item<double>() + 1e-3);
}

TEST(Precision, Bf16NetworksAndTheInferenceCopyReturnFloatAndAgreeWithFloat32) {
  torch::manual_seed(3);
  PoseRegressor reg(NetConfig::Preset("lite"));
  Policy policy(NetConfig::Preset("lite"));
  policy->WarmStart(reg);
  const torch::Tensor cur = torch::rand({4, 6, 64, 64}), tgt = torch::rand({4, 6, 64, 64});
  torch::NoGradGuard no_grad;
  const torch::Tensor p32 = reg->forward(cur, tgt);
  const PolicyOutput o32 = policy->forward(policy->Encode(cur), policy->Encode(tgt));
  reg->bf16 = policy->bf16 = true;
  const torch::Tensor p16 = reg->forward(cur, tgt);
  const PolicyOutput o16 = policy->forward(policy->Encode(cur), policy->Encode(tgt));
  EXPECT_EQ(p16.scalar_type(), torch::kFloat);
  EXPECT_EQ(o16.logits.scalar_type(), torch::kFloat);
  EXPECT_EQ(o16.value.scalar_type(), torch::kFloat);
  EXPECT_EQ(policy->Encode(cur).scalar_type(), torch::kFloat);
  // bfloat16 keeps 8 bits of mantissa: outputs agree to about a percent of their spread.
  EXPECT_LT(Spread(p16, p32), 0.03);
  EXPECT_LT(Spread(o16.logits, o32.logits), 0.03);
  EXPECT_LT(Spread(o16.value, o32.value), 0.03);
  EXPECT_FALSE(torch::equal(p16, p32));  // it did compute in bfloat16

  // The inference copy: bfloat16 weights, channels-last convolutions, float32 in and out.
  Policy copy = Bf16InferencePolicy(policy);
  const PolicyOutput o = copy->forward(copy->Encode(cur), copy->Encode(tgt));
  EXPECT_EQ(policy->encoder->stem->weight.scalar_type(), torch::kFloat);  // the source is kept
  EXPECT_EQ(copy->encoder->stem->weight.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(copy->encoder->stem->weight.is_contiguous(at::MemoryFormat::ChannelsLast));
  for (const auto& p : copy->parameters()) EXPECT_FALSE(p.requires_grad());
  EXPECT_EQ(copy->Encode(cur).scalar_type(), torch::kFloat);
  for (const torch::Tensor& t : {o.logits, o.value, o.fine_logit, o.terminate_logit})
    EXPECT_EQ(t.scalar_type(), torch::kFloat);
  // The same bfloat16 products as autocast in other kernels, so other summation orders: as far
  // from autocast's outputs as both are from float32 (measured 0.3-0.8 %).
  for (const auto& [x, y] : {std::pair{o.logits, o16.logits},
                             {o.value, o16.value},
                             {o.terminate_logit, o16.terminate_logit},
                             {o.logits, o32.logits},
                             {o.value, o32.value}})
    EXPECT_LT(Spread(x, y), 0.03);
}

TEST(Precision, TheOnednnTrunkComputesTheEncoderAndFusionAndLeavesItsInputs) {
  torch::manual_seed(4);
  PoseRegressor reg(NetConfig::Preset("lite"));
  Policy policy(NetConfig::Preset("lite"));
  policy->WarmStart(reg);
  Policy fused = Bf16InferencePolicy(policy);
  if (!fused->trunk) GTEST_SKIP() << "oneDNN computes no bfloat16 convolutions in this build/CPU";
  Policy plain = Bf16InferencePolicy(policy);
  plain->trunk.reset();  // LibTorch's modules, the same bfloat16 weights
  torch::NoGradGuard no_grad;
  const torch::Tensor cur = torch::rand({5, 6, 64, 64}), tgt = torch::rand({5, 6, 64, 64});
  const torch::Tensor cur_before = cur.clone();
  const torch::Tensor e = fused->Encode(cur), et = fused->Encode(tgt);
  EXPECT_TRUE(torch::equal(cur, cur_before));
  ASSERT_EQ(e.sizes(), (std::vector<int64_t>{5, 64, 16, 16}));
  EXPECT_EQ(e.scalar_type(), torch::kFloat);
  const torch::Tensor e_before = e.clone();
  const torch::Tensor z = fused->Embed(e, et);
  EXPECT_TRUE(torch::equal(e, e_before));  // the blocks compute in place, but on their own copy
  ASSERT_EQ(z.sizes(), (std::vector<int64_t>{5, 256}));
  // One rounding to bfloat16 after each fused post-op where LibTorch rounds after the convolution
  // and again after the add: as close to LibTorch's bfloat16 as that is to float32.
  const torch::Tensor e32 = policy->Encode(cur), et32 = policy->Encode(tgt);
  const torch::Tensor z32 = policy->Embed(e32, et32);
  EXPECT_LT(Spread(e, plain->Encode(cur)), 0.03);
  EXPECT_LT(Spread(e, e32), 0.03);
  EXPECT_LT(Spread(z, plain->Embed(plain->Encode(cur), plain->Encode(tgt))), 0.03);
  EXPECT_LT(Spread(z, z32), 0.03);
  EXPECT_GT(Spread(z, z32), 0.0);  // it computed in bfloat16
  // Another batch size gets its own kernels and the same values.
  const torch::Tensor z1 =
      fused->Embed(fused->Encode(cur.slice(0, 2, 3)), fused->Encode(tgt.slice(0, 2, 3)));
  EXPECT_LT(Spread(z1, z.slice(0, 2, 3)), 0.01);
  // A wrong shape is refused before oneDNN reads past a buffer.
  EXPECT_THROW(fused->trunk->Encode(torch::rand({2, 5, 64, 64})), std::invalid_argument);
  EXPECT_THROW(fused->trunk->Fuse(e, torch::rand({5, 32, 16, 16})), std::invalid_argument);
}

TEST(Pretrain, Bf16TrainsAndRecordsItsPrecision) {
  const testing::PhantomWithBank& d = Data();
  testing::TempDir tmp;
  PretrainConfig cfg = TinyPretraining(4);
  cfg.bf16 = true;
  const PretrainResult r = Pretrain(d.patient, d.bank, cfg, tmp / "h.pt", false, nullptr);
  EXPECT_EQ(r.steps, 4);
  ASSERT_EQ(r.eval.after.size(), 8u);
  for (double e : r.eval.after) EXPECT_TRUE(std::isfinite(e));
  const CheckpointMeta meta = ReadCheckpointMeta(tmp / "h.pt", "pose_regressor");
  EXPECT_EQ(meta.extra["hyper_parameters"]["bf16"], true);
  // The weights it saved are float32, loadable by a float32 regressor.
  PoseRegressor loaded(meta.config);
  CheckpointReader(tmp / "h.pt", "").Load(*loaded, nullptr);
  EXPECT_EQ(loaded->out->weight.scalar_type(), torch::kFloat);
}

TEST(Networks, ConfigFromJsonRoundTripsAndIsValidated) {
  NetConfig c = NetConfig::Preset("lite");
  c.c2 = 40;
  EXPECT_EQ(NetConfig::FromJson(c.ToJson(), "x").c2, 40);
  nlohmann::json bad = c.ToJson();
  bad["input_size"] = 60;  // not divisible by 8
  EXPECT_THROW(NetConfig::FromJson(bad, "x"), InputError);
  bad.erase("c3");
  EXPECT_THROW(NetConfig::FromJson(bad, "x"), InputError);
  // A damaged header: a float out of int's range, a width of a billion.
  for (const auto& [key, value] : {std::pair<std::string, nlohmann::json>{"c1", 1e300},
                                   {"c2", 1000000000},
                                   {"input_size", "64"}}) {
    nlohmann::json j = c.ToJson();
    j[key] = value;
    testing::ExpectInputError([&] { NetConfig::FromJson(j, "x"); }, "x: bad network config");
  }
}

// TrunkParameters, the bound a checkpoint's header is held to, counts the networks' own trunks.
TEST(Networks, TrunkParametersCountsTheEncoderAndTheFusion) {
  NetConfig odd = NetConfig::Preset("lite");
  odd.c1 = 5, odd.c2 = 7, odd.c3 = 11;
  for (const NetConfig& c : {NetConfig::Preset("lite"), NetConfig::Preset("paper"), odd}) {
    int64_t count = 0;
    const PoseRegressor regressor(c);
    const Policy policy(c);
    for (const auto& p : regressor->encoder->parameters()) count += p.numel();
    for (const auto& p : regressor->fusion->parameters()) count += p.numel();
    EXPECT_EQ(TrunkParameters(c), count) << c.preset << " c1 " << c.c1;
    int64_t policy_trunk = 0;
    for (const auto& p : policy->encoder->parameters()) policy_trunk += p.numel();
    for (const auto& p : policy->fusion->parameters()) policy_trunk += p.numel();
    EXPECT_EQ(policy_trunk, count);
  }
  EXPECT_EQ(TrunkParameters(NetConfig::Preset("lite")), 3'421'472);
}

// A header that asks for a network its file cannot hold is refused before the network is built
// (a damaged width would otherwise allocate gigabytes).
TEST(Checkpoint, AHeaderAskingForMoreThanTheFileHoldsIsRefused) {
  testing::TempDir tmp;
  NetConfig small = NetConfig::Preset("lite");
  small.c1 = 4, small.c2 = 8, small.c3 = 16, small.aux_hidden = 8;
  PoseRegressor model(small);
  CheckpointMeta meta;
  meta.kind = "pose_regressor";
  meta.config = small;
  SaveCheckpoint(tmp / "ok.pt", meta, *model, nullptr);
  EXPECT_EQ(ReadCheckpointMeta(tmp / "ok.pt", "").config.c3, 16);
  meta.config.c2 = meta.config.c3 = 4096;
  SaveCheckpoint(tmp / "big.pt", meta, *model, nullptr);
  testing::ExpectInputError([&] { LoadPolicy(tmp / "big.pt", torch::kCPU); },
                            "big.pt: header asks for a network of 3926090908 parameters");
}

// Cut or altered copies of a checkpoint: each is loaded whole or refused with an InputError
// naming it, never a crash or another exception.
TEST(Checkpoint, DamagedCopiesAreLoadedOrRefused) {
  testing::TempDir tmp;
  NetConfig c = NetConfig::Preset("lite");
  c.c1 = 4, c.c2 = 8, c.c3 = 16, c.aux_hidden = 8;
  PoseRegressor model(c);
  torch::optim::Adam adam(model->parameters(), torch::optim::AdamOptions(1e-3));
  CheckpointMeta meta;
  meta.kind = "pose_regressor";
  meta.config = c;
  SaveCheckpoint(tmp / "c.pt", meta, *model, &adam, {{"state", torch::arange(10)}});
  std::string bytes;
  {
    std::ifstream in(tmp / "c.pt", std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  auto attempt = [&](const std::string& damaged, const std::string& what) {
    std::ofstream(tmp / "d.pt", std::ios::binary).write(damaged.data(), damaged.size());
    try {
      CheckpointReader reader(tmp / "d.pt", "pose_regressor");
      PoseRegressor m(reader.meta().config);
      torch::optim::Adam o(m->parameters(), torch::optim::AdamOptions(1e-3));
      reader.Load(*m, &o);
      reader.Tensors();
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("d.pt"), std::string::npos) << what << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << what << ": not an InputError: " << e.what();
    }
  };
  for (int k = 1; k < 20; ++k) attempt(bytes.substr(0, bytes.size() * k / 20), "cut");
  for (uint32_t seed = 1; seed <= 64; ++seed) {
    std::mt19937 rng(seed);
    std::string damaged = bytes;
    std::uniform_int_distribution<size_t> at(0, bytes.size() - 1);
    for (int k = 0; k < 20; ++k) damaged[at(rng)] = char(rng() & 0xff);
    attempt(damaged, "seed " + std::to_string(seed));
  }
}

TEST(Pretrain, AnUntrainedRegressorLeavesPosesAsTheyAre) {
  const testing::PhantomWithBank& d = Data();
  torch::manual_seed(0);
  PoseRegressor model(NetConfig::Preset("lite"));
  const RegressionEval e = EvaluateRegressor(model, d.patient, d.bank, 16, 0);
  ASSERT_EQ(e.before.size(), 16u);
  EXPECT_GT(e.MedianBefore(), 10.0);
  EXPECT_NEAR(e.MedianAfter(), e.MedianBefore(), 0.1 * e.MedianBefore());
}

}  // namespace
}  // namespace lapreg
