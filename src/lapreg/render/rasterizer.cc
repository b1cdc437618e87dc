#include "lapreg/render/rasterizer.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>

#include "lapreg/render/raster_geometry.h"
#include "lapreg/util/errors.h"

namespace lapreg {

using raster::CamVert;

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

raster::Pinhole ToPinhole(const Intrinsics& k) {
  return {float(k.fx), float(k.fy), float(k.cx), float(k.cy)};
}

void ToPoseRows(const Mat4& cam_from_model, float rows[12]) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) rows[r * 4 + c] = float(cam_from_model(r, c));
}

namespace {

// Eight lanes at a time (vertices, faces, pixels of a row), in GCC's generic vectors: the
// compiler emits AVX2 or pairs of SSE2 instructions, per clone of RasterizeImage below.
constexpr int kLanes = 8;
typedef float Floats __attribute__((vector_size(4 * kLanes)));
typedef int32_t Ints __attribute__((vector_size(4 * kLanes)));

// Always inlined, so that each clone of RasterizeImage compiles them for its own instruction set.
#define LAPREG_LANES_INLINE inline __attribute__((always_inline))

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

}  // namespace

// raster_geometry.h's setup on vectors of faces: their conversions to and from integers.
namespace raster {
template <>
struct Num<Floats> {
  using Int = Ints;
  LAPREG_LANES_INLINE static Ints ToInt(Floats v) { return __builtin_convertvector(v, Ints); }
  LAPREG_LANES_INLINE static Floats ToFloat(Ints i) { return __builtin_convertvector(i, Floats); }
};
}  // namespace raster

namespace {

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

// One image: its inputs, scratch and outputs.
struct ImageJob {
  const RasterMesh* mesh;
  const float* m;  // [12] row-major [R | t], cam_from_model
  raster::Pinhole camera;
  const RasterSettings* settings;
  float* vertices;  // [V, 6] scratch: camera x, y, z and screen x, y, 1/z
  PixelBuffers buffers;
  uint8_t* face_class;   // [F] scratch, see ClassifyFaces
  int32_t* face_list;    // [F] scratch
  int32_t* pix_to_face;  // [H, W] output
  float* zbuf;           // [H, W] output
};

enum FaceClass : uint8_t { kSkip = 0, kDraw = 1, kClip = 2 };

// Sorts the faces of an image, eight at a time and without a branch: which faces are in view,
// culled or empty is a coin toss for the branch predictor, and deciding it face by face cost as
// much as drawing the faces that survive (about half). kDraw: in front of znear, not culled,
// and its box holds a pixel centre (the first tests of raster::SetupEdges, which the drawn faces
// still pass through); kClip: it crosses znear; kSkip: neither.
LAPREG_LANES_INLINE void ClassifyFaces(const ImageJob& job) {
  const RasterMesh& mesh = *job.mesh;
  const RasterSettings& s = *job.settings;
  const float* vs = job.vertices;
  const int32_t* fi = mesh.faces.data();
  const int8_t* cull = mesh.face_cull.data();
  const Floats zero = {}, zn = zero + s.znear;
  const Floats x_last = zero + float(s.width - 1), y_last = zero + float(s.height - 1);
  const Ints culling = Ints{} - int32_t(s.backface_culling);
  const int nf = mesh.num_faces();
  for (int f0 = 0; f0 < nf; f0 += kLanes) {
    // The lanes' vertices, transposed: attribute j (camera x, y, z, screen x, y) of vertex k.
    float g[3][5][kLanes];
    int32_t cull_lane[kLanes];
    for (int l = 0; l < kLanes; ++l) {
      const int f = std::min(f0 + l, nf - 1);
      for (int k = 0; k < 3; ++k)
        for (int j = 0; j < 5; ++j) g[k][j][l] = vs[6 * fi[3 * f + k] + j];
      cull_lane[l] = cull[f];
    }
    Floats v[3][5];
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 5; ++j) v[k][j] = Load<Floats>(g[k][j]);
    const Ints cl = Load<Ints>(cull_lane);
    const Ints fa = v[0][2] >= zn, fb = v[1][2] >= zn, fc = v[2][2] >= zn;
    const Ints away = raster::AwayProduct(v[0][0], v[0][1], v[0][2], v[1][0], v[1][1], v[1][2],
                                          v[2][0], v[2][1], v[2][2]) > zero;
    const Ints culled = culling & (cl != 0) & (away == (cl > 0));
    const Floats minx = raster::Min3(v[0][3], v[1][3], v[2][3]);
    const Floats maxx = raster::Max3(v[0][3], v[1][3], v[2][3]);
    const Floats miny = raster::Min3(v[0][4], v[1][4], v[2][4]);
    const Floats maxy = raster::Max3(v[0][4], v[1][4], v[2][4]);
    // As SetupEdges: the box must overlap the image (a NaN fails) and hold a pixel centre.
    const Ints in_view = (maxx >= zero) & (maxy >= zero) & (minx <= x_last) & (miny <= y_last);
    Floats x0, x1, y0, y1;
    raster::CentreSpan(minx, maxx, x_last, &x0, &x1);
    raster::CentreSpan(miny, maxy, y_last, &y0, &y1);
    const Ints centre = (x0 <= x1) & (y0 <= y1);
    const Ints front = fa & fb & fc;
    const Ints cls = (front & ~culled & in_view & centre & int32_t(kDraw)) |
                     (~front & (fa | fb | fc) & int32_t(kClip));
    for (int l = 0; l < kLanes && f0 + l < nf; ++l) job.face_class[f0 + l] = uint8_t(cls[l]);
  }
}

