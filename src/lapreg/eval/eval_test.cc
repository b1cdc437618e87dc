#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "lapreg/env/moves.h"
#include "lapreg/eval/evaluation.h"
#include "lapreg/eval/plots.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/render/alignment.h"
#include "lapreg/render/annotation_style.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

namespace fs = std::filesystem;
const testing::PhantomWithBank& Data() { return testing::SharedPhantom(); }

TEST(Eval, ParsesThresholdsAndMethods) {
  EXPECT_EQ(ParseThresholds("0.5:0.9:0.1", "--t"), (std::vector<double>{0.5, 0.6, 0.7, 0.8, 0.9}));
  EXPECT_EQ(ParseThresholds("0.8", "--t"), (std::vector<double>{0.8}));
  EXPECT_EQ(ParseThresholds("0.3,0.95", "--t"), (std::vector<double>{0.3, 0.95}));
  for (const char* bad : {"0:0.9:0.1", "0.9:0.5:0.1", "0.5:0.9", "x", "1.5", ""})
    EXPECT_THROW(ParseThresholds(bad, "--t"), InputError) << bad;
  EXPECT_EQ(ParseMethods("rl,cmaes,rl+cmaes", "--m"),
            (std::vector<Method>{Method::kRl, Method::kCmaes, Method::kRlCmaes}));
  EXPECT_FALSE(NeedsAgent(ParseMethods("cmaes", "--m")));
  EXPECT_EQ(ThresholdText(0.8), "0.80");
  EXPECT_EQ(ThresholdText(0.95), "0.95");
  EXPECT_EQ(ThresholdText(0.995), "0.995");
  EXPECT_EQ(ThresholdText(1), "1.00");
  EXPECT_TRUE(NeedsAgent(ParseMethods("cmaes,rl+cmaes", "--m")));
  for (const char* bad : {"rl,rl", "sgd", ""}) EXPECT_THROW(ParseMethods(bad, "--m"), InputError);
}

TEST(Eval, MaskNoiseRemovesItsShareAndAddsFalsePositivesInsideTheLiversBox) {
  const auto& d = Data();
  const int S = 128;
  const std::vector<float> clean = ObserveOne(d.patient, *d.patient.reference_pose, S);
  std::vector<float> noisy = clean;
  std::mt19937_64 rng(4);
  AddMaskNoise(noisy.data(), S, S, 0.3, rng);
  const size_t plane = size_t(S) * S;
  int x0 = S, x1 = -1, y0 = S, y1 = -1;
  for (int i = 0; i < S * S; ++i)
    if (clean[kChMask * plane + i] > 0.5f)
      x0 = std::min(x0, i % S), x1 = std::max(x1, i % S), y0 = std::min(y0, i / S),
      y1 = std::max(y1, i / S);
  for (int c : {kChLigament, kChSilhouette}) {
    int on = 0, kept = 0, added = 0;
    for (size_t i = 0; i < plane; ++i) {
      const bool was = clean[c * plane + i] > 0.5f, is = noisy[c * plane + i] > 0.5f;
      on += was;
      kept += was && is;
      if (is && !was) {
        ++added;
        const int x = int(i % S), y = int(i / S);
        EXPECT_TRUE(x >= x0 && x <= x1 && y >= y0 && y <= y1);
      }
    }
    ASSERT_GT(on, 60) << ChannelName(c);
    // About 70 % kept (binomial; 0.3 * on removed and as many drawn, some onto kept pixels).
    EXPECT_NEAR(double(kept) / on, 0.7, 0.12) << ChannelName(c);
    EXPECT_GT(added, 0.15 * on) << ChannelName(c);
    EXPECT_LE(added, on - kept);
  }
  // The liver mask and depth are untouched; the same seed gives the same noise.
  for (size_t i = 0; i < plane; ++i) {
    ASSERT_EQ(noisy[kChMask * plane + i], clean[kChMask * plane + i]);
    ASSERT_EQ(noisy[kChDepth * plane + i], clean[kChDepth * plane + i]);
  }
  std::vector<float> again = clean;
  std::mt19937_64 rng2(4);
  AddMaskNoise(again.data(), S, S, 0.3, rng2);
  EXPECT_EQ(again, noisy);
}

