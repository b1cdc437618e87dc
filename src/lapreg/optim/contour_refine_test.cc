#include "lapreg/optim/contour_refine.h"

#include <gtest/gtest.h>

#include <random>

#include "lapreg/env/moves.h"
#include "lapreg/optim/frame_search.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

const testing::PhantomWithBank& Data() { return testing::SharedPhantom(); }

double M(const Mat4& truth, const Mat4& found) {
  return PoseError(RelativePose(truth, found), Data().patient.liver_moments);
}

// Rendered targets of the phantom at the tracker's size, the camera moved by up to 3 mm and 1.5
// degrees about the liver (a few pixels, as between video frames): without the motion prior the
// refinement brings back the true pose (a tenth of the error, in 3 renders), where it also stays;
// the default prior holds it nearer the start, and a stiff one keeps it there.
TEST(ContourRefine, RecoversSmallCameraMotionsOnRenderedTargets) {
  const auto& f = Data();
  const Renderer renderer = SearchRenderer(f.patient, 240);
  const Vec3 pivot = f.patient.liver_moments.mean;
  AlignmentSettings weights;  // a complete target: every structure both ways
  ContourRefineConfig free;
  free.stiffness = 0;
  ContourRefineConfig stiff;
  stiff.stiffness = 100;
  std::mt19937_64 rng(11);
  std::vector<double> before, after, with_prior;
  for (int k = 0; k < 12; ++k) {
    const Mat4 truth = f.bank.poses[size_t(k) * 211 + 5];
    const RealTarget target = RenderedTarget(f.patient, truth)(240);
    const Mat4 start = NearPose(truth, pivot, 1.5, 3, rng);
    const ContourRefinement r = RefineByContours(renderer, start, target, weights, pivot, free);
    before.push_back(M(truth, start));
    after.push_back(M(truth, r.cam_from_model));
    EXPECT_LE(r.renders, 2 * ContourRefineConfig{}.renders);
    EXPECT_GT(r.points, 0);
    // Started at the truth: it stays there.
    const ContourRefinement still = RefineByContours(renderer, truth, target, weights, pivot, free);
    EXPECT_LT(M(truth, still.cam_from_model), 0.05) << "pose " << k;
    with_prior.push_back(
        M(truth, RefineByContours(renderer, start, target, weights, pivot, {}).cam_from_model));
    const Mat4 held =
        RefineByContours(renderer, start, target, weights, pivot, stiff).cam_from_model;
    EXPECT_LT(M(start, held), 0.01 * before.back()) << "pose " << k;
  }
  std::sort(after.begin(), after.end());
  std::sort(before.begin(), before.end());
  std::sort(with_prior.begin(), with_prior.end());
  // Medians: 1.9 -> 0.16 mm^2 when written; every one below 2 mm^2.
  EXPECT_GT(before[6], 1.5);
  EXPECT_LT(after[6], 0.3);
  EXPECT_LT(after.back(), 2.0);
  EXPECT_LT(with_prior[6], 0.25 * before[6]);  // 0.39 mm^2 when written
  EXPECT_GT(with_prior[6], after[6]);
}

// An annotation that draws both ridges in one colour: compared as one structure, the same.
TEST(ContourRefine, MergedRidgesAndInvisiblePixelsStillConverge) {
  const auto& f = Data();
  const Renderer renderer = SearchRenderer(f.patient, 240);
  const Vec3 pivot = f.patient.liver_moments.mean;
  AlignmentSettings weights = AlignmentSettings::Annotated(true);
  std::mt19937_64 rng(12);
  const Mat4 truth = f.bank.poses[77];
  RealTarget target = RenderedTarget(f.patient, truth)(240);
  // An instrument's bar across the middle: invisible, in every channel of the target.
  target.visibility.assign(size_t(target.height) * target.width, 1);
  for (int y = target.height / 2 - 6; y < target.height / 2 + 6; ++y)
    for (int x = 0; x < target.width; ++x) {
      target.visibility[size_t(y) * target.width + x] = 0;
      for (int c = 0; c < kNumChannels; ++c)
        target.obs[(size_t(c) * target.height + y) * target.width + x] = 0;
    }
  const Mat4 start = NearPose(truth, pivot, 1.5, 3, rng);
  ContourRefineConfig free;
  free.stiffness = 0;
  const ContourRefinement r = RefineByContours(renderer, start, target, weights, pivot, free);
  EXPECT_GT(M(truth, start), 2);
  EXPECT_LT(M(truth, r.cam_from_model), 0.25 * M(truth, start));
  EXPECT_THROW(RefineByContours(SearchRenderer(f.patient, 200), start, target, weights, pivot, {}),
               std::invalid_argument);
}

}  // namespace
}  // namespace lapreg
