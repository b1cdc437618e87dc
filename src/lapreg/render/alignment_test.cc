#include "lapreg/render/alignment.h"

#include <gtest/gtest.h>

#include <vector>

#include "lapreg/env/moves.h"
#include "lapreg/optim/frame_search.h"
#include "lapreg/render/observation.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

const testing::PhantomWithBank& Data() { return testing::SharedPhantom(); }

// The phantom at `pose`, `width` px of the camera's aspect, as the frame search renders it.
std::vector<float> Render(const Mat4& pose, int width) {
  return RenderedTarget(Data().patient, pose)(width).obs;
}

// An annotator's view of a render: both ridges in one class (channel 1), nothing in channel 2.
std::vector<float> MergeRidges(std::vector<float> obs, size_t plane) {
  for (size_t i = 0; i < plane; ++i) {
    float& right = obs[kChRidgeRight * plane + i];
    right = std::max(right, obs[kChRidgeLeft * plane + i]);
    obs[kChRidgeLeft * plane + i] = 0;
  }
  return obs;
}

// The twelve moves of 3 mm or 3 degrees about the liver's centroid, each way on each axis.
std::vector<Mat4> Neighbours(const Mat4& pose, double mm, double deg) {
  std::vector<Mat4> out;
  for (int axis = 0; axis < 6; ++axis)
    for (double sign : {-1.0, 1.0}) {
      Vec6 xi = Vec6::Zero();
      xi[axis] = sign * (axis < 3 ? mm : deg * M_PI / 180);
      out.push_back(MoveAboutPivot(pose, xi, Data().patient.liver_moments.mean));
    }
  return out;
}

TEST(Alignment, IsZeroForTheSameViewAndGrowsWithMisalignment) {
  const Mat4 ref = *Data().patient.reference_pose;
  const int W = 160, H = AspectHeight(Data().patient.intrinsics, W);
  const std::vector<float> a = Render(ref, W);
  const Alignment same = CompareObservations(a.data(), a.data(), H, W);
  EXPECT_DOUBLE_EQ(same.dice, 1.0);
  EXPECT_DOUBLE_EQ(same.cost, 0.0);
  for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette})
    EXPECT_EQ(same.distance[c], 0.0) << c;
  double last = 0;
  for (double mm : {3.0, 10.0, 30.0}) {
    Mat4 moved = ref;
    moved(0, 3) += mm;
    const std::vector<float> b = Render(moved, W);
    const Alignment al = CompareObservations(b.data(), a.data(), H, W);
    EXPECT_GT(al.cost, last) << mm;
    EXPECT_LT(al.dice, 1.0);
    for (int c = 0; c < 4; ++c) EXPECT_GE(al.distance[c], 0.0) << c;
    last = al.cost;
  }
  // A landmark that only one image has costs its whole weight, either way round for a
  // complete target, only when the target has it for an annotation.
  std::vector<float> no_ligament = a;
  std::fill_n(no_ligament.begin() + size_t(kChLigament) * H * W, size_t(H) * W, 0.f);
  AlignmentSettings s;
  s.ligament_weight = 2;
  EXPECT_EQ(CompareObservations(no_ligament.data(), a.data(), H, W, s).distance[kChLigament], 1);
  EXPECT_DOUBLE_EQ(CompareObservations(no_ligament.data(), a.data(), H, W, s).cost, 2);
  EXPECT_DOUBLE_EQ(CompareObservations(a.data(), no_ligament.data(), H, W, s).cost, 2);
  s.complete_target = false;  // the annotator left the ligament out: no term
  const Alignment left_out = CompareObservations(a.data(), no_ligament.data(), H, W, s);
  EXPECT_LT(left_out.distance[kChLigament], 0);
  EXPECT_DOUBLE_EQ(left_out.cost, 0);
}