// One run past every threshold gives, at each, what a run stopping there gives.
TEST(Eval, StopAtThresholdMatchesARunThatStops) {
  const auto& d = Data();
  testing::TempDir tmp;
  Policy policy = LoadPolicy(testing::UntrainedEncoder(tmp), torch::kCPU);
  RegisterConfig rc;
  rc.max_steps = 16;
  rc.batch = 4;
  const auto pairs = HeldOutPairs(d.bank, 4, 2);
  rc.threshold = 1.0;
  const auto runs = Register(Controller::kAgent, &policy, d.patient, d.bank, {}, pairs, rc);
  std::vector<float> p;
  for (const Registration& r : runs) {
    ASSERT_EQ(r.poses.size(), r.p_terminate.size());
    p.insert(p.end(), r.p_terminate.begin(), r.p_terminate.end());
  }
  std::sort(p.begin(), p.end());
  // Thresholds at which some registrations stop early and some run to the limit.
  for (double thr : {double(p[p.size() / 2]), double(p[p.size() * 9 / 10])}) {
    rc.threshold = thr;
    const auto direct = Register(Controller::kAgent, &policy, d.patient, d.bank, {}, pairs, rc);
    for (size_t k = 0; k < pairs.size(); ++k) {
      const Registration cut = StopAtThreshold(runs[k], thr);
      EXPECT_EQ(cut.steps, direct[k].steps);
      EXPECT_EQ(cut.chosen, direct[k].chosen);
      EXPECT_EQ(cut.confident, direct[k].confident);
      EXPECT_EQ(cut.m, direct[k].m);
      EXPECT_TRUE(cut.cam_from_model.isApprox(direct[k].cam_from_model, 1e-12));
    }
  }
}

TEST(Eval, CmaesCutAtABudgetKeepsItsBestPoseByThen) {
  MethodResults c;
  c.method = "cmaes";
  c.m = {1, 4, 100};
  c.steps = {NAN, NAN, NAN};
  c.renders = {100, 50, 10};
  c.seconds = {1.0, 0.5, 0.1};
  c.m_by_renders = {{{1, 900}, {10, 400}, {46, 1}}, {{1, 800}, {19, 4}}, {{1, 100}}};
  const MethodResults cut = CutAtBudget(c, 20);
  EXPECT_EQ(cut.m, (std::vector<double>{400, 4, 100}));
  EXPECT_EQ(cut.renders, (std::vector<double>{20, 20, 10}));
  EXPECT_DOUBLE_EQ(cut.seconds[0], 0.2);
  EXPECT_DOUBLE_EQ(cut.seconds[2], 0.1);
  EXPECT_EQ(cut.method, "cmaes <= 20 renders");
  EXPECT_EQ(CutAtBudget(c, 1000).m, c.m);
  // Median m by budget: 800 at 1 render, 400 at 10, 100 at 19, 4 at 46.
  EXPECT_EQ(BudgetToReach(c, 800), 1);
  EXPECT_EQ(BudgetToReach(c, 400), 10);
  EXPECT_EQ(BudgetToReach(c, 399), 19);
  EXPECT_EQ(BudgetToReach(c, 4), 46);
  EXPECT_FALSE(BudgetToReach(c, 3).has_value());
  MethodResults rl = c;
  rl.m_by_renders.clear();
  EXPECT_THROW(CutAtBudget(rl, 10), std::invalid_argument);
}

// The patient rendered at `pose` as a full-resolution target, `hidden` (x, y, w, h) under an
// instrument.
RealTarget RenderedFullTarget(const Patient& patient, const Mat4& pose, cv::Rect hidden = {}) {
  const Intrinsics& k = patient.intrinsics;
  RealTarget t;
  t.height = k.height;
  t.width = k.width;
  t.obs.resize(size_t(kNumChannels) * k.height * k.width);
  t.visibility.assign(size_t(k.height) * k.width, 1);
  for (int y = hidden.y; y < hidden.y + hidden.height; ++y)
    for (int x = hidden.x; x < hidden.x + hidden.width; ++x)
      t.visibility[size_t(y) * k.width + x] = 0;
  Renderer(patient, FullResolutionSettings(k.height, k.width))
      .Observe({pose}, t.obs.data(), t.visibility.data());
  return t;
}

