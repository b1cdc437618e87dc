#include "lapreg/model/deformation.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>

#include "lapreg/util/errors.h"

namespace lapreg {

void DeformationConfig::Validate() const {
  if (!(magnitude >= 0 && magnitude <= 0.5))
    FailInput("--deform-magnitude", "must lie in [0, 0.5]");
  if (bumps < 1 || bumps > 64) FailInput("--deform-bumps", "must lie in 1..64");
  if (!(sigma >= 0.02 && sigma <= 2)) FailInput("--deform-sigma", "must lie in [0.02, 2]");
  if (!(spread >= 0 && spread <= 2)) FailInput("--deform-spread", "must lie in [0, 2]");
}

namespace {

struct Field {
  std::vector<Vec3> centres, amplitudes;
  double sigma = 1;
  Vec3 operator()(const Vec3& x) const {
    Vec3 u = Vec3::Zero();
    for (size_t k = 0; k < centres.size(); ++k)
      u += amplitudes[k] * std::exp(-(x - centres[k]).squaredNorm() / (2 * sigma * sigma));
    return u;
  }
  // A bound on the operator norm of u's Jacobian.
  double GradientBound() const {
    double s = 0;
    for (const Vec3& a : amplitudes) s += a.norm();
    return s / (sigma * std::sqrt(std::exp(1.0)));
  }
};

void UpdateBounds(Patient& p) {
  for (Component& c : p.components) {
    if (c.num_vertices == 0) continue;
    Eigen::Vector3f lo = p.mesh.vertices[c.first_vertex], hi = lo;
    for (int i = c.first_vertex; i < c.first_vertex + c.num_vertices; ++i) {
      lo = lo.cwiseMin(p.mesh.vertices[i]);
      hi = hi.cwiseMax(p.mesh.vertices[i]);
    }
    c.bounds_min = lo, c.bounds_max = hi;
  }
}

}  // namespace

DeformedPatient DeformPatient(const Patient& patient, const DeformationConfig& config,
                              uint64_t seed) {
  config.Validate();
  const std::vector<Eigen::Vector3f> liver = patient.LiverVertices();
  if (liver.empty()) throw std::invalid_argument("DeformPatient: the patient has no liver");
  DeformedPatient out{patient, 0};
  if (config.magnitude == 0) return out;

  const Component& liver_part = patient.components[kLiver];
  const double side = double((liver_part.bounds_max - liver_part.bounds_min).maxCoeff());
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<size_t> pick(0, liver.size() - 1);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  auto random_vector = [&] { return Vec3(normal(rng), normal(rng), normal(rng)); };

  Field field;
  field.sigma = config.sigma * side;
  const Vec3 anchor = liver[pick(rng)].cast<double>();
  for (int k = 0; k < config.bumps; ++k) {
    field.centres.push_back(anchor + config.spread * side * random_vector());
    field.amplitudes.push_back(random_vector().normalized() * (0.5 + 0.5 * uniform(rng)));
  }
  // Scale to the drawn largest displacement, then within the one-to-one bound.
  double largest = 0;
  for (const auto& v : liver) largest = std::max(largest, field(v.cast<double>()).norm());
  const double wanted = config.magnitude * side * (0.5 + 0.5 * uniform(rng));
  double scale = largest > 0 ? wanted / largest : 0;
  for (Vec3& a : field.amplitudes) a *= scale;
  if (const double g = field.GradientBound(); g > 0.5)
    for (Vec3& a : field.amplitudes) a *= 0.5 / g;

  Patient& p = out.patient;
  for (auto& v : p.mesh.vertices) v += field(v.cast<double>()).cast<float>();
  if (p.tumour)
    for (auto& v : p.tumour->vertices) v += field(v.cast<double>()).cast<float>();

  // Undo the rigid part: the deformed liver's best rigid fit onto the original.
  const Component& lc = p.components[kLiver];
  Eigen::Matrix3Xd src(3, lc.num_vertices), dst(3, lc.num_vertices);
  for (int i = 0; i < lc.num_vertices; ++i) {
    src.col(i) = p.mesh.vertices[lc.first_vertex + i].cast<double>();
    dst.col(i) = liver[i].cast<double>();
  }
  const Mat4 fit = Eigen::umeyama(src, dst, false);
  auto apply = [&](Eigen::Vector3f& v) {
    v = (fit.topLeftCorner<3, 3>() * v.cast<double>() + fit.topRightCorner<3, 1>()).cast<float>();
  };
  for (auto& v : p.mesh.vertices) apply(v);
  if (p.tumour)
    for (auto& v : p.tumour->vertices) apply(v);
  UpdateBounds(p);
  for (int i = 0; i < lc.num_vertices; ++i)
    out.max_displacement_mm = std::max(
        out.max_displacement_mm, double((p.mesh.vertices[lc.first_vertex + i] - liver[i]).norm()));
  return out;
}

}  // namespace lapreg
