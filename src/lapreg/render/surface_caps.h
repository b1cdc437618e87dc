// Which faces the rasteriser may cull, and the caps that make culling exact on surfaces with
// small defects.
//
// For a camera outside a closed, consistently wound surface that does not cut itself, the
// nearest hit of every ray on it is a front face, so its back faces can be skipped. Segmented
// livers are seldom closed: 107 of the 190 of ../shared/data have a few holes of three to ten
// edges and a few folded faces (an edge traversed twice the same way). Per group of faces (a
// part: the liver, one landmark) this finds the sound faces (each edge shared with exactly one
// other face, the other way round, or with none), traces the loops of the holes, and of those
// that the other faces leave, and closes each with its least-area triangulation. Where a cap
// crosses the surface (the holes of segmented meshes sit among folded faces), the faces around
// the hole are taken out and the wider hole is capped again. The sound faces and the caps
// form a closed surface; the rasteriser culls the sound back faces except where a front cap is
// at least as near as the nearest drawn fragment, that is where the camera may see through a
// hole (rasterizer.h). Faces that are not sound are never culled.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "lapreg/model/mesh.h"

namespace lapreg {

struct SurfaceCaps {
  std::vector<int8_t> face_cull;       // [F] as RasterMesh::face_cull
  std::vector<Eigen::Vector3i> faces;  // [C] cap triangles on the mesh's vertices
  std::vector<uint8_t> group;          // [C] the group each cap closes
  std::vector<int8_t> cull;            // [C] as face_cull, for the caps
};

/// Per group of `face_group` (empty: one group), the faces that may be culled and the caps
/// that close their surface. A group is culled only where that is safe and pays: it has sound
/// faces, the caps' area is at most `max_cap_share` of theirs (an open sheet or strip would
/// need a cap as large as itself), the closed surface encloses a volume (whose sign tells
/// outward from inward winding), and no cap crosses a sound face or another hole's cap.
SurfaceCaps CapSurfaces(const TriMesh& mesh, const std::vector<uint8_t>& face_group = {},
                        double max_cap_share = 0.05);

}  // namespace lapreg
