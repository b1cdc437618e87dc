#include "lapreg/model/labelled.h"

#include <Eigen/Eigenvalues>
#include <map>
#include <set>
#include <sstream>

#include "lapreg/model/mesh_io.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"

namespace fs = std::filesystem;

namespace lapreg {
namespace {

std::vector<std::vector<long long>> ReadIntegerLines(const fs::path& path, int per_line) {
  std::istringstream in(ReadFileOrFail(path));
  std::vector<std::vector<long long>> rows;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream ls(line);
    std::vector<long long> row;
    long long v;
    while (ls >> v) row.push_back(v);
    ls.clear();
    std::string rest;
    if ((ls >> rest) || int(row.size()) != per_line)
      FailInput(path, "line " + std::to_string(line_no) + ": expected " + std::to_string(per_line) +
                          " integer(s)");
    rows.push_back(std::move(row));
  }
  return rows;
}

using EdgeKey = std::pair<int, int>;
EdgeKey Key(int a, int b) { return {std::min(a, b), std::max(a, b)}; }

}  // namespace

LabelledMesh ReadLabelledMesh(const fs::path& obj, const fs::path& edges, const fs::path& seg) {
  LabelledMesh out;
  out.mesh = ReadMesh(obj);
  const auto edge_rows = ReadIntegerLines(edges, 2);
  const auto label_rows = ReadIntegerLines(seg, 1);
  if (edge_rows.size() != label_rows.size())
    FailInput(seg, std::to_string(label_rows.size()) + " labels for " +
                       std::to_string(edge_rows.size()) + " edges in " + edges.string());
  std::set<EdgeKey> mesh_edges;
  for (const auto& f : out.mesh.faces)
    for (int k = 0; k < 3; ++k) mesh_edges.insert(Key(f[k], f[(k + 1) % 3]));
  const long long nv = (long long)out.mesh.vertices.size();
  for (size_t i = 0; i < edge_rows.size(); ++i) {
    const long long a = edge_rows[i][0], b = edge_rows[i][1];
    if (a < 0 || b < 0 || a >= nv || b >= nv)
      FailInput(edges, "edge " + std::to_string(i) + " names vertex out of range 0.." +
                           std::to_string(nv - 1));
    const long long label = label_rows[i][0];
    if (label < 1 || label > 3)
      FailInput(seg, "line " + std::to_string(i + 1) + ": label " + std::to_string(label) +
                         " is not 1, 2 or 3");
    if (label != kBackground && !mesh_edges.count(Key(int(a), int(b))))
      FailInput(edges, "edge " + std::to_string(i) + " (" + std::to_string(a) + " " +
                           std::to_string(b) + ") is not an edge of " + obj.string());
    out.edges.push_back({int(a), int(b)});
    out.labels.push_back(int(label));
  }
  for (const auto& [label, name] :
       {std::pair{kLigamentEdge, "2 (ligament)"}, std::pair{kRidgeEdge, "3 (ridge)"}})
    if (std::find(out.labels.begin(), out.labels.end(), label) == out.labels.end())
      FailInput(seg, std::string("no edge labelled ") + name);
  return out;
}

LandmarkParts SplitLandmarks(const LabelledMesh& lm, const std::string& what) {
  const TriMesh& mesh = lm.mesh;
  std::map<EdgeKey, std::vector<int>> edge_faces;
  for (int f = 0; f < int(mesh.faces.size()); ++f)
    for (int k = 0; k < 3; ++k)
      edge_faces[Key(mesh.faces[f][k], mesh.faces[f][(k + 1) % 3])].push_back(f);

  std::vector<int> ligament_vertices, ridge_vertices;
  std::vector<size_t> ridge_edges;
  for (size_t i = 0; i < lm.edges.size(); ++i) {
    if (lm.labels[i] == kLigamentEdge)
      ligament_vertices.insert(ligament_vertices.end(), {lm.edges[i][0], lm.edges[i][1]});
    if (lm.labels[i] == kRidgeEdge) {
      ridge_edges.push_back(i);
      ridge_vertices.insert(ridge_vertices.end(), {lm.edges[i][0], lm.edges[i][1]});
    }
  }
  if (ligament_vertices.empty()) FailInput(what, "no edge labelled as ligament");
  if (ridge_vertices.empty()) FailInput(what, "no edge labelled as ridge");

  LandmarkParts parts;
  // Split point: the ridge vertex nearest to the ligament.
  double best = std::numeric_limits<double>::infinity();
  for (int r : ridge_vertices)
    for (int l : ligament_vertices) {
      const double d = (mesh.vertices[r] - mesh.vertices[l]).squaredNorm();
      if (d < best) best = d, parts.ridge_split_point = mesh.vertices[r];
    }
  // Principal axis of the ridge.
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int r : ridge_vertices) mean += mesh.vertices[r].cast<double>();
  mean /= double(ridge_vertices.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (int r : ridge_vertices) {
    const Eigen::Vector3d d = mesh.vertices[r].cast<double>() - mean;
    cov += d * d.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  const Eigen::Vector3f axis = eig.eigenvectors().col(2).cast<float>();
  auto side = [&](const Eigen::Vector3f& p) { return (p - parts.ridge_split_point).dot(axis); };
  long long positive = 0;
  for (const auto& v : mesh.vertices) positive += side(v) > 0 ? 1 : -1;
  const float right_sign = positive >= 0 ? 1.0f : -1.0f;

  std::set<int> lig_faces, right_faces, left_faces;
  for (size_t i = 0; i < lm.edges.size(); ++i) {
    if (lm.labels[i] == kBackground) continue;
    const auto& faces = edge_faces[Key(lm.edges[i][0], lm.edges[i][1])];
    if (lm.labels[i] == kLigamentEdge) {
      lig_faces.insert(faces.begin(), faces.end());
    } else {
      const Eigen::Vector3f mid =
          0.5f * (mesh.vertices[lm.edges[i][0]] + mesh.vertices[lm.edges[i][1]]);
      auto& target = side(mid) * right_sign > 0 ? right_faces : left_faces;
      target.insert(faces.begin(), faces.end());
    }
  }
  if (right_faces.empty() || left_faces.empty())
    FailInput(what,
              "the ridge lies wholly on one side of the ligament; cannot split it into "
              "right and left");
  parts.ligament = Submesh(mesh, {lig_faces.begin(), lig_faces.end()});
  parts.ridge_right = Submesh(mesh, {right_faces.begin(), right_faces.end()});
  parts.ridge_left = Submesh(mesh, {left_faces.begin(), left_faces.end()});
  return parts;
}

}  // namespace lapreg
