// CMA-ES (covariance matrix adaptation evolution strategy, Hansen's (mu/mu_w, lambda) form with
// rank-one and rank-mu updates and cumulative step-size adaptation), minimising a cost over R^n.
// The cost is evaluated a generation at a time, so that a caller renders all candidates of a
// generation in one batch.
//
// Parameters follow Hansen, "The CMA Evolution Strategy: A Tutorial" (2016), Table 1; only the
// population size, the initial step size and the stopping rules are settings.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <functional>
#include <utility>
#include <vector>

namespace lapreg {

struct CmaesConfig {
  int population = 0;          // lambda; 0 = 4 + floor(3 ln n)
  double sigma = 1.0;          // initial step size, in the caller's units
  int max_evaluations = 3000;  // the start's evaluation included; no generation is cut short
  double tol_sigma = 1e-3;     // stop when sigma times the largest axis of C falls below this
  double tol_cost = 1e-4;      // stop when the best costs of the last 10 + 30 n / lambda
                               // generations lie within this of each other
  uint64_t seed = 0;
};

struct CmaesResult {
  Eigen::VectorXd best;  // the best point evaluated, the start included
  double best_cost = 0;
  // Each time the best improved: (evaluations by then, the best point); the start first.
  std::vector<std::pair<int, Eigen::VectorXd>> improvements;
  int evaluations = 0;
  int generations = 0;
  enum class Stop { kMaxEvaluations, kSigma, kCost } stop = Stop::kMaxEvaluations;
};

/// Costs of a generation's points (each of size n), in order.
using BatchCost = std::function<std::vector<double>(const std::vector<Eigen::VectorXd>&)>;

/// Minimises `cost` from `start`. Deterministic for a seed.
CmaesResult MinimiseCmaes(const BatchCost& cost, const Eigen::VectorXd& start,
                          const CmaesConfig& config);

}  // namespace lapreg
