// The greedy expert: the move and step mode that most reduce the pose error m from a state, for
// tests (do actions and reward agree?), imitation and evaluation. It sees the true poses.
#pragma once

#include "lapreg/env/moves.h"

namespace lapreg {

struct OracleChoice {
  int move = 0;
  StepMode mode = StepMode::kCoarse;
  double m = 0;           // m after the move
  bool improves = false;  // whether any move reduces m
};

/// Tries all 24 (move, mode) pairs; m costs O(1) each through the liver's point moments.
OracleChoice GreedyOracle(const Mat4& cam_from_model, const Mat4& target_cam_from_model,
                          const PointMoments& liver, const StepSizes& steps,
                          const Vec3& pivot_model, Pivot pivot);

}  // namespace lapreg
