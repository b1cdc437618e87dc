#include "lapreg/render/annotation_style.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <opencv2/ximgproc.hpp>
#include <random>

#include "lapreg/env/real_target.h"
#include "lapreg/env/synthetic_frame.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

bool Same(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && cv::countNonZero(a != b) == 0;
}

// Rendered-like structures at W x H: a ligament down the middle, two ridges, an outline arc.
Strokes Lines(int H, int W, int thickness) {
  Strokes s{cv::Mat::zeros(H, W, CV_8U), cv::Mat::zeros(H, W, CV_8U), cv::Mat::zeros(H, W, CV_8U),
            cv::Mat::zeros(H, W, CV_8U), false};
  auto pt = [&](double x, double y) { return cv::Point(int(x * W), int(y * H)); };
  cv::line(s.ligament, pt(0.5, 0.2), pt(0.5, 0.6), 1, thickness);
  cv::line(s.ridge_right, pt(0.15, 0.7), pt(0.45, 0.65), 1, thickness);
  cv::line(s.ridge_left, pt(0.55, 0.65), pt(0.85, 0.7), 1, thickness);
  cv::ellipse(s.silhouette, pt(0.5, 0.5), cv::Size(int(0.4 * W), int(0.35 * H)), 0, 180, 360, 1,
              std::max(1, thickness / 3));
  return s;
}

AnnotationStyle Clean() {  // strokes only: no gaps, truncation, drops
  AnnotationStyle s;
  s.p_gaps = s.p_truncate = s.p_drop = 0;
  s.stroke_jitter = 0;
  return s;
}

TEST(AnnotationStyle, CentreLineIsOpenCVsThinning) {
  // CentreLine's own Zhang-Suen thinning against the library's (cv::ximgproc::thinning), on the
  // whole image: random thick scribbles, some touching the border; random pixel noise, which
  // meets every neighbourhood the rules tell apart; an annotation-sized stroke; an empty image.
  auto expected = [](const cv::Mat& on) {
    cv::Mat whole;
    cv::ximgproc::thinning(on > 0, whole);
    return cv::countNonZero(whole) ? whole : on > 0;
  };
  std::mt19937_64 rng(11);
  std::uniform_int_distribution<int> x(-20, 339), y(-20, 219), w(1, 15);
  for (int k = 0; k < 20; ++k) {
    cv::Mat on = cv::Mat::zeros(200, 320, CV_8U);
    for (int s = 0; s < 1 + k % 4; ++s)
      cv::line(on, cv::Point(x(rng), y(rng)), cv::Point(x(rng), y(rng)), 255, w(rng));
    EXPECT_TRUE(Same(CentreLine(on), expected(on))) << "scribble " << k;
  }
  for (int k = 0; k < 10; ++k) {
    cv::Mat noise(60, 90, CV_8U);
    cv::RNG(uint64_t(100 + k)).fill(noise, cv::RNG::UNIFORM, 0, 256);
    const cv::Mat on = noise < 40 + 20 * k;  // 16 % to 86 % of the pixels set
    EXPECT_TRUE(Same(CentreLine(on), expected(on))) << "noise " << k;
  }
  cv::Mat stroke = cv::Mat::zeros(1080, 1920, CV_8U);
  cv::ellipse(stroke, {960, 540}, {700, 400}, 10, 200, 340, 1, 12);
  EXPECT_TRUE(Same(CentreLine(stroke), expected(stroke)));
  const cv::Mat none = cv::Mat::zeros(50, 60, CV_8U);
  EXPECT_EQ(cv::countNonZero(CentreLine(none)), 0);
}

