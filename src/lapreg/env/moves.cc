#include "lapreg/env/moves.h"

#include <cmath>

namespace lapreg {

const char* MoveName(int move) {
  static const char* const kNames[kNumMoves] = {"+x",  "-x",  "+y",  "-y",  "+z",  "-z",
                                                "+rx", "-rx", "+ry", "-ry", "+rz", "-rz"};
  return move >= 0 && move < kNumMoves ? kNames[move] : "?";
}

Vec6 TwistAboutPivot(const Vec6& xi_pivot, const Vec3& pivot_cam) {
  Vec6 xi = xi_pivot;
  xi.head<3>() -= xi_pivot.tail<3>().cross(pivot_cam);
  return xi;
}

Mat4 MoveAboutPivot(const Mat4& cam_from_model, const Vec6& xi_pivot, const Vec3& pivot_model) {
  const Vec3 pivot_cam =
      cam_from_model.topLeftCorner<3, 3>() * pivot_model + cam_from_model.topRightCorner<3, 1>();
  return Orthonormalize(Mat4(Se3Exp(TwistAboutPivot(xi_pivot, pivot_cam)) * cam_from_model));
}

Vec6 MoveTwist(int move, StepMode mode, const StepSizes& steps, const Vec3& pivot_cam) {
  const bool fine = mode == StepMode::kFine;
  const double sign = move % 2 == 0 ? 1.0 : -1.0;
  Vec3 axis = Vec3::Zero();
  axis[(move % 6) / 2] = sign;
  Vec6 xi = Vec6::Zero();
  if (move < 6) {
    xi.head<3>() = axis * (fine ? steps.fine_mm : steps.coarse_mm);
  } else {
    xi.tail<3>() = axis * ((fine ? steps.fine_deg : steps.coarse_deg) * M_PI / 180.0);
    xi = TwistAboutPivot(xi, pivot_cam);
  }
  return xi;
}

Mat4 ApplyMove(const Mat4& cam_from_model, int move, StepMode mode, const StepSizes& steps,
               const Vec3& pivot_model, Pivot pivot) {
  const Vec3 pivot_cam = pivot == Pivot::kCamera
                             ? Vec3::Zero()
                             : Vec3(cam_from_model.topLeftCorner<3, 3>() * pivot_model +
                                    cam_from_model.topRightCorner<3, 1>());
  return Orthonormalize(Mat4(Se3Exp(MoveTwist(move, mode, steps, pivot_cam)) * cam_from_model));
}

Mat4 NearPose(const Mat4& cam_from_model, const Vec3& centroid_model, double deg, double mm,
              std::mt19937_64& rng) {
  std::normal_distribution<double> n01;
  std::uniform_real_distribution<double> u01;
  auto direction = [&] {
    Vec3 d(n01(rng), n01(rng), n01(rng));
    return d.norm() > 1e-12 ? Vec3(d.normalized()) : Vec3::UnitX();
  };
  Vec6 xi;
  xi.tail<3>() = direction() * (u01(rng) * deg * M_PI / 180.0);
  xi.head<3>() = direction() * (u01(rng) * mm);
  return MoveAboutPivot(cam_from_model, xi, centroid_model);
}

}  // namespace lapreg
