// Simple closed and flat surfaces for the phantom and for analytic render tests.
#pragma once

#include "lapreg/model/mesh.h"

namespace lapreg {

/// Icosphere: an icosahedron subdivided `subdivisions` times (20 * 4^s faces), outward winding.
TriMesh MakeIcosphere(const Eigen::Vector3f& centre, float radius, int subdivisions);

/// A planar grid of (nx x ny) quads, two triangles each, spanning `corner` to corner + u + v.
TriMesh MakeGrid(const Eigen::Vector3f& corner, const Eigen::Vector3f& u, const Eigen::Vector3f& v,
                 int nx, int ny);

}  // namespace lapreg
