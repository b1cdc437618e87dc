// The agent's discrete actions (paper, Action space): 12 moves, +-x, +-y, +-z, +-rx, +-ry, +-rz,
// each in a coarse or a fine step. A move is a twist xi in the camera frame applied through the
// SE(3) exponential: cam_from_model <- Exp(xi) * cam_from_model, so "+x" moves the model right in
// the image (the camera left). Defaults from the paper's code: coarse 10 mm / 5 deg, fine
// 2 mm / 1 deg.
//
// Rotations pivot about the liver's centroid (in the camera frame) by default: a rotation about
// the camera centre swings the liver across the image (5 deg at 180 mm moves it by 16 mm, about
// 10 px at 128 px) and mixes rotation with translation, where one about the liver turns it in
// place. BENCHMARKS.md has the greedy oracle's success with either pivot.
#pragma once

#include <cstdint>
#include <random>

#include "lapreg/geometry/se3.h"

namespace lapreg {

inline constexpr int kNumMoves = 12;
enum class StepMode : uint8_t { kCoarse = 0, kFine = 1 };
enum class Pivot : uint8_t { kLiverCentroid = 0, kCamera = 1 };

struct StepSizes {
  double coarse_mm = 10.0;  // translation of a coarse step
  double coarse_deg = 5.0;  // rotation of a coarse step
  double fine_mm = 2.0;     // translation of a fine step
  double fine_deg = 1.0;    // rotation of a fine step
};

/// "+x", "-x", ..., "-rz".
const char* MoveName(int move);

/// The camera-frame twist of `move`: moves 0-5 translate along +-x, +-y, +-z; moves 6-11 rotate
/// about +-x, +-y, +-z through `pivot_cam` (v = -omega x pivot).
Vec6 MoveTwist(int move, StepMode mode, const StepSizes& steps, const Vec3& pivot_cam);

/// A twist whose rotation `xi_pivot.tail<3>()` turns about `pivot_cam` instead of the camera
/// centre: v = xi_pivot.head<3>() - omega x pivot_cam.
Vec6 TwistAboutPivot(const Vec6& xi_pivot, const Vec3& pivot_cam);

/// Exp(TwistAboutPivot(xi_pivot, pivot)) * cam_from_model with the pivot at `pivot_model` seen
/// from `cam_from_model`: the continuous form of the liver-pivot moves (pre-training's near
/// pairs, the CMA-ES baseline's search space).
Mat4 MoveAboutPivot(const Mat4& cam_from_model, const Vec6& xi_pivot, const Vec3& pivot_model);

/// `cam_from_model` moved by a random rotation about `centroid_model` of up to `deg` and a random
/// translation of up to `mm`, both of uniform size in a uniform direction (pre-training's near
/// pairs, a tracker's perturbed starts).
Mat4 NearPose(const Mat4& cam_from_model, const Vec3& centroid_model, double deg, double mm,
              std::mt19937_64& rng);

/// Exp(MoveTwist(...)) * cam_from_model, with the pivot at `pivot_model` (the liver's centroid,
/// model frame) seen from the current pose, or at the camera centre.
Mat4 ApplyMove(const Mat4& cam_from_model, int move, StepMode mode, const StepSizes& steps,
               const Vec3& pivot_model, Pivot pivot);

}  // namespace lapreg