TEST(Eval, FrameAlignmentIsPerfectAtTheTruePoseAndWorseAway) {
  const auto& d = Data();
  const Intrinsics& k = d.patient.intrinsics;
  const Mat4 truth = *d.patient.reference_pose;
  const RealTarget t = RenderedFullTarget(d.patient, truth);
  const FrameAlignment same = MeasureFrameAlignment(d.patient, truth, t);
  EXPECT_DOUBLE_EQ(same.dice, 1.0);
  for (int k = 0; k < 3; ++k) {
    EXPECT_DOUBLE_EQ(same.mean_px[k], 0.0) << k;
    EXPECT_DOUBLE_EQ(same.hausdorff_px[k], 0.0) << k;
    EXPECT_DOUBLE_EQ(same.precision[k], 1.0) << k;
    EXPECT_DOUBLE_EQ(same.sensitivity[k], 1.0) << k;
  }
  EXPECT_DOUBLE_EQ(same.reprojection_px, 0.0);
  Vec6 xi;
  xi << 8, 0, 0, 0, 0, 0;  // 8 mm sideways: an image shift of f * 8 / z, about 50 px
  const Mat4 moved_pose = MoveAboutPivot(truth, xi, d.patient.liver_moments.mean);
  const FrameAlignment moved = MeasureFrameAlignment(d.patient, moved_pose, t);
  const Vec3 centre = moved_pose.topLeftCorner<3, 3>() * d.patient.liver_moments.mean +
                      moved_pose.topRightCorner<3, 1>();
  const double shift_px = k.fx * 8 / centre.z();
  EXPECT_LT(moved.dice, 0.95);
  // A line moved by the shift lies at most about the shift away (less where it runs along it),
  // its farthest point farther (Hausdorff: the parts that came into view or left it count too),
  // and its 12-px band overlaps the annotated one in part only.
  for (int s = 0; s < 3; ++s) {
    EXPECT_GT(moved.mean_px[s], 3) << s;
    EXPECT_LT(moved.mean_px[s], 1.3 * shift_px) << s;
    EXPECT_GT(moved.hausdorff_px[s], 0.5 * shift_px) << s;
    EXPECT_LT(moved.precision[s], 0.9) << s;
    EXPECT_LT(moved.sensitivity[s], 0.9) << s;
  }
  // The annotation itself shifted by 40 px: no curve lies farther than that from its copy.
  RealTarget shifted = t;
  const size_t plane = size_t(k.height) * k.width;
  for (int c = 0; c < kNumChannels; ++c)
    for (int y = 0; y < k.height; ++y)
      for (int x = k.width - 1; x >= 0; --x)
        shifted.obs[c * plane + size_t(y) * k.width + x] =
            x >= 40 ? t.obs[c * plane + size_t(y) * k.width + x - 40] : 0.f;
  const FrameAlignment by40 = MeasureFrameAlignment(d.patient, truth, shifted);
  for (int s = 0; s < 3; ++s) {
    EXPECT_GT(by40.hausdorff_px[s], 5) << s;
    EXPECT_LE(by40.hausdorff_px[s], 40) << s;
    EXPECT_LE(by40.mean_px[s], 40) << s;
  }
  EXPECT_DOUBLE_EQ(moved.reprojection_px, 0.5 * (moved.hausdorff_px[0] + moved.hausdorff_px[1]));
  const nlohmann::json j = FrameAlignmentJson(moved);
  EXPECT_EQ(j["ridge_px"].get<double>(), moved.mean_px[1]);
  EXPECT_EQ(j["p2ilf"]["silhouette"]["sensitivity"].get<double>(), moved.sensitivity[2]);
}

// MeasureFrameAlignment's definition over the whole image (it works in each structure's
// bounding box), for the test below.
FrameAlignment WholeImageAlignment(const Patient& patient, const Mat4& pose, const RealTarget& t) {
  const int H = t.height, W = t.width;
  const size_t plane = size_t(H) * W;
  std::vector<float> obs(kNumChannels * plane);
  Renderer(patient, FullResolutionSettings(H, W)).Observe({pose}, obs.data(), t.visibility.data());
  auto max_over = [](const cv::Mat& on, const cv::Mat& dist) {
    double m = 0;
    for (size_t i = 0; i < on.total(); ++i)
      if (on.data[i]) m = std::max(m, double(dist.ptr<float>()[i]));
    return m;
  };
  FrameAlignment a;
  a.dice = MaskDice(obs.data() + kChMask * plane, t.obs.data() + kChMask * plane, plane);
  double sum = 0;
  int count = 0;
  for (int k = 0; k < 3; ++k) {
    const int c = kFrameStructures[k];
    const cv::Mat annotated = StructureMask(t.obs.data(), c, true, H, W);
    if (cv::countNonZero(annotated) == 0) continue;
    const cv::Mat rendered = StructureMask(obs.data(), c, true, H, W);
    if (cv::countNonZero(rendered) == 0) {
      a.mean_px[k] = a.hausdorff_px[k] = H + W;
      a.precision[k] = a.sensitivity[k] = 0;
    } else {
      a.mean_px[k] = MeanOverMask(annotated, DistanceToMask(rendered));
      const cv::Mat al = CentreLine(annotated), rl = CentreLine(rendered);
      const cv::Mat to_al = DistanceToMask(al), to_rl = DistanceToMask(rl);
      a.hausdorff_px[k] = std::max(max_over(al, to_rl), max_over(rl, to_al));
      const cv::Mat ab = to_al <= kContourHalfWidth, rb = to_rl <= kContourHalfWidth;
      const double overlap = cv::countNonZero(ab & rb);
      a.precision[k] = overlap / cv::countNonZero(rb);
      a.sensitivity[k] = overlap / cv::countNonZero(ab);
    }
    if (c != kChSilhouette) sum += a.hausdorff_px[k], ++count;
  }
  if (count) a.reprojection_px = sum / count;
  return a;
}

