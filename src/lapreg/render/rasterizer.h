// Batched triangle rasterisation: for every pose of a batch, which face each pixel sees and at
// what depth. The CPU version runs here; rasterizer_cuda.h has the CUDA one, which shares its
// geometry (raster_geometry.h) and output layout.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "lapreg/geometry/camera.h"
#include "lapreg/geometry/se3.h"
#include "lapreg/model/mesh.h"
#include "lapreg/render/raster_geometry.h"

namespace lapreg {

struct RasterSettings {
  int height = 128;                      // render rows
  int width = 128;                       // render columns
  float znear = 1.0f;                    // mm; triangles are clipped to z >= znear
  float zfar = 10000.0f;                 // mm; fragments beyond are discarded
  float coincident_tolerance_mm = 0.1f;  // depth bias per priority level (BiasedInverseDepth)
  bool backface_culling = true;          // skip back faces of closed surfaces (exact, see below)
  // CPU threads; 0 = OpenMP's maximum (omp_get_max_threads): all cores, or OMP_NUM_THREADS.
  // LibTorch may lower it to one in a process that uses it (cli::SetTorchThreads raises it).
  int num_threads = 0;

  /// InputError naming the offending field unless the settings make sense.
  void Validate() const;
  /// The least camera z a fragment may have: znear less rounding. Fragments at exactly znear
  /// come only from clipping; they are kept, those rounded below are not.
  float MinFragmentZ() const { return znear * (1.0f - 1e-6f); }
  /// The inverse depths of fragments: 1/z from 1/zfar to 1/MinFragmentZ().
  raster::DepthWindow Window() const { return {1.0f / zfar, 1.0f / MinFragmentZ()}; }
};

/// A mesh as the rasteriser reads it: flat arrays, a priority per face (0 = lowest), which
/// faces may be culled when they face away, and the caps that make culling them exact.
///
/// Culling is exact (surface_caps.h): a face is cullable only when it is a sound face of a
/// group (a part: the liver, one landmark) that is closed, or closed by small caps over its
/// holes, and for a camera outside a closed surface the nearest hit of every ray on it is a
/// front face. So a culled face is drawn only at the pixels where the camera may see through a
/// hole: where a cap that is not itself culled is at least as near (in biased depth) as the
/// nearest fragment of the faces that are not culled. Caps are never drawn themselves. Open
/// parts (strips, patches) are never culled.
///
/// A cullable face in front of znear is culled when its screen area has the culled sign
/// (raster::Culled), or when the camera lies clearly behind its plane (raster::TurnedAway):
/// the second test needs no projected vertex, so the rasteriser rejects most back faces with
/// it before it reads their vertices; both find only faces turned away from the camera.
struct RasterMesh {
  std::vector<float> vertices;         // [V, 3] model frame, mm
  std::vector<int32_t> faces;          // [F, 3]
  std::vector<uint8_t> face_priority;  // [F]
  std::vector<int8_t> face_cull;       // [F]: 0 never; +1 / -1 cull when turned away from /
                                       // towards the camera (outward / inward winding)
  std::vector<int32_t> cap_faces;      // [C, 3]
  std::vector<uint8_t> cap_priority;   // [C]: the highest priority of the group it closes
  std::vector<int8_t> cap_cull;        // [C], as face_cull
  // [4, P]: per face its unit normal's x, y, z (towards the side from which face_cull culls
  // it), then the plane's offset d = n.p (mm); P is F rounded up to a multiple of 16 so that
  // vector loads need no tail. Zero (never turned away) for the faces that are never culled
  // and for degenerate ones.
  std::vector<float> face_planes;
  float bounds[4] = {0, 0, 0, 0};  // a ball holding every vertex: centre x, y, z, radius (mm)

  /// `face_group` (empty: one group) names the surface of each face for surface_caps.h.
  static RasterMesh From(const TriMesh& mesh, std::vector<uint8_t> face_priority = {},
                         const std::vector<uint8_t>& face_group = {});
  int num_vertices() const { return int(vertices.size() / 3); }
  int num_faces() const { return int(faces.size() / 3); }
  int num_caps() const { return int(cap_faces.size() / 3); }
  int plane_stride() const { return int(face_planes.size() / 4); }  // P above
  /// raster::TurnedAway for face f's plane.
  bool TurnedAway(int f, const raster::AwayTest& test) const {
    const float* p = face_planes.data() + f;
    const int stride = plane_stride();
    return raster::TurnedAway(p[0], p[stride], p[2 * stride], p[3 * stride], test);
  }
};

/// Rasteriser output, laid out like PyTorch3D's Fragments with one face per pixel.
struct Fragments {
  int batch = 0, height = 0, width = 0;
  std::vector<int32_t> pix_to_face;  // [B, H, W]; -1 = background
  std::vector<float> zbuf;           // [B, H, W]; camera z in mm; -1 = background

