// SE(3) and SO(3) maps used throughout lapreg.
//
// Conventions (stated once, used everywhere):
// - Camera: OpenCV pinhole, x right, y down, z forward; a point in front of the camera has z > 0.
// - Poses are rigid transforms named `a_from_b`: they map coordinates in frame b to frame a.
//   A camera pose is `cam_from_model`, a 4x4 matrix in millimetres.
// - A twist xi = (v, omega) in R^6 holds the translational part first and the rotational part
//   (axis * angle, radians) second; Exp(xi) is the paper's Eq. 1.
// - A pose file is JSON {"cam_from_model": [[4 rows of 4]]} (see pose_io.h).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

namespace lapreg {

using Mat3 = Eigen::Matrix3d;
using Mat4 = Eigen::Matrix4d;
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;

/// [w]x, the skew-symmetric matrix with [w]x * p = w x p.
Mat3 Hat(const Vec3& w);
/// Inverse of Hat for a skew-symmetric matrix.
Vec3 Vee(const Mat3& m);

/// Rodrigues' formula; exact for all angles, series branch below 1e-4 rad.
Mat3 So3Exp(const Vec3& omega);
/// Rotation vector of R (angle in [0, pi]); stable near 0 and near pi.
Vec3 So3Log(const Mat3& R);
/// V = I + (1 - cos t)/t^2 [w]x + (t - sin t)/t^3 [w]x^2 (paper Eq. 1), t = |w|.
Mat3 So3LeftJacobian(const Vec3& omega);
/// V^-1, so that Log(Exp(xi)) recovers v.
Mat3 So3LeftJacobianInverse(const Vec3& omega);

/// T(xi) = [Exp([w]x), V v; 0, 1] (paper Eq. 1).
Mat4 Se3Exp(const Vec6& xi);
/// Inverse of Se3Exp for rotation angles in [0, pi].
Vec6 Se3Log(const Mat4& T);

/// Rigid inverse [R^T, -R^T t; 0, 1].
Mat4 Se3Inverse(const Mat4& T);
/// Nearest rotation to R in the Frobenius norm, by SVD, with det = +1.
Mat3 Orthonormalize(const Mat3& R);
/// T with its rotation block re-orthonormalised and its last row reset to (0, 0, 0, 1).
Mat4 Orthonormalize(const Mat4& T);

/// The paper's relative pose T_rel = T_tgt^-1 * T_t (both cam_from_model): it maps model points
/// to where the current pose puts them, expressed through the target's camera.
Mat4 RelativePose(const Mat4& cam_from_model_tgt, const Mat4& cam_from_model_cur);

/// First and second moments of a point set, so that the pose error costs O(1) per pose.
struct PointMoments {
  Vec3 mean = Vec3::Zero();    // (1/N) sum p
  Mat3 second = Mat3::Zero();  // (1/N) sum p p^T
  static PointMoments Of(const std::vector<Eigen::Vector3f>& points);
};

/// Paper Eq. 2: m = (1/N) sum |p - (R p + t)|^2 in mm^2 for T_rel = [R, t].
double PoseError(const Mat4& T_rel, const PointMoments& moments);
/// The same by a direct sum over the points (reference for tests).
double PoseErrorDirect(const Mat4& T_rel, const std::vector<Eigen::Vector3f>& points);

/// A camera pose at `eye` (model frame) looking at `target`, with image "up" (-y) as close to
/// `up` as possible. Returns cam_from_model.
Mat4 LookAt(const Vec3& eye, const Vec3& target, const Vec3& up);

}  // namespace lapreg
