#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "lapreg/env/moves.h"
#include "lapreg/optim/cmaes.h"
#include "lapreg/optim/cmaes_registration.h"
#include "lapreg/optim/frame_search.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

using Eigen::VectorXd;

BatchCost Each(std::function<double(const VectorXd&)> f, int* calls = nullptr,
               std::vector<int>* batch_sizes = nullptr) {
  return [=](const std::vector<VectorXd>& xs) {
    if (calls) ++*calls;
    if (batch_sizes) batch_sizes->push_back(int(xs.size()));
    std::vector<double> out;
    for (const auto& x : xs) out.push_back(f(x));
    return out;
  };
}

double Sphere(const VectorXd& x) { return x.squaredNorm(); }

double Rosenbrock(const VectorXd& x) {
  double s = 0;
  for (int i = 0; i + 1 < x.size(); ++i)
    s += 100 * std::pow(x[i + 1] - x[i] * x[i], 2) + std::pow(1 - x[i], 2);
  return s;
}

// An ellipsoid of condition 1e4 in a rotated frame: needs the covariance to adapt.
double RotatedEllipsoid(const VectorXd& x) {
  static const Eigen::MatrixXd Q = [] {
    std::mt19937_64 rng(3);
    std::normal_distribution<double> n;
    Eigen::MatrixXd A(6, 6);
    for (int i = 0; i < 36; ++i) A.data()[i] = n(rng);
    return Eigen::MatrixXd(Eigen::HouseholderQR<Eigen::MatrixXd>(A).householderQ());
  }();
  const VectorXd y = Q * x;
  double s = 0;
  for (int i = 0; i < 6; ++i) s += std::pow(1e4, i / 5.0) * y[i] * y[i];
  return s;
}

CmaesConfig Strict(uint64_t seed) {
  CmaesConfig c;
  c.max_evaluations = 30000;
  c.tol_sigma = 1e-9;
  c.tol_cost = 1e-14;
  c.seed = seed;
  return c;
}

TEST(Cmaes, SolvesSphereEllipsoidAndRosenbrock) {
  const VectorXd x0 = VectorXd::Constant(6, 3.0);
  const CmaesResult s = MinimiseCmaes(Each(Sphere), x0, Strict(1));
  EXPECT_LT(s.best_cost, 1e-12);
  const CmaesResult e = MinimiseCmaes(Each(RotatedEllipsoid), x0, Strict(2));
  EXPECT_LT(e.best_cost, 1e-10);
  const CmaesResult r = MinimiseCmaes(Each(Rosenbrock), VectorXd::Zero(4), Strict(3));
  EXPECT_LT(r.best_cost, 1e-10);
  EXPECT_LT((r.best - VectorXd::Ones(4)).norm(), 1e-4);
  EXPECT_LE(r.evaluations, 30000);
}

TEST(Cmaes, EvaluatesWholeGenerationsAndIsSeeded) {
  std::vector<int> sizes;
  CmaesConfig c;
  c.max_evaluations = 1 + 9 * 20;
  c.tol_sigma = 0;
  c.tol_cost = -1;
  c.seed = 7;
  const CmaesResult a = MinimiseCmaes(Each(Sphere, nullptr, &sizes), VectorXd::Constant(6, 1), c);
  ASSERT_EQ(sizes.size(), 21u);
  EXPECT_EQ(sizes[0], 1);                                            // the start
  for (size_t i = 1; i < sizes.size(); ++i) EXPECT_EQ(sizes[i], 9);  // 4 + floor(3 ln 6)
  EXPECT_EQ(a.evaluations, 181);
  EXPECT_EQ(a.generations, 20);
  const CmaesResult b = MinimiseCmaes(Each(Sphere), VectorXd::Constant(6, 1), c);
  EXPECT_EQ(a.best, b.best);
  // Improvements: the start first, evaluations rising, ending at the best point.
  ASSERT_GE(a.improvements.size(), 2u);
  EXPECT_EQ(a.improvements.front().first, 1);
  EXPECT_EQ(a.improvements.front().second, VectorXd::Constant(6, 1));
  for (size_t i = 1; i < a.improvements.size(); ++i)
    EXPECT_GT(a.improvements[i].first, a.improvements[i - 1].first);
  EXPECT_EQ(a.improvements.back().second, a.best);
  c.seed = 8;
  const CmaesResult d = MinimiseCmaes(Each(Sphere), VectorXd::Constant(6, 1), c);
  EXPECT_NE(a.best, d.best);
}

TEST(Cmaes, NeverReturnsWorseThanItsStartAndStopsOnAFlatCost) {
  // Every point but the start costs more; a flat cost elsewhere ends on the cost rule.
  const CmaesResult r = MinimiseCmaes(
      Each([](const VectorXd& x) { return x.isZero() ? 0.0 : 1.0; }), VectorXd::Zero(3), {});
  EXPECT_EQ(r.best_cost, 0.0);
  EXPECT_TRUE(r.best.isZero());
  EXPECT_EQ(r.stop, CmaesResult::Stop::kCost);
  EXPECT_LT(r.evaluations, 3000);
}