// Measured within the structures' bounding boxes, the measures are the whole image's, exactly:
// near the truth and far from it, an instrument hiding part of the frame.
TEST(Eval, FrameAlignmentIsItsWholeImageDefinition) {
  const auto& d = Data();
  const Mat4 truth = *d.patient.reference_pose;
  const RealTarget t = RenderedFullTarget(d.patient, truth, cv::Rect(900, 400, 100, 200));
  for (const double mm : {3.0, 25.0, 90.0}) {
    Vec6 xi;
    xi << mm, -0.4 * mm, 0.2 * mm, 0.002 * mm, 0, -0.003 * mm;
    const Mat4 pose = MoveAboutPivot(truth, xi, d.patient.liver_moments.mean);
    const FrameAlignment a = MeasureFrameAlignment(d.patient, pose, t);
    const FrameAlignment b = WholeImageAlignment(d.patient, pose, t);
    EXPECT_EQ(a.dice, b.dice) << mm;
    EXPECT_EQ(a.reprojection_px, b.reprojection_px) << mm;
    for (int s = 0; s < 3; ++s) {
      EXPECT_EQ(a.mean_px[s], b.mean_px[s]) << mm << " " << s;
      EXPECT_EQ(a.hausdorff_px[s], b.hausdorff_px[s]) << mm << " " << s;
      EXPECT_EQ(a.precision[s], b.precision[s]) << mm << " " << s;
      EXPECT_EQ(a.sensitivity[s], b.sensitivity[s]) << mm << " " << s;
      EXPECT_GT(a.mean_px[s], 0) << mm << " " << s;
    }
  }
}

TEST(Eval, PlotsHaveAColumnOrRowPerGroupAndMarkMeanAndMedian) {
  // Group a's mean (of log10: 1.5) lies above its median (1); b's coincide (blue over red).
  std::vector<PlotGroup> groups = {{"a", {1, 10, 10, 10000}}, {"b", {5, 5, 5, NAN}}};
  const cv::Mat v = ViolinPlot("t", "m", groups, true);
  EXPECT_EQ(v.cols, 80 + 2 * 140 + 20);
  int red = 0, blue = 0;
  for (int y = 0; y < v.rows; ++y)
    for (int x = 0; x < v.cols; ++x) {
      const cv::Vec3b p = v.at<cv::Vec3b>(y, x);
      red += p == cv::Vec3b(40, 40, 220);
      blue += p == cv::Vec3b(200, 90, 30);
    }
  EXPECT_GT(red, 150);   // one line, 2/3 of a 140-px column, 2 px thick
  EXPECT_GT(blue, 300);  // two
  const cv::Mat h = HistogramPlot("t", "steps", groups, 0, 1000, 10);
  EXPECT_EQ(h.rows, 40 + 2 * 110 + 40);
}

