#include "lapreg/render/rasterizer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#if defined(__SSE__)
#include <pmmintrin.h>
#endif

#include "lapreg/model/shapes.h"
#include "lapreg/render/raster_geometry.h"
#include "lapreg/render/raster_reference.h"
#include "lapreg/render/raster_testing.h"
#include "lapreg/render/rasterizer_cuda.h"
#include "lapreg/render/rasterizer_cuda_stages.h"
#include "lapreg/util/errors.h"

namespace lapreg {
namespace {

RasterSettings Settings128() {
  RasterSettings s;
  s.height = s.width = 128;
  return s;
}

Intrinsics Camera128() {
  Intrinsics k;
  k.width = k.height = 128;
  k.fx = k.fy = 100;
  k.cx = k.cy = 63.5;
  return k;
}

// `count` poses of an object at the origin: rotations up to `angle` rad per axis, lateral offsets
// up to 100 * angle mm, depths in [z_lo, z_hi] mm.
std::vector<Mat4> RandomPoses(int count, unsigned seed, double angle, double z_lo, double z_hi) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-angle, angle), z(z_lo, z_hi);
  std::vector<Mat4> poses;
  for (int i = 0; i < count; ++i)
    poses.push_back(
        Se3Exp((Vec6() << 100 * u(rng), 100 * u(rng), z(rng), u(rng), u(rng), u(rng)).finished()));
  return poses;
}

int Covered(const Fragments& f, int b = 0) {
  int n = 0;
  for (int i = 0; i < f.height * f.width; ++i) n += f.pix_to_face[b * f.height * f.width + i] >= 0;
  return n;
}

// A square facing the camera at depth d, spanning [-a, a]^2 in x and y.
TriMesh Square(float a, float d, int cells = 1) {
  return MakeGrid({-a, -a, d}, {2 * a, 0, 0}, {0, 2 * a, 0}, cells, cells);
}

TEST(Rasterizer, SquareAtKnownDepthHasExactPixelCountAndDepth) {
  // Projected edges at 63.5 +- 20.25: pixel centres 44..83, 40 per side.
  const Fragments f = Rasterize(RasterMesh::From(Square(20.25f, 100.f)), Camera128(),
                                {Mat4::Identity()}, Settings128());
  EXPECT_EQ(Covered(f), 40 * 40);
  for (int i = 0; i < 128 * 128; ++i)
    if (f.pix_to_face[i] >= 0) ASSERT_NEAR(f.zbuf[i], 100.f, 1e-3f);
  EXPECT_EQ(f.pix_to_face[f.Index(0, 43, 43)], -1);
  EXPECT_GE(f.pix_to_face[f.Index(0, 44, 44)], 0);
  EXPECT_EQ(f.zbuf[f.Index(0, 0, 0)], -1.f);
}

TEST(Rasterizer, SharedEdgesThroughPixelCentresLeaveNoGapsAndNoDoubleCoverage) {
  // A 7x5 grid whose vertices fall exactly on pixel centres: every pixel centre on an inner edge
  // or vertex must be covered by exactly one triangle.
  const Intrinsics k = Camera128();
  // Half-width a puts the grid's border at 63.5 +- a; with a = 31.5 (63 px) and 9 or 7 cells,
  // and a = 22.5 (45 px) with 9 cells, every grid line and diagonal vertex lies on pixel
  // centres; 7 cells of 45 px give off-centre lines for contrast.
  for (float a : {31.5f, 22.5f}) {
    for (int cells : {7, 9}) {
      const TriMesh grid = Square(a, 100.f, cells);
      const RasterMesh m = RasterMesh::From(grid);
      std::vector<int> count(128 * 128, 0);
      std::vector<raster::ScreenVert> sv;
      for (const auto& v : grid.vertices)
        sv.push_back(raster::Project(raster::CamVert{v.x(), v.y(), v.z()}, ToPinhole(k)));
      for (const auto& f : grid.faces) {
        raster::Triangle t;
        if (!raster::Setup(sv[f[0]], sv[f[1]], sv[f[2]], 128, 128, &t)) continue;
        for (int y = t.y0; y <= t.y1; ++y)
          for (int x = t.x0; x <= t.x1; ++x) {
            float iz;
            count[y * 128 + x] += raster::Sample(t, float(x), float(y), &iz);
          }
      }
      const float lo = 63.5f - a, hi = 63.5f + a;
      for (int y = 0; y < 128; ++y)
        for (int x = 0; x < 128; ++x) {
          const bool strictly_inside = x > lo && x < hi && y > lo && y < hi;
          if (strictly_inside) ASSERT_EQ(count[y * 128 + x], 1) << "pixel " << x << "," << y;
          ASSERT_LE(count[y * 128 + x], 1) << "pixel " << x << "," << y;
        }
      const Fragments frag = Rasterize(m, k, {Mat4::Identity()}, Settings128());
      int inside = 0;
      for (int y = 0; y < 128; ++y)
        for (int x = 0; x < 128; ++x) inside += (x > lo && x < hi && y > lo && y < hi);
      EXPECT_GE(Covered(frag), inside);
    }
  }
}

