// The optimisation baseline (issue 7; the paper's "CMA-ES Hausdorff optimization", its
// ref. [17]): CMA-ES over the six degrees of freedom of the camera pose, minimising the
// image-space alignment cost (render/alignment.h: 1 - Dice of the liver masks plus the robust
// symmetric chamfer distances of the landmarks) between renders and the target. No network, no
// training. optim/frame_search.h runs it coarse to fine from many starts for real frames.
//
// Search space: a twist about the liver's centroid applied to the start pose (env/moves.h,
// MoveAboutPivot), translation in units of `sigma_mm` and rotation in units of `sigma_deg`, so
// that CMA-ES starts with a step size of 1 in both.
#pragma once

#include <cstdint>
#include <utility>
#include <vector>

#include "lapreg/geometry/se3.h"
#include "lapreg/model/patient.h"
#include "lapreg/optim/cmaes.h"
#include "lapreg/render/alignment.h"
#include "lapreg/render/observation.h"

namespace lapreg {

struct CmaesRegistrationConfig {
  int size = 128;          // px of the compared renders (square, the target's size)
  double sigma_mm = 20;    // initial step size of the translation
  double sigma_deg = 10;   // initial step size of the rotation
  int max_renders = 3000;  // evaluations of the cost at most
  int population = 0;      // CMA-ES lambda; 0 = its default (9 for six dimensions)
  double tol_step = 0.01;  // stop when the step size falls below this (in the units above)
  uint64_t seed = 0;
  AlignmentSettings alignment;  // the cost; a real frame's comes with its target
};

struct CmaesRegistration {
  Mat4 cam_from_model;
  double cost = 0;  // alignment cost at the result
  int renders = 0;
  int generations = 0;
  // The best pose each time it improved, with the renders spent by then; the start first. The
  // last entry within a budget B is what the same run given max_renders = B returns: the search
  // does not depend on its budget and no generation is cut short (optim/cmaes.h).
  std::vector<std::pair<int, Mat4>> improvements;
};

/// Registers from `start` to `target` ([6, H, W] at the renderer's size, observation.h), whose
/// invisible pixels (`visibility`: H*W bytes, 0 = hidden; empty = all visible) are hidden in
/// every render.
CmaesRegistration RegisterCmaes(const Renderer& renderer, const Vec3& pivot_model,
                                const Mat4& start, const std::vector<float>& target,
                                const std::vector<uint8_t>& visibility,
                                const CmaesRegistrationConfig& config);

/// A renderer of `patient` at config.size x config.size, for RegisterCmaes.
Renderer CmaesRenderer(const Patient& patient, const CmaesRegistrationConfig& config);

}  // namespace lapreg