TEST(Eval, TheCommandReportsEveryThresholdAndMethod) {
  const auto& d = Data();
  testing::TempDir tmp;
  const std::string encoder = testing::UntrainedEncoder(tmp).string();
  const std::string patient = (d.tmp / "phantom").string(), poses = (d.tmp / "bank").string();
  const std::string out = (tmp / "report").string();
  auto run = [&](std::vector<std::string> extra, const std::string& to = "",
                 const std::string& cmaes_size = "64") {
    std::vector<std::string> args = {
        "lapreg",       "eval",     "--patient",       patient,
        "--poses",      poses,      "--out",           to.empty() ? out : to,
        "--pairs",      "3",        "--max-steps",     "8",
        "--cmaes-size", cmaes_size, "--cmaes-renders", "200"};
    args.insert(args.end(), extra.begin(), extra.end());
    return RunCli(args);
  };
  // Bad input: exit 2, nothing written.
  EXPECT_EQ(run({"--agent", encoder, "--thresholds", "0.5:0.2:0.1"}), 2);
  EXPECT_EQ(run({"--agent", encoder, "--methods", "rl,sgd"}), 2);
  EXPECT_EQ(run({"--methods", "rl"}), 2);  // no agent
  EXPECT_EQ(run({"--agent", encoder, "--mask-noise", "1.5"}), 2);
  EXPECT_EQ(run({"--agent", encoder, "--tail-mean", "0"}), 2);
  EXPECT_EQ(run({"--agent", encoder, "--methods", "cmaes"}, "", "4"), 2);
  EXPECT_FALSE(fs::exists(out));

  ASSERT_EQ(run({"--agent", encoder, "--methods", "rl,cmaes,rl+cmaes", "--mask-noise", "0.2",
                 "--no-step-mode", "--seed", "3", "--bf16"}),
            0);
  const auto j = nlohmann::json::parse(ReadFileOrFail(tmp / "report" / "report.json"));
  ASSERT_EQ(j["by_threshold"].size(), 5u);
  ASSERT_EQ(j["methods"].size(), 3u);
  EXPECT_EQ(j["config"]["mask_noise"], 0.2);
  EXPECT_EQ(j["config"]["step_mode"], false);
  for (const auto& row : j["by_threshold"]) {
    EXPECT_EQ(row["count"], 3);
    EXPECT_LE(row["steps_median"].get<double>(), 8);
  }
  // CMA-ES never ends worse than its start; refining starts from the agent's result.
  const auto& pp = j["per_pair"];
  for (int k = 0; k < 3; ++k) {
    EXPECT_GT(pp["initial_m"][k].get<double>(), 0);
    EXPECT_LE(pp["cmaes m"][k].get<double>(), 1.5 * pp["initial_m"][k].get<double>());
  }
  EXPECT_GT(j["methods"][1]["renders_median"].get<double>(), 100);
  // CMA-ES by budget (below its 200 renders) and against each threshold of the agent.
  ASSERT_EQ(j["cmaes_budget"].size(), 4u);
  EXPECT_EQ(j["cmaes_budget"][3]["method"], "cmaes <= 100 renders");
  EXPECT_LE(j["cmaes_budget"][3]["renders_median"].get<double>(), 100);
  ASSERT_EQ(j["rl_vs_cmaes"].size(), 5u);
  for (const auto& s : j["rl_vs_cmaes"]) {
    if (s["cmaes_renders"].is_null()) continue;
    EXPECT_LE(s["cmaes_m_median"].get<double>(), s["rl_m_median"].get<double>());
    EXPECT_NEAR(s["speedup"].get<double>(),
                s["cmaes_seconds_median"].get<double>() / s["rl_seconds_median"].get<double>(),
                1e-9);
  }
  // The runs apart from the terminate head: the best visited state is no worse than any
  // threshold's, and the last state is the step limit's.
  ASSERT_EQ(j["trajectory"].size(), 4u);
  EXPECT_EQ(j["trajectory"][1]["method"], "rl mean of last 64");
  EXPECT_EQ(j["trajectory"][3]["method"], "rl best aligned");
  for (int k = 0; k < 3; ++k) {
    for (const char* thr : {"0.50", "0.70", "0.90"})
      EXPECT_LE(pp["rl best visited m"][k].get<double>(),
                pp[std::string("rl @ ") + thr + " m"][k].get<double>());
    EXPECT_LE(pp["rl best visited m"][k].get<double>(), pp["rl last state m"][k].get<double>());
    EXPECT_LE(pp["rl best visited m"][k].get<double>(), pp["rl best aligned m"][k].get<double>());
    EXPECT_LE(pp["rl best visited steps"][k].get<double>(), 8);
  }
  EXPECT_EQ(j["trajectory"][0]["steps_median"], 8);
  // The phantom has a tumour: its error is reported.
  EXPECT_TRUE(j["methods"][0].contains("tumour_mm_median"));
  for (const char* f : {"report.md", "violin_m.png", "steps.png"})
    EXPECT_TRUE(fs::exists(tmp / "report" / f)) << f;
  EXPECT_EQ(cv::imread((tmp / "report" / "violin_m.png").string()).cols, 80 + 5 * 140 + 20);

  // CMA-ES alone needs no agent.
  ASSERT_EQ(run({"--methods", "cmaes"}, (tmp / "c").string()), 0);
  EXPECT_TRUE(
      nlohmann::json::parse(ReadFileOrFail(tmp / "c" / "report.json"))["by_threshold"].empty());

  // The alignment fallback: a threshold never passed returns the best-aligned state, after the
  // whole run and its comparison; one passed at the start keeps the paper's result.
  EXPECT_EQ(run({"--agent", encoder, "--fallback", "best"}, (tmp / "f").string()), 2);
  ASSERT_EQ(run({"--agent", encoder, "--methods", "rl", "--thresholds", "0.01,1", "--fallback",
                 "alignment"},
                (tmp / "f").string()),
            0);
  const auto f = nlohmann::json::parse(ReadFileOrFail(tmp / "f" / "report.json"));
  EXPECT_EQ(f["config"]["fallback"], "alignment");
  const auto& fp = f["per_pair"];
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(fp["rl @ 1.00 m"][k], fp["rl best aligned m"][k]);
    EXPECT_EQ(fp["rl @ 1.00 steps"][k], 8);
    EXPECT_GT(fp["rl @ 1.00 seconds"][k].get<double>(),
              fp["rl last state seconds"][k].get<double>());
    EXPECT_EQ(fp["rl @ 0.01 steps"][k], 0);
  }
}