TEST(Rasterizer, SphereSilhouetteRadiusWithinOnePixel) {
  const float R = 30.f, d = 200.f;
  const TriMesh sphere = MakeIcosphere({0, 0, d}, R, 6);  // 81920 faces: polygonal error < 0.02%
  const Fragments f =
      Rasterize(RasterMesh::From(sphere), Camera128(), {Mat4::Identity()}, Settings128());
  const double r = 100.0 * R / std::sqrt(d * d - R * R);
  for (int y = 0; y < 128; ++y)
    for (int x = 0; x < 128; ++x) {
      const double rho = std::hypot(x - 63.5, y - 63.5);
      const bool covered = f.pix_to_face[f.Index(0, y, x)] >= 0;
      if (rho < r - 1.0) ASSERT_TRUE(covered) << x << "," << y;
      if (rho > r + 1.0) ASSERT_FALSE(covered) << x << "," << y;
    }
  // The nearest point of the sphere is on the axis at d - R.
  EXPECT_NEAR(f.zbuf[f.Index(0, 63, 63)], d - R, 0.2f);
}

TEST(Rasterizer, NearerOfTwoOverlappingSquaresWins) {
  TriMesh scene = Square(20.f, 150.f);
  const int far_faces = int(scene.faces.size());
  TriMesh near = MakeGrid({-5, -5, 100}, {30, 0, 0}, {0, 30, 0}, 1, 1);
  scene.Append(near);
  const Fragments f =
      Rasterize(RasterMesh::From(scene), Camera128(), {Mat4::Identity()}, Settings128());
  int near_px = 0, far_px = 0;
  for (int i = 0; i < 128 * 128; ++i) {
    if (f.pix_to_face[i] < 0) continue;
    if (f.pix_to_face[i] >= far_faces) {
      ++near_px;
      EXPECT_NEAR(f.zbuf[i], 100.f, 1e-3f);
    } else {
      ++far_px;
      EXPECT_NEAR(f.zbuf[i], 150.f, 1e-3f);
    }
  }
  // Near square: x, y in [-5, 25] at depth 100 -> pixels 59..88 (30 x 30).
  EXPECT_EQ(near_px, 30 * 30);
  EXPECT_GT(far_px, 0);
  EXPECT_GE(f.pix_to_face[f.Index(0, 70, 70)], far_faces);
}

TEST(Rasterizer, PoseBehindCameraRendersBackground) {
  Mat4 behind = Mat4::Identity();
  behind(2, 3) = -300;  // the square at z = 100 ends up at z = -200
  const Fragments f =
      Rasterize(RasterMesh::From(Square(20.f, 100.f)), Camera128(), {behind}, Settings128());
  EXPECT_EQ(Covered(f), 0);
}

TEST(Rasterizer, TriangleCrossingNearPlaneIsClippedAndMatchesReference) {
  TriMesh tri;
  tri.vertices = {{-40, -30, 80}, {50, -10, 120}, {0, 40, -60}};
  tri.faces = {{0, 1, 2}};
  RasterSettings s = Settings128();
  s.znear = 10.f;
  const RasterMesh m = RasterMesh::From(tri);
  const Fragments f = Rasterize(m, Camera128(), {Mat4::Identity()}, s);
  const Fragments ref = RasterizeReference(m, Camera128(), Mat4::Identity(), s);
  int agree = 0, covered = 0;
  for (int i = 0; i < 128 * 128; ++i) {
    agree += (f.pix_to_face[i] >= 0) == (ref.pix_to_face[i] >= 0);
    if (f.pix_to_face[i] >= 0) {
      ++covered;
      ASSERT_GE(f.zbuf[i], s.znear * (1 - 1e-5f));
      ASSERT_NEAR(f.zbuf[i], ref.zbuf[i], 1e-3f * ref.zbuf[i]);
    }
  }
  EXPECT_GT(covered, 1000);
  EXPECT_GE(agree, 128 * 128 - 128);  // differences only on the boundary
}