// Per vertex once, eight at a time: camera coordinates and projection.
LAPREG_LANES_INLINE void TransformVertices(const ImageJob& job) {
  const int nv = job.mesh->num_vertices();
  const float* mv = job.mesh->vertices.data();
  for (int i0 = 0; i0 < nv; i0 += kLanes) {
    float g[3][kLanes];  // model x, y, z by lane
    for (int l = 0; l < kLanes; ++l)
      for (int j = 0; j < 3; ++j) g[j][l] = mv[3 * std::min(i0 + l, nv - 1) + j];
    const raster::CamVertOf<Floats> c =
        raster::Transform(job.m, Load<Floats>(g[0]), Load<Floats>(g[1]), Load<Floats>(g[2]));
    const raster::ScreenVertOf<Floats> p = raster::Project(c, job.camera);
    for (int l = 0; l < kLanes && i0 + l < nv; ++l) {
      float* o = job.vertices + 6 * (i0 + l);
      o[0] = c.x[l], o[1] = c.y[l], o[2] = c.z[l], o[3] = p.x[l], o[4] = p.y[l], o[5] = p.iz[l];
    }
  }
}

// The winners into the caller's buffers; -1 where no face won.
LAPREG_LANES_INLINE void Resolve(const ImageJob& job) {
  const PixelBuffers& buf = job.buffers;
  const int npix = job.settings->height * job.settings->width;
  const Floats none = Floats{} + std::numeric_limits<float>::infinity();
  auto tile = [&](int i, Ints* face, Floats* z) {
    const Ints hit = Load<Floats>(buf.best + i) < none;
    *face = hit ? Load<Ints>(buf.face + i) : Ints{} - 1;
    *z = hit ? Load<Floats>(buf.depth + i) : Floats{} - 1.0f;
  };
  Ints face;
  Floats z;
  int i = 0;
  for (; i + kLanes <= npix; i += kLanes) {
    tile(i, &face, &z);
    Store(job.pix_to_face + i, face);
    Store(job.zbuf + i, z);
  }
  if (i < npix) {  // the scratch has a tile beyond the image, the outputs have not
    tile(i, &face, &z);
    std::memcpy(job.pix_to_face + i, &face, (npix - i) * sizeof(int32_t));
    std::memcpy(job.zbuf + i, &z, (npix - i) * sizeof(float));
  }
}

