#include "lapreg/geometry/se3.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "lapreg/geometry/mean_pose.h"

namespace lapreg {
namespace {

// Twists covering the regimes of the closed forms: generic, tiny angle, and angle near pi.
std::vector<Vec6> TestTwists() {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<Vec6> out;
  auto random_axis = [&] { return Vec3(n(rng), n(rng), n(rng)).normalized(); };
  auto random_v = [&] { return Vec3(50 * n(rng), 50 * n(rng), 50 * n(rng)); };
  for (int i = 0; i < 50; ++i) {
    Vec6 xi;
    xi << random_v(), random_axis() * std::uniform_real_distribution<double>(0.01, 3.0)(rng);
    out.push_back(xi);
  }
  for (double angle : {1e-9, 1e-7, 1e-5, 2e-4, M_PI - 1e-6, M_PI - 1e-7, M_PI - 1e-3}) {
    for (int i = 0; i < 5; ++i) {
      Vec6 xi;
      xi << random_v(), random_axis() * angle;
      out.push_back(xi);
    }
  }
  Vec6 zero = Vec6::Zero();
  zero.head<3>() << 1, 2, 3;
  out.push_back(zero);
  return out;
}

TEST(Se3, LogOfExpIsIdentity) {
  for (const Vec6& xi : TestTwists()) {
    const Vec6 back = Se3Log(Se3Exp(xi));
    // Near pi the rotation vector is determined only up to rounding of R (~1e-16 / (pi - t)).
    const double tol = 1e-7 * (1.0 + xi.head<3>().norm());
    EXPECT_LT((back - xi).norm(), tol) << "xi = " << xi.transpose();
  }
}

TEST(Se3, ExpOfLogIsIdentity) {
  for (const Vec6& xi : TestTwists()) {
    const Mat4 T = Se3Exp(xi);
    EXPECT_LT((Se3Exp(Se3Log(T)) - T).norm(), 1e-9 * (1.0 + xi.head<3>().norm()))
        << "xi = " << xi.transpose();
  }
}

TEST(Se3, ExpIsARigidTransform) {
  for (const Vec6& xi : TestTwists()) {
    const Mat3 R = Se3Exp(xi).topLeftCorner<3, 3>();
    EXPECT_LT((R * R.transpose() - Mat3::Identity()).norm(), 1e-12);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
  }
}

TEST(Se3, VMatchesNumericalIntegrationOfExp) {
  // V = integral_0^1 exp(s [w]x) ds; Simpson's rule with 2000 intervals.
  for (const Vec6& xi : TestTwists()) {
    const Vec3 w = xi.tail<3>();
    const int n = 2000;
    Mat3 integral = Mat3::Zero();
    for (int i = 0; i <= n; ++i) {
      const double weight = (i == 0 || i == n) ? 1 : (i % 2 ? 4 : 2);
      integral += weight * So3Exp(w * (double(i) / n));
    }
    integral /= 3.0 * n;
    EXPECT_LT((integral - So3LeftJacobian(w)).norm(), 1e-10) << "w = " << w.transpose();
    EXPECT_LT((So3LeftJacobianInverse(w) * So3LeftJacobian(w) - Mat3::Identity()).norm(), 1e-9);
  }
}

TEST(Se3, InverseAndCompose) {
  for (const Vec6& xi : TestTwists()) {
    const Mat4 T = Se3Exp(xi);
    EXPECT_LT((Se3Inverse(T) * T - Mat4::Identity()).norm(), 1e-12 * (1 + xi.norm()));
    // Exp of a scaled twist composes: Exp(a xi) Exp(b xi) = Exp((a + b) xi).
    EXPECT_LT((Se3Exp(0.3 * xi) * Se3Exp(0.7 * xi) - T).norm(), 1e-9 * (1 + xi.norm()));
  }
}

TEST(Se3, OrthonormalizeRestoresRotationWithPositiveDeterminant) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n(0.0, 1e-3);
  for (const Vec6& xi : TestTwists()) {
    Mat3 R = So3Exp(xi.tail<3>());
    Mat3 noisy = R;
    for (int i = 0; i < 9; ++i) noisy.data()[i] += n(rng);
    const Mat3 fixed = Orthonormalize(noisy);
    EXPECT_LT((fixed * fixed.transpose() - Mat3::Identity()).norm(), 1e-12);
    EXPECT_NEAR(fixed.determinant(), 1.0, 1e-12);
    EXPECT_LT((fixed - R).norm(), 1e-2);
  }
  // A reflection is mapped to a proper rotation.
  EXPECT_NEAR(Orthonormalize(Mat3(Eigen::Vector3d(1, 1, -1).asDiagonal())).determinant(), 1.0,
              1e-12);
}

std::vector<Eigen::Vector3f> RandomPoints(int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-100, 100);
  std::vector<Eigen::Vector3f> pts(count);
  for (auto& p : pts) p = Eigen::Vector3f(u(rng), u(rng), u(rng) + 50);
  return pts;
}

TEST(PoseError, PureTranslationGivesSquaredNorm) {
  const auto pts = RandomPoints(500, 1);
  const PointMoments mom = PointMoments::Of(pts);
  Mat4 T = Mat4::Identity();
  T.topRightCorner<3, 1>() << 3, -4, 12;
  EXPECT_NEAR(PoseError(T, mom), 169.0, 1e-9);
  EXPECT_NEAR(PoseErrorDirect(T, pts), 169.0, 1e-6);
}