TEST(Eval, RegisterByCmaesNeedsNoAgentAndRefinesTheAgent) {
  const auto& d = Data();
  testing::TempDir tmp;
  const auto tasks = HeldOutPairs(d.bank, 1, 9);
  WritePoseFile(tmp / "target.json", *tasks[0].target_pose);
  WritePoseFile(tmp / "start.json", tasks[0].start);
  const std::string patient = (d.tmp / "phantom").string();
  auto run = [&](std::vector<std::string> extra) {
    std::vector<std::string> args = {"lapreg",
                                     "register",
                                     "--patient",
                                     patient,
                                     "--target-pose",
                                     (tmp / "target.json").string(),
                                     "--init",
                                     (tmp / "start.json").string(),
                                     "--out",
                                     (tmp / "r.json").string(),
                                     "--search-coarse-width",
                                     "96",
                                     "--search-fine-width",
                                     "192",
                                     "--search-coarse-renders",
                                     "300",
                                     "--search-fine-renders",
                                     "300",
                                     "--search-restarts",
                                     "1"};
    args.insert(args.end(), extra.begin(), extra.end());
    return RunCli(args);
  };
  EXPECT_EQ(run({}), 2);  // rl needs --agent
  EXPECT_EQ(run({"--method", "cmaes", "--refine", "cmaes"}), 2);
  EXPECT_EQ(run({"--refine", "sgd"}), 2);
  ASSERT_EQ(run({"--method", "cmaes"}), 0);
  const auto r = nlohmann::json::parse(ReadFileOrFail(tmp / "r.json"));
  EXPECT_EQ(r["method"], "cmaes");
  const double m0 =
      PoseError(RelativePose(*tasks[0].target_pose, tasks[0].start), d.patient.liver_moments);
  EXPECT_LT(r["m_final"].get<double>(), 0.05 * m0);
  EXPECT_LE(r["renders"].get<int>(), 3000);
  const Mat4 pose = ReadPoseFile(tmp / "r.json");
  EXPECT_NEAR(PoseError(RelativePose(*tasks[0].target_pose, pose), d.patient.liver_moments),
              r["m_final"].get<double>(), 1e-6);

  ASSERT_EQ(run({"--agent", testing::UntrainedEncoder(tmp).string(), "--refine", "cmaes",
                 "--max-steps", "4", "--threshold", "1"}),
            0);
  const auto rr = nlohmann::json::parse(ReadFileOrFail(tmp / "r.json"));
  EXPECT_EQ(rr["method"], "rl+cmaes");
  EXPECT_EQ(rr["steps"], 4);
  EXPECT_TRUE(rr.contains("search"));
  // The agent's result, the one start: no bank to screen.
  EXPECT_EQ(rr["search"]["origin"].get<std::string>().rfind("start 0", 0), 0u);
  EXPECT_EQ(rr["renders"].get<int>(), 5 + rr["search"]["renders"].get<int>());
}

