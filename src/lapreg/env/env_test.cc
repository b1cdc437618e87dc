#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "lapreg/cli/commands.h"
#include "lapreg/env/batch_env.h"
#include "lapreg/env/oracle.h"
#include "lapreg/env/real_target.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

namespace fs = std::filesystem;

using Fixture = testing::PhantomWithBank;
const Fixture& Phantom() { return testing::SharedPhantom(); }

TEST(Moves, AMoveIsTheExponentialOfItsTwist) {
  const Fixture& f = Phantom();
  const Mat4 T = f.bank.poses[3];
  const Vec3 c = f.patient.liver_moments.mean;
  const Vec3 c_cam = T.topLeftCorner<3, 3>() * c + T.topRightCorner<3, 1>();
  StepSizes steps;
  for (int mode = 0; mode < 2; ++mode)
    for (int move = 0; move < kNumMoves; ++move) {
      const Mat4 moved = ApplyMove(T, move, StepMode(mode), steps, c, Pivot::kLiverCentroid);
      const Vec6 xi = MoveTwist(move, StepMode(mode), steps, c_cam);
      EXPECT_LT((moved - Se3Exp(xi) * T).norm(), 1e-9) << MoveName(move);
      const Mat4 rel = moved * Se3Inverse(T);  // the move in the camera frame
      if (move < 6) {
        // A translation by the step size: m = |t|^2 (Eq. 2 for a pure translation).
        const double step = mode ? steps.fine_mm : steps.coarse_mm;
        EXPECT_NEAR((rel.topRightCorner<3, 1>().norm()), step, 1e-9);
        EXPECT_NEAR(PoseError(RelativePose(T, moved), f.patient.liver_moments), step * step, 1e-6);
      } else {
        // A rotation by the step angle that keeps the liver's centroid in place.
        const double deg = mode ? steps.fine_deg : steps.coarse_deg;
        EXPECT_NEAR((So3Log(rel.topLeftCorner<3, 3>()).norm()), deg * M_PI / 180, 1e-9);
        const Vec3 c_after = moved.topLeftCorner<3, 3>() * c + moved.topRightCorner<3, 1>();
        EXPECT_LT((c_after - c_cam).norm(), 1e-9);
      }
    }
  // The continuous form: a rotation about the liver's centroid keeps it in place, a translation
  // moves it by exactly t.
  Vec6 rot, shift;
  rot << 0, 0, 0, 0.2, -0.1, 0.3;
  shift << 12, -5, 7, 0, 0, 0;
  for (const Vec6& xi : {rot, shift}) {
    const Mat4 moved = MoveAboutPivot(T, xi, c);
    const Vec3 c_after = moved.topLeftCorner<3, 3>() * c + moved.topRightCorner<3, 1>();
    EXPECT_LT((c_after - c_cam - xi.head<3>()).norm(), 1e-9);
    EXPECT_NEAR(
        So3Log(Mat3(moved.topLeftCorner<3, 3>() * T.topLeftCorner<3, 3>().transpose())).norm(),
        xi.tail<3>().norm(), 1e-9);
  }
  // Opposite moves cancel.
  const Mat4 back = ApplyMove(ApplyMove(T, 6, StepMode::kCoarse, steps, c, Pivot::kLiverCentroid),
                              7, StepMode::kCoarse, steps, c, Pivot::kLiverCentroid);
  EXPECT_LT((back - T).norm(), 1e-9);
}

TEST(Reward, SignsAndFinalBonus) {
  RewardConfig r;
  EXPECT_EQ(StepReward(100, 90, r), 1.0);
  EXPECT_EQ(StepReward(90, 100, r), -1.1);
  EXPECT_EQ(StepReward(90, 90, r), 0.0);
  EXPECT_NEAR(FinalReward(100, 25, false, r), 75.0, 1e-4);
  EXPECT_NEAR(FinalReward(100, 5, true, r), 95.0 + 50.0, 1e-4);
  EXPECT_EQ(FinalReward(100, 150, false, r), 0.0);  // no bonus for getting worse
}

