#include "lapreg/render/observation.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <random>

#include "lapreg/cli/commands.h"
#include "lapreg/model/labelled.h"
#include "lapreg/render/raster_reference.h"
#include "lapreg/render/raster_testing.h"
#include "lapreg/render/rasterizer_cuda_stages.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

namespace fs = std::filesystem;

const Patient& PhantomPatient() { return testing::SharedPhantom().patient; }

struct Channels {
  std::vector<float> data;
  int H, W;
  float at(int c, int i) const { return data[size_t(c) * H * W + i]; }
  int Count(int c) const {
    int n = 0;
    for (int i = 0; i < H * W; ++i) n += at(c, i) > 0.5f;
    return n;
  }
};

Channels Observe(const Renderer& r, const Mat4& pose, const uint8_t* vis = nullptr) {
  Channels ch{std::vector<float>(size_t(kNumChannels) * r.height() * r.width()), r.height(),
              r.width()};
  r.Observe({pose}, ch.data.data(), vis);
  return ch;
}

TEST(Observation, PhantomReferenceViewHasEveryChannelAndConsistentMasks) {
  const Patient& p = PhantomPatient();
  const Renderer r(p, ObservationSettings{});
  const Channels ch = Observe(r, *p.reference_pose);
  for (int c = 0; c < kNumChannels; ++c)
    EXPECT_GT(ch.Count(c) + (c == kChDepth), 0) << ChannelName(c);
  int depth_nonzero = 0, depth_one = 0, mask = ch.Count(kChMask);
  for (int i = 0; i < ch.H * ch.W; ++i) {
    const bool in_mask = ch.at(kChMask, i) > 0.5f;
    for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft})
      if (ch.at(c, i) > 0.5f) ASSERT_TRUE(in_mask) << "landmark outside the liver mask";
    if (ch.at(kChSilhouette, i) > 0.5f) ASSERT_FALSE(in_mask) << "silhouette inside the mask";
    const float d = ch.at(kChDepth, i);
    ASSERT_GE(d, 0.0f);
    ASSERT_LE(d, 1.0f);
    if (!in_mask) ASSERT_EQ(d, 0.0f);
    depth_nonzero += d > 0;
    depth_one += d == 1.0f;
  }
  EXPECT_EQ(depth_nonzero, mask);
  // Divided by the 95th percentile: about 5% of the liver saturates at 1.
  EXPECT_NEAR(double(depth_one) / mask, 0.05, 0.01);
}

// The phantom with its faces in a random order, so that its parts' faces no longer come one
// part after another (the renderer then reads each face's part from a table).
Patient Shuffled(const Patient& p) {
  std::vector<int> order(p.mesh.faces.size());
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), std::mt19937(7));
  Patient q = p;
  for (size_t i = 0; i < order.size(); ++i) {
    q.mesh.faces[i] = p.mesh.faces[order[i]];
    q.face_component[i] = p.face_component[order[i]];
  }
  return q;
}