TEST(Rasterizer, CoincidentPartsResolveByPriorityNotOrder) {
  const TriMesh sq = Square(20.f, 100.f, 4);
  TriMesh scene = sq;
  scene.Append(sq);
  const int n = int(sq.faces.size());
  for (int high_first = 0; high_first < 2; ++high_first) {
    std::vector<uint8_t> prio(2 * n, 0);
    for (int i = 0; i < n; ++i) prio[high_first ? i : n + i] = 1;
    const Fragments f =
        Rasterize(RasterMesh::From(scene, prio), Camera128(), {Mat4::Identity()}, Settings128());
    for (int i = 0; i < 128 * 128; ++i) {
      if (f.pix_to_face[i] < 0) continue;
      ASSERT_EQ(prio[f.pix_to_face[i]], 1);
      ASSERT_NEAR(f.zbuf[i], 100.f, 1e-3f);  // the true depth, not the biased one
    }
  }
}

TEST(Rasterizer, BatchMatchesSingleImagesAndIsDeterministicAcrossThreads) {
  const TriMesh sphere = MakeIcosphere({0, 0, 0}, 40.f, 3);
  const RasterMesh m = RasterMesh::From(sphere);
  const std::vector<Mat4> poses = RandomPoses(9, 5, 0.3, 250, 250);
  RasterSettings one = Settings128(), two = Settings128();
  one.num_threads = 1;
  two.num_threads = 2;
  const Fragments a = Rasterize(m, Camera128(), poses, one);
  const Fragments b = Rasterize(m, Camera128(), poses, two);
  EXPECT_EQ(a.pix_to_face, b.pix_to_face);
  EXPECT_EQ(a.zbuf, b.zbuf);
  const Fragments single = Rasterize(m, Camera128(), {poses[4]}, one);
  EXPECT_TRUE(std::equal(single.pix_to_face.begin(), single.pix_to_face.end(),
                         a.pix_to_face.begin() + 4 * 128 * 128));
}

TEST(Rasterizer, TheModelFrameTestTurnsAwayMostBackFacesAndNoOtherFace) {
  const TriMesh sphere = MakeIcosphere({0, 0, 0}, 40.f, 4);
  const RasterMesh m = RasterMesh::From(sphere);
  const raster::Pinhole pin = ToPinhole(Camera128());
  const RasterSettings s = Settings128();
  int away = 0, culled = 0;
  for (const Mat4& pose : RandomPoses(8, 23, 0.4, 60, 300)) {
    float rows[12];
    ToPoseRows(pose, rows);
    const raster::AwayTest test = AwayTestFor(m, rows, s);
    ASSERT_TRUE(std::isfinite(test.margin));  // the sphere lies beyond znear
    const Vec3 eye = -pose.topLeftCorner<3, 3>().transpose() * pose.topRightCorner<3, 1>();
    for (int f = 0; f < m.num_faces(); ++f) {
      const bool turned = m.TurnedAway(f, test);
      raster::CamVert c[3];
      Vec3 v[3];
      for (int k = 0; k < 3; ++k) {
        v[k] = sphere.vertices[sphere.faces[f][k]].cast<double>();
        c[k] = raster::Transform(rows, float(v[k].x()), float(v[k].y()), float(v[k].z()));
      }
      const bool screen = raster::Culled(c, m.face_cull[f], s.znear, pin);
      culled += screen;
      away += turned;
      if (turned) {
        // Its view cosine, from the outward normal.
        const Vec3 n = (v[1] - v[0]).cross(v[2] - v[0]).normalized();
        EXPECT_LT(n.dot((eye - v[0]).normalized()), -0.99 * raster::kAwayCosine) << "face " << f;
        EXPECT_TRUE(screen) << "face " << f;
      }
    }
  }
  EXPECT_GT(away, 0.95 * culled);
  // Disabled without culling, where the ball reaches znear, and for a mirroring pose.
  float rows[12];
  ToPoseRows(RandomPoses(1, 1, 0.1, 40, 40)[0], rows);
  EXPECT_TRUE(std::isinf(AwayTestFor(m, rows, s).margin));
  ToPoseRows(RandomPoses(1, 1, 0.1, 200, 200)[0], rows);
  RasterSettings no_culling = s;
  no_culling.backface_culling = false;
  EXPECT_TRUE(std::isfinite(AwayTestFor(m, rows, s).margin));
  EXPECT_TRUE(std::isinf(AwayTestFor(m, rows, no_culling).margin));
  for (int c = 0; c < 4; ++c) rows[c] = -rows[c];
  EXPECT_TRUE(std::isinf(AwayTestFor(m, rows, s).margin));
}