TEST(Env, EpisodeEndsAtTheStepLimitAndSameSeedReproducesBitForBit) {
  const Fixture& f = Phantom();
  EnvConfig c;
  c.num_envs = 4;
  c.max_steps = 7;
  c.success_m = 0;  // never succeed
  c.augment.enabled = true;
  c.seed = 11;
  auto run = [&](uint64_t seed) {
    c.seed = seed;
    BatchEnv env(f.patient, f.bank, c);
    env.Reset();
    std::vector<torch::Tensor> record = {env.target.clone(), env.obs.clone()};
    std::mt19937 rng(1);
    for (int t = 0; t < 7; ++t) {
      std::vector<Action> a(4);
      for (auto& x : a) x.move = int(rng() % kNumMoves);
      env.Step(a);
      record.push_back(env.reward.clone());
      record.push_back(env.obs.clone());
      const bool last = t == 6;
      for (int i = 0; i < 4; ++i) {
        EXPECT_EQ(env.done.data_ptr<bool>()[i], last);
        if (last) EXPECT_EQ(EndReason(env.end_reason.data_ptr<int8_t>()[i]), EndReason::kStepLimit);
      }
    }
    EXPECT_EQ(env.steps.data_ptr<int32_t>()[0], 7);
    return record;
  };
  const auto a = run(11), b = run(11), other = run(12);
  ASSERT_EQ(a.size(), b.size());
  for (size_t k = 0; k < a.size(); ++k) EXPECT_TRUE(torch::equal(a[k], b[k])) << k;
  EXPECT_FALSE(torch::equal(a[0], other[0]));
}

TEST(Env, RewardsFollowThePoseErrorAndSuccessEndsTheEpisode) {
  const Fixture& f = Phantom();
  EnvConfig c;
  c.num_envs = 1;
  BatchEnv env(f.patient, f.bank, c);
  const Mat4 tgt = f.bank.poses[0];
  const Vec3 centre = f.patient.liver_moments.mean;
  // Start 30 mm to the right of the target along camera x: -x moves improve, +x worsen.
  Mat4 start = tgt;
  start(0, 3) += 30;
  env.StartEpisode(0, tgt, start);
  EXPECT_NEAR(env.m.data_ptr<double>()[0], 900.0, 1e-6);
  env.Step({{1, StepMode::kCoarse, false}});  // -x
  EXPECT_FLOAT_EQ(env.reward.data_ptr<float>()[0], 1.0f);
  EXPECT_NEAR(env.m.data_ptr<double>()[0], 400.0, 1e-6);
  env.Step({{0, StepMode::kCoarse, false}});  // +x
  EXPECT_FLOAT_EQ(env.reward.data_ptr<float>()[0], -1.1f);
  env.Step({{1, StepMode::kCoarse, false}});
  env.Step({{1, StepMode::kCoarse, false}});  // 10 mm off: m = 100
  env.Step({{1, StepMode::kFine, false}});
  env.Step({{1, StepMode::kFine, false}});
  env.Step({{1, StepMode::kFine, false}});
  env.Step({{1, StepMode::kFine, false}});  // 2 mm off: m = 4 < 10, success
  EXPECT_TRUE(env.done.data_ptr<bool>()[0]);
  EXPECT_EQ(EndReason(env.end_reason.data_ptr<int8_t>()[0]), EndReason::kSuccess);
  EXPECT_NEAR(env.m.data_ptr<double>()[0], 4.0, 1e-6);
  // Step reward 1, plus beta (900 - 4) / 900, plus the success bonus.
  EXPECT_NEAR(env.reward.data_ptr<float>()[0], 1.0 + 100.0 * 896.0 / 900.0 + 50.0, 1e-3);
  (void)centre;
}

TEST(Env, AMoveThatEmptiesTheViewIsUndone) {
  const Fixture& f = Phantom();
  EnvConfig c;
  c.num_envs = 1;
  BatchEnv env(f.patient, f.bank, c);
  const Mat4 ref = *f.patient.reference_pose;
  // Slide the liver right until one more coarse +x step would take it out of view.
  Mat4 edge = ref;
  for (int k = 0; k < 200; ++k) {
    Mat4 next = edge;
    next(0, 3) += 10;
    env.StartEpisode(0, ref, next);
    if (env.obs[0][kChMask].sum().item<float>() == 0) break;
    edge = next;
  }
  env.StartEpisode(0, ref, edge);
  ASSERT_GT(env.obs[0][kChMask].sum().item<float>(), 0);
  const torch::Tensor before = env.obs.clone();
  env.Step({{0, StepMode::kCoarse, false}});  // +x: empty view
  EXPECT_TRUE(env.undone.data_ptr<bool>()[0]);
  EXPECT_FALSE(env.done.data_ptr<bool>()[0]);
  EXPECT_FLOAT_EQ(env.reward.data_ptr<float>()[0], -1.1f);
  EXPECT_LT((env.pose(0) - edge).norm(), 1e-12);
  EXPECT_TRUE(torch::equal(env.obs, before));
}

