#include "lapreg/optim/cmaes_registration.h"

#include <cmath>
#include <stdexcept>

#include "lapreg/env/moves.h"
#include "lapreg/util/errors.h"

namespace lapreg {
namespace {

Mat4 PoseAt(const Eigen::VectorXd& x, const Mat4& start, const Vec3& pivot_model,
            const CmaesRegistrationConfig& c) {
  Vec6 xi;
  xi.head<3>() = x.head<3>() * c.sigma_mm;
  xi.tail<3>() = x.tail<3>() * (c.sigma_deg * M_PI / 180.0);
  return MoveAboutPivot(start, xi, pivot_model);
}

}  // namespace

Renderer CmaesRenderer(const Patient& patient, const CmaesRegistrationConfig& config) {
  if (config.size < 8 || config.size > 1024) FailInput("--cmaes-size", "must lie in 8..1024");
  return Renderer(patient, ObservationSettings::Square(config.size));
}

CmaesRegistration RegisterCmaes(const Renderer& renderer, const Vec3& pivot_model,
                                const Mat4& start, const std::vector<float>& target,
                                const std::vector<uint8_t>& visibility,
                                const CmaesRegistrationConfig& config) {
  const int H = renderer.height(), W = renderer.width();
  const size_t obs_size = size_t(kNumChannels) * H * W;
  if (target.size() != obs_size) throw std::invalid_argument("RegisterCmaes: target size");
  if (!visibility.empty() && visibility.size() != size_t(H) * W)
    throw std::invalid_argument("RegisterCmaes: visibility size");
  if (!(config.sigma_mm > 0) || !(config.sigma_deg > 0))
    FailInput("--cmaes-sigma", "step sizes must be > 0");
  if (config.max_renders < 1) FailInput("--cmaes-renders", "must be >= 1");

  const AlignmentTarget aligned(target.data(), H, W, config.alignment);
  std::vector<float> renders;
  const BatchCost cost = [&](const std::vector<Eigen::VectorXd>& xs) {
    std::vector<Mat4> poses;
    for (const auto& x : xs) poses.push_back(PoseAt(x, start, pivot_model, config));
    renders.resize(poses.size() * obs_size);
    renderer.Observe(poses, renders.data(), visibility.empty() ? nullptr : visibility.data());
    std::vector<double> f(xs.size());
#pragma omp parallel for schedule(dynamic)
    for (int k = 0; k < int(xs.size()); ++k)
      f[k] = aligned.Compare(renders.data() + k * obs_size).cost;
    return f;
  };
  CmaesConfig cc;
  cc.population = config.population;
  cc.sigma = 1.0;
  cc.max_evaluations = config.max_renders;
  cc.tol_sigma = config.tol_step;
  cc.seed = config.seed;
  const CmaesResult r = MinimiseCmaes(cost, Eigen::VectorXd::Zero(6), cc);
  CmaesRegistration out;
  out.cam_from_model = PoseAt(r.best, start, pivot_model, config);
  out.cost = r.best_cost;
  out.renders = r.evaluations;
  out.generations = r.generations;
  for (const auto& [evaluations, x] : r.improvements)
    out.improvements.push_back({evaluations, PoseAt(x, start, pivot_model, config)});
  return out;
}

}  // namespace lapreg