TEST(Rasterizer, CodePathsEndWithThePlainOneAndUnknownNamesAreRefused) {
  const std::vector<std::string> paths = RasterCodePaths();
  ASSERT_FALSE(paths.empty());
  EXPECT_EQ(paths.back(), "plain");
  EXPECT_THROW(ForceRasterCodePath("sse9"), InputError);
  ForceRasterCodePath("plain");
  ForceRasterCodePath("");
}

TEST(Rasterizer, EqualsItsDefinitionBitForBitOnSoupsSliversAndCoincidentFaces) {
  // A soup of triangles of every size and shape in front of the camera, some through the near
  // plane, a third of them slivers, each drawn twice with another priority (coincident faces).
  std::mt19937 rng(17);
  std::uniform_real_distribution<float> u(-1, 1);
  TriMesh soup;
  std::vector<uint8_t> priority;
  for (int i = 0; i < 400; ++i) {
    const Vec3 centre(60 * u(rng), 60 * u(rng), 100 + 90 * u(rng));
    const float size = i % 4 == 0 ? 40.f : 4.f;
    const Vec3 a = centre + size * Vec3(u(rng), u(rng), u(rng));
    const Vec3 b = centre + size * Vec3(u(rng), u(rng), u(rng));
    Vec3 c = centre + size * Vec3(u(rng), u(rng), u(rng));
    if (i % 3 == 0) c = a + (b - a) * (0.5f + 0.5f * u(rng)) + 0.05f * Vec3(u(rng), u(rng), 0);
    for (int twin = 0; twin < 2; ++twin) {
      const int v = int(soup.vertices.size());
      soup.vertices.insert(soup.vertices.end(),
                           {a.cast<float>(), b.cast<float>(), c.cast<float>()});
      soup.faces.push_back({v, v + 1, v + 2});
      priority.push_back(uint8_t(rng() % 3));
    }
  }
  const RasterMesh m = RasterMesh::From(soup, priority);
  const std::vector<Mat4> poses = RandomPoses(6, 3, 0.3, -60, 40);
  for (int size : {37, 64, 128}) {
    RasterSettings s = Settings128();
    s.height = s.width = size;
    s.znear = 30.0f;
    Intrinsics k = Camera128().Scaled(size, size);
    EXPECT_GT(ExpectEqualsDefinition(m, k, poses, s), 0.2);
  }
  // Images narrower than a chunk of eight pixels, whose chunks reach into the next rows.
  for (const auto [h, w] : {std::pair{7, 3}, std::pair{9, 4}, std::pair{6, 5}}) {
    RasterSettings s = Settings128();
    s.height = h, s.width = w;
    s.znear = 30.0f;
    EXPECT_GT(ExpectEqualsDefinition(m, Camera128().Scaled(w, h), poses, s), 0.2);
  }
  // A closed sphere, culled, close enough that some poses clip it.
  const RasterMesh sphere = RasterMesh::From(MakeIcosphere({0, 0, 0}, 40.f, 4));
  EXPECT_GT(
      ExpectEqualsDefinition(sphere, Camera128(), RandomPoses(8, 11, 0.4, 40, 280), Settings128()),
      0.1);
}

