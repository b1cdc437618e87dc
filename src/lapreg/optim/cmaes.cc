#include "lapreg/optim/cmaes.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <stdexcept>

namespace lapreg {

CmaesResult MinimiseCmaes(const BatchCost& cost, const Eigen::VectorXd& start,
                          const CmaesConfig& config) {
  using Eigen::MatrixXd;
  using Eigen::VectorXd;
  const int n = int(start.size());
  if (n < 1) throw std::invalid_argument("MinimiseCmaes: empty start");
  if (!(config.sigma > 0)) throw std::invalid_argument("MinimiseCmaes: sigma must be > 0");
  const int lambda =
      config.population > 0 ? config.population : 4 + int(std::floor(3 * std::log(double(n))));
  if (lambda < 2) throw std::invalid_argument("MinimiseCmaes: population must be >= 2");
  const int mu = lambda / 2;

  // Strategy parameters (Hansen 2016, Table 1, positive weights only).
  VectorXd w(mu);
  for (int i = 0; i < mu; ++i) w[i] = std::log((lambda + 1) / 2.0) - std::log(i + 1.0);
  w /= w.sum();
  const double mueff = 1.0 / w.squaredNorm();
  const double cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n);
  const double cs = (mueff + 2) / (n + mueff + 5);
  const double c1 = 2 / ((n + 1.3) * (n + 1.3) + mueff);
  const double cmu = std::min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) * (n + 2) + mueff));
  const double damps = 1 + 2 * std::max(0.0, std::sqrt((mueff - 1) / (n + 1)) - 1) + cs;
  const double chi_n = std::sqrt(double(n)) * (1 - 1.0 / (4 * n) + 1.0 / (21.0 * n * n));
  const int history = 10 + int(std::ceil(30.0 * n / lambda));

  VectorXd mean = start, pc = VectorXd::Zero(n), ps = VectorXd::Zero(n);
  MatrixXd C = MatrixXd::Identity(n, n), B = MatrixXd::Identity(n, n);
  VectorXd D = VectorXd::Ones(n);  // square roots of C's eigenvalues
  double sigma = config.sigma;
  std::mt19937_64 rng(config.seed);
  std::normal_distribution<double> normal;

  // The start is evaluated too, so that the result is never worse than it.
  CmaesResult r;
  r.best = start;
  const std::vector<double> f0 = cost({start});
  if (f0.size() != 1) throw std::logic_error("MinimiseCmaes: cost returned a wrong count");
  r.best_cost = std::isnan(f0[0]) ? INFINITY : f0[0];
  r.evaluations = 1;
  r.improvements.push_back({r.evaluations, start});
  std::vector<double> recent_best;
  std::vector<VectorXd> x(lambda), y(lambda);
  std::vector<int> order(lambda);
  while (r.evaluations + lambda <= config.max_evaluations) {
    for (int k = 0; k < lambda; ++k) {
      VectorXd z(n);
      for (int j = 0; j < n; ++j) z[j] = normal(rng);
      y[k] = B * D.cwiseProduct(z);
      x[k] = mean + sigma * y[k];
    }
    const std::vector<double> f = cost(x);
    if (int(f.size()) != lambda)
      throw std::logic_error("MinimiseCmaes: cost returned a wrong count");
    r.evaluations += lambda;
    ++r.generations;
    std::iota(order.begin(), order.end(), 0);
    // NaN costs sort last.
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
      return std::isnan(f[b]) ? !std::isnan(f[a]) : f[a] < f[b];
    });
    if (f[order[0]] < r.best_cost) {
      r.best_cost = f[order[0]], r.best = x[order[0]];
      r.improvements.push_back({r.evaluations, r.best});
    }

    VectorXd y_w = VectorXd::Zero(n);
    for (int i = 0; i < mu; ++i) y_w += w[i] * y[order[i]];
    mean += sigma * y_w;
    const VectorXd c_inv_half_y = B * (B.transpose() * y_w).cwiseQuotient(D);
    ps = (1 - cs) * ps + std::sqrt(cs * (2 - cs) * mueff) * c_inv_half_y;
    const double ps_norm = ps.norm();
    const bool hsig = ps_norm / std::sqrt(1 - std::pow(1 - cs, 2.0 * r.generations)) <
                      (1.4 + 2.0 / (n + 1)) * chi_n;
    pc = (1 - cc) * pc + (hsig ? std::sqrt(cc * (2 - cc) * mueff) : 0.0) * y_w;
    MatrixXd rank_mu = MatrixXd::Zero(n, n);
    for (int i = 0; i < mu; ++i) rank_mu += w[i] * y[order[i]] * y[order[i]].transpose();
    C = (1 - c1 - cmu) * C + c1 * (pc * pc.transpose() + (hsig ? 0.0 : cc * (2 - cc)) * C) +
        cmu * rank_mu;
    sigma *= std::exp((cs / damps) * (ps_norm / chi_n - 1));

    C = 0.5 * (C + C.transpose());
    Eigen::SelfAdjointEigenSolver<MatrixXd> eig(C);
    B = eig.eigenvectors();
    D = eig.eigenvalues().cwiseMax(1e-20).cwiseSqrt();

    recent_best.push_back(f[order[0]]);
    if (sigma * D.maxCoeff() < config.tol_sigma) {
      r.stop = CmaesResult::Stop::kSigma;
      break;
    }
    if (int(recent_best.size()) >= history) {
      const auto [lo, hi] = std::minmax_element(recent_best.end() - history, recent_best.end());
      if (*hi - *lo < config.tol_cost) {
        r.stop = CmaesResult::Stop::kCost;
        break;
      }
    }
  }
  return r;
}

}  // namespace lapreg