TEST(PoseBank, KeepsOnlyPosesShowingEnoughStructuresAndChecksItsFile) {
  const Fixture& f = Phantom();
  const PoseBank& bank = f.bank;
  ASSERT_GT(bank.poses.size(), 1000u);
  EXPECT_LT(bank.poses.size(), 3000u);  // some candidates were rejected
  // Recompute the filter for kept and rejected candidates.
  ObservationSettings s;
  s.raster.height = s.raster.width = bank.params.size;
  const Renderer r(f.patient, s);
  auto visible = [&](const Mat4& T) {
    std::vector<float> obs(size_t(kNumChannels) * 64 * 64);
    r.Observe({T}, obs.data());
    int n = 0;
    for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette}) {
      int px = 0;
      for (int i = 0; i < 64 * 64; ++i) px += obs[c * 64 * 64 + i] > 0.5f;
      n += px >= bank.params.min_pixels;
    }
    return n;
  };
  size_t k = 0;
  int rejected_checked = 0;
  for (int64_t i = 0; i < bank.params.candidates; ++i) {
    const Mat4 T = CandidatePose(f.patient, bank.params, i);
    const bool kept = k < bank.poses.size() && (bank.poses[k] - T).norm() < 1e-12;
    if (kept) ++k;
    if (kept && i < 100) EXPECT_GE(visible(T), 2) << i;
    if (!kept && rejected_checked < 20) {
      EXPECT_LT(visible(T), 2) << i;
      ++rejected_checked;
    }
  }
  EXPECT_EQ(k, bank.poses.size());  // the bank holds the kept candidates, in order
  EXPECT_EQ(rejected_checked, 20);
  // Perturbations stay within their ranges.
  const Mat4 ref = *f.patient.reference_pose;
  for (const Mat4& T : bank.poses) {
    const Mat3 dR = T.topLeftCorner<3, 3>() * ref.topLeftCorner<3, 3>().transpose();
    ASSERT_LE(So3Log(dR).norm(), std::sqrt(3.0) * 20 * M_PI / 180 + 1e-9);
  }
  // Splits are disjoint and cover the bank.
  const auto train = bank.Indices(Split::kTrain), eval = bank.Indices(Split::kEval);
  EXPECT_EQ(train.size() + eval.size(), bank.poses.size());
  for (int e : eval) EXPECT_FALSE(std::binary_search(train.begin(), train.end(), e));
  // The file: round trip, another patient, truncation.
  testing::TempDir tmp;
  WritePoseBank(tmp / "b", bank);
  EXPECT_EQ(ReadPoseBank(tmp / "b", f.patient).poses, bank.poses);
  Patient other = f.patient;
  other.intrinsics.fx += 1;
  EXPECT_THROW(ReadPoseBank(tmp / "b", other), InputError);
  std::string bytes;
  {
    std::ifstream in(tmp / "b", std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  std::ofstream(tmp / "cut", std::ios::binary).write(bytes.data(), bytes.size() - 8);
  EXPECT_THROW(ReadPoseBank(tmp / "cut", f.patient), InputError);
  std::ofstream(tmp / "junk") << "hello";
  EXPECT_THROW(ReadPoseBank(tmp / "junk", f.patient), InputError);
}

// A pose bank's bytes by its format (pose_bank.h), with a header and poses of our choosing.
std::string BankBytes(const nlohmann::json& header, const std::vector<double>& payload) {
  const std::string h = header.dump();
  const uint32_t version = 1, hlen = uint32_t(h.size());
  std::string out = "LAPRBANK";
  out.append(reinterpret_cast<const char*>(&version), 4);
  out.append(reinterpret_cast<const char*>(&hlen), 4);
  out += h;
  out.append(reinterpret_cast<const char*>(payload.data()), payload.size() * 8);
  return out;
}

TEST(PoseBank, CorruptHeadersAndPosesAreRefusedByName) {
  const Fixture& f = Phantom();
  const nlohmann::json good = {
      {"candidates", 10},    {"rot_deg", 20.0},  {"trans_mm", 50.0},
      {"min_structures", 2}, {"min_pixels", 10}, {"size", 64},
      {"seed", 1},           {"kept", 2},        {"patient_hash", f.bank.patient_hash}};
  std::vector<double> poses;
  for (int k = 0; k < 2; ++k)
    for (int i = 0; i < 12; ++i) poses.push_back(f.bank.poses[k](i / 4, i % 4));
  testing::TempDir tmp;
  const fs::path file = tmp / "b";
  auto write = [&](const std::string& bytes) {
    std::ofstream(file, std::ios::binary).write(bytes.data(), bytes.size());
  };
  write(BankBytes(good, poses));
  ASSERT_EQ(ReadPoseBank(file, f.patient).poses.size(), 2u);
  const std::pair<std::string, nlohmann::json> fields[] = {
      {"kept", 1152921504606846976LL},  // 2^60: kept * 96 bytes wraps around 64 bits
      {"kept", -1},
      {"candidates", 1e300},  // a float where an integer belongs
      {"size", "64"},
      {"size", 4},  // out of the range poses accepts
      {"rot_deg", nullptr},
  };
  for (const auto& [key, value] : fields) {
    nlohmann::json h = good;
    h[key] = value;
    write(BankBytes(h, poses));
    testing::ExpectInputError([&] { ReadPoseBank(file, f.patient); }, file.string() + ": ");
  }
  nlohmann::json missing = good;
  missing.erase("seed");
  write(BankBytes(missing, poses));
  testing::ExpectInputError([&] { ReadPoseBank(file, f.patient); }, "no integer \"seed\"");
  std::vector<double> bad = poses;
  bad[12 + 5] = std::nan("");
  write(BankBytes(good, bad));
  testing::ExpectInputError([&] { ReadPoseBank(file, f.patient); }, "pose 1 is not a rigid motion");
  bad = poses;
  bad[0] *= 2;
  write(BankBytes(good, bad));
  testing::ExpectInputError([&] { ReadPoseBank(file, f.patient); }, "pose 0 is not a rigid motion");
}

TEST(Augment, IsSeededAndKeepsTheFieldOfViewDark) {
  const Fixture& f = Phantom();
  ObservationSettings s;
  s.raster.height = s.raster.width = 64;
  const Renderer r(f.patient, s);
  torch::Tensor base = torch::empty({8, kNumChannels, 64, 64});
  r.Observe(std::vector<Mat4>(8, *f.patient.reference_pose), base.data_ptr<float>());
  AugmentConfig cfg;
  cfg.enabled = true;
  cfg.p_fov = 1.0;
  auto augment = [&](uint64_t seed) {
    std::vector<std::mt19937_64> rngs;
    for (int i = 0; i < 8; ++i) rngs.emplace_back(seed + i);
    std::vector<std::mt19937_64*> ptrs;
    for (auto& g : rngs) ptrs.push_back(&g);
    torch::Tensor t = base.clone();
    AugmentTargets(t, cfg, ptrs);
    return t;
  };
  const torch::Tensor a = augment(1), b = augment(1), c = augment(2);
  EXPECT_TRUE(torch::equal(a, b));
  EXPECT_FALSE(torch::equal(a, c));
  // Corners lie outside any field of view of radius <= 75% of the width near the centre.
  EXPECT_EQ(
      a.index({torch::indexing::Slice(), torch::indexing::Slice(), 0, 0}).abs().sum().item<float>(),
      0.0f);
  EXPECT_LE(a.max().item<float>(), 1.0f);
  EXPECT_GE(a.min().item<float>(), 0.0f);
  AugmentConfig off;
  torch::Tensor t = base.clone();
  std::mt19937_64 g(0);
  AugmentTargets(t, off, std::vector<std::mt19937_64*>(8, &g));
  EXPECT_TRUE(torch::equal(t, base));
}

// The sim-to-real augmentations alone (the paper's off): seeded; instruments remove the liver,
// its lines and its depth together; annotation strokes stay on the rendered structures.
TEST(Augment, SimToRealIsSeededAndInstrumentsHideEveryChannelAlike) {
  const Fixture& f = Phantom();
  const int S = 96, B = 8;
  const Renderer r(f.patient, ObservationSettings::Square(S));
  std::vector<Mat4> poses;
  const std::vector<int> eval = f.bank.Indices(Split::kEval);
  for (int i = 0; i < B; ++i) poses.push_back(f.bank.poses[eval[i]]);
  torch::Tensor base = torch::empty({B, kNumChannels, S, S});
  r.Observe(poses, base.data_ptr<float>());
  AugmentConfig cfg;
  cfg.enabled = true;
  cfg.p_morphology = cfg.p_erase = cfg.p_depth_occlusion = cfg.p_fov = 0;
  auto augment = [&](const AugmentConfig& c, uint64_t seed) {
    std::vector<std::mt19937_64> rngs;
    for (int i = 0; i < B; ++i) rngs.emplace_back(seed + i);
    std::vector<std::mt19937_64*> ptrs;
    for (auto& g : rngs) ptrs.push_back(&g);
    torch::Tensor t = base.clone();
    AugmentTargets(t, c, ptrs);
    return t;
  };
  using torch::indexing::Slice;
  AugmentConfig tools = cfg;
  tools.p_instruments = 1;
  const torch::Tensor a = augment(tools, 1);
  EXPECT_TRUE(torch::equal(a, augment(tools, 1)));
  EXPECT_FALSE(torch::equal(a, augment(tools, 2)));
  // Where the liver was removed, every channel is empty.
  const torch::Tensor removed = (base.select(1, kChMask) > 0.5) & (a.select(1, kChMask) < 0.5);
  EXPECT_GT(removed.sum().item<int64_t>(), 50);
  EXPECT_EQ((a.sum(1) * removed).sum().item<float>(), 0.0f);
  // Nothing is added, and the depth is normalised again over what is left.
  EXPECT_EQ((a.select(1, kChMask) > base.select(1, kChMask)).sum().item<int64_t>(), 0);
  EXPECT_LE(a.max().item<float>(), 1.0f);

  AugmentConfig strokes = cfg;
  strokes.p_annotation = 1;
  strokes.annotation.p_drop = 0;
  const torch::Tensor s = augment(strokes, 3);
  EXPECT_TRUE(torch::equal(s, augment(strokes, 3)));
  // The ridge lines, merged and split again, lie on the rendered ridges (1 px at 96 px) and keep
  // most of them unless broken; mask and depth are untouched.
  const torch::Tensor ridges_in = base.slice(1, kChRidgeRight, kChRidgeLeft + 1).amax(1);
  const torch::Tensor ridges_out = s.slice(1, kChRidgeRight, kChRidgeLeft + 1).amax(1);
  const torch::Tensor near = torch::max_pool2d(ridges_in.unsqueeze(1), 3, 1, 1).squeeze(1);
  EXPECT_EQ((ridges_out * (1 - near)).sum().item<float>(), 0.0f);
  EXPECT_GT(ridges_out.sum().item<float>(), 0.2 * ridges_in.sum().item<float>());
  EXPECT_TRUE(torch::equal(s.select(1, kChMask), base.select(1, kChMask)));
  EXPECT_TRUE(torch::equal(s.select(1, kChDepth), base.select(1, kChDepth)));

  AugmentConfig depth = cfg;
  depth.p_depth_style = 1;
  depth.depth.p_drop = 0;
  const torch::Tensor d = augment(depth, 4);
  EXPECT_FALSE(torch::equal(d.select(1, kChDepth), base.select(1, kChDepth)));
  EXPECT_EQ((d.select(1, kChDepth) * (1 - base.select(1, kChMask))).abs().sum().item<float>(),
            0.0f);
}

// Deformed copies: a target drawn from one differs from the undeformed render of its pose; the
// same seed gives the same targets, and a run without copies is unchanged by the option's code.
TEST(Env, TargetsFromDeformedCopiesAreSeeded) {
  const Fixture& f = Phantom();
  EnvConfig c;
  c.num_envs = 4;
  c.size = 64;
  c.seed = 9;
  c.augment.enabled = true;
  c.augment.p_morphology = c.augment.p_erase = c.augment.p_depth_occlusion = c.augment.p_fov = 0;
  BatchEnv plain(f.patient, f.bank, c);
  c.augment.deformed_models = 6;
  BatchEnv a(f.patient, f.bank, c), b(f.patient, f.bank, c);
  const std::vector<int> eval = f.bank.Indices(Split::kEval);
  for (int i = 0; i < 4; ++i)
    for (BatchEnv* e : {&plain, &a, &b})
      e->StartEpisode(i, f.bank.poses[eval[i]], f.bank.poses[eval[i + 4]]);
  EXPECT_TRUE(torch::equal(a.target, b.target));
  EXPECT_TRUE(torch::equal(a.obs, plain.obs));  // the current views: the undeformed model
  int deformed = 0;
  for (int i = 0; i < 4; ++i) deformed += !torch::equal(a.target[i], plain.target[i]);
  EXPECT_GE(deformed, 2);  // each target draws one of 7 models, 6 deformed
  const std::vector<float> own = ObserveOne(f.patient, f.bank.poses[eval[0]], 64);
  EXPECT_TRUE(std::equal(own.begin(), own.end(), plain.target[0].data_ptr<float>()));
  c.augment.deformed_models = -1;
  testing::ExpectInputError([&] { BatchEnv e(f.patient, f.bank, c); }, "--deform");
}

TEST(RealTarget, Patient4Frame02) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  const fs::path frames = data / "patient4" / "frames";
  const Intrinsics k = cli::DefaultIntrinsics();  // patient 4's laparoscope
  const RealTarget t = BuildRealTarget(FrameFiles::Find(frames, "02"), k, TargetOptions{});
  const int n = t.height * t.width;
  auto count = [&](int c) {
    int px = 0;
    for (int i = 0; i < n; ++i) px += t.obs[c * n + i] > 0;
    return px;
  };
  EXPECT_GT(count(kChLigament), 50);
  EXPECT_GT(count(kChRidgeRight), 100);
  // Frame 02 draws the anterior ridge only on the right lobe (left of the ligament in the
  // image); the left lobe's border is not annotated, so the split leaves the left ridge empty.
  EXPECT_EQ(count(kChRidgeLeft), 0);
  EXPECT_GT(count(kChSilhouette), 100);
  EXPECT_GT(count(kChMask), 3000);
  EXPECT_GT(count(kChDepth), 3000);
  int invisible = 0;
  for (uint8_t v : t.visibility) invisible += v == 0;
  EXPECT_GT(invisible, 100);  // the instrument
  for (int i = 0; i < n; ++i) {
    if (t.obs[kChDepth * n + i] > 0) ASSERT_GT(t.obs[kChMask * n + i], 0);
    if (!t.visibility[i]) ASSERT_EQ(t.obs[kChMask * n + i], 0);
  }
}