TEST(RasterGeometry, EdgeCoversByOneThresholdIsTheOwnershipRule) {
  // w >= 0 on an owned edge, w > 0 on the other: at the floats where the two could differ
  // (signed zeros, the least denormals, NaN, infinities) and at random bit patterns.
  std::vector<float> w = {0.0f,
                          -0.0f,
                          0x1p-149f,
                          -0x1p-149f,
                          0x1p-148f,
                          -0x1p-148f,
                          std::numeric_limits<float>::min(),
                          -std::numeric_limits<float>::min(),
                          std::numeric_limits<float>::infinity(),
                          -std::numeric_limits<float>::infinity(),
                          std::numeric_limits<float>::quiet_NaN(),
                          1.0f,
                          -1.0f};
  std::mt19937 rng(5);
  for (int i = 0; i < 100000; ++i) {
    const uint32_t bits = uint32_t(rng());
    float f;
    std::memcpy(&f, &bits, sizeof f);
    w.push_back(f);
  }
  int owned_zero = 0;
  for (float x : w) {
    EXPECT_EQ(raster::EdgeCovers(x, true), x >= 0.0f) << x;
    EXPECT_EQ(raster::EdgeCovers(x, false), x > 0.0f) << x;
    owned_zero += raster::EdgeCovers(x, true) && x == 0.0f;
  }
  EXPECT_EQ(owned_zero, 2);  // +0 and -0 lie on an owned edge
}

#if defined(__SSE__)
TEST(Rasterizer, FragmentsDoNotDependOnTheCallersDenormalMode) {
  // Flush-to-zero and denormals-are-zero (as torch.set_flush_denormal sets them) would make the
  // least denormal that CoverThreshold compares with a zero, and pixels exactly on a shared
  // edge covered by neither triangle; the rasteriser runs with IEEE denormals whatever the
  // caller's mode, and gives the caller's mode back.
  // A grid whose edges run through pixel centres (as in the test of shared edges above).
  const RasterMesh m = RasterMesh::From(Square(31.5f, 100.f, 9));
  std::vector<Mat4> poses = RandomPoses(3, 2, 0.3, -20, 20);
  poses.push_back(Mat4::Identity());
  RasterSettings s = Settings128();
  s.num_threads = 1;  // the mode is per thread
  const Fragments ieee = Rasterize(m, Camera128(), poses, s);
  constexpr unsigned kFlushBits = _MM_FLUSH_ZERO_MASK | _MM_DENORMALS_ZERO_MASK;
  const unsigned saved = _mm_getcsr();
  _mm_setcsr(saved | kFlushBits);
  const Fragments flushed = Rasterize(m, Camera128(), poses, s);
  const unsigned after = _mm_getcsr();
  _mm_setcsr(saved);
  EXPECT_EQ(after, saved | kFlushBits);
  EXPECT_EQ(flushed.pix_to_face, ieee.pix_to_face);
  EXPECT_EQ(std::memcmp(flushed.zbuf.data(), ieee.zbuf.data(), ieee.zbuf.size() * sizeof(float)),
            0);
  EXPECT_GT(Covered(ieee), 1000);
}
#endif

TEST(Rasterizer, IntrinsicsScaleKeepsPixelEdgesAligned) {
  Intrinsics full;
  full.width = 1920;
  full.height = 1080;
  full.fx = full.fy = 1279.81;
  full.cx = 955.17;
  full.cy = 499.17;
  const Intrinsics k = full.Scaled(128, 128);
  EXPECT_NEAR(k.fx, 1279.81 * 128 / 1920, 1e-9);
  EXPECT_NEAR(k.fy, 1279.81 * 128 / 1080, 1e-9);
  EXPECT_NEAR(k.cx, (955.17 + 0.5) * 128 / 1920 - 0.5, 1e-9);
  // The image's left edge (-0.5) and right edge (W - 0.5) map onto the new image's edges.
  Intrinsics c;
  c.width = 100, c.height = 50, c.fx = c.fy = 10, c.cx = 49.5, c.cy = 24.5;
  const Intrinsics h = c.Scaled(50, 25);
  EXPECT_NEAR(h.cx, 24.5, 1e-12);
  EXPECT_NEAR(h.cy, 12.0, 1e-12);
}

// The CUDA rasteriser's scenes: a closed sphere, and one with a hole towards the camera, capped
// (surface_caps.h), at 32 random poses, some clipping znear.
struct CudaScene {
  RasterMesh mesh;
  std::vector<Mat4> poses;
};
std::vector<CudaScene> CudaScenes() {
  const TriMesh sphere = MakeIcosphere({0, 0, 0}, 40.f, 4);
  TriMesh holed = sphere;
  holed.faces.clear();
  for (const auto& f : sphere.faces)
    if ((sphere.vertices[f[0]] + sphere.vertices[f[1]] + sphere.vertices[f[2]]).normalized().z() >
        -0.95f)
      holed.faces.push_back(f);
  std::vector<CudaScene> scenes;
  for (const TriMesh* mesh : std::initializer_list<const TriMesh*>{&sphere, &holed})
    scenes.push_back({RasterMesh::From(*mesh), RandomPoses(32, 11, 0.4, 40, 280)});
  EXPECT_EQ(scenes[0].mesh.num_caps(), 0);
  EXPECT_GT(scenes[1].mesh.num_caps(), 0);
  return scenes;
}

