#include "lapreg/render/rasterizer.h"

#include <omp.h>

#include <cmath>
#include <map>

#include "lapreg/render/raster_geometry.h"
#include "lapreg/util/errors.h"

namespace lapreg {

using raster::CamVert;
using raster::ScreenVert;

void RasterSettings::Validate() const {
  if (height <= 0 || width <= 0 || height > 8192 || width > 8192)
    FailInput("render size", "height and width must lie in 1..8192");
  if (!(znear > 0.0f) || !(zfar > znear)) FailInput("render settings", "need 0 < znear < zfar");
  if (!(coincident_tolerance_mm >= 0.0f))
    FailInput("render settings", "coincident_tolerance_mm must be >= 0");
  if (num_threads < 0) FailInput("render settings", "num_threads must be >= 0");
}

RasterMesh RasterMesh::From(const TriMesh& mesh, std::vector<uint8_t> face_priority,
                            const std::vector<uint8_t>& face_group) {
  RasterMesh r;
  r.vertices.reserve(mesh.vertices.size() * 3);
  for (const auto& v : mesh.vertices) r.vertices.insert(r.vertices.end(), {v.x(), v.y(), v.z()});
  r.faces.reserve(mesh.faces.size() * 3);
  for (const auto& f : mesh.faces) r.faces.insert(r.faces.end(), {f[0], f[1], f[2]});
  r.face_priority =
      face_priority.empty() ? std::vector<uint8_t>(mesh.faces.size(), 0) : std::move(face_priority);
  // Closed and consistently wound: every directed edge once, and its reverse once. The sign of
  // the enclosed volume then tells outward from inward winding.
  const int num_groups =
      face_group.empty() ? 1 : 1 + *std::max_element(face_group.begin(), face_group.end());
  std::vector<std::map<std::pair<int, int>, int>> directed(num_groups);
  std::vector<double> volume(num_groups, 0.0);
  auto group = [&](size_t f) { return face_group.empty() ? 0 : int(face_group[f]); };
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    const auto& t = mesh.faces[f];
    for (int k = 0; k < 3; ++k) ++directed[group(f)][{t[k], t[(k + 1) % 3]}];
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>(),
                          b = mesh.vertices[t[1]].cast<double>(),
                          c = mesh.vertices[t[2]].cast<double>();
    volume[group(f)] += a.dot(b.cross(c)) / 6.0;
  }
  std::vector<int8_t> group_cull(num_groups, 0);
  for (int g = 0; g < num_groups; ++g) {
    bool closed = !directed[g].empty();
    for (const auto& [e, n] : directed[g]) {
      const auto rev = directed[g].find({e.second, e.first});
      closed &= n == 1 && rev != directed[g].end() && rev->second == 1;
    }
    if (closed && volume[g] != 0.0) group_cull[g] = volume[g] > 0 ? 1 : -1;
  }
  r.face_cull.resize(mesh.faces.size());
  for (size_t f = 0; f < mesh.faces.size(); ++f) r.face_cull[f] = group_cull[group(f)];
  return r;
}

Intrinsics RenderIntrinsics(const Intrinsics& full, const RasterSettings& settings) {
  return full.Scaled(settings.width, settings.height);
}

namespace {

inline void DrawCovered(raster::Triangle& t, bool& depth_ready, int x, int y, float z_lo,
                        float zfar, float bias, int face, uint64_t* key, float* zbuf) {
  if (!depth_ready) {
    if (!raster::SetupDepth(&t)) return;
    depth_ready = true;
  }
  const float iz = raster::InverseDepth(t, float(x), float(y));
  if (!(iz > 0.0f)) return;
  const float z = 1.0f / iz;
  if (!(z >= z_lo && z <= zfar)) return;
  const uint64_t k = raster::FragmentKey(z, bias, face);
  if (k < *key) {
    *key = k;
    *zbuf = z;
  }
}

// Every pixel centre of the bounding box gets the exact test of raster_geometry.h. A row's
// coverage is gathered branch-free into a bit mask first (rows of up to 64 pixels), and only
// covered pixels are visited: for pixel-sized triangles the outcome is unpredictable.
inline void DrawTriangle(raster::Triangle& t, float z_lo, float zfar, float bias, int face,
                         int width, uint64_t* keys, float* zbuf) {
  bool depth_ready = false;
  for (int y = t.y0; y <= t.y1; ++y) {
    const float py = float(y);
    const float r0 = t.e[0].Row(py), r1 = t.e[1].Row(py), r2 = t.e[2].Row(py);
    const size_t base = size_t(y) * width;
    for (int x_start = t.x0; x_start <= t.x1; x_start += 64) {
      const int n = std::min(64, t.x1 - x_start + 1);
      uint64_t mask = 0;
      for (int i = 0; i < n; ++i) {
        const float px = float(x_start + i);
        mask |= uint64_t(raster::Covers(t, t.e[0].At(px, r0), t.e[1].At(px, r1), t.e[2].At(px, r2)))
                << i;
      }
      while (mask) {
        const int x = x_start + __builtin_ctzll(mask);
        mask &= mask - 1;
        DrawCovered(t, depth_ready, x, y, z_lo, zfar, bias, face, keys + base + x, zbuf + base + x);
      }
    }
  }
}

}  // namespace