TEST(RealTarget, SplitsARidgeThatCrossesTheLigament) {
  testing::TempDir tmp;
  Intrinsics k;
  k.width = 640, k.height = 480, k.fx = k.fy = 500, k.cx = 319.5, k.cy = 239.5;
  cv::Mat mask(480, 640, CV_8U, cv::Scalar(0));
  cv::rectangle(mask, cv::Rect(40, 40, 560, 360), cv::Scalar(255), cv::FILLED);
  cv::imwrite((tmp / "01_liver_mask.png").string(), mask);
  cv::Mat contours(480, 640, CV_8UC3, cv::Scalar(0, 0, 0));
  cv::line(contours, {400, 80}, {400, 380}, cv::Scalar(0, 0, 255), 8);  // red ligament (BGR)
  cv::line(contours, {60, 390}, {580, 390}, cv::Scalar(255, 0, 0), 8);  // blue ridge
  cv::imwrite((tmp / "01_contours.png").string(), contours);
  TargetOptions opt;
  opt.size = 64;
  const RealTarget t = BuildRealTarget(FrameFiles::Find(tmp.path(), "01"), k, opt);
  const int n = 64 * 64;
  int right = 0, left = 0, right_x = 0, left_x = 0;
  for (int i = 0; i < n; ++i) {
    if (t.obs[kChRidgeRight * n + i] > 0) ++right, right_x += i % 64;
    if (t.obs[kChRidgeLeft * n + i] > 0) ++left, left_x += i % 64;
  }
  ASSERT_GT(right, 0);
  ASSERT_GT(left, 0);
  // More liver lies left of the ligament (x < 400): that is the right lobe.
  EXPECT_LT(right_x / right, 40);
  EXPECT_GT(left_x / left, 40);
  opt.right_lobe = RightLobe::kImageRight;  // the override swaps them
  const RealTarget s = BuildRealTarget(FrameFiles::Find(tmp.path(), "01"), k, opt);
  for (int i = 0; i < n; ++i) ASSERT_EQ(s.obs[kChRidgeRight * n + i], t.obs[kChRidgeLeft * n + i]);
  EXPECT_THROW(BuildRealTarget(FrameFiles::Find(tmp.path(), "09"), k, opt), InputError);
}