  size_t Index(int b, int y, int x) const { return (size_t(b) * height + y) * width + x; }
  /// `batch` images of height × width, every pixel background.
  static Fragments Background(int batch, int height, int width) {
    Fragments f;
    f.batch = batch;
    f.height = height;
    f.width = width;
    f.pix_to_face.assign(size_t(batch) * height * width, -1);
    f.zbuf.assign(f.pix_to_face.size(), -1.0f);
    return f;
  }
};

/// The render camera: `full` intrinsics scaled to the settings' resolution.
Intrinsics RenderIntrinsics(const Intrinsics& full, const RasterSettings& settings);

/// The rasterisers' float inputs: the render camera as a pinhole, and `cam_from_model`'s rows
/// [R | t] as raster_geometry.h's Transform reads them (row-major, 12 floats).
raster::Pinhole ToPinhole(const Intrinsics& render_camera);
void ToPoseRows(const Mat4& cam_from_model, float rows[12]);
/// The model-frame culling test (raster::AwayTest) of one image, from its pose rows: disabled
/// without culling, or where the mesh's ball is not clearly in front of znear (a face through
/// znear is never culled).
raster::AwayTest AwayTestFor(const RasterMesh& mesh, const float cam_from_model[12],
                             const RasterSettings& settings);

/// Rasterises `mesh` seen from each of `cam_from_model` (the nearest face wins, biased by
/// priority; ties by the fragment key of raster_geometry.h). Runs in parallel over images on the
/// CPU, with IEEE denormals whatever the calling thread's flush-to-zero mode (restored after each
/// image).
Fragments Rasterize(const RasterMesh& mesh, const Intrinsics& render_camera,
                    const std::vector<Mat4>& cam_from_model, const RasterSettings& settings);

/// The CPU rasteriser's code paths that this build holds and this CPU runs, best first: on
/// x86-64 "x86-64-v4" (AVX-512), "avx2", then "plain"; elsewhere "plain". All give the same
/// Fragments, bit for bit; the best runs unless a test forces another.
std::vector<std::string> RasterCodePaths();
/// For tests and benchmarks: run `path` (one of RasterCodePaths()) from now on, in every
/// thread; "" restores the best. InputError for any other name.
void ForceRasterCodePath(const std::string& path);
/// Whether the code path that runs now (the forced one, else the best) is sixteen lanes wide
/// ("x86-64-v4"); the observation's pixel passes follow it.
bool RasterCodePathIsWide();

/// Working memory of RasterizeOne, kept by the caller between images so that the inner loop of
/// environments allocates nothing. After RasterizeOne it holds the image's winners: pixel i has
/// one where best[i] > 0, of face face[i] at inverse depth iz[i] (1/mm); where best[i] is 0 (the
/// background), face[i] and iz[i] are left from earlier images.
struct RasterScratch {
  std::vector<float> vertices;  // [V, 6]: camera x, y, z and screen x, y, 1/z
  // Per pixel, H*W plus one SIMD tile:
  std::vector<float> best;    // biased inverse depth of the winning fragment; 0 = none
  std::vector<float> iz;      // its inverse depth 1/z (1/mm)
  std::vector<int32_t> face;  // its face
  // Per face:
  std::vector<int32_t> candidates, away;  // the faces not turned away, and those turned away
  std::vector<uint8_t> face_class;        // what the face loop does with it (rasterizer.cc)
  std::vector<int32_t> face_list;         // the faces it draws, a list per class
  // Only for meshes with caps: the culled faces' fragments, and per pixel whether it shows a
  // hole (all zero between images).
  std::vector<float> hole_best, hole_iz;
  std::vector<int32_t> hole_face;
  std::vector<uint8_t> hole;
};

/// One image, its winners into `scratch` (see RasterScratch) and, where pix_to_face and zbuf
/// are given (H*W entries each), written out as Fragments has them. A caller that reads the
/// winners once, as the observation does, reads them from the scratch and spares that pass.
void RasterizeOne(const RasterMesh& mesh, const Intrinsics& render_camera, const Mat4& pose,
                  const RasterSettings& settings, RasterScratch* scratch,
                  int32_t* pix_to_face = nullptr, float* zbuf = nullptr);

}  // namespace lapreg
