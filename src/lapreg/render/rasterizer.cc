#include "lapreg/render/rasterizer.h"

#include <omp.h>

#include <cmath>

#include "lapreg/render/raster_geometry.h"
#include "lapreg/util/errors.h"

namespace lapreg {

using raster::CamVert;
using raster::ScreenVert;

void RasterSettings::Validate() const {
  if (height <= 0 || width <= 0 || height > 8192 || width > 8192)
    FailInput("render size", "height and width must lie in 1..8192");
  if (!(znear > 0.0f) || !(zfar > znear))
    FailInput("render settings", "need 0 < znear < zfar");
  if (!(coincident_tolerance_mm >= 0.0f))
    FailInput("render settings", "coincident_tolerance_mm must be >= 0");
  if (num_threads < 0) FailInput("render settings", "num_threads must be >= 0");
}

RasterMesh RasterMesh::From(const TriMesh& mesh, std::vector<uint8_t> face_priority) {
  RasterMesh r;
  r.vertices.reserve(mesh.vertices.size() * 3);
  for (const auto& v : mesh.vertices) r.vertices.insert(r.vertices.end(), {v.x(), v.y(), v.z()});
  r.faces.reserve(mesh.faces.size() * 3);
  for (const auto& f : mesh.faces) r.faces.insert(r.faces.end(), {f[0], f[1], f[2]});
  r.face_priority = face_priority.empty() ? std::vector<uint8_t>(mesh.faces.size(), 0)
                                          : std::move(face_priority);
  return r;
}

Intrinsics RenderIntrinsics(const Intrinsics& full, const RasterSettings& settings) {
  return full.Scaled(settings.width, settings.height);
}

namespace {

inline void DrawTriangle(const raster::Triangle& t, float z_lo, float zfar, float bias, int face,
                         int width, uint64_t* keys, float* zbuf) {
  for (int y = t.y0; y <= t.y1; ++y) {
    const float py = float(y);
    for (int x = t.x0; x <= t.x1; ++x) {
      float iz;
      if (!raster::Sample(t, float(x), py, &iz)) continue;
      const float z = 1.0f / iz;
      if (!(z >= z_lo && z <= zfar)) continue;
      const uint64_t key = raster::FragmentKey(z, bias, face);
      const size_t i = size_t(y) * width + x;
      if (key < keys[i]) {
        keys[i] = key;
        zbuf[i] = z;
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
      if (raster::Setup(scr_vert(a), scr_vert(b), scr_vert(c), W, H, &t))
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
      if (raster::Setup(sp[0], sp[i], sp[i + 1], W, H, &t))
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