TEST(Observation, EqualsItsDefinitionFromTheFragments) {
  // Every channel against a pixel-by-pixel reading of the header's definition, from the
  // Fragments, and alike on every code path: at sizes that are not multiples of the vector width,
  // with and without a visibility mask, with the parts' faces in runs and shuffled, and with the
  // liver in the middle and cut by the top and the bottom of the image (the renderer computes only
  // the rows around the liver's).
  const Patient shuffled = Shuffled(PhantomPatient());
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1, 1);
  for (const Patient* patient : {&PhantomPatient(), &shuffled})
    for (const auto [H, W] : {std::pair{45, 37}, std::pair{128, 128}}) {
      const Patient& p = *patient;
      ObservationSettings s;
      s.raster.height = H, s.raster.width = W;
      const Renderer r(p, s);
      const Mat4 middle =
          Se3Exp((Vec6() << 10 * u(rng), 10 * u(rng), 10 * u(rng), 0.1 * u(rng), 0.1 * u(rng), 0)
                     .finished()) *
          *p.reference_pose;
      // The pose moved along the camera's y axis until the centroid is seen in image row v.
      auto centroid_in_row = [&](double v) {
        Mat4 q = middle;
        const Vec3 c =
            middle.topLeftCorner<3, 3>() * p.mesh.Centroid() + middle.topRightCorner<3, 1>();
        q(1, 3) += (v - r.camera().cy) * c.z() / r.camera().fy - c.y();
        return q;
      };
      std::vector<uint8_t> vis(size_t(H) * W);
      for (auto& v : vis) v = u(rng) < 0.6;
      const Mat4 poses[] = {middle, centroid_in_row(0), centroid_in_row(H - 1)};
      for (int place = 0; place < 3; ++place)
        for (const uint8_t* visible : {(const uint8_t*)nullptr, (const uint8_t*)vis.data()}) {
          const Mat4& pose = poses[place];
          const Channels ch = Observe(r, pose, visible);
          // The same, bit for bit, on every code path (the pixel passes follow the
          // rasteriser's: sixteen lanes on the AVX-512 one, eight on the others).
          for (const std::string& path : RasterCodePaths()) {
            ForceRasterCodePath(path);
            const Channels other = Observe(r, pose, visible);
            ForceRasterCodePath("");
            ASSERT_EQ(
                std::memcmp(other.data.data(), ch.data.data(), ch.data.size() * sizeof(float)), 0)
                << "code path " << path << " at " << W << "x" << H;
          }
          const Fragments f = r.Rasterize({pose});
          const int npix = H * W;
          if (place > 0) {  // the liver cut by the first or the last row
            const int row = place == 1 ? 0 : H - 1;
            EXPECT_GT(std::count_if(f.pix_to_face.begin() + row * W,
                                    f.pix_to_face.begin() + (row + 1) * W,
                                    [](int32_t face) { return face >= 0; }),
                      0);
          }
          auto part = [&](int i) {
            return f.pix_to_face[i] < 0 ? -1 : p.face_component[f.pix_to_face[i]];
          };
          auto excluded = [&](int i) {
            const int c = part(i);
            return c >= 0 && (p.components[c].is_landmark || c >= kFirstExtraPart);
          };
          std::vector<float> depths;
          for (int i = 0; i < npix; ++i)
            if (part(i) >= 0 && (!visible || visible[i])) depths.push_back(1.0f / f.zbuf[i]);
          ASSERT_FALSE(depths.empty());
          std::sort(depths.begin(), depths.end());
          const float scale = 1.0f / depths[size_t(std::floor(0.95f * float(depths.size() - 1)))];
          const int rb = s.BandRadius(), re = s.ExclusionRadius();
          auto near = [&](int i, int radius, auto pred) {
            const int y = i / W, x = i % W;
            for (int yy = std::max(0, y - radius); yy <= std::min(H - 1, y + radius); ++yy)
              for (int xx = std::max(0, x - radius); xx <= std::min(W - 1, x + radius); ++xx)
                if (pred(yy * W + xx)) return true;
            return false;
          };
          for (int i = 0; i < npix; ++i) {
            const bool shown = !visible || visible[i], liver = part(i) >= 0;
            float expect[kNumChannels];
            for (int k = 0; k < 3; ++k) expect[kChLigament + k] = part(i) == kLigament + k;
            expect[kChMask] = liver;
            expect[kChDepth] = liver ? std::min(1.0f / f.zbuf[i] * scale, 1.0f) : 0.0f;
            expect[kChSilhouette] = !liver && near(i, rb, [&](int j) { return part(j) >= 0; }) &&
                                    !near(i, re, excluded);
            // The depth channel is the rasteriser's 1/z, which the zbuf's division rounds once
            // more, and its percentile with it: within a few ulps of 1.
            for (int c = 0; c < kNumChannels; ++c)
              if (c == kChDepth)
                ASSERT_NEAR(ch.at(c, i), shown ? expect[c] : 0.0f, 5e-7f) << "at pixel " << i;
              else
                ASSERT_EQ(ch.at(c, i), shown ? expect[c] : 0.0f)
                    << ChannelName(c) << " at pixel " << i << " of " << W << "x" << H;
          }
        }
    }
}

