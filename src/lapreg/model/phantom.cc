#include "lapreg/model/phantom.h"

#include <cmath>
#include <queue>
#include <random>
#include <set>

#include "lapreg/model/shapes.h"

namespace lapreg {
namespace {

struct Shape {
  double sx = 200, sy = 150,
         sz = 128;            // extent of the base ellipsoid, mm (~200x150x100 after shaping)
  double ligament_u = -0.25;  // ligament plane in sphere coordinates (u = p.x)
  double left_taper = 0.45;   // thickness lost towards the left lobe's tip
  double groove_mm = 4.0;     // depth of the ligament's notch
  Eigen::Vector3d tumour_param{0.25, 0.15, 0.0};
  double tumour_radius = 12.0;
};

double SmoothStep(double t) {
  t = std::clamp(t, 0.0, 1.0);
  return t * t * (3 - 2 * t);
}

// Sphere point p (|p| <= 1) to the liver's model frame.
Eigen::Vector3d MapToLiver(const Shape& s, const Eigen::Vector3d& p) {
  const double x = 0.5 * s.sx * p.x();
  const double y = 0.5 * s.sy * p.y();
  // Thick superiorly, a thin blade at the inferior border (the anterior ridge).
  double thickness = 0.5 * s.sz * (0.3 + 0.7 * SmoothStep((p.y() + 1.0) / 2.0));
  if (p.x() < s.ligament_u)
    thickness *= 1.0 - s.left_taper * SmoothStep((s.ligament_u - p.x()) / (1.0 + s.ligament_u));
  double z = thickness * p.z();
  z += 0.3 * s.sz * std::pow(std::max(0.0, -p.y()), 2.0);  // the inferior border lies anterior
  if (p.z() > 0) {
    const double d = (p.x() - s.ligament_u) / 0.05;
    z -= s.groove_mm * std::exp(-d * d) * p.z();
  }
  return {x, y, z};
}

// Shortest edge path from vertex `from` to `to` where an edge's cost is its length on the unit
// sphere times (1 + penalty(midpoint)): a path that hugs the curve where penalty vanishes.
template <typename Penalty>
std::vector<int> CurvePath(const std::vector<Eigen::Vector3d>& unit,
                           const std::vector<std::vector<int>>& adjacency, int from, int to,
                           Penalty penalty) {
  std::vector<double> dist(unit.size(), std::numeric_limits<double>::infinity());
  std::vector<int> prev(unit.size(), -1);
  using Item = std::pair<double, int>;
  std::priority_queue<Item, std::vector<Item>, std::greater<>> queue;
  dist[from] = 0;
  queue.push({0, from});
  while (!queue.empty()) {
    const auto [d, v] = queue.top();
    queue.pop();
    if (v == to) break;
    if (d > dist[v]) continue;
    for (int w : adjacency[v]) {
      const double c =
          (unit[v] - unit[w]).norm() * (1.0 + penalty(0.5 * (unit[v] + unit[w]).normalized()));
      if (d + c < dist[w]) {
        dist[w] = d + c;
        prev[w] = v;
        queue.push({d + c, w});
      }
    }
  }
  std::vector<int> path;
  for (int v = to; v >= 0; v = prev[v]) path.push_back(v);
  std::reverse(path.begin(), path.end());
  return path;
}

int Nearest(const std::vector<Eigen::Vector3d>& unit, const Eigen::Vector3d& target) {
  int best = 0;
  for (int i = 1; i < int(unit.size()); ++i)
    if ((unit[i] - target).squaredNorm() < (unit[best] - target).squaredNorm()) best = i;
  return best;
}

}  // namespace

Phantom MakePhantom(uint64_t seed) {
  Shape s;
  if (seed != 0) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    s.sx *= 1 + 0.05 * u(rng);
    s.sy *= 1 + 0.05 * u(rng);
    s.sz *= 1 + 0.05 * u(rng);
    s.ligament_u += 0.05 * u(rng);
    s.tumour_param += 0.1 * Eigen::Vector3d(u(rng), u(rng), 0.5 * u(rng));
  }
  const TriMesh sphere = MakeIcosphere(Eigen::Vector3f::Zero(), 1.0f, 4);  // 5120 faces
  std::vector<Eigen::Vector3d> unit;
  for (const auto& v : sphere.vertices) unit.push_back(v.cast<double>());

  Phantom ph;
  TriMesh& liver = ph.liver.mesh;
  liver.faces = sphere.faces;
  for (const auto& p : unit) liver.vertices.push_back(MapToLiver(s, p).cast<float>());

  std::set<std::pair<int, int>> edge_set;
  for (const auto& f : liver.faces)
    for (int k = 0; k < 3; ++k) edge_set.insert(std::minmax(f[k], f[(k + 1) % 3]));
  std::vector<std::vector<int>> adjacency(unit.size());
  for (const auto& [a, b] : edge_set) {
    adjacency[a].push_back(b);
    adjacency[b].push_back(a);
  }
  // Ridge: the inferior border, the half great circle z = 0, y < 0, between the lobes' tips.
  const int ridge_a = Nearest(unit, Eigen::Vector3d(-0.92, -0.39, 0));
  const int ridge_b = Nearest(unit, Eigen::Vector3d(0.92, -0.39, 0));
  const auto ridge = CurvePath(unit, adjacency, ridge_a, ridge_b, [](const Eigen::Vector3d& m) {
    return m.y() > 0 ? 1e3 : 200.0 * std::abs(m.z());
  });
  // Ligament: from the ridge over the anterior surface along the plane x = ligament_u.
  const double lu = s.ligament_u;
  const int lig_a = Nearest(unit, Eigen::Vector3d(lu, -std::sqrt(1 - lu * lu), 0));
  const int lig_b = Nearest(unit, Eigen::Vector3d(lu, 0.55, std::sqrt(1 - lu * lu - 0.3025)));
  const auto ligament = CurvePath(unit, adjacency, lig_a, lig_b, [&](const Eigen::Vector3d& m) {
    return m.z() < -0.02 ? 1e3 : 200.0 * std::abs(m.x() - lu);
  });
  std::set<std::pair<int, int>> ridge_edges, lig_edges;
  for (size_t i = 0; i + 1 < ridge.size(); ++i)
    ridge_edges.insert(std::minmax(ridge[i], ridge[i + 1]));
  for (size_t i = 0; i + 1 < ligament.size(); ++i)
    lig_edges.insert(std::minmax(ligament[i], ligament[i + 1]));
  for (const auto& e : edge_set) {
    ph.liver.edges.push_back({e.first, e.second});
    ph.liver.labels.push_back(lig_edges.count(e)     ? kLigamentEdge
                              : ridge_edges.count(e) ? kRidgeEdge
                                                     : kBackground);
  }

  // Bottom: the posterior-inferior surface.
  std::vector<int> bottom_faces;
  for (int f = 0; f < int(sphere.faces.size()); ++f) {
    const Eigen::Vector3d c =
        (unit[sphere.faces[f][0]] + unit[sphere.faces[f][1]] + unit[sphere.faces[f][2]]) / 3.0;
    if (c.z() < -0.25 && c.y() < 0.3) bottom_faces.push_back(f);
  }
  ph.bottom = Submesh(liver, bottom_faces);
  ph.tumour = MakeIcosphere(MapToLiver(s, s.tumour_param).cast<float>(), float(s.tumour_radius), 2);
  return ph;
}

}  // namespace lapreg
