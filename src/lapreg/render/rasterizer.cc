#include "lapreg/render/rasterizer.h"

#include <omp.h>
#if defined(__SSE__)
#include <pmmintrin.h>
#endif

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <iterator>
#include <limits>
#include <stdexcept>

#include "lapreg/render/raster_geometry.h"
#include "lapreg/render/rasterizer_lanes.h"
#include "lapreg/render/surface_caps.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/lanes.h"
#include "lapreg/util/vector_memory.h"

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
  SurfaceCaps caps = CapSurfaces(mesh, face_group);
  r.vertices.reserve(mesh.vertices.size() * 3);
  for (const auto& v : mesh.vertices) r.vertices.insert(r.vertices.end(), {v.x(), v.y(), v.z()});
  r.faces.reserve(mesh.faces.size() * 3);
  for (const auto& f : mesh.faces) r.faces.insert(r.faces.end(), {f[0], f[1], f[2]});
  r.face_priority =
      face_priority.empty() ? std::vector<uint8_t>(mesh.faces.size(), 0) : std::move(face_priority);
  r.face_cull = std::move(caps.face_cull);
  // A cap must be at least as near, biased, as any face of its group behind it.
  std::vector<uint8_t> group_priority;
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    const size_t g = face_group.empty() ? 0 : face_group[f];
    if (g >= group_priority.size()) group_priority.resize(g + 1, 0);
    group_priority[g] = std::max(group_priority[g], r.face_priority[f]);
  }
  for (size_t c = 0; c < caps.faces.size(); ++c) {
    const auto& t = caps.faces[c];
    r.cap_faces.insert(r.cap_faces.end(), {t[0], t[1], t[2]});
    r.cap_priority.push_back(group_priority[caps.group[c]]);
  }
  r.cap_cull = std::move(caps.cull);
  // The planes in double from the float vertices, so that only their rounding to float (far
  // below AwayTest's margin) separates them from the faces'.
  const int nf = r.num_faces(), stride = (nf + 15) / 16 * 16;
  r.face_planes.assign(4 * size_t(stride), 0.0f);
  auto vertex = [&](int i) {
    return Vec3(r.vertices[3 * i], r.vertices[3 * i + 1], r.vertices[3 * i + 2]);
  };
  for (int f = 0; f < nf; ++f) {
    if (r.face_cull[f] == 0) continue;
    const Vec3 a = vertex(r.faces[3 * f]), b = vertex(r.faces[3 * f + 1]),
               c = vertex(r.faces[3 * f + 2]);
    const Vec3 n = (b - a).cross(c - a);
    if (!(n.norm() > 0)) continue;
    const Vec3 u = n.normalized() * double(r.face_cull[f]);
    for (int k = 0; k < 3; ++k) r.face_planes[k * size_t(stride) + f] = float(u[k]);
    r.face_planes[3 * size_t(stride) + f] = float(u.dot(a));
  }
  if (r.num_vertices() > 0) {
    Vec3 lo = vertex(0), hi = lo;
    for (int i = 1; i < r.num_vertices(); ++i)
      lo = lo.cwiseMin(vertex(i)), hi = hi.cwiseMax(vertex(i));
    const Vec3 centre = 0.5 * (lo + hi);
    double radius = 0;
    for (int i = 0; i < r.num_vertices(); ++i)
      radius = std::max(radius, (vertex(i) - centre).norm());
    for (int k = 0; k < 3; ++k) r.bounds[k] = float(centre[k]);
    // Rounded up, and wide enough for the float centre.
    r.bounds[3] = float(radius * (1 + 1e-6) + 1e-6 * centre.norm());
  }
  return r;
}

