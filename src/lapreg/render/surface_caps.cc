#include "lapreg/render/surface_caps.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_map>

namespace lapreg {
namespace {

using V3 = Eigen::Vector3d;

uint64_t EdgeKey(int a, int b) {
  return uint64_t(uint32_t(std::min(a, b))) << 32 | uint32_t(std::max(a, b));
}

// Whether segment p-q passes through the interior of triangle (a, b, c) (Moller-Trumbore, with
// a margin so that touching at a shared point or edge does not count).
bool SegmentCrosses(const V3& p, const V3& q, const V3& a, const V3& b, const V3& c) {
  constexpr double kMargin = 1e-9;
  const V3 d = q - p, e1 = b - a, e2 = c - a;
  const V3 h = d.cross(e2);
  const double det = e1.dot(h);
  if (std::abs(det) <= 1e-12 * d.norm() * e1.norm() * e2.norm()) return false;  // parallel
  const V3 s = p - a;
  const double u = s.dot(h) / det;
  if (u <= kMargin || u >= 1 - kMargin) return false;
  const V3 r = s.cross(e1);
  const double v = d.dot(r) / det;
  if (v <= kMargin || u + v >= 1 - kMargin) return false;
  const double t = e2.dot(r) / det;
  return t > kMargin && t < 1 - kMargin;
}

bool TrianglesCross(const V3 t[3], const V3 o[3]) {
  for (int k = 0; k < 3; ++k)
    if (SegmentCrosses(t[k], t[(k + 1) % 3], o[0], o[1], o[2]) ||
        SegmentCrosses(o[k], o[(k + 1) % 3], t[0], t[1], t[2]))
      return true;
  return false;
}

double Area(const V3& a, const V3& b, const V3& c) { return 0.5 * (b - a).cross(c - a).norm(); }

// The least-area triangulation of a simple loop of vertices (dynamic programming over its
// diagonals), wound against the loop: its triangles traverse the loop's edges the other way.
// A diagonal may not be an edge of the mesh already (`is_edge`); false when none is left.
template <class IsEdge>
bool CapLoop(const std::vector<int>& loop, const std::vector<V3>& pos, IsEdge is_edge,
             std::vector<Eigen::Vector3i>* caps) {
  const int n = int(loop.size());
  auto at = [n](int i, int j) { return size_t(i) * n + j; };
  std::vector<char> chord(size_t(n) * n);  // whether i-j may be a cap edge
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j)
      chord[at(i, j)] = j == i + 1 || (i == 0 && j == n - 1) || !is_edge(loop[i], loop[j]);
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> best(size_t(n) * n, 0.0);
  std::vector<int> split(size_t(n) * n, -1);
  for (int len = 2; len < n; ++len)
    for (int i = 0; i + len < n; ++i) {
      const int j = i + len;
      double& b = best[at(i, j)];
      b = inf;
      if (!chord[at(i, j)]) continue;
      for (int k = i + 1; k < j; ++k) {
        if (!chord[at(i, k)] || !chord[at(k, j)]) continue;
        const double a =
            best[at(i, k)] + best[at(k, j)] + Area(pos[loop[i]], pos[loop[k]], pos[loop[j]]);
        if (a < b) b = a, split[at(i, j)] = k;
      }
    }
  if (!(best[at(0, n - 1)] < inf)) return false;
  std::vector<std::pair<int, int>> todo = {{0, n - 1}};
  while (!todo.empty()) {
    const auto [i, j] = todo.back();
    todo.pop_back();
    if (j - i < 2) continue;
    const int k = split[at(i, j)];
    caps->emplace_back(loop[j], loop[k], loop[i]);
    todo.push_back({i, k});
    todo.push_back({k, j});
  }
  return true;
}

// Whether every directed edge of `faces` occurs once, and its reverse once.
bool Closed(const std::vector<Eigen::Vector3i>& faces) {
  std::unordered_map<uint64_t, int> directed;
  for (const auto& t : faces)
    for (int k = 0; k < 3; ++k)
      ++directed[uint64_t(uint32_t(t[k])) << 32 | uint32_t(t[(k + 1) % 3])];
  for (const auto& [e, n] : directed) {
    const auto rev = directed.find(e << 32 | e >> 32);
    if (n != 1 || rev == directed.end() || rev->second != 1) return false;
  }
  return true;
}

// One group's faces: which are sound, and the caps that close them; sign 0 when the group may
// not be culled.
struct GroupCaps {
  std::vector<char> sound;  // by index into the group's faces
  std::vector<Eigen::Vector3i> caps;
  int8_t sign = 0;
};

// Where a cap crosses the surface, the loop's neighbourhood is tangled (the holes of segmented
// meshes sit among folded faces): the faces at the loop become unsound and the wider hole is
// capped again, a few times at most.
constexpr int kMaxGrowth = 8;

GroupCaps CapGroup(const TriMesh& mesh, const std::vector<int>& faces, double max_cap_share) {
  GroupCaps g;
  std::vector<V3> pos(mesh.vertices.size());
  for (size_t v = 0; v < pos.size(); ++v) pos[v] = mesh.vertices[v].cast<double>();
  // Each undirected edge: how many faces use it, and which way the first two do.
  struct Use {
    int n = 0;
    int face[2] = {-1, -1};
    bool forward[2] = {false, false};
  };
  std::unordered_map<uint64_t, Use> edges;
  edges.reserve(faces.size() * 2);
  for (size_t i = 0; i < faces.size(); ++i) {
    const Eigen::Vector3i& t = mesh.faces[faces[i]];
    for (int k = 0; k < 3; ++k) {
      const int a = t[k], b = t[(k + 1) % 3];
      Use& u = edges[EdgeKey(a, b)];
      if (u.n < 2) u.face[u.n] = int(i), u.forward[u.n] = a < b;
      ++u.n;
    }
  }
  // Sound: each edge shared with one other face the other way round, or with none.
  g.sound.assign(faces.size(), 1);
  for (size_t i = 0; i < faces.size(); ++i) {
    const Eigen::Vector3i& t = mesh.faces[faces[i]];
    for (int k = 0; k < 3; ++k) {
      const Use& u = edges[EdgeKey(t[k], t[(k + 1) % 3])];
      const bool border = u.n == 1, shared = u.n == 2 && u.forward[0] != u.forward[1];
      if (t[k] == t[(k + 1) % 3] || !(border || shared)) g.sound[i] = 0;
    }
  }
  std::vector<std::vector<int>> faces_at(mesh.vertices.size());
  for (size_t i = 0; i < faces.size(); ++i)
    for (int k = 0; k < 3; ++k) faces_at[mesh.faces[faces[i]][k]].push_back(int(i));
  for (int growth = 0; growth <= kMaxGrowth; ++growth) {
    // The holes: directed edges of sound faces without a sound other face. At every vertex as
    // many leave as arrive, so following them closes loops; a loop is cut where it meets
    // itself, so that each is simple.
    std::unordered_multimap<int, int> out;
    double sound_area = 0;
    for (size_t i = 0; i < faces.size(); ++i) {
      if (!g.sound[i]) continue;
      const Eigen::Vector3i& t = mesh.faces[faces[i]];
      sound_area += Area(pos[t[0]], pos[t[1]], pos[t[2]]);
      for (int k = 0; k < 3; ++k) {
        const Use& u = edges[EdgeKey(t[k], t[(k + 1) % 3])];
        const int other = u.face[0] == int(i) ? u.face[1] : u.face[0];
        if (u.n == 1 || !g.sound[other]) out.emplace(t[k], t[(k + 1) % 3]);
      }
    }
    if (sound_area == 0) return g;
    std::vector<std::vector<int>> loops;
    while (!out.empty()) {
      std::vector<int> path = {out.begin()->first};
      std::unordered_map<int, int> at = {{path[0], 0}};
      while (!path.empty()) {
        const auto it = out.find(path.back());
        if (it == out.end()) return g;  // cannot happen for sound faces; refuse rather than guess
        const int w = it->second;
        out.erase(it);
        const auto seen = at.find(w);
        if (seen == at.end()) {
          at[w] = int(path.size());
          path.push_back(w);
          continue;
        }
        loops.emplace_back(path.begin() + seen->second, path.end());
        if (loops.back().size() < 3) return g;  // cannot happen either
        for (size_t k = seen->second + 1; k < path.size(); ++k) at.erase(path[k]);
        path.resize(seen->second + 1);
        if (seen->second == 0 && out.find(w) == out.end()) path.clear();
      }
    }
    g.caps.clear();
    std::vector<int> loop_of;
    std::vector<char> tangled(loops.size(), 0);
    double cap_area = 0;
    auto is_edge = [&](int a, int b) { return edges.count(EdgeKey(a, b)) > 0; };
    for (size_t l = 0; l < loops.size(); ++l) {
      const size_t before = g.caps.size();
      tangled[l] = !CapLoop(loops[l], pos, is_edge, &g.caps);
      loop_of.resize(g.caps.size(), int(l));
      for (size_t c = before; c < g.caps.size(); ++c)
        cap_area += Area(pos[g.caps[c][0]], pos[g.caps[c][1]], pos[g.caps[c][2]]);
    }
    if (cap_area > max_cap_share * sound_area) return g;
    // A cap must not cross a sound face or a cap of another loop (bounding boxes first).
    for (size_t c = 0; c < g.caps.size(); ++c) {
      const Eigen::Vector3i& cap = g.caps[c];
      const V3 t[3] = {pos[cap[0]], pos[cap[1]], pos[cap[2]]};
      const V3 lo = t[0].cwiseMin(t[1]).cwiseMin(t[2]), hi = t[0].cwiseMax(t[1]).cwiseMax(t[2]);
      auto crosses = [&](const Eigen::Vector3i& f) {
        if ((f.array() == cap[0] || f.array() == cap[1] || f.array() == cap[2]).any()) return false;
        const V3 o[3] = {pos[f[0]], pos[f[1]], pos[f[2]]};
        const V3 olo = o[0].cwiseMin(o[1]).cwiseMin(o[2]);
        const V3 ohi = o[0].cwiseMax(o[1]).cwiseMax(o[2]);
        if ((olo.array() > hi.array()).any() || (ohi.array() < lo.array()).any()) return false;
        return TrianglesCross(t, o);
      };
      for (size_t i = 0; i < faces.size() && !tangled[loop_of[c]]; ++i)
        if (g.sound[i] && crosses(mesh.faces[faces[i]])) tangled[loop_of[c]] = 1;
      for (size_t o = 0; o < g.caps.size() && !tangled[loop_of[c]]; ++o)
        if (loop_of[o] != loop_of[c] && crosses(g.caps[o])) tangled[loop_of[c]] = 1;
    }
    if (std::count(tangled.begin(), tangled.end(), 1) == 0) {
      std::vector<Eigen::Vector3i> surface = g.caps;
      for (size_t i = 0; i < faces.size(); ++i)
        if (g.sound[i]) surface.push_back(mesh.faces[faces[i]]);
      if (!Closed(surface)) return g;  // by construction it is; the culling rests on it
      // The enclosed volume's sign: outward or inward winding.
      double volume = 0;
      for (const auto& t : surface) volume += pos[t[0]].dot(pos[t[1]].cross(pos[t[2]]));
      if (std::abs(volume) > 1e-6 * std::pow(sound_area, 1.5)) g.sign = volume > 0 ? 1 : -1;
      return g;
    }
    for (size_t l = 0; l < loops.size(); ++l)
      if (tangled[l])
        for (int v : loops[l])
          for (int i : faces_at[v]) g.sound[i] = 0;
  }
  return g;
}

}  // namespace

SurfaceCaps CapSurfaces(const TriMesh& mesh, const std::vector<uint8_t>& face_group,
                        double max_cap_share) {
  const int num_groups =
      face_group.empty() ? 1 : 1 + *std::max_element(face_group.begin(), face_group.end());
  std::vector<std::vector<int>> members(num_groups);
  for (size_t f = 0; f < mesh.faces.size(); ++f)
    members[face_group.empty() ? 0 : face_group[f]].push_back(int(f));
  SurfaceCaps s;
  s.face_cull.assign(mesh.faces.size(), 0);
  for (int gi = 0; gi < num_groups; ++gi) {
    if (members[gi].empty()) continue;
    const GroupCaps g = CapGroup(mesh, members[gi], max_cap_share);
    if (g.sign == 0) continue;
    for (size_t i = 0; i < members[gi].size(); ++i)
      if (g.sound[i]) s.face_cull[members[gi][i]] = g.sign;
    s.faces.insert(s.faces.end(), g.caps.begin(), g.caps.end());
    s.group.insert(s.group.end(), g.caps.size(), uint8_t(gi));
    s.cull.insert(s.cull.end(), g.caps.size(), g.sign);
  }
  return s;
}

}  // namespace lapreg
