// Rewards (paper Eq. 3 and 4, and its code).
#pragma once

namespace lapreg {

struct RewardConfig {
  double improve = 1.0;         // step reward when m decreases
  double worsen = -1.1;         // when m increases (and for an undone move that emptied the view)
  double beta = 100.0;          // scale of the final bonus
  double epsilon = 1e-6;        // mm^2, keeps the bonus finite when m0 = 0
  double success_bonus = 50.0;  // added at the end of a successful episode
};

/// Eq. 3: +improve if m_new < m_prev, worsen if m_new > m_prev, 0 otherwise.
inline double StepReward(double m_prev, double m_new, const RewardConfig& r) {
  return m_new < m_prev ? r.improve : (m_new > m_prev ? r.worsen : 0.0);
}

/// Eq. 4 plus the success bonus: beta * max(0, (m0 - mT) / (m0 + eps)) (+ success_bonus).
inline double FinalReward(double m0, double mT, bool success, const RewardConfig& r) {
  const double gain = (m0 - mT) / (m0 + r.epsilon);
  return r.beta * (gain > 0 ? gain : 0.0) + (success ? r.success_bonus : 0.0);
}

}  // namespace lapreg