TEST(Eval, TheAlignmentFallbackReturnsTheVisitedStateThatBestMatchesTheTarget) {
  const auto& d = Data();
  testing::TempDir tmp;
  Policy policy = LoadPolicy(testing::UntrainedEncoder(tmp), torch::kCPU);
  const auto tasks = HeldOutPairs(d.bank, 2, 11);
  TargetViews views;
  views.target_pose = tasks[0].target_pose;
  views.agent_obs = ObserveOne(d.patient, *tasks[0].target_pose, 64);
  const std::vector<Mat4> starts = {tasks[0].start, tasks[1].start};
  RegisterConfig rc;
  rc.max_steps = 5;
  rc.threshold = 1.0;  // never passed: the fallback decides
  const FrameSearchConfig sc;
  const TargetRegistration paper =
      RegisterTarget(Method::kRl, &policy, d.patient, d.bank, starts, views, rc, sc);
  rc.align_fallback = true;
  const TargetRegistration aligned =
      RegisterTarget(Method::kRl, &policy, d.patient, d.bank, starts, views, rc, sc);
  ASSERT_EQ(aligned.rl.size(), 2u);
  EXPECT_EQ(paper.rl_best, MostConfident(paper.rl));
  // The same runs; every visited state rendered once more to be compared.
  EXPECT_EQ(aligned.renders, 2 * paper.renders);
  double best_cost = INFINITY;
  for (size_t k = 0; k < 2; ++k) {
    ASSERT_EQ(aligned.rl[k].poses.size(), 6u);
    for (size_t t = 0; t < 6; ++t) {
      EXPECT_TRUE(aligned.rl[k].poses[t].isApprox(paper.rl[k].poses[t], 1e-12));
      best_cost = std::min(
          best_cost, CompareObservations(ObserveOne(d.patient, aligned.rl[k].poses[t], 64).data(),
                                         views.agent_obs.data(), 64, 64)
                         .cost);
    }
  }
  const Registration& chosen = aligned.rl[aligned.rl_best];
  EXPECT_TRUE(aligned.cam_from_model.isApprox(chosen.poses[chosen.chosen], 1e-12));
  EXPECT_DOUBLE_EQ(CompareObservations(ObserveOne(d.patient, aligned.cam_from_model, 64).data(),
                                       views.agent_obs.data(), 64, 64)
                       .cost,
                   best_cost);
  // A confident run is the paper's result, fallback or not.
  rc.threshold = 0.01;  // passed at the start
  const TargetRegistration confident =
      RegisterTarget(Method::kRl, &policy, d.patient, d.bank, starts, views, rc, sc);
  EXPECT_TRUE(confident.rl[confident.rl_best].confident);
  EXPECT_EQ(confident.rl[confident.rl_best].chosen, 0);
  EXPECT_EQ(confident.renders, 2);
}

TEST(Eval, FramesOfPatientFourAreRegisteredAndMeasured) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  testing::TempDir tmp;
  testing::InitPatient4(data, tmp / "p4");
  const std::string p4 = (tmp / "p4").string(), bank = (tmp / "bank").string();
  ASSERT_EQ(
      RunCli({"lapreg", "poses", "--patient", p4, "--count", "300", "--seed", "1", "--out", bank}),
      0);
  const std::string out = (tmp / "frames").string();
  std::vector<std::string> args = {"lapreg",
                                   "eval-frames",
                                   "--patient",
                                   p4,
                                   "--poses",
                                   bank,
                                   "--frame-dir",
                                   (data / "patient4" / "frames").string(),
                                   "--inits",
                                   "2",
                                   "--methods",
                                   "cmaes",
                                   "--search-screen",
                                   "200",
                                   "--search-coarse-width",
                                   "96",
                                   "--search-fine-width",
                                   "240",
                                   "--search-coarse-renders",
                                   "200",
                                   "--search-fine-renders",
                                   "200",
                                   "--search-restarts",
                                   "1",
                                   "--search-restart-renders",
                                   "300",
                                   "--out",
                                   out};
  EXPECT_EQ(RunCli({"lapreg", "eval-frames", "--patient", p4, "--poses", bank, "--frame-dir",
                    (tmp / "nowhere").string(), "--methods", "cmaes", "--out", out}),
            2);
  ASSERT_EQ(RunCli(args), 0);
  const auto j = nlohmann::json::parse(ReadFileOrFail(tmp / "frames" / "report.json"));
  ASSERT_EQ(j["frames"].size(), 2u);  // 02 and 03
  for (const auto& f : j["frames"]) {
    const auto& m = f["methods"][0];
    // CMA-ES keeps the better of its starts by its own cost; Dice at full resolution follows.
    EXPECT_GT(m["dice"].get<double>(), f["start_dice_median"].get<double>());
    EXPECT_GT(m["dice"].get<double>(), 0.6);
    EXPECT_GT(m["ligament_px"].get<double>(), 0);
    EXPECT_GT(m["reprojection_px"].get<double>(), 0);
    for (const char* s : {"ligament", "ridge", "silhouette"}) {
      EXPECT_GE(m["p2ilf"][s]["precision"].get<double>(), 0) << s;
      EXPECT_LE(m["p2ilf"][s]["sensitivity"].get<double>(), 1) << s;
    }
    EXPECT_TRUE(m["search"].contains("origin"));
    const cv::Mat overlay = cv::imread((tmp / "frames" / m["overlay"].get<std::string>()).string());
    EXPECT_EQ(overlay.cols, 1920);
  }
}