TEST(AnnotationStyle, StrokesAreAnAnnotatorsWidthAtAnyResolution) {
  std::mt19937_64 rng(1);
  const Strokes big = DrawStrokes(Lines(1080, 1920, 5), Clean(), rng);
  // 12 px wide at 1920: area over the centre line's length.
  const double length = cv::countNonZero(CentreLine(big.ligament));
  EXPECT_NEAR(cv::countNonZero(big.ligament) / length, 12.0, 1.5);
  // At 128 px the same style is the one-pixel centre line.
  const Strokes small_in = Lines(72, 128, 1);
  const Strokes small = DrawStrokes(small_in, Clean(), rng);
  EXPECT_TRUE(Same(small.ligament * 255, CentreLine(small_in.ligament)));
  // Merged: one ridge holding both lines' centre lines.
  EXPECT_TRUE(big.ridges_merged);
  EXPECT_EQ(cv::countNonZero(big.ridge_left), 0);
  const cv::Mat both =
      CentreLine(Lines(1080, 1920, 5).ridge_right | Lines(1080, 1920, 5).ridge_left);
  EXPECT_EQ(cv::countNonZero(both & ~(big.ridge_right * 255)), 0);
  AnnotationStyle apart = Clean();
  apart.p_merge_ridges = 0;
  const Strokes two = DrawStrokes(Lines(1080, 1920, 5), apart, rng);
  EXPECT_FALSE(two.ridges_merged);
  EXPECT_GT(cv::countNonZero(two.ridge_left), 1000);
}

TEST(AnnotationStyle, GapsTruncationsAndDropsRemoveStrokesAndTheSeedReproducesThem) {
  const Strokes in = Lines(540, 960, 3);
  AnnotationStyle broken = Clean();
  broken.p_gaps = broken.p_truncate = 1;
  std::mt19937_64 r0(5), r1(5), r2(6), rc(5);
  const Strokes a = DrawStrokes(in, broken, r0), b = DrawStrokes(in, broken, r1),
                c = DrawStrokes(in, broken, r2), clean = DrawStrokes(in, Clean(), rc);
  EXPECT_TRUE(Same(a.ligament, b.ligament) && Same(a.silhouette, b.silhouette));
  EXPECT_FALSE(Same(a.ligament, c.ligament) && Same(a.ridge_right, c.ridge_right));
  for (auto m : {&Strokes::ligament, &Strokes::ridge_right, &Strokes::silhouette}) {
    EXPECT_LT(cv::countNonZero(a.*m), cv::countNonZero(clean.*m));
    EXPECT_EQ(cv::countNonZero((a.*m) & ~(clean.*m)), 0);  // nothing drawn that was not there
  }
  AnnotationStyle dropped = Clean();
  dropped.p_drop = 1;
  const Strokes none = DrawStrokes(in, dropped, r0);
  EXPECT_EQ(cv::countNonZero(none.ligament) + cv::countNonZero(none.ridge_right) +
                cv::countNonZero(none.silhouette),
            0);
}

TEST(AnnotationStyle, TheOutlineStopsShortOfTheBorderAndTheLigament) {
  const int H = 540, W = 960;
  Strokes in = Lines(H, W, 3);
  cv::rectangle(in.silhouette, cv::Rect(0, 0, W, H), 1, 3);  // an outline along the border
  AnnotationStyle s = Clean();
  s.stroke = 1.0 / W;  // one pixel: the cut itself is measured
  std::mt19937_64 rng(2);
  const Strokes out = DrawStrokes(in, s, rng);
  const int cut = int(std::lround(s.silhouette_cut * W));
  cv::Mat inner = cv::Mat::zeros(H, W, CV_8U);
  inner(cv::Rect(cut, cut, W - 2 * cut, H - 2 * cut)).setTo(1);
  EXPECT_EQ(cv::countNonZero(out.silhouette & ~(inner * 255)), 0);
  cv::Mat near;
  cv::dilate(in.ligament, near,
             cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * cut - 1, 2 * cut - 1}));
  EXPECT_EQ(cv::countNonZero(out.silhouette & near), 0);
  EXPECT_GT(cv::countNonZero(out.silhouette), 500);  // the arc is still drawn
}

