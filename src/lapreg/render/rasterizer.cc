#include "lapreg/render/rasterizer.h"

#include <omp.h>

#include <cmath>
#include <cstring>
#include <limits>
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

// Eight pixels of a row at a time, in GCC's generic vectors: the compiler emits AVX2 or pairs
// of SSE2 instructions, per clone of DrawFaces below.
constexpr int kLanes = 8;
typedef float Floats __attribute__((vector_size(4 * kLanes)));
typedef int32_t Ints __attribute__((vector_size(4 * kLanes)));

// Always inlined, so that each clone of DrawFaces compiles them for its own instruction set
// (and GCC's note that 32-byte vector returns change the ABI without AVX does not apply).
#define LAPREG_LANES_INLINE inline __attribute__((always_inline))
#pragma GCC diagnostic ignored "-Wpsabi"

template <class V, class T>
LAPREG_LANES_INLINE V Load(const T* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class V, class T>
LAPREG_LANES_INLINE void Store(T* p, const V& v) {
  std::memcpy(p, &v, sizeof v);
}

// Per-image pixel buffers of the scratch, H*W plus one tile: the last tile of the last row
// reaches past the image.
struct PixelBuffers {
  float* best;
  float* depth;
  int32_t* face;
  int width;
};

// Every pixel centre of the bounding box gets the exact test of raster_geometry.h, eight
// consecutive pixels of a row at a time, with the same operations in the same order as the
// scalar functions: the result is bit-identical to raster::Sample, and shared edges keep their
// no-gap, no-overlap guarantee. Branch-free within a row: at 128 px a face covers about nine
// pixels of a 5x5 box, so whether a pixel is covered is a coin toss for the branch predictor.
//
// The winner of a pixel is the fragment of least biased depth, then of lowest face. Faces are
// drawn in increasing order, so a strict comparison gives raster::FragmentKey's order.
LAPREG_LANES_INLINE void DrawTriangle(const raster::Triangle& t, float z_lo, float zfar, float bias,
                                      int face, const PixelBuffers& buf) {
  const Floats lane = {0, 1, 2, 3, 4, 5, 6, 7};
  const Floats zero = {};
  Ints own[3];
  for (int k = 0; k < 3; ++k) own[k] = Ints{} - int32_t(t.own[k]);  // all ones or zeros
  const float x_last = float(t.x1);
  for (int y = t.y0; y <= t.y1; ++y) {
    const float py = float(y);
    const float row0 = t.e[0].Row(py), row1 = t.e[1].Row(py), row2 = t.e[2].Row(py);
    const float q_row = t.Q * (py - t.v[0].y);
    const size_t base = size_t(y) * buf.width;
    for (int xs = t.x0; xs <= t.x1; xs += kLanes) {
      const Floats px = float(xs) + lane;
      const Floats w0 = t.e[0].A * (px - t.e[0].ox) + row0;  // raster::EdgeFn::At
      const Floats w1 = t.e[1].A * (px - t.e[1].ox) + row1;
      const Floats w2 = t.e[2].A * (px - t.e[2].ox) + row2;
      const Ints cover = (px <= x_last) & ((w0 > zero) | ((w0 == zero) & own[0])) &
                         ((w1 > zero) | ((w1 == zero) & own[1])) &
                         ((w2 > zero) | ((w2 == zero) & own[2]));     // raster::Covers
      const Floats iz = t.v[0].iz + (t.P * (px - t.v[0].x) + q_row);  // raster::InverseDepth
      const Floats z = 1.0f / iz;
      const Floats shifted = z - bias;
      const Floats biased = shifted > zero ? shifted : zero;
      float* best = buf.best + base + xs;
      const Floats old = Load<Floats>(best);
      const Ints win = cover & (iz > zero) & (z >= z_lo) & (z <= zfar) & (biased < old);
      Store(best, win ? biased : old);
      float* depth = buf.depth + base + xs;
      Store(depth, win ? z : Load<Floats>(depth));
      int32_t* f = buf.face + base + xs;
      Store(f, win ? Ints{} + face : Load<Ints>(f));
    }
  }
}

struct FaceLoop {
  const RasterMesh* mesh;
  const float* vertices;  // RasterScratch::vertices
  raster::Pinhole camera;
  const RasterSettings* settings;
  PixelBuffers buffers;
};

// The face loop, compiled twice on x86-64: for CPUs with AVX2 and for any other; the loader
// picks one.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(LAPREG_NO_SIMD_CLONES)
__attribute__((target_clones("avx2", "default")))
#endif
void DrawFaces(const FaceLoop& loop) {
  const RasterMesh& mesh = *loop.mesh;
  const RasterSettings& s = *loop.settings;
  const float* vs = loop.vertices;
  auto cam_vert = [&](int i) { return CamVert{vs[6 * i], vs[6 * i + 1], vs[6 * i + 2]}; };
  auto scr_vert = [&](int i) { return ScreenVert{vs[6 * i + 3], vs[6 * i + 4], vs[6 * i + 5]}; };
  const int nf = mesh.num_faces();
  const int32_t* fi = mesh.faces.data();
  // Fragments at exactly znear come only from clipping; keep them, reject rounding below.
  const float z_lo = s.znear * (1.0f - 1e-6f);
  for (int f = 0; f < nf; ++f) {
    const int a = fi[3 * f], b = fi[3 * f + 1], c = fi[3 * f + 2];
    const float za = vs[6 * a + 2], zb = vs[6 * b + 2], zc = vs[6 * c + 2];
    ScreenVert tri[2][3];  // the face, or the one or two triangles of its part beyond znear
    int num_tri = 0;
    if (za >= s.znear && zb >= s.znear && zc >= s.znear) {
      const int8_t cull = mesh.face_cull[f];
      if (s.backface_culling && cull != 0 &&
          raster::FacesAway(cam_vert(a), cam_vert(b), cam_vert(c)) == (cull > 0))
        continue;
      tri[0][0] = scr_vert(a), tri[0][1] = scr_vert(b), tri[0][2] = scr_vert(c);
      num_tri = 1;
    } else {
      if (za < s.znear && zb < s.znear && zc < s.znear) continue;  // wholly behind znear
      const CamVert in[3] = {cam_vert(a), cam_vert(b), cam_vert(c)};
      CamVert poly[4];
      const int n = raster::ClipNear(in, s.znear, poly);
      ScreenVert sp[4];
      for (int i = 0; i < n; ++i) sp[i] = raster::Project(poly[i], loop.camera);
      for (int i = 1; i + 1 < n; ++i, ++num_tri)
        tri[num_tri][0] = sp[0], tri[num_tri][1] = sp[i], tri[num_tri][2] = sp[i + 1];
    }
    const float bias = s.coincident_tolerance_mm * float(mesh.face_priority[f]);
    for (int i = 0; i < num_tri; ++i) {
      raster::Triangle t;
      if (raster::Setup(tri[i][0], tri[i][1], tri[i][2], s.width, s.height, &t))
        DrawTriangle(t, z_lo, s.zfar, bias, f, loop.buffers);
    }
  }
}

}  // namespace