TEST(Observation, OverwritesEveryValueOfItsBuffer) {
  // Into a buffer of garbage, the same observations as into one of zeros: of nothing (the
  // liver behind the camera) all zero, and of the reference view.
  const Patient& p = PhantomPatient();
  const Renderer r(p, ObservationSettings{});
  Mat4 behind = *p.reference_pose;
  behind(2, 3) -= 2000;
  const size_t size = size_t(kNumChannels) * r.height() * r.width();
  std::vector<float> garbage(2 * size, 7.0f), zeros(2 * size, 0.0f);
  r.Observe({behind, *p.reference_pose}, garbage.data());
  r.Observe({behind, *p.reference_pose}, zeros.data());
  for (size_t i = 0; i < size; ++i) ASSERT_EQ(garbage[i], 0.0f) << "at " << i;
  EXPECT_EQ(garbage, zeros);
  EXPECT_GT(std::count(zeros.begin() + size, zeros.end(), 1.0f), 100);
}

TEST(Observation, SilhouetteIsTheOuterBandAwayFromLandmarks) {
  const Patient& p = PhantomPatient();
  ObservationSettings s;
  const Renderer r(p, s);
  const Channels ch = Observe(r, *p.reference_pose);
  const int re = s.ExclusionRadius();
  EXPECT_EQ(s.BandRadius(), 1);
  EXPECT_EQ(re, 7);
  for (int y = 0; y < ch.H; ++y)
    for (int x = 0; x < ch.W; ++x) {
      if (ch.at(kChSilhouette, y * ch.W + x) < 0.5f) continue;
      bool touches_liver = false, near_landmark = false;
      for (int dy = -re; dy <= re; ++dy)
        for (int dx = -re; dx <= re; ++dx) {
          const int yy = y + dy, xx = x + dx;
          if (yy < 0 || xx < 0 || yy >= ch.H || xx >= ch.W) continue;
          const int j = yy * ch.W + xx;
          if (std::abs(dx) <= 1 && std::abs(dy) <= 1) touches_liver |= ch.at(kChMask, j) > 0.5f;
          for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft})
            near_landmark |= ch.at(c, j) > 0.5f;
        }
      ASSERT_TRUE(touches_liver);
      ASSERT_FALSE(near_landmark);
    }
  ObservationSettings small;
  small.raster.height = small.raster.width = 64;
  EXPECT_EQ(small.ExclusionRadius(), 4);  // 7 * 64 / 128 = 3.5, rounded
}

TEST(Observation, MinMaxDepthSpansZeroToOneAndVisibilityMasksEverything) {
  const Patient& p = PhantomPatient();
  ObservationSettings s;
  s.depth = DepthNormalization::kMinMax;
  const Renderer r(p, s);
  const Channels ch = Observe(r, *p.reference_pose);
  float lo = 2, hi = -1;
  for (int i = 0; i < ch.H * ch.W; ++i)
    if (ch.at(kChMask, i) > 0.5f)
      lo = std::min(lo, ch.at(kChDepth, i)), hi = std::max(hi, ch.at(kChDepth, i));
  EXPECT_FLOAT_EQ(lo, 0.0f);
  EXPECT_FLOAT_EQ(hi, 1.0f);
  // A circular field of view: nothing survives outside it.
  std::vector<uint8_t> vis(ch.H * ch.W);
  for (int y = 0; y < ch.H; ++y)
    for (int x = 0; x < ch.W; ++x) vis[y * ch.W + x] = std::hypot(x - 63.5, y - 63.5) < 40;
  const Channels masked = Observe(r, *p.reference_pose, vis.data());
  for (int c = 0; c < kNumChannels; ++c)
    for (int i = 0; i < ch.H * ch.W; ++i) {
      if (!vis[i])
        ASSERT_EQ(masked.at(c, i), 0.0f);
      else if (c != kChDepth)
        ASSERT_EQ(masked.at(c, i), ch.at(c, i));
    }
}