raster::AwayTest AwayTestFor(const RasterMesh& mesh, const float m[12], const RasterSettings& s) {
  raster::AwayTest a{{0, 0, 0}, std::numeric_limits<float>::infinity()};
  if (!s.backface_culling || mesh.plane_stride() < mesh.num_faces() || mesh.num_faces() == 0)
    return a;
  Mat3 rotation;
  Vec3 t;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) rotation(r, c) = m[4 * r + c];
    t[r] = m[4 * r + 3];
  }
  // A mirroring pose would flip the screen areas' signs but not the planes' sides.
  if (!(rotation.determinant() > 0)) return a;
  const Vec3 centre(mesh.bounds[0], mesh.bounds[1], mesh.bounds[2]);
  const double radius = mesh.bounds[3];
  // Every vertex's camera z, as Transform rounds it, at least znear: the bound on z and a
  // slack far above Transform's rounding (a few float ulps of its terms).
  const double z_min = rotation.row(2).dot(centre) + t[2] - rotation.row(2).norm() * radius;
  const double slack = 1e-4 * (1 + t.norm() + 3 * (centre.norm() + radius));
  if (!(z_min >= s.znear + slack)) return a;
  const Vec3 eye = -rotation.inverse() * t;
  for (int k = 0; k < 3; ++k) a.eye[k] = float(eye[k]);
  a.margin = float(raster::kAwayCosine * ((eye - centre).norm() + radius));
  return a;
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
// compiler emits AVX-512, AVX2 or pairs of SSE2 instructions, per clone of RasterizeImage below.
using namespace lanes;

// Faces (n of them) whose classes are in face_class, appended by class to the first kLists
// lists, branch-free (in a pass of its own: inside ClassifyFaces' vector loop it was 5 %
// slower). kMostlySkipped: eight kSkip faces in a row are passed over in one test.
template <int kLists, bool kMostlySkipped = false>
LAPREG_LANES_INLINE void SortFaces(const int32_t* faces, const uint8_t* face_class, int n,
                                   int32_t* const* list, int* count) {
  for (int i = 0; i < n; ++i) {
    if constexpr (kMostlySkipped) {
      constexpr uint64_t kEightSkips = 0x0101010101010101u * kSkip;
      uint64_t eight;
      if (i + 8 <= n && (std::memcpy(&eight, face_class + i, 8), eight == kEightSkips)) {
        i += 7;
        continue;
      }
    }
    const int c = face_class[i];
    for (int k = 0; k < kLists; ++k) {
      list[k][count[k]] = faces[i];
      count[k] += c == k;
    }
  }
}

// faces[0..n) classified (ClassifyFaces) and appended by class to the first num_lists (kClip + 1
// or kNumLists) lists: where kWide (the AVX-512 code path) sixteen at a time and straight into
// the lists, else eight at a time and sorted in a pass of their own. kMostlySkipped: SortFaces'.
template <bool kWide, bool kMostlySkipped = false>
LAPREG_LANES_INLINE void ClassifyIntoLists(const ImageJob& job, const int32_t* faces, int n,
                                           bool away, const Box& within, int32_t* const* list,
                                           int* count, int num_lists) {
  if constexpr (kWide) {
    ClassifyFacesWide(job, faces, n, away, within, list, count, num_lists);
  } else {
    ClassifyFaces<Floats>(job, faces, n, away, within, ClassBytes{job.face_class});
    if (num_lists == kNumLists)
      SortFaces<kNumLists, kMostlySkipped>(faces, job.face_class, n, list, count);
    else
      SortFaces<kClip + 1, kMostlySkipped>(faces, job.face_class, n, list, count);
  }
}

// The winners into the caller's buffers: the face or -1, and camera z or -1.
LAPREG_LANES_INLINE void Resolve(const ImageJob& job) {
  const PixelBuffers& buf = job.buffers;
  const int npix = job.settings->height * job.settings->width;
  auto tile = [&](int i, Ints* face, Floats* z) {
    const Ints hit = LoadVector<Floats>(buf.best + i) > 0.0f;
    *face = hit ? LoadVector<Ints>(buf.face + i) : Ints{} - 1;
    *z = hit ? 1.0f / LoadVector<Floats>(buf.iz + i) : Floats{} - 1.0f;
  };
  Ints face;
  Floats z;
  int i = 0;
  for (; i + kLanes <= npix; i += kLanes) {
    tile(i, &face, &z);
    StoreVector(job.pix_to_face + i, face);
    StoreVector(job.zbuf + i, z);
  }
  if (i < npix) {  // the scratch has a tile beyond the image, the outputs have not
    tile(i, &face, &z);
    std::memcpy(job.pix_to_face + i, &face, (npix - i) * sizeof(int32_t));
    std::memcpy(job.zbuf + i, &z, (npix - i) * sizeof(float));
  }
}