// Synthetic frames carry their true pose: eval-frames measures the pose error beside the image
// measures, and the true pose itself as a row. On undeformed, unstyled frames the search finds
// the pose; on deformed, annotated ones the truth still fits its frame well.
TEST(Eval, SyntheticFramesAreMeasuredAgainstTheirTruePoses) {
  const auto& phantom = testing::SharedPhantom();
  testing::TempDir tmp;
  const std::string patient = phantom.patient.dir.string();
  const std::string bank = (phantom.tmp / "bank").string();
  const std::string plain = (tmp / "plain").string(), styled = (tmp / "styled").string();
  ASSERT_EQ(RunCli({"lapreg", "synth-frames", "--patient", patient, "--poses", bank, "--count", "2",
                    "--seed", "3", "--no-deform", "--plain", "--no-instruments", "--raw-depth",
                    "--out", plain}),
            0);
  ASSERT_EQ(RunCli({"lapreg", "synth-frames", "--patient", patient, "--poses", bank, "--count", "2",
                    "--seed", "3", "--instruments", "1", "--out", styled}),
            0);
  const auto synth = nlohmann::json::parse(ReadFileOrFail(tmp / "styled" / "synth.json"));
  ASSERT_EQ(synth["frames"].size(), 2u);
  for (const auto& f : synth["frames"]) EXPECT_GT(f["max_displacement_mm"].get<double>(), 5);
  auto eval = [&](const std::string& frames, const std::string& out) {
    return RunCli({"lapreg",
                   "eval-frames",
                   "--patient",
                   patient,
                   "--poses",
                   bank,
                   "--frame-dir",
                   frames,
                   "--inits",
                   "2",
                   "--methods",
                   "cmaes",
                   "--search-screen",
                   "300",
                   "--search-coarse-width",
                   "96",
                   "--search-fine-width",
                   "240",
                   "--search-restart-renders",
                   "300",
                   "--seed",
                   "1",
                   "--out",
                   out});
  };
  ASSERT_EQ(eval(plain, (tmp / "e_plain").string()), 0);
  ASSERT_EQ(eval(styled, (tmp / "e_styled").string()), 0);
  const auto p = nlohmann::json::parse(ReadFileOrFail(tmp / "e_plain" / "report.json"));
  EXPECT_EQ(p["truth"]["cmaes"]["frames"].get<int>(), 2);
  for (const auto& f : p["frames"]) {
    EXPECT_GT(f["truth"]["dice"].get<double>(), 0.99);  // the render itself
    EXPECT_LT(f["methods"][0]["m"].get<double>(), 50);
  }
  const auto s = nlohmann::json::parse(ReadFileOrFail(tmp / "e_styled" / "report.json"));
  for (const auto& f : s["frames"]) {
    EXPECT_GT(f["truth"]["dice"].get<double>(), 0.8);  // a deformed liver at its rigid pose
    EXPECT_LT(f["truth"]["dice"].get<double>(), 0.995);
    EXPECT_GE(f["methods"][0]["m"].get<double>(), 0);
  }
  const std::string md = ReadFileOrFail(tmp / "e_styled" / "report.md");
  EXPECT_NE(md.find("| the truth |"), std::string::npos);
  EXPECT_NE(md.find("Against the true poses"), std::string::npos);
}

}  // namespace
}  // namespace lapreg