TEST(CmaesRegistration, RecoversAPerturbedPhantomPose) {
  const auto& f = testing::SharedPhantom();
  CmaesRegistrationConfig c;
  c.size = 64;
  c.seed = 1;
  const Renderer renderer = CmaesRenderer(f.patient, c);
  const Mat4 target_pose = f.bank.poses[10];
  std::vector<float> target(size_t(kNumChannels) * 64 * 64);
  renderer.Observe({target_pose}, target.data());
  const Vec3 pivot = f.patient.liver_moments.mean;
  Vec6 xi;
  xi << 15, -10, 20, 0.15, -0.1, 0.12;  // mm; rad (about 9, 6 and 7 degrees)
  const Mat4 start = MoveAboutPivot(target_pose, xi, pivot);
  const double m0 = PoseError(RelativePose(target_pose, start), f.patient.liver_moments);
  const CmaesRegistration r = RegisterCmaes(renderer, pivot, start, target, {}, c);
  const double m1 = PoseError(RelativePose(target_pose, r.cam_from_model), f.patient.liver_moments);
  EXPECT_GT(m0, 300);
  EXPECT_LT(m1, 25) << "from " << m0;
  EXPECT_LE(r.renders, c.max_renders);
  EXPECT_LT(r.cost, 0.1);

  // Its improvements: the start first, renders rising, ending at the result; the same run given
  // a third of the renders returns the improvement it had reached by then.
  ASSERT_GE(r.improvements.size(), 2u);
  EXPECT_EQ(r.improvements.front().first, 1);
  EXPECT_TRUE(r.improvements.front().second.isApprox(start));
  for (size_t i = 1; i < r.improvements.size(); ++i)
    EXPECT_GT(r.improvements[i].first, r.improvements[i - 1].first);
  EXPECT_LE(r.improvements.back().first, r.renders);
  EXPECT_TRUE(r.improvements.back().second.isApprox(r.cam_from_model));
  CmaesRegistrationConfig shorter = c;
  shorter.max_renders = r.renders / 3;
  const CmaesRegistration s = RegisterCmaes(renderer, pivot, start, target, {}, shorter);
  Mat4 reached = start;
  for (const auto& [renders, pose] : r.improvements)
    if (renders <= shorter.max_renders) reached = pose;
  EXPECT_TRUE(s.cam_from_model.isApprox(reached));
  EXPECT_FALSE(s.cam_from_model.isApprox(r.cam_from_model));
}

TEST(FrameSearch, FindsRenderedTargetsFromTheBankAndFromFarStartsAlike) {
  // A rendered target of the phantom; the search starts from a far pose and screens the bank
  // (which holds the target's own pose). As a complete render and as an annotation (ridges in
  // one class), it lands within a few mm; the same seed gives the same pose.
  const auto& f = testing::SharedPhantom();
  const Mat4 target_pose = f.bank.poses[123];
  const Mat4 start = f.bank.poses[2345 % f.bank.poses.size()];
  const double m0 = PoseError(RelativePose(target_pose, start), f.patient.liver_moments);
  ASSERT_GT(m0, 300);
  FrameSearchConfig c;
  c.screen = 500;
  c.keep = 3;
  c.coarse_width = 96;
  c.fine_width = 192;
  c.coarse_renders = 150;
  c.fine_renders = 400;
  c.restarts = 1;
  c.restart_renders = 600;
  c.seed = 3;
  for (bool annotated : {false, true}) {
    const TargetAtWidth target = [&](int width) {
      RealTarget t = RenderedTarget(f.patient, target_pose)(width);
      if (annotated) {
        const size_t plane = size_t(t.height) * t.width;
        for (size_t i = 0; i < plane; ++i) {
          t.obs[kChRidgeRight * plane + i] += t.obs[kChRidgeLeft * plane + i];
          t.obs[kChRidgeLeft * plane + i] = 0;
        }
      }
      return t;
    };
    c.alignment = annotated ? AlignmentSettings::Annotated(true) : AlignmentSettings{};
    const FrameSearchResult r = SearchFrame(f.patient, {start}, f.bank.poses, target, c);
    const double m =
        PoseError(RelativePose(target_pose, r.cam_from_model), f.patient.liver_moments);
    EXPECT_LT(m, 10) << "annotated " << annotated << ", from " << r.origin;
    EXPECT_GT(r.alignment.dice, 0.97);
    // Screening, four coarse starts, a restart and two fine runs at most, each CMA-ES run within
    // a generation of its budget.
    EXPECT_LE(r.renders, 500 + 4 * (150 + 9) + (600 + 18) + 2 * (400 + 9) + 1);
    const FrameSearchResult again = SearchFrame(f.patient, {start}, f.bank.poses, target, c);
    EXPECT_TRUE(again.cam_from_model.isApprox(r.cam_from_model, 0));
    EXPECT_EQ(again.renders, r.renders);
  }
  // Nothing to start from.
  EXPECT_THROW(SearchFrame(f.patient, {}, {}, {}, c), std::invalid_argument);
  c.fine_width = 4;
  EXPECT_THROW(SearchFrame(f.patient, {start}, {}, {}, c), InputError);
}

}  // namespace
}  // namespace lapreg
