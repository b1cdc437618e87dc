// The CUDA rasteriser's work, written once as stages of independent threads (__host__
// __device__ under nvcc): rasterizer_cuda.cu launches each stage as one kernel, and
// RunStagesOnHost runs the same threads one after another, so the kernels' algorithm is tested
// against the CPU rasteriser on every machine, GPU or not. Within a stage, threads either write
// disjoint pixels or meet only in atomic minima over a total order (the 64-bit fragment keys), so
// every order of a stage's threads, the GPU's or the host's, leaves the same buffers.
//
// The stages: clear the keys; (draw) one thread per (image, face) sets the face up and takes the
// minimum of its fragments' keys at their pixels, so the winner is the CPU's (key order, not
// arrival order); where the mesh has caps (RasterMesh) and culling is on, (caps) one thread per
// (image, cap) takes the minimum of the caps' keys' upper halves (their biased depth), (holes)
// one thread per pixel marks where that is at least as near as the drawn fragments, and (draw
// culled) draws the culled faces there; (resolve) one thread per pixel turns the winning key
// into pix_to_face and recomputes the winner's exact depth with the same functions.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "lapreg/render/raster_geometry.h"
#include "lapreg/render/rasterizer.h"

namespace lapreg {
namespace raster {

/// The mesh's arrays (all on the device, or all on the host), as RasterMesh holds them.
struct StageMesh {
  const float* vertices = nullptr;        // [V, 3]
  const int32_t* faces = nullptr;         // [F, 3]
  const uint8_t* priority = nullptr;      // [F]
  const int8_t* cull = nullptr;           // [F], see RasterMesh::face_cull
  const int32_t* cap_faces = nullptr;     // [C, 3]
  const uint8_t* cap_priority = nullptr;  // [C]
  const int8_t* cap_cull = nullptr;       // [C]
  int num_faces = 0, num_caps = 0;
};

/// The per-image arrays.
struct StageImages {
  float* poses = nullptr;              // [B, 12]: ToPoseRows
  unsigned long long* keys = nullptr;  // [B, H, W]: the nearest fragment's key (FragmentKey)
  unsigned int* cap_bits = nullptr;    // [B, H, W] where there are caps: their nearest key's
                                       // upper half
  uint8_t* hole = nullptr;             // [B, H, W] where there are caps: culled faces show
  int32_t* pix_to_face = nullptr;      // [B, H, W]: Fragments'
  float* zbuf = nullptr;               // [B, H, W]: Fragments'
};

/// The one parameter struct of every stage.
struct StageParams {
  StageMesh mesh;
  StageImages images;
  int batch = 0, height = 0, width = 0;
  Pinhole k;
  float znear = 0, tolerance = 0;
  DepthWindow window;
  bool backface_culling = false;
  long long pixels() const { return (long long)batch * height * width; }
};

/// Everything but the arrays, from the settings and the render camera.
inline StageParams MakeStageParams(const RasterSettings& settings, const Intrinsics& render_camera,
                                   int batch) {
  StageParams p;
  p.batch = batch;
  p.height = settings.height;
  p.width = settings.width;
  p.k = ToPinhole(render_camera);
  p.znear = settings.znear;
  p.tolerance = settings.coincident_tolerance_mm;
  p.window = settings.Window();
  p.backface_culling = settings.backface_culling;
  return p;
}

/// StageImages::poses on the host: ToPoseRows of every image.
inline std::vector<float> PoseRowsOf(const std::vector<Mat4>& cam_from_model) {
  std::vector<float> rows(12 * cam_from_model.size());
  for (size_t b = 0; b < cam_from_model.size(); ++b) ToPoseRows(cam_from_model[b], &rows[12 * b]);
  return rows;
}

enum class Stage : int { kClear, kDraw, kCaps, kHoles, kDrawCulled, kResolve };

struct StageRun {
  Stage stage;
  long long threads;
};

inline constexpr int kNumStages = 6;

/// The stages of one call, in order, with their thread counts; returns how many: all six, or
/// clear, draw and resolve where the mesh has no caps or culling is off.
inline int StagesOf(const StageParams& p, StageRun runs[kNumStages]) {
  int n = 0;
  const long long draws = (long long)p.batch * p.mesh.num_faces;
  runs[n++] = {Stage::kClear, p.pixels()};
  runs[n++] = {Stage::kDraw, draws};
  if (p.backface_culling && p.mesh.num_caps > 0) {
    runs[n++] = {Stage::kCaps, (long long)p.batch * p.mesh.num_caps};
    runs[n++] = {Stage::kHoles, p.pixels()};
    runs[n++] = {Stage::kDrawCulled, draws};
  }
  runs[n++] = {Stage::kResolve, p.pixels()};
  return n;
}

namespace stages {

// For T = unsigned int or unsigned long long. The host runs a stage's threads one at a time.
template <class T>
LAPREG_HD void AtomicMin(T* at, T v) {
#ifdef __CUDA_ARCH__
  atomicMin(at, v);
#else
  if (v < *at) *at = v;
#endif
}

// Face `face` (three vertex indices) of image b in the camera frame.
LAPREG_HD void CameraFace(const StageParams& p, int b, const int32_t* face, CamVert c[3]) {
  const float* m = p.images.poses + 12 * b;
  for (int i = 0; i < 3; ++i) {
    const float* v = p.mesh.vertices + 3 * face[i];
    c[i] = Transform(m, v[0], v[1], v[2]);
  }
}

// Calls fragment(pixel in the image, iz) for each fragment of face c (FragmentAt).
template <class Fragment>
LAPREG_HD void DrawFace(const StageParams& p, const CamVert c[3], Fragment& fragment) {
  Triangle tris[2];
  const int n = FaceTriangles(c, p.znear, p.k, p.width, p.height, tris);
  for (int t = 0; t < n; ++t)
    for (int y = tris[t].y0; y <= tris[t].y1; ++y)
      for (int x = tris[t].x0; x <= tris[t].x1; ++x) {
        float iz;
        if (FragmentAt(tris[t], float(x), float(y), p.window, &iz))
          fragment(size_t(y) * p.width + x, iz);
      }
}

// The faces that are not culled (`culled` false), or the culled ones at the hole pixels.
struct FaceKeys {
  const StageParams& p;
  size_t image;
  int face;
  float bias;
  bool culled;
  LAPREG_HD void operator()(size_t i, float iz) const {
    if (!culled || p.images.hole[image + i])
      AtomicMin(p.images.keys + image + i,
                (unsigned long long)FragmentKey(BiasedInverseDepth(iz, bias), face));
  }
};

LAPREG_HD void Draw(const StageParams& p, long long id, bool culled) {
  const int b = int(id / p.mesh.num_faces), f = int(id % p.mesh.num_faces);
  CamVert c[3];
  CameraFace(p, b, p.mesh.faces + 3 * f, c);
  if (culled != (p.backface_culling && Culled(c, p.mesh.cull[f], p.znear, p.k))) return;
  FaceKeys keys{p, size_t(b) * p.height * p.width, f, p.tolerance * float(p.mesh.priority[f]),
                culled};
  DrawFace(p, c, keys);
}

struct CapKeys {
  const StageParams& p;
  size_t image;
  float bias;
  LAPREG_HD void operator()(size_t i, float iz) const {
    const uint64_t key = FragmentKey(BiasedInverseDepth(iz, bias), 0);
    AtomicMin(p.images.cap_bits + image + i, (unsigned int)(key >> 32));
  }
};

LAPREG_HD void Caps(const StageParams& p, long long id) {
  const int b = int(id / p.mesh.num_caps), cap = int(id % p.mesh.num_caps);
  CamVert c[3];
  CameraFace(p, b, p.mesh.cap_faces + 3 * cap, c);
  if (Culled(c, p.mesh.cap_cull[cap], p.znear, p.k)) return;
  CapKeys keys{p, size_t(b) * p.height * p.width, p.tolerance * float(p.mesh.cap_priority[cap])};
  DrawFace(p, c, keys);
}

LAPREG_HD void Resolve(const StageParams& p, long long i) {
  const unsigned long long key = p.images.keys[i];
  if (key == kEmptyKey) {
    p.images.pix_to_face[i] = -1;
    p.images.zbuf[i] = -1.0f;
    return;
  }
  const long long npix = (long long)p.height * p.width;
  const int f = int(key & 0xffffffffu);
  const int b = int(i / npix);
  const int x = int((i % npix) % p.width), y = int((i % npix) / p.width);
  p.images.pix_to_face[i] = f;
  CamVert c[3];
  CameraFace(p, b, p.mesh.faces + 3 * f, c);
  Triangle tris[2];
  const int n = FaceTriangles(c, p.znear, p.k, p.width, p.height, tris);
  for (int t = 0; t < n; ++t) {
    float iz;
    if (Sample(tris[t], float(x), float(y), &iz)) {
      p.images.zbuf[i] = 1.0f / iz;
      return;
    }
  }
}

}  // namespace stages

/// Thread `id` (< the stage's thread count, StagesOf) of stage `s`.
LAPREG_HD void RunStageThread(const StageParams& p, Stage s, long long id) {
  const StageImages& im = p.images;
  switch (s) {
    case Stage::kClear:
      im.keys[id] = kEmptyKey;
      if (im.cap_bits) im.cap_bits[id] = ~0u;
      break;
    case Stage::kDraw:
      stages::Draw(p, id, false);
      break;
    case Stage::kCaps:
      stages::Caps(p, id);
      break;
    case Stage::kHoles: {
      const unsigned int cap = im.cap_bits[id];
      im.hole[id] = cap != ~0u && cap <= (unsigned int)(im.keys[id] >> 32);
      break;
    }
    case Stage::kDrawCulled:
      stages::Draw(p, id, true);
      break;
    case Stage::kResolve:
      stages::Resolve(p, id);
      break;
  }
}

/// The stages run on the host, their threads one after another: the CUDA rasteriser's output,
/// computed without a GPU.
inline Fragments RunStagesOnHost(const RasterMesh& mesh, const RasterSettings& settings,
                                 const Intrinsics& render_camera,
                                 const std::vector<Mat4>& cam_from_model) {
  settings.Validate();
  StageParams p = MakeStageParams(settings, render_camera, int(cam_from_model.size()));
  p.mesh = {mesh.vertices.data(),  mesh.faces.data(),     mesh.face_priority.data(),
            mesh.face_cull.data(), mesh.cap_faces.data(), mesh.cap_priority.data(),
            mesh.cap_cull.data(),  mesh.num_faces(),      mesh.num_caps()};
  Fragments out = Fragments::Background(p.batch, p.height, p.width);
  const size_t npix = out.pix_to_face.size();
  std::vector<float> poses = PoseRowsOf(cam_from_model);
  std::vector<unsigned long long> keys(npix);
  std::vector<unsigned int> cap_bits(mesh.num_caps() > 0 ? npix : 0);
  std::vector<uint8_t> hole(cap_bits.size());
  p.images = {poses.data(),
              keys.data(),
              cap_bits.empty() ? nullptr : cap_bits.data(),
              hole.data(),
              out.pix_to_face.data(),
              out.zbuf.data()};
  StageRun runs[kNumStages];
  const int n = StagesOf(p, runs);
  for (int r = 0; r < n; ++r)
    for (long long id = 0; id < runs[r].threads; ++id) RunStageThread(p, runs[r].stage, id);
  return out;
}

}  // namespace raster
}  // namespace lapreg