TEST(AnnotationStyle, InstrumentsEnterFromTheBorder) {
  InstrumentStyle s;
  s.p = 1;
  for (uint64_t seed = 0; seed < 8; ++seed) {
    std::mt19937_64 a(seed), b(seed);
    const cv::Mat t = DrawInstruments(270, 480, s, a);
    EXPECT_TRUE(Same(t, DrawInstruments(270, 480, s, b)));
    const double share = cv::countNonZero(t) / double(t.total());
    EXPECT_GT(share, 0.005);
    EXPECT_LT(share, 0.35);
    // Every instrument touches the border: each connected piece has a border pixel.
    cv::Mat labels;
    const int n = cv::connectedComponents(t, labels, 8, CV_32S);
    for (int k = 1; k < n; ++k) {
      const cv::Mat piece = labels == k;
      const int border = cv::countNonZero(piece.row(0)) + cv::countNonZero(piece.row(t.rows - 1)) +
                         cv::countNonZero(piece.col(0)) + cv::countNonZero(piece.col(t.cols - 1));
      EXPECT_GT(border, 0) << "seed " << seed;
    }
  }
  s.p = 0;
  std::mt19937_64 rng(1);
  EXPECT_EQ(cv::countNonZero(DrawInstruments(270, 480, s, rng)), 0);
}

TEST(AnnotationStyle, DepthKeepsItsOrderInsideTheLiverAndNothingOutside) {
  const int H = 120, W = 160;
  cv::Mat mask = cv::Mat::zeros(H, W, CV_8U), depth = cv::Mat::zeros(H, W, CV_32F);
  cv::ellipse(mask, {80, 60}, {60, 40}, 0, 0, 360, 1, cv::FILLED);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      if (mask.at<uint8_t>(y, x)) depth.at<float>(y, x) = 0.2f + 0.6f * x / W;  // a slope
  DepthStyle s;
  s.p_drop = 0;
  for (uint64_t seed = 0; seed < 6; ++seed) {
    std::mt19937_64 a(seed), b(seed);
    cv::Mat d = depth.clone(), e = depth.clone();
    StyleDepth(d, mask, s, a);
    StyleDepth(e, mask, s, b);
    EXPECT_TRUE(Same(d, e));
    EXPECT_EQ(cv::countNonZero((d != 0) & (mask == 0)), 0);
    double lo;
    cv::minMaxLoc(d, &lo, nullptr, nullptr, nullptr, mask);
    EXPECT_GT(lo, 0);
    // Still a depth map of the same slope: restyled values correlate with the originals.
    cv::Scalar ma, sa, mb, sb;
    cv::meanStdDev(depth, ma, sa, mask);
    cv::meanStdDev(d, mb, sb, mask);
    cv::Mat prod = (depth - ma[0]).mul(d - mb[0]);
    const double corr = cv::mean(prod, mask)[0] / (sa[0] * sb[0]);
    EXPECT_GT(corr, 0.8) << "seed " << seed;
  }
  s.p_drop = 1;
  std::mt19937_64 rng(0);
  cv::Mat d = depth.clone();
  StyleDepth(d, mask, s, rng);
  EXPECT_EQ(cv::countNonZero(d), 0);
}