TEST(Rasterizer, CudaMatchesCpu) {
  if (CudaDeviceCount() == 0) GTEST_SKIP() << "no CUDA device (or a build without CUDA)";
  const RasterSettings s = Settings128();
  for (const CudaScene& scene : CudaScenes()) {
    const Fragments cpu = Rasterize(scene.mesh, Camera128(), scene.poses, s);
    CudaRasterizer gpu(scene.mesh, s);
    const Fragments g = gpu.Rasterize(Camera128(), scene.poses);
    size_t agree = 0, depth_off = 0;
    for (size_t i = 0; i < cpu.pix_to_face.size(); ++i) {
      agree += cpu.pix_to_face[i] == g.pix_to_face[i];
      depth_off += cpu.pix_to_face[i] == g.pix_to_face[i] &&
                   std::abs(cpu.zbuf[i] - g.zbuf[i]) > 1e-5f * std::abs(cpu.zbuf[i]);
    }
    EXPECT_GE(double(agree) / cpu.pix_to_face.size(), 0.999);
    EXPECT_EQ(depth_off, 0u);
  }
}

// The CUDA kernels' stages, run on the host, give the CPU rasteriser's definition bit for bit:
// this checks their algorithm on every machine; CudaMatchesCpu adds the GPU's own run.
TEST(Rasterizer, CudaStagesOnTheHostEqualTheDefinition) {
  for (const bool culling : {true, false}) {
    SCOPED_TRACE(culling ? "culling" : "no culling");
    RasterSettings s = Settings128();
    s.backface_culling = culling;
    for (const CudaScene& scene : CudaScenes()) {
      const Fragments f = raster::RunStagesOnHost(scene.mesh, s, Camera128(), scene.poses);
      ExpectEqualsDefinitionOn(f, scene.mesh, Camera128(), scene.poses, s);
      EXPECT_GT(std::count(f.pix_to_face.begin(), f.pix_to_face.end(), -1), 0);
      EXPECT_GT(std::count_if(f.pix_to_face.begin(), f.pix_to_face.end(),
                              [](int32_t face) { return face >= 0; }),
                int(f.pix_to_face.size() / 10));
    }
  }
}

}  // namespace
}  // namespace lapreg

namespace lapreg {
namespace {

TEST(Rasterizer, CullsOnlyClosedSurfacesAndCullingChangesNothing) {
  TriMesh scene = MakeIcosphere({0, 0, 0}, 40.f, 3);
  const int sphere_faces = int(scene.faces.size());
  TriMesh inward = MakeIcosphere({60, 0, 0}, 15.f, 2);
  for (auto& f : inward.faces) std::swap(f[1], f[2]);
  scene.Append(inward);
  const int inward_end = int(scene.faces.size());
  scene.Append(Square(30.f, -50.f, 3));  // an open sheet behind the spheres
  std::vector<uint8_t> group(scene.faces.size(), 0);
  for (int f = sphere_faces; f < inward_end; ++f) group[f] = 1;
  for (int f = inward_end; f < int(scene.faces.size()); ++f) group[f] = 2;
  const RasterMesh m = RasterMesh::From(scene, {}, group);
  EXPECT_EQ(m.face_cull[0], 1);
  EXPECT_EQ(m.face_cull[sphere_faces], -1);
  EXPECT_EQ(m.face_cull.back(), 0);
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Mat4> poses;
  for (int i = 0; i < 12; ++i)
    poses.push_back(LookAt(Vec3(u(rng), u(rng), u(rng)).normalized() * (150 + 100 * u(rng)),
                           Vec3(20 * u(rng), 20 * u(rng), 0),
                           Vec3(u(rng), u(rng), 1).normalized()));
  RasterSettings on = Settings128(), off = Settings128();
  off.backface_culling = false;
  const Fragments a = Rasterize(m, Camera128(), poses, on);
  const Fragments b = Rasterize(m, Camera128(), poses, off);
  EXPECT_EQ(a.pix_to_face, b.pix_to_face);
  EXPECT_GT(Covered(a, 0) + Covered(a, 5), 1000);
}

}  // namespace
}  // namespace lapreg