TEST(PoseError, MomentsMatchDirectSumAndVanishOnlyAtIdentity) {
  const auto pts = RandomPoints(800, 2);
  const PointMoments mom = PointMoments::Of(pts);
  const Mat4 tgt = Se3Exp((Vec6() << 10, 20, 300, 0.1, -0.2, 0.3).finished());
  EXPECT_NEAR(PoseError(RelativePose(tgt, tgt), mom), 0.0, 1e-9);
  for (const Vec6& xi : TestTwists()) {
    const Mat4 cur = Se3Exp(xi) * tgt;
    const Mat4 rel = RelativePose(tgt, cur);
    const double direct = PoseErrorDirect(rel, pts);
    EXPECT_NEAR(PoseError(rel, mom), direct, 1e-6 * (1 + direct));
    if (xi.norm() > 1e-6) EXPECT_GT(direct, 0.0);
  }
}

// Anisotropic points (a flat, long body, as a liver is) so that the rotation's weighting matters.
PointMoments FlatBody() {
  auto pts = RandomPoints(600, 3);
  for (auto& p : pts) p = Eigen::Vector3f(p.x(), 0.3f * p.y(), 0.05f * p.z() + 20);
  return PointMoments::Of(pts);
}

double SumOfErrors(const Mat4& T, const std::vector<Mat4>& poses, const PointMoments& mom) {
  double s = 0;
  for (const Mat4& P : poses) s += PoseError(RelativePose(P, T), mom);
  return s;
}

std::vector<Mat4> PosesAround(const Mat4& centre, int count, double mm, double rad, int seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<Mat4> poses;
  for (int i = 0; i < count; ++i)
    poses.push_back(Se3Exp((Vec6() << mm * n(rng), mm * n(rng), mm * n(rng), rad * n(rng),
                            rad * n(rng), rad * n(rng))
                               .finished()) *
                    centre);
  return poses;
}

TEST(MeanPose, OfOnePoseIsThePoseAndOfTranslationsTheirMean) {
  const PointMoments mom = FlatBody();
  for (const Vec6& xi : TestTwists()) {
    const Mat4 T = Se3Exp(xi);
    EXPECT_LT((MeanPose({T}, mom) - T).norm(), 1e-9 * (1 + T.norm()));
  }
  const Mat4 T = Se3Exp((Vec6() << 10, 20, 300, 0.1, -0.2, 0.3).finished());
  Mat4 a = T, b = T;
  a.topRightCorner<3, 1>() += Vec3(4, 0, -2);
  b.topRightCorner<3, 1>() += Vec3(0, 6, 8);
  Mat4 expected = T;
  expected.topRightCorner<3, 1>() += Vec3(2, 3, 3);
  EXPECT_LT((MeanPose({a, b}, mom) - expected).norm(), 1e-9);
  EXPECT_THROW(MeanPose({}, mom), std::invalid_argument);
}

TEST(MeanPose, MinimisesTheSumOfPointErrors) {
  const PointMoments mom = FlatBody();
  const Mat4 centre = Se3Exp((Vec6() << 10, 20, 300, 0.1, -0.2, 0.3).finished());
  for (double rad : {0.02, 0.3}) {
    const std::vector<Mat4> poses = PosesAround(centre, 16, 5, rad, 4);
    const Mat4 mean = MeanPose(poses, mom);
    const double best = SumOfErrors(mean, poses, mom);
    for (const Mat4& P : poses) EXPECT_LT(best, SumOfErrors(P, poses, mom));
    // A local minimum: every small move about the mean's points costs more.
    for (const Mat4& moved : PosesAround(mean, 50, 0.2, 0.002, 5))
      EXPECT_GT(SumOfErrors(moved, poses, mom), best);
  }
}

TEST(MeanPose, DoesNotDependOnTheModelFramesOrigin) {
  const PointMoments mom = FlatBody();
  const std::vector<Mat4> poses =
      PosesAround(Se3Exp((Vec6() << 0, 0, 250, 0.2, 0.1, 0).finished()), 8, 5, 0.2, 6);
  // The same body with its model coordinates shifted by s: p' = p + s, cam_from_model' = T S^-1.
  const Vec3 s(300, -200, 80);
  Mat4 S = Mat4::Identity();
  S.topRightCorner<3, 1>() = s;
  PointMoments shifted;
  shifted.mean = mom.mean + s;
  shifted.second =
      mom.second + mom.mean * s.transpose() + s * mom.mean.transpose() + s * s.transpose();
  std::vector<Mat4> shifted_poses;
  for (const Mat4& T : poses) shifted_poses.push_back(T * Se3Inverse(S));
  const Mat4 a = MeanPose(poses, mom), b = MeanPose(shifted_poses, shifted) * S;
  EXPECT_LT((a - b).norm(), 1e-6);
}

TEST(LookAt, PutsTargetOnOpticalAxisWithImageUpMatchingUp) {
  const Vec3 eye(0, 0, 300), target(0, 0, 0), up(0, 1, 0);
  const Mat4 cam_from_model = LookAt(eye, target, up);
  const Eigen::Vector4d t_cam = cam_from_model * Eigen::Vector4d(0, 0, 0, 1);
  EXPECT_NEAR(t_cam.x(), 0, 1e-12);
  EXPECT_NEAR(t_cam.y(), 0, 1e-12);
  EXPECT_NEAR(t_cam.z(), 300, 1e-12);
  // A point above the target (+up) appears above the centre: negative image y.
  const Eigen::Vector4d above = cam_from_model * Eigen::Vector4d(0, 10, 0, 1);
  EXPECT_LT(above.y(), 0);
  EXPECT_NEAR((cam_from_model.topLeftCorner<3, 3>().determinant()), 1.0, 1e-12);
}

}  // namespace
}  // namespace lapreg