TEST(SyntheticFrame, InstrumentsHideEveryChannelAndTheFilesReadBackAsAFrame) {
  const Patient& p = testing::SharedPhantom().patient;
  const PoseBank& bank = testing::SharedPhantom().bank;
  SyntheticFrameConfig cfg;
  cfg.instrument.p = 1;
  cfg.annotation.p_drop = 0;
  const int H = p.intrinsics.height, W = p.intrinsics.width;
  const Mat4 pose = bank.poses[bank.Indices(Split::kEval)[0]];
  const DeformedPatient d = DeformPatient(p, cfg.deformation, 3);
  std::mt19937_64 rng(4), again(4);
  const SyntheticFrame f = SynthesiseFrame(d.patient, pose, H, W, cfg, rng);
  const SyntheticFrame g = SynthesiseFrame(d.patient, pose, H, W, cfg, again);
  EXPECT_TRUE(Same(f.strokes.ligament, g.strokes.ligament) && Same(f.tools, g.tools));
  ASSERT_GT(cv::countNonZero(f.tools & f.liver), 0) << "no instrument over the liver";
  const cv::Mat under = f.tools * 255;
  for (const cv::Mat* m : {&f.strokes.ligament, &f.strokes.ridge_right, &f.strokes.silhouette})
    EXPECT_EQ(cv::countNonZero(*m & under), 0);
  if (!f.depth.empty()) EXPECT_EQ(cv::countNonZero((f.depth != 0) & under), 0);
  EXPECT_GT(cv::countNonZero(f.strokes.ligament), 0);

  testing::TempDir tmp;
  WriteSyntheticFrame(tmp.path(), "07", f, pose);
  EXPECT_LT((*FramePoseFile(tmp.path(), "07") - pose).norm(), 1e-6);
  EXPECT_FALSE(FramePoseFile(tmp.path(), "08"));
  TargetOptions opt;
  opt.full_resolution = true;
  const FrameImages images =
      FrameImages::Read(FrameFiles::Find(tmp.path(), "07"), p.intrinsics, opt);
  EXPECT_EQ(images.ridges_merged(), f.strokes.ridges_merged);
  const RealTarget t = BuildRealTarget(images, opt);
  const size_t plane = size_t(H) * W;
  size_t mask_differs = 0, hidden_differs = 0;
  for (size_t i = 0; i < plane; ++i) {
    const bool tool = f.tools.data[i], liver = f.liver.data[i];
    hidden_differs += (t.visibility[i] == 0) != (tool && liver);
    mask_differs += (t.obs[kChMask * plane + i] > 0.5f) != (liver && !tool);
  }
  EXPECT_EQ(hidden_differs, 0u);
  EXPECT_EQ(mask_differs, 0u);
}

// A sequence's camera path: through its keys, at constant speed along each segment, each step a
// small fraction of the distance between keys.
TEST(SyntheticFrame, CameraPathsRunThroughTheirKeysAtConstantSpeed) {
  const PoseBank& bank = testing::SharedPhantom().bank;
  const PointMoments& moments = testing::SharedPhantom().patient.liver_moments;
  std::vector<Mat4> candidates;
  for (int k : bank.Indices(Split::kEval)) candidates.push_back(bank.poses[k]);
  const std::vector<Mat4> keys = ChainedKeys(candidates, 3, moments, 4);
  ASSERT_EQ(keys.size(), 3u);
  EXPECT_TRUE(keys == ChainedKeys(candidates, 3, moments, 4));
  // Each next key is the nearest unused candidate.
  for (const Mat4& c : candidates)
    if (!c.isApprox(keys[0]) && !c.isApprox(keys[1]))
      EXPECT_GE(PoseError(RelativePose(keys[0], c), moments),
                PoseError(RelativePose(keys[0], keys[1]), moments) - 1e-9);
  const std::vector<Mat4> path = CameraPath(keys, 61);
  ASSERT_EQ(path.size(), 61u);
  EXPECT_LT((path.front() - keys[0]).norm(), 1e-12);
  EXPECT_LT((path.back() - keys[2]).norm(), 1e-12);
  const double whole = std::max(PoseError(RelativePose(keys[0], keys[1]), moments),
                                PoseError(RelativePose(keys[1], keys[2]), moments));
  std::vector<double> step;
  for (size_t i = 1; i < path.size(); ++i) {
    step.push_back(PoseError(RelativePose(path[i - 1], path[i]), moments));
    EXPECT_LT(step.back(), whole / 50) << "frame " << i;  // small steps: a video, not jumps
    // Rigid poses throughout.
    EXPECT_LT((path[i].topLeftCorner<3, 3>() * path[i].topLeftCorner<3, 3>().transpose() -
               Mat3::Identity())
                  .norm(),
              1e-9);
  }
  // Constant speed within the first segment: its first steps are alike.
  EXPECT_NEAR(step[1], step[2], 1e-6 * (1 + step[1]));
}

}  // namespace
}  // namespace lapreg
