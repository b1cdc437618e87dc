// Liver meshes with landmark labels on their edges (the TSMCN / MeshGraphCNN format of
// ../shared/data/livers: NAME.obj, NAME.edges with one "i j" vertex pair a line, NAME.eseg with
// one label a line: 1 background, 2 falciform ligament, 3 anterior ridge) and their conversion
// into lapreg's parts.
//
// Landmark parts are strips of the liver's own faces: every face that has a labelled edge as
// one of its sides. They coincide with the liver there; the renderer gives them priority.
//
// Ridge split rule: the anterior ridge comes as one label; it is split at the ridge vertex
// nearest to the ligament (the ligament meets the ridge at the umbilical notch). The plane
// through that vertex, normal to the ridge's principal axis (PCA of its vertices), divides the
// ridge's edges into two sides by their midpoints; the side on which more of the liver's vertices
// lie is the larger lobe, whose ridge is the right ridge.
#pragma once

#include <array>
#include <filesystem>
#include <vector>

#include "lapreg/model/mesh.h"

namespace lapreg {

enum EdgeLabel : int { kBackground = 1, kLigamentEdge = 2, kRidgeEdge = 3 };

struct LabelledMesh {
  TriMesh mesh;
  std::vector<std::array<int, 2>> edges;  // vertex pairs
  std::vector<int> labels;                // one EdgeLabel per edge
};

/// Reads the three files; InputError naming the file for a count mismatch, an index out of
/// range, an unknown label, a pair that is not an edge of the mesh, or a missing landmark.
LabelledMesh ReadLabelledMesh(const std::filesystem::path& obj, const std::filesystem::path& edges,
                              const std::filesystem::path& seg);

struct LandmarkParts {
  TriMesh ligament, ridge_right, ridge_left;
  Eigen::Vector3f ridge_split_point = Eigen::Vector3f::Zero();
};

/// Builds the strips and splits the ridge as described above. `what` names the input in
/// errors (a landmark with no faces).
LandmarkParts SplitLandmarks(const LabelledMesh& labelled, const std::string& what);

}  // namespace lapreg
