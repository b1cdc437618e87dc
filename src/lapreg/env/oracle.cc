#include "lapreg/env/oracle.h"

namespace lapreg {

OracleChoice GreedyOracle(const Mat4& cur, const Mat4& tgt, const PointMoments& liver,
                          const StepSizes& steps, const Vec3& pivot_model, Pivot pivot) {
  const double m_now = PoseError(RelativePose(tgt, cur), liver);
  OracleChoice best;
  best.m = std::numeric_limits<double>::infinity();
  for (int mode = 0; mode < 2; ++mode)
    for (int move = 0; move < kNumMoves; ++move) {
      const Mat4 next = ApplyMove(cur, move, StepMode(mode), steps, pivot_model, pivot);
      const double m = PoseError(RelativePose(tgt, next), liver);
      if (m < best.m) best = {move, StepMode(mode), m, m < m_now};
    }
  return best;
}

}  // namespace lapreg
