#include "lapreg/geometry/mean_pose.h"

#include <stdexcept>

namespace lapreg {

Mat4 MeanPose(const std::vector<Mat4>& poses, const PointMoments& points) {
  if (poses.empty()) throw std::invalid_argument("MeanPose: no poses");
  Mat3 A = Mat3::Zero();
  Vec3 b = Vec3::Zero();
  for (const Mat4& T : poses) {
    A += T.topLeftCorner<3, 3>() / double(poses.size());
    b += T.topRightCorner<3, 1>() / double(poses.size());
  }
  // sum_p |R q + c - A q - d|^2 over centred points q: c = d, and R maximises tr(R^T A C).
  const Mat3 C = points.second - points.mean * points.mean.transpose();
  const Mat3 R = Orthonormalize(Mat3(A * C));
  Mat4 out = Mat4::Identity();
  out.topLeftCorner<3, 3>() = R;
  out.topRightCorner<3, 1>() = b + (A - R) * points.mean;
  return out;
}

}  // namespace lapreg