TEST(Alignment, TruncationBoundsWhatAStrayStrokeCosts) {
  const Mat4 ref = *Data().patient.reference_pose;
  const int W = 160, H = AspectHeight(Data().patient.intrinsics, W);
  const std::vector<float> a = Render(ref, W);
  std::vector<float> stray = a;  // a stroke of silhouette in the corner, far from the liver
  const size_t plane = size_t(H) * W;
  int stray_pixels = 0;
  for (int x = 0; x < 12; ++x) stray[kChSilhouette * plane + x] = 1, ++stray_pixels;
  const int silhouette = ChannelPixels(a.data(), kChSilhouette, int(plane));
  ASSERT_GT(silhouette, 4 * stray_pixels);
  AlignmentSettings s;
  s.truncation = 0.05;
  const Alignment al = CompareObservations(a.data(), stray.data(), H, W, s);
  // Every stray pixel costs at most tau: its share of the target's pixels, halved.
  EXPECT_GT(al.distance[kChSilhouette], 0);
  EXPECT_LE(al.distance[kChSilhouette],
            0.5 * stray_pixels / double(silhouette + stray_pixels) + 1e-9);
}

TEST(Alignment, IsLeastAtTheTruePoseWithRidgesApartOrMerged) {
  // Rendered targets of test poses, at the search's two sizes; the cost at the true pose is
  // below that of every 3 mm / 3 degree move, whether the target tells the ridges apart or not.
  const auto& d = Data();
  for (size_t k : {size_t(11), size_t(170), 2000 % d.bank.poses.size()}) {
    const Mat4 truth = d.bank.poses[k];
    for (int W : {160, 480}) {
      const int H = AspectHeight(d.patient.intrinsics, W);
      const size_t plane = size_t(H) * W;
      const std::vector<float> target = Render(truth, W);
      const std::vector<float> merged = MergeRidges(target, plane);
      AlignmentSettings apart;
      const AlignmentSettings annotated = AlignmentSettings::Annotated(true);
      const AlignmentTarget t_apart(target.data(), H, W, apart);
      const AlignmentTarget t_merged(merged.data(), H, W, annotated);
      EXPECT_EQ(t_apart.Compare(target.data()).cost, 0);
      // The true render against the merged annotation: its ridges, united, match exactly.
      const Alignment at_truth = t_merged.Compare(target.data());
      EXPECT_EQ(at_truth.cost, 0) << k << " " << W;
      EXPECT_TRUE(at_truth.merged_ridges);
      EXPECT_LT(at_truth.distance[kChRidgeLeft], 0);  // no term of its own
      for (const Mat4& near : Neighbours(truth, 3, 3)) {
        const std::vector<float> r = Render(near, W);
        EXPECT_GT(t_apart.Compare(r.data()).cost, 0.0) << k << " " << W;
        EXPECT_GT(t_merged.Compare(r.data()).cost, 0.0) << k << " " << W;
      }
      // Without merging, the one-class annotation would cost the true pose its left ridge.
      AlignmentSettings unmerged = annotated;
      unmerged.merge_ridges = false;
      if (ChannelPixels(target.data(), kChRidgeLeft, int(plane)) > 0)
        EXPECT_GT(AlignmentTarget(merged.data(), H, W, unmerged).Compare(target.data()).cost, 0);
    }
  }
}

TEST(Alignment, RankAlignedPutsTheTargetsOwnPoseFirst) {
  const auto& d = Data();
  const std::vector<Mat4> candidates(d.bank.poses.begin(), d.bank.poses.begin() + 300);
  const Renderer renderer(d.patient, ObservationSettings::Square(64));
  for (size_t truth : {37, 290}) {
    const std::vector<float> target = ObserveOne(d.patient, candidates[truth], 64);
    EXPECT_EQ(BestAligned(renderer, candidates, target, {}), truth);
    const std::vector<size_t> ranked = RankAligned(renderer, candidates, target, {}, {}, 5);
    ASSERT_EQ(ranked.size(), 5u);
    EXPECT_EQ(ranked[0], truth);
    // Best first: the costs rise along the ranking.
    double last = -1;
    for (size_t i : ranked) {
      const std::vector<float> r = ObserveOne(d.patient, candidates[i], 64);
      const double cost = CompareObservations(r.data(), target.data(), 64, 64).cost;
      EXPECT_GE(cost, last);
      last = cost;
    }
  }
}

}  // namespace
}  // namespace lapreg
