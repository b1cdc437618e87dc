#include "lapreg/render/surface_caps.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <random>

#include "lapreg/geometry/se3.h"
#include "lapreg/model/labelled.h"
#include "lapreg/model/shapes.h"
#include "lapreg/render/raster_testing.h"
#include "lapreg/render/rasterizer.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

// A sphere with the faces removed whose centres lie within `degrees` of +z and of -x, and its
// face nearest -z wound the other way: two holes (one where the cones overlap) and a fold.
struct Defective {
  TriMesh mesh;
  int flipped = -1;
  explicit Defective(float degrees) {
    const TriMesh sphere = MakeIcosphere({0, 0, 0}, 40.f, 4);
    mesh.vertices = sphere.vertices;
    const float c = std::cos(degrees * float(M_PI) / 180);
    float lowest = 0;
    for (const auto& f : sphere.faces) {
      const Eigen::Vector3f m =
          (sphere.vertices[f[0]] + sphere.vertices[f[1]] + sphere.vertices[f[2]]).normalized();
      if (m.z() >= c || -m.x() >= c) continue;
      if (m.z() < lowest) lowest = m.z(), flipped = int(mesh.faces.size());
      mesh.faces.push_back(f);
    }
    std::swap(mesh.faces[flipped][1], mesh.faces[flipped][2]);
  }
};

// Every directed edge of the culled faces and the caps once, and its reverse once.
void ExpectClosed(const TriMesh& mesh, const SurfaceCaps& caps) {
  std::map<std::pair<int, int>, int> directed;
  auto add = [&](const Eigen::Vector3i& t) {
    for (int k = 0; k < 3; ++k) ++directed[{t[k], t[(k + 1) % 3]}];
  };
  for (size_t f = 0; f < mesh.faces.size(); ++f)
    if (caps.face_cull[f] != 0) add(mesh.faces[f]);
  for (const auto& t : caps.faces) add(t);
  ASSERT_FALSE(directed.empty());
  for (const auto& [e, n] : directed) {
    EXPECT_EQ(n, 1);
    const auto rev = directed.find({e.second, e.first});
    ASSERT_NE(rev, directed.end()) << e.first << " -> " << e.second;
    EXPECT_EQ(rev->second, 1);
  }
}

// Directions from the origin to the caps' centres, and how many lie within 20 degrees of `axis`.
std::vector<Eigen::Vector3f> CapDirections(const TriMesh& mesh, const SurfaceCaps& s) {
  std::vector<Eigen::Vector3f> d;
  for (const auto& t : s.faces)
    d.push_back((mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]]).normalized());
  return d;
}
int Toward(const std::vector<Eigen::Vector3f>& directions, const Eigen::Vector3f& axis) {
  return int(std::count_if(directions.begin(), directions.end(), [&](const Eigen::Vector3f& d) {
    return d.dot(axis) > std::cos(20 * M_PI / 180);
  }));
}

TEST(SurfaceCaps, ClosedSurfacesNeedNoCapsAndTheirWindingGivesTheSign) {
  TriMesh sphere = MakeIcosphere({0, 0, 0}, 40.f, 2);
  SurfaceCaps s = CapSurfaces(sphere);
  EXPECT_TRUE(s.faces.empty());
  EXPECT_EQ(std::count(s.face_cull.begin(), s.face_cull.end(), 1), int(sphere.faces.size()));
  for (auto& f : sphere.faces) std::swap(f[1], f[2]);
  s = CapSurfaces(sphere);
  EXPECT_EQ(std::count(s.face_cull.begin(), s.face_cull.end(), -1), int(sphere.faces.size()));
}

TEST(SurfaceCaps, HolesAreCappedAndFoldedFacesNeverCulled) {
  const Defective d(12.f);
  const TriMesh& mesh = d.mesh;
  const SurfaceCaps s = CapSurfaces(mesh);
  // The flipped face and its three neighbours share a folded edge: not sound.
  EXPECT_EQ(std::count(s.face_cull.begin(), s.face_cull.end(), 0), 4);
  EXPECT_EQ(s.face_cull[d.flipped], 0);
  EXPECT_EQ(std::count(s.face_cull.begin(), s.face_cull.end(), 1), int(mesh.faces.size()) - 4);
  // Two holes and the fold's, each capped on its own, outward.
  EXPECT_EQ(std::count(s.cull.begin(), s.cull.end(), 1), int(s.faces.size()));
  ExpectClosed(mesh, s);
  const std::vector<Eigen::Vector3f> directions = CapDirections(mesh, s);
  EXPECT_EQ(Toward(directions, {0, 0, 1}) + Toward(directions, {-1, 0, 0}) +
                Toward(directions, {0, 0, -1}),
            int(s.faces.size()));
  EXPECT_GT(Toward(directions, {0, 0, 1}), 0);
  EXPECT_GT(Toward(directions, {-1, 0, 0}), 0);
  EXPECT_EQ(Toward(directions, {0, 0, -1}), 4);  // the fold: a hexagon
}