void RasterizeOne(const RasterMesh& mesh, const Intrinsics& cam, const Mat4& pose,
                  const RasterSettings& s, int32_t* pix_to_face, float* zbuf,
                  RasterScratch* scratch) {
  const int npix = s.width * s.height;
  const float none = std::numeric_limits<float>::infinity();
  scratch->best.assign(size_t(npix) + kLanes, none);
  scratch->depth.resize(size_t(npix) + kLanes);
  scratch->face.resize(size_t(npix) + kLanes);
  const PixelBuffers buf{scratch->best.data(), scratch->depth.data(), scratch->face.data(),
                         s.width};
  float m[12];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) m[r * 4 + c] = float(pose(r, c));
  const raster::Pinhole k{float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)};

  // Per vertex once: camera coordinates (x, y, z) and projection (sx, sy, iz).
  const int nv = mesh.num_vertices();
  scratch->vertices.resize(size_t(nv) * 6);
  float* vs = scratch->vertices.data();
  const float* mv = mesh.vertices.data();
  for (int i = 0; i < nv; ++i) {
    const CamVert c = raster::Transform(m, mv[3 * i], mv[3 * i + 1], mv[3 * i + 2]);
    const ScreenVert p = raster::Project(c, k);
    float* o = vs + 6 * i;
    o[0] = c.x, o[1] = c.y, o[2] = c.z, o[3] = p.x, o[4] = p.y, o[5] = p.iz;
  }
  DrawFaces({&mesh, vs, k, &s, buf});
  for (int i = 0; i < npix; ++i) {
    const bool hit = buf.best[i] < none;
    pix_to_face[i] = hit ? buf.face[i] : -1;
    zbuf[i] = hit ? buf.depth[i] : -1.0f;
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
    RasterScratch scratch;
#pragma omp for schedule(dynamic)
    for (int b = 0; b < out.batch; ++b)
      RasterizeOne(mesh, cam, cam_from_model[b], s, out.pix_to_face.data() + b * npix,
                   out.zbuf.data() + b * npix, &scratch);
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