TEST(Observation, DepthNormalisationUsesTheExactOrderStatisticAndExtremes) {
  // Depth maps of every kind the selection could trip on: spread over decades, clustered in a
  // narrow band (one histogram bucket), quantised to a few repeated values, a single pixel;
  // with background zeros and with a visibility mask; percentiles above and below the median
  // (the selection's histogram is searched from the nearer end).
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0, 1);
  for (int kind = 0; kind < 4; ++kind)
    for (bool masked : {false, true}) {
      const int npix = kind == 3 ? 7 : 4096;
      std::vector<float> depth(npix, 0.0f);
      std::vector<uint8_t> visible(npix, 1);
      for (int i = 0; i < npix; ++i) {
        if (kind != 3 && u(rng) < 0.4f) continue;  // background
        if (kind == 3 && i != 4) continue;
        const float x = u(rng);
        depth[i] = kind == 0   ? std::pow(10.0f, -6 * x)
                   : kind == 1 ? 0.005f + 1e-6f * x
                               : 0.004f + 0.001f * int(5 * x);
        if (masked && kind != 3) visible[i] = u(rng) < 0.7f;
      }
      const uint8_t* vis = masked ? visible.data() : nullptr;
      std::vector<float> in;
      for (int i = 0; i < npix; ++i)
        if (depth[i] > 0 && (!vis || vis[i])) in.push_back(depth[i]);
      std::sort(in.begin(), in.end());
      ASSERT_FALSE(in.empty());
      for (const float percentile : {0.95f, 0.3f}) {
        ObservationSettings s;
        s.depth_percentile = percentile;
        std::vector<float> pct = depth;
        NormaliseDepth(pct.data(), npix, vis, s);
        const float scale = 1.0f / in[size_t(std::floor(percentile * (in.size() - 1)))];
        for (int i = 0; i < npix; ++i)
          ASSERT_EQ(pct[i], std::min(depth[i] * scale, 1.0f))
              << kind << " " << masked << " " << percentile << " " << i;
      }
      ObservationSettings s;
      std::vector<float> minmax = depth;
      s.depth = DepthNormalization::kMinMax;
      NormaliseDepth(minmax.data(), npix, vis, s);
      const float range = in.back() - in.front();
      for (int i = 0; i < npix; ++i) {
        const float mm = depth[i] <= 0 ? 0.0f
                         : range > 0   ? std::clamp((depth[i] - in.front()) / range, 0.0f, 1.0f)
                                       : 1.0f;
        ASSERT_EQ(minmax[i], mm) << kind << " " << masked << " " << i;
      }
    }
}

TEST(Observation, TumourIsKeptOutOfTheRenderedMesh) {
  const Patient& p = PhantomPatient();
  ASSERT_TRUE(p.tumour.has_value());
  int faces = 0;
  for (const auto& c : p.components) faces += c.num_faces;
  EXPECT_EQ(faces, int(p.mesh.faces.size()));
  for (const auto& c : p.components) EXPECT_NE(c.name, "tumour");
}

TEST(Rasterizer, EqualsItsDefinitionBitForBitOnThePhantom) {
  // The renderer's own mesh: parts with priorities, the closed liver culled; poses around the
  // reference as training draws them, some close enough to clip the near plane.
  const Patient& p = PhantomPatient();
  std::mt19937 rng(8);
  std::uniform_real_distribution<double> rot(-0.35, 0.35), tr(-50, 50);
  for (int size : {64, 128}) {
    const Renderer r(p, ObservationSettings::Square(size));
    const Vec3 centroid = p.mesh.Centroid();
    std::vector<Mat4> poses;
    for (int i = 0; i < 6; ++i) {
      Mat4 pose =
          Se3Exp((Vec6() << tr(rng), tr(rng), tr(rng), rot(rng), rot(rng), rot(rng)).finished()) *
          *p.reference_pose;
      // The first two moved forward until the centroid is 5 mm in front of the camera.
      const double depth = (pose.topLeftCorner<3, 3>() * centroid + pose.topRightCorner<3, 1>())(2);
      if (i < 2) pose(2, 3) -= depth - 5.0;
      poses.push_back(pose);
    }
    EXPECT_GT(ExpectEqualsDefinition(r.mesh(), r.camera(), poses, r.settings().raster), 0.1);
    SCOPED_TRACE("the CUDA rasteriser's stages on the host");
    ExpectEqualsDefinitionOn(
        raster::RunStagesOnHost(r.mesh(), r.settings().raster, r.camera(), poses), r.mesh(),
        r.camera(), poses, r.settings().raster);
  }
}

