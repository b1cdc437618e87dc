// Triangle meshes as lapreg holds them: float vertices (mm) and int32 triangles, contiguous so
// that the rasterisers (CPU and CUDA) read them as flat arrays.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <vector>

namespace lapreg {

struct TriMesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector3i> faces;  // indices into vertices, any winding
  int dropped_degenerate = 0;          // faces removed on load (repeated or collinear vertices)

  Eigen::Vector3f BoundsMin() const;
  Eigen::Vector3f BoundsMax() const;
  Eigen::Vector3d Centroid() const;  // mean of the vertices
  /// Appends `other`, offsetting its indices.
  void Append(const TriMesh& other);
};

/// Drops faces with repeated indices or (near) zero area; returns how many were dropped.
int DropDegenerateFaces(TriMesh& mesh);

}  // namespace lapreg

namespace lapreg {
/// The faces `face_ids` of `mesh` with only the vertices they use, re-indexed in order.
TriMesh Submesh(const TriMesh& mesh, const std::vector<int>& face_ids);
}  // namespace lapreg