// A frame with the liver mask alone (a segmentation's output): no landmarks, no silhouette.
TEST(RealTarget, AFrameMayBeTheLiverMaskAlone) {
  testing::TempDir tmp;
  Intrinsics k;
  k.width = 320, k.height = 240, k.fx = k.fy = 250, k.cx = 159.5, k.cy = 119.5;
  cv::Mat mask(240, 320, CV_8U, cv::Scalar(0));
  cv::circle(mask, {150, 120}, 90, cv::Scalar(255), cv::FILLED);
  cv::imwrite((tmp / "01_liver_mask.png").string(), mask);
  const FrameFiles files = FrameFiles::Find(tmp.path(), "01");
  EXPECT_FALSE(files.contours || files.ligament || files.ridge || files.silhouette);
  TargetOptions opt;
  opt.size = 64;
  const RealTarget t = BuildRealTarget(files, k, opt);
  const int n = 64 * 64;
  for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette, kChDepth})
    EXPECT_EQ(ChannelPixels(t.obs.data(), c, n), 0) << c;
  // The circle of radius 90 px, scaled per axis (320 x 240 -> 64 x 64): an ellipse of 18 x 24.
  EXPECT_NEAR(ChannelPixels(t.obs.data(), kChMask, n), M_PI * 18 * 24, 60);
}