TEST(Rasterizer, AgreesWithBruteForceReferenceOnRealLivers) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  const fs::path livers = data / "livers";
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> u(-1, 1);
  RasterSettings s;
  s.height = s.width = 96;
  const Intrinsics k = cli::DefaultIntrinsics();  // patient 4's laparoscope
  const Intrinsics kr = k.Scaled(s.width, s.height);
  size_t agree = 0, total = 0, covered = 0, culling_changed = 0, never_culled = 0, faces = 0;
  for (const char* name : {"3Dircadb-10", "LiTS-23", "Amos-001"}) {
    const fs::path obj = livers / "obj" / (std::string(name) + ".obj");
    ASSERT_TRUE(fs::exists(obj)) << obj;
    const LabelledMesh lm = ReadLabelledMesh(obj, livers / "edges" / (std::string(name) + ".edges"),
                                             livers / "seg" / (std::string(name) + ".eseg"));
    const RasterMesh mesh = RasterMesh::From(lm.mesh);
    never_culled += std::count(mesh.face_cull.begin(), mesh.face_cull.end(), 0);
    faces += mesh.face_cull.size();
    const Vec3 c = lm.mesh.Centroid();
    for (int i = 0; i < 3; ++i) {
      const Vec3 dir = Vec3(u(rng), u(rng), u(rng)).normalized();
      const Mat4 pose =
          LookAt(c + dir * (250 + 100 * u(rng)), c + 20 * Vec3(u(rng), u(rng), u(rng)),
                 Vec3(u(rng), u(rng), u(rng)).normalized());
      const Fragments f = Rasterize(mesh, kr, {pose}, s);
      const Fragments ref = RasterizeReference(mesh, kr, pose, s);
      ExpectEqualsDefinition(mesh, kr, {pose}, s);
      ExpectEqualsDefinitionOn(raster::RunStagesOnHost(mesh, s, kr, {pose}), mesh, kr, {pose}, s);
      RasterSettings all = s;  // no face culled
      all.backface_culling = false;
      const Fragments unculled = Rasterize(mesh, kr, {pose}, all);
      for (size_t j = 0; j < f.pix_to_face.size(); ++j) {
        culling_changed += f.pix_to_face[j] != unculled.pix_to_face[j];
        agree += f.pix_to_face[j] == ref.pix_to_face[j];
        covered += ref.pix_to_face[j] >= 0;
        if (f.pix_to_face[j] >= 0 && f.pix_to_face[j] == ref.pix_to_face[j])
          ASSERT_NEAR(f.zbuf[j], ref.zbuf[j], 1e-4f * ref.zbuf[j]);
      }
      total += f.pix_to_face.size();
    }
  }
  ASSERT_GT(total, 0u);
  EXPECT_GT(covered, total / 20);  // the livers are in view
  EXPECT_GE(double(agree) / total, 0.995);
  // Culling (most faces may be, surface_caps.h) changes no pixel.
  EXPECT_LT(never_culled, faces / 10);
  EXPECT_EQ(culling_changed, 0u);
}

}  // namespace
}  // namespace lapreg

#include "lapreg/render/observation_torch.h"

namespace lapreg {
namespace {

TEST(Observation, TensorMatchesBufferAndHasNetworkLayout) {
  const Patient& p = PhantomPatient();
  ObservationSettings s;
  s.raster.height = s.raster.width = 64;
  const Renderer r(p, s);
  const Mat4 other = Se3Exp((Vec6() << 10, -5, 20, 0.05, 0.1, 0).finished()) * *p.reference_pose;
  const torch::Tensor t = ObserveTensor(r, {*p.reference_pose, other});
  ASSERT_EQ(t.sizes(), (std::vector<int64_t>{2, 6, 64, 64}));
  EXPECT_EQ(t.dtype(), torch::kFloat32);
  const Channels ch = Observe(r, other);
  const torch::Tensor expect = torch::from_blob(const_cast<float*>(ch.data.data()), {6, 64, 64});
  EXPECT_TRUE(torch::equal(t[1], expect));
  torch::Tensor vis = torch::zeros({64, 64}, torch::kBool);
  vis.slice(0, 0, 32).fill_(true);
  const torch::Tensor masked = ObserveTensor(r, {other}, vis);
  EXPECT_EQ(masked.slice(2, 32, 64).abs().sum().item<float>(), 0.0f);
  EXPECT_TRUE(torch::equal(masked[0].slice(1, 0, 32).select(0, kChMask),
                           t[1].slice(1, 0, 32).select(0, kChMask)));
}

}  // namespace
}  // namespace lapreg