// The faces of a small and a large list whose boxes meet `box`, into `buf`. kWide: as
// RasterizeImage's.
template <bool kWide>
LAPREG_LANES_INLINE void DrawFaces(const ImageJob& job, const int32_t* small, int num_small,
                                   const int32_t* large, int num_large, const Box& box,
                                   const PixelBuffers& buf) {
  if constexpr (kWide) {
    DrawSmallFacesWide(job, small, num_small, box, buf);
    DrawLargeFacesWide(job, large, num_large, box, buf);
  } else {
    DrawSmallList<Floats>(job, small, num_small, box, buf, job.fragments);
    DrawLargeList<Floats>(job, large, num_large, box, buf);
  }
}

// Rows y0..y1 of `buf` emptied.
LAPREG_LANES_INLINE void ClearRows(const PixelBuffers& buf, int y0, int y1) {
  std::fill(buf.best + size_t(y0) * buf.width, buf.best + size_t(y1 + 1) * buf.width, 0.0f);
}

// DrawTriangle's fragments of a cap: they mark the pixels (0xff in `hole`) where they are at
// least as near, biased, as the drawn fragment in `best`, and the lanes that marked one in `any`.
struct MarkHoles {
  const float* best;
  uint8_t* hole;
  Ints* any;
  LAPREG_LANES_INLINE void operator()(size_t pixel, size_t, Ints in, Floats biased, Floats) const {
    const Ints mark = in & (biased >= LoadVector<Floats>(best + pixel));
    StoreVector(hole + pixel,
                LoadVector<Bytes>(hole + pixel) | __builtin_convertvector(mark, Bytes));
    *any |= mark;
  }
};

// The culled faces at the pixels where the camera may see through a hole (RasterMesh): where a
// cap that is not culled is at least as near, biased, as the drawn fragments (job.hole marks
// them), the culled faces whose boxes meet those pixels are drawn into job.holes, and win there
// by FragmentKey's order. Nothing to do in most images: the holes are small and seldom face the
// camera. The culled faces: those of lists kCulledSmall and kCulledLarge, and the num_away of
// job.away, which are classified only here. job.hole is all zero before and after.
template <bool kWide>
LAPREG_LANES_INLINE void DrawThroughHoles(const ImageJob& job, int32_t* const* list, int* count,
                                          int num_away) {
  const RasterMesh& mesh = *job.mesh;
  const RasterSettings& s = *job.settings;
  const float* vs = job.vertices;
  const PixelBuffers& buf = job.buffers;
  Box holes;  // the boxes of the cap triangles that mark a pixel
  for (int i = 0; i < mesh.num_caps(); ++i) {
    CamVert c[3];
    for (int k = 0; k < 3; ++k) {
      const float* v = vs + 6 * mesh.cap_faces[3 * i + k];
      c[k] = {v[0], v[1], v[2]};
    }
    if (raster::Culled(c, mesh.cap_cull[i], s.znear, job.camera)) continue;
    raster::Triangle tris[2];
    const int n = raster::FaceTriangles(c, s.znear, job.camera, s.width, s.height, tris);
    const float bias = s.coincident_tolerance_mm * float(mesh.cap_priority[i]);
    for (int k = 0; k < n; ++k) {
      Ints any = {};
      DrawTriangle<Floats>(tris[k], job.window, bias, s.width, MarkHoles{buf.best, job.hole, &any});
      if (AcrossLanes(any, [](Ints a, Ints b) { return a | b; }))
        holes.Add(tris[k].x0, tris[k].x1, tris[k].y0, tris[k].y1);
    }
  }
  if (holes.empty()) return;
  // Only the faces whose boxes meet the holes': the others cannot reach a marked pixel, and
  // setting them all up cost as much as the image's own faces where a hole showed.
  ClassifyIntoLists<kWide, true>(job, job.away, num_away, true, holes, list, count, kNumLists);
  const PixelBuffers& aux = job.holes;
  ClearRows(aux, holes.y0, holes.y1);
  DrawFaces<kWide>(job, list[kCulledSmall], count[kCulledSmall], list[kCulledLarge],
                   count[kCulledLarge], holes, aux);
  // Where a culled face's fragment precedes the drawn one in FragmentKey's order, it wins.
  for (int y = holes.y0; y <= holes.y1; ++y)
    for (int x = holes.x0; x <= holes.x1; ++x) {
      const size_t p = size_t(y) * s.width + x;
      if (job.hole[p] && aux.best[p] > 0.0f)
        KeepFirst(buf, int32_t(p), BitsAt(aux.best + p), uint32_t(aux.face[p]), BitsAt(aux.iz + p));
      job.hole[p] = 0;
    }
}