TEST(RealTarget, AFrameReadOnceGivesTheTargetsOfReadingItAgainAtEverySize) {
  testing::TempDir tmp;
  Intrinsics k;
  k.width = 320, k.height = 240, k.fx = k.fy = 250, k.cx = 159.5, k.cy = 119.5;
  cv::Mat mask(240, 320, CV_8U, cv::Scalar(0)), depth(240, 320, CV_8U, cv::Scalar(0));
  cv::circle(mask, {150, 120}, 90, cv::Scalar(255), cv::FILLED);
  for (int y = 0; y < 240; ++y) depth.row(y).setTo(cv::Scalar(40 + y / 2));
  cv::Mat without_tool = mask.clone();
  cv::rectangle(without_tool, cv::Rect(195, 0, 15, 240), cv::Scalar(0), cv::FILLED);
  cv::Mat contours(240, 320, CV_8UC3, cv::Scalar(0, 0, 0));
  cv::line(contours, {150, 40}, {150, 200}, cv::Scalar(0, 0, 255), 4);  // ligament
  cv::line(contours, {70, 170}, {230, 170}, cv::Scalar(255, 0, 0), 4);  // ridge
  cv::circle(contours, {150, 120}, 90, cv::Scalar(255, 255, 255), 4);   // silhouette
  cv::imwrite((tmp / "01_liver_mask.png").string(), mask);
  cv::imwrite((tmp / "01_depth.png").string(), depth);
  cv::imwrite((tmp / "01_liver_mask_without_tool.png").string(), without_tool);
  cv::imwrite((tmp / "01_contours.png").string(), contours);
  const FrameFiles files = FrameFiles::Find(tmp.path(), "01");
  TargetOptions opt;
  const FrameImages images = FrameImages::Read(files, k, opt);
  for (int size : {0, 32, 64}) {
    opt.size = size;
    opt.full_resolution = size == 0;
    const RealTarget once = BuildRealTarget(images, opt), again = BuildRealTarget(files, k, opt);
    EXPECT_EQ(once.height, size ? size : 240);
    EXPECT_EQ(once.obs, again.obs) << size;
    EXPECT_EQ(once.visibility, again.visibility) << size;
    const int n = once.height * once.width;
    for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette, kChDepth, kChMask})
      EXPECT_GT(ChannelPixels(once.obs.data(), c, n), 0) << c;
  }
}

}  // namespace
}  // namespace lapreg
