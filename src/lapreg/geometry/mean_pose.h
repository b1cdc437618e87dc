// The mean of several poses of one rigid body, measured by where they put its points.
#pragma once

#include <vector>

#include "lapreg/geometry/se3.h"

namespace lapreg {

/// The rigid pose T minimising sum_i m(T, poses[i]), m being paper Eq. 2's mean squared distance
/// of the points: their images under T lie, in least squares, closest to their mean image under
/// the poses. In closed form through the points' moments: with A, b the mean of the poses'
/// rotations and translations and C the points' covariance, R is the nearest rotation to A C
/// and t = b + (A - R) mean. Independent of the model frame's origin, unlike averaging twists.
/// Throws std::invalid_argument for no poses.
Mat4 MeanPose(const std::vector<Mat4>& cam_from_model, const PointMoments& points);

}  // namespace lapreg
