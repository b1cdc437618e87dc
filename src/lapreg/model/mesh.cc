#include "lapreg/model/mesh.h"

#include <algorithm>

namespace lapreg {

Eigen::Vector3f TriMesh::BoundsMin() const {
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::max());
  for (const auto& v : vertices) lo = lo.cwiseMin(v);
  return lo;
}

Eigen::Vector3f TriMesh::BoundsMax() const {
  Eigen::Vector3f hi = Eigen::Vector3f::Constant(std::numeric_limits<float>::lowest());
  for (const auto& v : vertices) hi = hi.cwiseMax(v);
  return hi;
}

Eigen::Vector3d TriMesh::Centroid() const {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& v : vertices) c += v.cast<double>();
  return vertices.empty() ? c : Eigen::Vector3d(c / double(vertices.size()));
}

void TriMesh::Append(const TriMesh& other) {
  const int offset = int(vertices.size());
  vertices.insert(vertices.end(), other.vertices.begin(), other.vertices.end());
  for (const auto& f : other.faces) faces.push_back(f.array() + offset);
  dropped_degenerate += other.dropped_degenerate;
}

int DropDegenerateFaces(TriMesh& mesh) {
  const size_t before = mesh.faces.size();
  const int n = int(mesh.vertices.size());
  auto degenerate = [&](const Eigen::Vector3i& f) {
    if (f.minCoeff() < 0 || f.maxCoeff() >= n) return true;
    if (f[0] == f[1] || f[1] == f[2] || f[0] == f[2]) return true;
    const Eigen::Vector3d a = mesh.vertices[f[0]].cast<double>();
    const Eigen::Vector3d e1 = mesh.vertices[f[1]].cast<double>() - a;
    const Eigen::Vector3d e2 = mesh.vertices[f[2]].cast<double>() - a;
    // Relative test: area negligible against the edge lengths.
    return e1.cross(e2).norm() <= 1e-12 * (e1.squaredNorm() + e2.squaredNorm());
  };
  mesh.faces.erase(std::remove_if(mesh.faces.begin(), mesh.faces.end(), degenerate),
                   mesh.faces.end());
  const int dropped = int(before - mesh.faces.size());
  mesh.dropped_degenerate += dropped;
  return dropped;
}

}  // namespace lapreg

namespace lapreg {
TriMesh Submesh(const TriMesh& mesh, const std::vector<int>& face_ids) {
  TriMesh out;
  std::vector<int> remap(mesh.vertices.size(), -1);
  for (int f : face_ids) {
    Eigen::Vector3i face;
    for (int k = 0; k < 3; ++k) {
      int& r = remap[mesh.faces[f][k]];
      if (r < 0) {
        r = int(out.vertices.size());
        out.vertices.push_back(mesh.vertices[mesh.faces[f][k]]);
      }
      face[k] = r;
    }
    out.faces.push_back(face);
  }
  return out;
}
}  // namespace lapreg
