#include "lapreg/geometry/se3.h"

#include <Eigen/SVD>
#include <cmath>

namespace lapreg {
namespace {
// Below this angle the closed forms lose precision and their Taylor series are exact to double.
constexpr double kSmallAngle = 1e-4;
}  // namespace

Mat3 Hat(const Vec3& w) {
  Mat3 m;
  m << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return m;
}

Vec3 Vee(const Mat3& m) { return Vec3(m(2, 1), m(0, 2), m(1, 0)); }

Mat3 So3Exp(const Vec3& omega) {
  const double t2 = omega.squaredNorm();
  const double t = std::sqrt(t2);
  double a, b;  // R = I + a W + b W^2
  if (t < kSmallAngle) {
    a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0;
    b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0;
  } else {
    a = std::sin(t) / t;
    b = (1.0 - std::cos(t)) / t2;
  }
  const Mat3 W = Hat(omega);
  return Mat3::Identity() + a * W + b * W * W;
}

Vec3 So3Log(const Mat3& R) {
  const Vec3 s = 0.5 * Vee(R - R.transpose());  // sin(t) * axis
  const double sin_t = s.norm();
  const double cos_t = std::clamp(0.5 * (R.trace() - 1.0), -1.0, 1.0);
  const double t = std::atan2(sin_t, cos_t);
  if (t < kSmallAngle) {
    // t / sin t = 1 + t^2/6 + 7 t^4/360
    return (1.0 + t * t / 6.0 + 7.0 * t * t * t * t / 360.0) * s;
  }
  if (cos_t > -0.99) return (t / sin_t) * s;
  // Near pi, sin t carries no precision: the axis comes from the symmetric part,
  // (R + R^T)/2 - cos t I = (1 - cos t) a a^T, and the sign from s.
  const Mat3 B = (0.5 * (R + R.transpose()) - cos_t * Mat3::Identity()) / (1.0 - cos_t);
  int k;
  B.diagonal().maxCoeff(&k);
  Vec3 axis = B.col(k) / std::sqrt(std::max(B(k, k), 1e-300));
  axis.normalize();
  if (axis.dot(s) < 0) axis = -axis;
  return t * axis;
}

Mat3 So3LeftJacobian(const Vec3& omega) {
  const double t2 = omega.squaredNorm();
  const double t = std::sqrt(t2);
  double b, c;  // V = I + b W + c W^2
  if (t < kSmallAngle) {
    b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0;
    c = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0;
  } else {
    b = (1.0 - std::cos(t)) / t2;
    c = (t - std::sin(t)) / (t2 * t);
  }
  const Mat3 W = Hat(omega);
  return Mat3::Identity() + b * W + c * W * W;
}

Mat3 So3LeftJacobianInverse(const Vec3& omega) {
  const double t2 = omega.squaredNorm();
  const double t = std::sqrt(t2);
  double c;  // V^-1 = I - W/2 + c W^2
  if (t < kSmallAngle) {
    c = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0;
  } else {
    // 1/t^2 - cot(t/2)/(2t): finite at t = pi, where cot(pi/2) = 0.
    c = 1.0 / t2 - 1.0 / (2.0 * t * std::tan(0.5 * t));
  }
  const Mat3 W = Hat(omega);
  return Mat3::Identity() - 0.5 * W + c * W * W;
}

Mat4 Se3Exp(const Vec6& xi) {
  const Vec3 v = xi.head<3>();
  const Vec3 w = xi.tail<3>();
  Mat4 T = Mat4::Identity();
  T.topLeftCorner<3, 3>() = So3Exp(w);
  T.topRightCorner<3, 1>() = So3LeftJacobian(w) * v;
  return T;
}

Vec6 Se3Log(const Mat4& T) {
  const Vec3 w = So3Log(T.topLeftCorner<3, 3>());
  Vec6 xi;
  xi.head<3>() = So3LeftJacobianInverse(w) * T.topRightCorner<3, 1>();
  xi.tail<3>() = w;
  return xi;
}

Mat4 Se3Inverse(const Mat4& T) {
  Mat4 inv = Mat4::Identity();
  const Mat3 Rt = T.topLeftCorner<3, 3>().transpose();
  inv.topLeftCorner<3, 3>() = Rt;
  inv.topRightCorner<3, 1>() = -Rt * T.topRightCorner<3, 1>();
  return inv;
}

Mat3 Orthonormalize(const Mat3& R) {
  Eigen::JacobiSVD<Mat3> svd(R, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Mat3 U = svd.matrixU();
  const Mat3 V = svd.matrixV();
  Mat3 D = Mat3::Identity();
  D(2, 2) = (U * V.transpose()).determinant() < 0 ? -1.0 : 1.0;
  return U * D * V.transpose();
}

Mat4 Orthonormalize(const Mat4& T) {
  Mat4 out = T;
  out.topLeftCorner<3, 3>() = Orthonormalize(Mat3(T.topLeftCorner<3, 3>()));
  out.row(3) << 0, 0, 0, 1;
  return out;
}

Mat4 RelativePose(const Mat4& cam_from_model_tgt, const Mat4& cam_from_model_cur) {
  return Se3Inverse(cam_from_model_tgt) * cam_from_model_cur;
}

PointMoments PointMoments::Of(const std::vector<Eigen::Vector3f>& points) {
  PointMoments m;
  if (points.empty()) return m;
  for (const auto& pf : points) {
    const Vec3 p = pf.cast<double>();
    m.mean += p;
    m.second += p * p.transpose();
  }
  m.mean /= double(points.size());
  m.second /= double(points.size());
  return m;
}

double PoseError(const Mat4& T_rel, const PointMoments& moments) {
  // |(I - R) p - t|^2 averaged: tr(A^T A S) - 2 t^T A mean + |t|^2, with A = I - R.
  const Mat3 A = Mat3::Identity() - T_rel.topLeftCorner<3, 3>();
  const Vec3 t = T_rel.topRightCorner<3, 1>();
  const double m = (A.transpose() * A * moments.second).trace() - 2.0 * t.dot(A * moments.mean) +
                   t.squaredNorm();
  return std::max(m, 0.0);
}

double PoseErrorDirect(const Mat4& T_rel, const std::vector<Eigen::Vector3f>& points) {
  const Mat3 R = T_rel.topLeftCorner<3, 3>();
  const Vec3 t = T_rel.topRightCorner<3, 1>();
  double sum = 0;
  for (const auto& pf : points) {
    const Vec3 p = pf.cast<double>();
    sum += (p - (R * p + t)).squaredNorm();
  }
  return points.empty() ? 0.0 : sum / double(points.size());
}

Mat4 LookAt(const Vec3& eye, const Vec3& target, const Vec3& up) {
  const Vec3 z = (target - eye).normalized();  // forward
  Vec3 x = z.cross(up);  // right, so that y = z x x = -up: image y points down
  if (x.norm() < 1e-9) x = z.unitOrthogonal();
  x.normalize();
  const Vec3 y = z.cross(x);
  Mat3 R_model_from_cam;
  R_model_from_cam << x, y, z;
  Mat4 model_from_cam = Mat4::Identity();
  model_from_cam.topLeftCorner<3, 3>() = R_model_from_cam;
  model_from_cam.topRightCorner<3, 1>() = eye;
  return Se3Inverse(model_from_cam);
}

}  // namespace lapreg