TEST(SurfaceCaps, SheetsAndLargeHolesAreNotCulled) {
  // An open sheet would need a cap as large as itself.
  const TriMesh sheet = MakeGrid({-10, -10, 0}, {20, 0, 0}, {0, 20, 0}, 4, 4);
  SurfaceCaps s = CapSurfaces(sheet);
  EXPECT_EQ(std::count(s.face_cull.begin(), s.face_cull.end(), 0), int(sheet.faces.size()));
  EXPECT_TRUE(s.faces.empty());
  // Cones of 70 degrees: one hole, larger than a hemisphere, too large a share to cap.
  const TriMesh bowl = Defective(70.f).mesh;
  s = CapSurfaces(bowl);
  EXPECT_EQ(std::count(s.face_cull.begin(), s.face_cull.end(), 0), int(bowl.faces.size()));
  EXPECT_TRUE(s.faces.empty());
  s = CapSurfaces(bowl, {}, 1.0);  // allowed: then capped and closed
  EXPECT_FALSE(s.faces.empty());
  ExpectClosed(bowl, s);
}

TEST(SurfaceCaps, GroupsAreCappedOnTheirOwnAndCapsMayNotCrossTheSurface) {
  TriMesh scene = Defective(12.f).mesh;
  const size_t first = scene.faces.size();
  scene.Append(MakeGrid({-5, -5, 60}, {10, 0, 0}, {0, 10, 0}, 2, 2));
  std::vector<uint8_t> group(scene.faces.size(), 0);
  std::fill(group.begin() + first, group.end(), 1);
  const SurfaceCaps s = CapSurfaces(scene, group);
  EXPECT_FALSE(s.faces.empty());
  EXPECT_EQ(std::count(s.group.begin(), s.group.end(), 0), int(s.faces.size()));
  EXPECT_EQ(s.face_cull.back(), 0);
  // A small closed sphere in the same group through the +z hole: its cap would cut it.
  TriMesh cut = Defective(12.f).mesh;
  cut.Append(MakeIcosphere({0, 0, 39.f}, 3.f, 2));
  const SurfaceCaps c = CapSurfaces(cut);
  EXPECT_TRUE(c.faces.empty());
  EXPECT_EQ(std::count(c.face_cull.begin(), c.face_cull.end(), 0), int(cut.faces.size()));
}

TEST(SurfaceCaps, CullingThroughHolesChangesNothing) {
  const RasterMesh m = RasterMesh::From(Defective(15.f).mesh);
  ASSERT_GT(m.num_caps(), 0);
  RasterSettings on;
  on.height = on.width = 96;
  RasterSettings off = on;
  off.backface_culling = false;
  Intrinsics k;
  k.width = k.height = 96;
  k.fx = k.fy = 90;
  k.cx = k.cy = 47.5;
  // Half the cameras look into the +z hole, the others from anywhere.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Mat4> poses;
  for (int i = 0; i < 12; ++i) {
    const Vec3 dir = i % 2 ? Vec3(u(rng), u(rng), u(rng)).normalized()
                           : Vec3(0.2 * u(rng), 0.2 * u(rng), 1).normalized();
    poses.push_back(LookAt(dir * (110 + 50 * u(rng)), Vec3(5 * u(rng), 5 * u(rng), 0),
                           Vec3(u(rng), 1, u(rng)).normalized()));
  }
  const Fragments a = Rasterize(m, k, poses, on), b = Rasterize(m, k, poses, off);
  size_t differ = 0;
  for (size_t i = 0; i < a.pix_to_face.size(); ++i) differ += a.pix_to_face[i] != b.pix_to_face[i];
  EXPECT_EQ(differ, 0u);
  EXPECT_EQ(a.zbuf, b.zbuf);
  EXPECT_GT(ExpectEqualsDefinition(m, k, poses, on), 0.2);
  // Without its caps the culled sphere shows nothing through the holes: those pixels are many.
  RasterMesh uncapped = m;
  uncapped.cap_faces.clear();
  uncapped.cap_priority.clear();
  uncapped.cap_cull.clear();
  const Fragments c = Rasterize(uncapped, k, poses, on);
  size_t through = 0;
  for (size_t i = 0; i < a.pix_to_face.size(); ++i) through += a.pix_to_face[i] != c.pix_to_face[i];
  EXPECT_GT(through, 500u);
}

TEST(SurfaceCaps, MostFacesOfTheSegmentedLiversAreCulled) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  // Every fourth of the 190 livers, most of them open and folded in places.
  std::vector<std::filesystem::path> objs;
  for (const auto& e : std::filesystem::directory_iterator(data / "livers" / "obj"))
    objs.push_back(e.path());
  std::sort(objs.begin(), objs.end());
  int livers = 0, mostly_culled = 0, capped = 0;
  for (size_t i = 0; i < objs.size(); i += 4) {
    const std::string name = objs[i].stem().string();
    const auto file = [&](const char* dir, const char* ext) {
      return data / "livers" / dir / (name + ext);
    };
    const TriMesh mesh =
        ReadLabelledMesh(objs[i], file("edges", ".edges"), file("seg", ".eseg")).mesh;
    const SurfaceCaps s = CapSurfaces(mesh);
    const auto culled =
        std::count_if(s.face_cull.begin(), s.face_cull.end(), [](int8_t c) { return c != 0; });
    ++livers;
    mostly_culled += culled > 0.9 * double(mesh.faces.size());
    capped += !s.faces.empty();
    if (culled > 0) ExpectClosed(mesh, s);
  }
  ASSERT_GE(livers, 40);
  EXPECT_GE(mostly_culled, livers * 9 / 10);
  EXPECT_GE(capped, livers / 3);
}

}  // namespace
}  // namespace lapreg