// One image, compiled twice on x86-64: for CPUs with AVX2 and for any other; the loader picks
// one. Flattened, so that the templates of raster_geometry.h are compiled into each clone too.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(LAPREG_NO_SIMD_CLONES)
__attribute__((target_clones("avx2", "default")))
#endif
__attribute__((flatten)) void
RasterizeImage(const ImageJob& job) {
  TransformVertices(job);
  const RasterMesh& mesh = *job.mesh;
  const RasterSettings& s = *job.settings;
  const float* vs = job.vertices;
  auto cam_vert = [&](int i) { return CamVert{vs[6 * i], vs[6 * i + 1], vs[6 * i + 2]}; };
  ClassifyFaces(job);
  // The faces to draw, in increasing order (the tie rule below needs it), gathered branch-free.
  const int nf = mesh.num_faces();
  int n = 0;
  for (int f = 0; f < nf; ++f) {
    job.face_list[n] = f;
    n += job.face_class[f] != kSkip;
  }
  const int32_t* fi = mesh.faces.data();
  const float z_lo = s.MinFragmentZ();
  auto bias = [&](int f) { return s.coincident_tolerance_mm * float(mesh.face_priority[f]); };
  // A face through znear: the one or two triangles of its part beyond, each set up on its own.
  auto draw_clipped = [&](int f) {
    const CamVert c[3] = {cam_vert(fi[3 * f]), cam_vert(fi[3 * f + 1]), cam_vert(fi[3 * f + 2])};
    raster::Triangle tris[2];
    const int n = raster::FaceTriangles(c, mesh.face_cull[f], s.backface_culling, s.znear,
                                        job.camera, s.width, s.height, tris);
    for (int k = 0; k < n; ++k) DrawTriangle(tris[k], z_lo, s.zfar, bias(f), f, job.buffers);
  };
  // The others eight at a time: set up together (raster_geometry.h's functions on vectors, the
  // scalar code's results in every lane), then drawn one by one in increasing order, which the
  // tie rule of DrawTriangle needs.
  for (int i0 = 0; i0 < n; i0 += kLanes) {
    const int lanes = std::min(kLanes, n - i0);
    float g[3][3][kLanes];  // screen x, y and 1/z of vertex k, by lane
    for (int l = 0; l < kLanes; ++l) {
      const int f = job.face_list[i0 + std::min(l, lanes - 1)];
      for (int k = 0; k < 3; ++k)
        for (int j = 0; j < 3; ++j) g[k][j][l] = vs[6 * fi[3 * f + k] + 3 + j];
    }
    raster::ScreenVertOf<Floats> v[3];
    for (int k = 0; k < 3; ++k)
      v[k] = {Load<Floats>(g[k][0]), Load<Floats>(g[k][1]), Load<Floats>(g[k][2])};
    raster::TriangleOf<Floats> t8;
    const Ints ok =
        raster::SetupEdges(v[0], v[1], v[2], s.width, s.height, &t8) & raster::SetupDepth(&t8);
    for (int l = 0; l < lanes; ++l) {
      const int f = job.face_list[i0 + l];
      if (job.face_class[f] == kClip) {
        draw_clipped(f);
      } else if (ok[l]) {
        raster::Triangle t;
        for (int k = 0; k < 3; ++k) {
          t.v[k] = {t8.v[k].x[l], t8.v[k].y[l], t8.v[k].iz[l]};
          t.e[k] = {t8.e[k].A[l], t8.e[k].B[l], t8.e[k].ox[l], t8.e[k].oy[l]};
          t.own[k] = t8.own[k][l] != 0;
        }
        t.P = t8.P[l], t.Q = t8.Q[l];
        t.x0 = t8.x0[l], t.x1 = t8.x1[l], t.y0 = t8.y0[l], t.y1 = t8.y1[l];
        DrawTriangle(t, z_lo, s.zfar, bias(f), f, job.buffers);
      }
    }
  }
  Resolve(job);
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
  ToPoseRows(pose, m);
  const raster::Pinhole k = ToPinhole(cam);
  scratch->vertices.resize(size_t(mesh.num_vertices()) * 6);
  scratch->face_class.resize(mesh.num_faces());
  scratch->face_list.resize(mesh.num_faces());
  RasterizeImage({&mesh, m, k, &s, scratch->vertices.data(), buf, scratch->face_class.data(),
                  scratch->face_list.data(), pix_to_face, zbuf});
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