// One image. Always inlined into one function per instruction set below, together with the
// templates of raster_geometry.h (flatten), so that each is compiled for its own. kWide: the
// AVX-512 code path, whose stages on faces and vertices run sixteen lanes wide from
// rasterizer_wide.cc (rasterizer_lanes.h).
template <bool kWide>
LAPREG_LANES_INLINE void RasterizeImage(const ImageJob& job) {
  if constexpr (kWide)
    TransformVerticesWide(job);
  else
    TransformVertices<Floats>(job);
  const RasterMesh& mesh = *job.mesh;
  const RasterSettings& s = *job.settings;
  const float* vs = job.vertices;
  int num_away, num_candidates;
  if constexpr (kWide)
    num_candidates = SelectFacesWide(job, &num_away);
  else
    num_candidates = SelectFaces<Floats>(job, &num_away);
  // The faces to draw, by class into lists. Each is drawn on its own: the order of the faces
  // does not matter (FragmentKey's), and the phases keep the small faces' single-pixel writes
  // out of the way of the large faces' vector reads of the same pixels, which would wait for
  // them. The culled faces' lists exist only where the mesh has caps.
  const int nf = mesh.num_faces();
  int32_t* list[kNumLists];
  int count[kNumLists] = {};
  for (int c = 0; c < kNumLists; ++c) list[c] = job.face_list + c * size_t(nf + kMaxLanes);
  const Box image = {0, s.width - 1, 0, s.height - 1};
  ClassifyIntoLists<kWide>(job, job.candidates, num_candidates, false, image, list, count,
                           mesh.num_caps() > 0 ? kNumLists : kClip + 1);
  DrawFaces<kWide>(job, list[kSmall], count[kSmall], list[kLarge], count[kLarge], image,
                   job.buffers);
  // A face through znear: the one or two triangles of its part beyond, each set up on its own.
  const int32_t* fi = mesh.faces.data();
  for (int i = 0; i < count[kClip]; ++i) {
    const int f = list[kClip][i];
    CamVert c[3];
    for (int k = 0; k < 3; ++k) {
      const float* v = vs + 6 * fi[3 * f + k];
      c[k] = {v[0], v[1], v[2]};
    }
    raster::Triangle tris[2];
    const int n = raster::FaceTriangles(c, s.znear, job.camera, s.width, s.height, tris);
    for (int k = 0; k < n; ++k)
      DrawTriangle<Floats>(tris[k], job.window, FaceBias(job, f), s.width,
                           KeepNearest(job.buffers, f));
  }
  if (mesh.num_caps() > 0 && count[kCulledSmall] + count[kCulledLarge] + num_away > 0)
    DrawThroughHoles<kWide>(job, list, count, num_away);
  if (job.pix_to_face) Resolve(job);
}

// The code paths, best first, each with the test of whether this CPU runs it. (Explicit
// functions rather than GCC's target_clones, so that tests can run every path.)
struct CodePath {
  const char* name;
  void (*rasterize)(const ImageJob&);
  bool (*runs)();
  bool wide;  // sixteen lanes (RasterizeImage<true>)
};
#define LAPREG_CODE_PATH(fn, target_attr, wide) \
  target_attr __attribute__((flatten)) void fn(const ImageJob& job) { RasterizeImage<wide>(job); }
#if defined(LAPREG_RASTER_CLONES)
LAPREG_CODE_PATH(RasterizeImageV4, __attribute__((target("arch=x86-64-v4"))), true)
LAPREG_CODE_PATH(RasterizeImageAvx2, __attribute__((target("avx2"))), false)
#endif
LAPREG_CODE_PATH(RasterizeImagePlain, , false)
#undef LAPREG_CODE_PATH
const CodePath kCodePaths[] = {
#if defined(LAPREG_RASTER_CLONES)
    {"x86-64-v4", RasterizeImageV4, [] { return bool(__builtin_cpu_supports("x86-64-v4")); }, true},
    {"avx2", RasterizeImageAvx2, [] { return bool(__builtin_cpu_supports("avx2")); }, false},
#endif
    {"plain", RasterizeImagePlain, [] { return true; }, false},
};
std::atomic<const CodePath*> g_forced_path{nullptr};

