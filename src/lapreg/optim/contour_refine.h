// Pose refinement by the image distances of the contours, Gauss-Newton: the local step of a
// tracker (eval/tracking.h), whose camera moved by a few pixels since the last frame. A render at
// the current pose gives each structure's visible pixels (the ligament; the ridge, both ridges as
// one where the target does not tell them apart; the liver's outline) and, through its depth
// buffer, the model point behind each. Those points are then moved by robust Gauss-Newton steps:
// each rendered point towards the nearest target pixel of its structure, and each target pixel
// pulls the rendered point nearest to it, so that both directions count as in the alignment cost
// (render/alignment.h), whose weights it takes; each direction is a mean over its pixels. A
// residual is the distance along the curve's normal at the pixel matched (point to line: a curve
// may slide along itself), the whole offset where the pixels there draw no line. Then the model
// is rendered again at the new pose, `renders` times at most.
//   Outline: the liver-mask pixels with a 4-neighbour in the image that is visible background: the
//            occluding contour, not the image border nor an instrument's edge. It stands for the
//            mask and the silhouette: it weighs mask_weight + silhouette_weight.
//   Robust:  Tukey's biweight of the residual's length, zero beyond `truncation` x the image
//            diagonal (the cost's truncation): a deformed lobe or a stray stroke pulls nothing.
//   Prior:   1/2 xi^T P xi of the motion xi from the start (see `stiffness`), so that the pose
//            stays put along the directions that the few contours of a frame leave free.
//   Steps:   about the liver's centroid (its translation apart from the rotation), Levenberg-
//            Marquardt damped, taken only where the robust sum plus the prior falls.
#pragma once

#include "lapreg/env/real_target.h"
#include "lapreg/geometry/se3.h"
#include "lapreg/render/alignment.h"
#include "lapreg/render/observation.h"

namespace lapreg {

struct ContourRefineConfig {
  int renders = 3;           // renders at most, each followed by up to `steps` steps
  int steps = 4;             // Gauss-Newton steps per render
  double truncation = 0.05;  // Tukey's scale, a share of the image diagonal
  double stop_px = 0.05;     // converged when a render's first step moves the points less (mean)
  // The motion prior's weight: the pose barely moves from the start along directions where the
  // contours' curvature is below about this share of its mean over the translations. Chosen
  // from 0, 0.01, 0.03 and 0.1 on rendered and deformed 100-frame sequences (BENCHMARKS.md,
  // "Video tracking"): without it, per-frame annotation noise moves weakly seen directions.
  double stiffness = 0.03;

  /// InputError naming the flag of a bad value.
  void Validate() const;
};

struct ContourRefinement {
  Mat4 cam_from_model;
  int renders = 0;  // rasterisations: two per render (the observation and the depth buffer)
  int steps = 0;    // Gauss-Newton steps taken
  // At the last linearisation (before the last step): the residuals within the image (both
  // directions, every structure) and their root mean square length, px.
  int points = 0;
  double rms_px = 0;
};

/// Refines `start` against `target` (at `renderer`'s size; its visibility hides the same pixels
/// of every render) with `weights`' structure weights and ridge merging. `pivot_model`: the point
/// the rotation steps turn about (the liver's centroid). Deterministic.
ContourRefinement RefineByContours(const Renderer& renderer, const Mat4& start,
                                   const RealTarget& target, const AlignmentSettings& weights,
                                   const Vec3& pivot_model, const ContourRefineConfig& config);

}  // namespace lapreg