void RasterizeOne(const RasterMesh& mesh, const Intrinsics& cam, const Mat4& pose,
                  const RasterSettings& s, int32_t* pix_to_face, float* zbuf, uint64_t* keys,
                  std::vector<float>* vertex_scratch) {
  const int W = s.width, H = s.height, npix = W * H;
  std::fill(keys, keys + npix, raster::kEmptyKey);
  float m[12];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) m[r * 4 + c] = float(pose(r, c));
  const raster::Pinhole k{float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)};

  // Per vertex once: camera coordinates (x, y, z) and projection (sx, sy, iz).
  const int nv = mesh.num_vertices();
  vertex_scratch->resize(size_t(nv) * 6);
  float* vs = vertex_scratch->data();
  const float* mv = mesh.vertices.data();
  for (int i = 0; i < nv; ++i) {
    const CamVert c = raster::Transform(m, mv[3 * i], mv[3 * i + 1], mv[3 * i + 2]);
    const ScreenVert p = raster::Project(c, k);
    float* o = vs + 6 * i;
    o[0] = c.x, o[1] = c.y, o[2] = c.z, o[3] = p.x, o[4] = p.y, o[5] = p.iz;
  }
  auto cam_vert = [&](int i) { return CamVert{vs[6 * i], vs[6 * i + 1], vs[6 * i + 2]}; };
  auto scr_vert = [&](int i) { return ScreenVert{vs[6 * i + 3], vs[6 * i + 4], vs[6 * i + 5]}; };

  const int nf = mesh.num_faces();
  const int32_t* fi = mesh.faces.data();
  // Fragments at exactly znear come only from clipping; keep them, reject rounding below.
  const float z_lo = s.znear * (1.0f - 1e-6f);
  for (int f = 0; f < nf; ++f) {
    const int a = fi[3 * f], b = fi[3 * f + 1], c = fi[3 * f + 2];
    const float za = vs[6 * a + 2], zb = vs[6 * b + 2], zc = vs[6 * c + 2];
    const float bias = s.coincident_tolerance_mm * float(mesh.face_priority[f]);
    raster::Triangle t;
    if (za >= s.znear && zb >= s.znear && zc >= s.znear) {
      const int8_t cull = mesh.face_cull[f];
      if (s.backface_culling && cull != 0 &&
          raster::FacesAway(cam_vert(a), cam_vert(b), cam_vert(c)) == (cull > 0))
        continue;
      if (raster::SetupEdges(scr_vert(a), scr_vert(b), scr_vert(c), W, H, &t))
        DrawTriangle(t, z_lo, s.zfar, bias, f, W, keys, zbuf);
      continue;
    }
    if (za < s.znear && zb < s.znear && zc < s.znear) continue;  // wholly behind the near plane
    const CamVert in[3] = {cam_vert(a), cam_vert(b), cam_vert(c)};
    CamVert poly[4];
    const int n = raster::ClipNear(in, s.znear, poly);
    ScreenVert sp[4];
    for (int i = 0; i < n; ++i) sp[i] = raster::Project(poly[i], k);
    for (int i = 1; i + 1 < n; ++i)
      if (raster::SetupEdges(sp[0], sp[i], sp[i + 1], W, H, &t))
        DrawTriangle(t, z_lo, s.zfar, bias, f, W, keys, zbuf);
  }
  for (int i = 0; i < npix; ++i) {
    if (keys[i] == raster::kEmptyKey) {
      pix_to_face[i] = -1;
      zbuf[i] = -1.0f;
    } else {
      pix_to_face[i] = int32_t(keys[i] & 0xffffffffu);
    }
  }
}

Fragments Rasterize(const RasterMesh& mesh, const Intrinsics& cam,
                    const std::vector<Mat4>& cam_from_model, const RasterSettings& s) {
  s.Validate();
  Fragments out;
  out.batch = int(cam_from_model.size());
  out.height = s.height;
  out.width = s.width;
  const size_t npix = size_t(s.height) * s.width;
  out.pix_to_face.resize(npix * out.batch);
  out.zbuf.resize(npix * out.batch);
  const int threads = s.num_threads > 0 ? s.num_threads : omp_get_max_threads();
#pragma omp parallel num_threads(threads)
  {
    std::vector<uint64_t> keys(npix);
    std::vector<float> vscratch;
#pragma omp for schedule(dynamic)
    for (int b = 0; b < out.batch; ++b)
      RasterizeOne(mesh, cam, cam_from_model[b], s, out.pix_to_face.data() + b * npix,
                   out.zbuf.data() + b * npix, keys.data(), &vscratch);
  }
  return out;
}

}  // namespace lapreg

#ifndef LAPREG_HAVE_CUDA
// Without a CUDA build the GPU rasteriser exists only to say so.
#include "lapreg/render/rasterizer_cuda.h"
namespace lapreg {
int CudaDeviceCount() { return 0; }
struct CudaRasterizer::Impl {};
CudaRasterizer::CudaRasterizer(const RasterMesh&, const RasterSettings&) {
  throw std::runtime_error("lapreg was built without CUDA");
}
CudaRasterizer::~CudaRasterizer() = default;
Fragments CudaRasterizer::Rasterize(const Intrinsics&, const std::vector<Mat4>&) { return {}; }
}  // namespace lapreg
#endif