const CodePath& CodePathInUse() {
  static const CodePath* best = [] {
    for (const CodePath& p : kCodePaths)
      if (p.runs()) return &p;
    return &kCodePaths[std::size(kCodePaths) - 1];
  }();
  const CodePath* forced = g_forced_path.load(std::memory_order_relaxed);
  return forced ? *forced : *best;
}

}  // namespace

std::vector<std::string> RasterCodePaths() {
  std::vector<std::string> names;
  for (const CodePath& p : kCodePaths)
    if (p.runs()) names.push_back(p.name);
  return names;
}

void ForceRasterCodePath(const std::string& name) {
  if (name.empty()) {
    g_forced_path = nullptr;
    return;
  }
  for (const CodePath& p : kCodePaths)
    if (p.runs() && name == p.name) {
      g_forced_path = &p;
      return;
    }
  FailInput("raster code path", "'" + name + "' is not compiled in or not run by this CPU");
}

bool RasterCodePathIsWide() { return CodePathInUse().wide; }

namespace {
// IEEE denormals for the duration of one image, whatever the caller's mode
// (raster::CoverThreshold compares with the least denormal; LibTorch's set_flush_denormal, for
// one, sets denormals-are-zero and flush-to-zero), so that its Fragments do not depend on it.
class IeeeDenormals {
 public:
#if defined(__SSE__)
  IeeeDenormals() : saved_(_mm_getcsr()) {
    if (saved_ & kFlushBits) _mm_setcsr(saved_ & ~kFlushBits);
  }
  ~IeeeDenormals() {
    if (saved_ & kFlushBits) _mm_setcsr(saved_);
  }

 private:
  static constexpr unsigned kFlushBits = _MM_FLUSH_ZERO_MASK | _MM_DENORMALS_ZERO_MASK;
  unsigned saved_;
#endif
};
}  // namespace

void RasterizeOne(const RasterMesh& mesh, const Intrinsics& cam, const Mat4& pose,
                  const RasterSettings& s, RasterScratch* scratch, int32_t* pix_to_face,
                  float* zbuf) {
  if (!pix_to_face != !zbuf)
    throw std::invalid_argument("RasterizeOne: pix_to_face and zbuf are given together or not");
  const IeeeDenormals ieee_denormals;
  const int npix = s.width * s.height;
  scratch->best.assign(size_t(npix) + kLanes, 0.0f);
  scratch->iz.resize(size_t(npix) + kLanes);
  scratch->face.resize(size_t(npix) + kLanes);
  const PixelBuffers buf{scratch->best.data(), scratch->iz.data(), scratch->face.data(), s.width};
  float m[12];
  ToPoseRows(pose, m);
  const raster::Pinhole k = ToPinhole(cam);
  // Two floats beyond the last row: LoadVertexLanes reads eight from a row's start.
  scratch->vertices.resize(size_t(mesh.num_vertices()) * 6 + 2);
  scratch->candidates.resize(size_t(mesh.num_faces()) + kMaxLanes);
  scratch->away.resize(size_t(mesh.num_faces()) + kMaxLanes);
  scratch->face_class.resize(mesh.num_faces());
  scratch->face_list.resize(size_t(mesh.num_faces() + kMaxLanes) * kNumLists);
  PixelBuffers holes{};
  if (mesh.num_caps() > 0) {
    scratch->hole_best.resize(size_t(npix) + kLanes);
    scratch->hole_iz.resize(size_t(npix) + kLanes);
    scratch->hole_face.resize(size_t(npix) + kLanes);
    scratch->hole.resize(size_t(npix) + kLanes);  // new entries zero, as the old ones are
    holes = {scratch->hole_best.data(), scratch->hole_iz.data(), scratch->hole_face.data(),
             s.width};
  }
  FragmentList fragments;
  CodePathInUse().rasterize(
      {&mesh, m, k, AwayTestFor(mesh, m, s), s.Window(), &s, scratch->vertices.data(), buf,
       scratch->candidates.data(), scratch->away.data(), scratch->face_class.data(),
       scratch->face_list.data(), &fragments, holes, scratch->hole.data(), pix_to_face, zbuf});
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
      RasterizeOne(mesh, cam, cam_from_model[b], s, &scratch, out.pix_to_face.data() + b * npix,
                   out.zbuf.data() + b * npix);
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
