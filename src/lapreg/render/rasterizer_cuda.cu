// Kernels: (1) one thread per (image, face) sets the face up and draws its pixels with an
// atomicMin on the 64-bit fragment key, so the winner is the CPU's (key order, not arrival
// order); where the mesh has caps (RasterMesh), (2) one thread per (image, cap) draws the caps'
// nearest key (its upper half, their biased depth), (3) one thread per pixel marks the pixels
// where that is at least as near as the drawn fragments', and (1) again draws the culled faces
// there; (4) one thread per pixel turns the winning key into pix_to_face and recomputes the
// winner's exact depth with the same functions. Compiled with -fmad=false so that the float
// arithmetic rounds as the CPU's does.
#include <cuda_runtime.h>

#include <stdexcept>
#include <string>

#include "lapreg/render/raster_geometry.h"
#include "lapreg/render/rasterizer_cuda.h"

namespace lapreg {
namespace {

using raster::CamVert;

void Check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) throw std::runtime_error(std::string(what) + ": " + cudaGetErrorString(e));
}

struct RasterParams {           // shared by the kernels; device pointers
  const float* vertices;        // [V, 3]
  const int32_t* faces;         // [F, 3]
  const uint8_t* priority;      // [F]
  const int8_t* cull;           // [F], see RasterMesh::face_cull
  const int32_t* cap_faces;     // [C, 3]
  const uint8_t* cap_priority;  // [C]
  const int8_t* cap_cull;       // [C]
  bool backface_culling;
  const float* poses;  // [B, 12] row-major [R | t]
  int num_faces, num_caps, batch, height, width;
  raster::Pinhole k;
  float znear, tolerance;
  raster::DepthWindow window;
  unsigned long long* keys;  // [B, H, W]
  unsigned int* cap_bits;    // [B, H, W] where there are caps: their nearest key's upper half
  uint8_t* hole;             // [B, H, W] where there are caps: whether culled faces show
  int32_t* pix_to_face;      // [B, H, W]
  float* zbuf;               // [B, H, W]
};

// Face `face` (three vertex indices) of image b in the camera frame.
__device__ void CameraFace(const RasterParams& p, int b, const int32_t* face, CamVert c[3]) {
  const float* m = p.poses + 12 * b;
  for (int i = 0; i < 3; ++i) {
    const float* v = p.vertices + 3 * face[i];
    c[i] = raster::Transform(m, v[0], v[1], v[2]);
  }
}

// Calls fragment(pixel, iz) for each fragment of face c (raster::FragmentAt).
template <class Fragment>
__device__ void DrawFace(const RasterParams& p, const CamVert c[3], Fragment fragment) {
  raster::Triangle tris[2];
  const int n = raster::FaceTriangles(c, p.znear, p.k, p.width, p.height, tris);
  for (int t = 0; t < n; ++t)
    for (int y = tris[t].y0; y <= tris[t].y1; ++y)
      for (int x = tris[t].x0; x <= tris[t].x1; ++x) {
        float iz;
        if (raster::FragmentAt(tris[t], float(x), float(y), p.window, &iz))
          fragment((size_t)y * p.width + x, iz);
      }
}

// The faces that are not culled (`culled` false), or the culled ones at the hole pixels.
__global__ void DrawKernel(RasterParams p, bool culled) {
  const long long id = blockIdx.x * (long long)blockDim.x + threadIdx.x;
  if (id >= (long long)p.batch * p.num_faces) return;
  const int b = int(id / p.num_faces), f = int(id % p.num_faces);
  CamVert c[3];
  CameraFace(p, b, p.faces + 3 * f, c);
  if (culled != (p.backface_culling && raster::Culled(c, p.cull[f], p.znear, p.k))) return;
  const float bias = p.tolerance * float(p.priority[f]);
  const size_t image = (size_t)b * p.height * p.width;
  DrawFace(p, c, [&](size_t i, float iz) {
    if (!culled || p.hole[image + i])
      atomicMin(p.keys + image + i,
                (unsigned long long)raster::FragmentKey(raster::BiasedInverseDepth(iz, bias), f));
  });
}

__global__ void CapKernel(RasterParams p) {
  const long long id = blockIdx.x * (long long)blockDim.x + threadIdx.x;
  if (id >= (long long)p.batch * p.num_caps) return;
  const int b = int(id / p.num_caps), cap = int(id % p.num_caps);
  CamVert c[3];
  CameraFace(p, b, p.cap_faces + 3 * cap, c);
  if (raster::Culled(c, p.cap_cull[cap], p.znear, p.k)) return;
  const float bias = p.tolerance * float(p.cap_priority[cap]);
  const size_t image = (size_t)b * p.height * p.width;
  DrawFace(p, c, [&](size_t i, float iz) {
    const uint64_t key = raster::FragmentKey(raster::BiasedInverseDepth(iz, bias), 0);
    atomicMin(p.cap_bits + image + i, (unsigned int)(key >> 32));
  });
}

__global__ void HoleKernel(RasterParams p) {
  const long long i = blockIdx.x * (long long)blockDim.x + threadIdx.x;
  if (i >= (long long)p.batch * p.height * p.width) return;
  const unsigned int cap = p.cap_bits[i];
  p.hole[i] = cap != ~0u && cap <= (unsigned int)(p.keys[i] >> 32);
}

__global__ void ResolveKernel(RasterParams p) {
  const long long i = blockIdx.x * (long long)blockDim.x + threadIdx.x;
  const long long npix = (long long)p.height * p.width;
  if (i >= p.batch * npix) return;
  const unsigned long long key = p.keys[i];
  if (key == raster::kEmptyKey) {
    p.pix_to_face[i] = -1;
    p.zbuf[i] = -1.0f;
    return;
  }
  const int f = int(key & 0xffffffffu);
  const int b = int(i / npix);
  const int x = int((i % npix) % p.width), y = int((i % npix) / p.width);
  p.pix_to_face[i] = f;
  CamVert c[3];
  CameraFace(p, b, p.faces + 3 * f, c);
  raster::Triangle tris[2];
  const int n = raster::FaceTriangles(c, p.znear, p.k, p.width, p.height, tris);
  for (int t = 0; t < n; ++t) {
    float iz;
    if (raster::Sample(tris[t], float(x), float(y), &iz)) {
      p.zbuf[i] = 1.0f / iz;
      return;
    }
  }
}

}  // namespace

int CudaDeviceCount() {
  int n = 0;
  if (cudaGetDeviceCount(&n) != cudaSuccess) {
    cudaGetLastError();  // clear the sticky "no driver" error
    return 0;
  }
  return n;
}

struct CudaRasterizer::Impl {
  RasterSettings settings;
  int num_vertices = 0, num_faces = 0;
  float* vertices = nullptr;
  int32_t* faces = nullptr;
  uint8_t* priority = nullptr;
  int8_t* cull = nullptr;
  int num_caps = 0;
  int32_t* cap_faces = nullptr;
  uint8_t* cap_priority = nullptr;
  int8_t* cap_cull = nullptr;
  float* poses = nullptr;
  unsigned long long* keys = nullptr;
  unsigned int* cap_bits = nullptr;
  uint8_t* hole = nullptr;
  int32_t* pix_to_face = nullptr;
  float* zbuf = nullptr;
  int capacity = 0;  // images the per-image buffers hold

  void Reserve(int batch) {
    if (batch <= capacity) return;
    cudaFree(poses);
    cudaFree(keys);
    cudaFree(pix_to_face);
    cudaFree(zbuf);
    cudaFree(cap_bits);
    cudaFree(hole);
    const size_t npix = size_t(batch) * settings.height * settings.width;
    if (num_caps > 0) {
      Check(cudaMalloc(&cap_bits, sizeof(unsigned int) * npix), "cudaMalloc cap_bits");
      Check(cudaMalloc(&hole, npix), "cudaMalloc hole");
    }
    Check(cudaMalloc(&poses, sizeof(float) * 12 * batch), "cudaMalloc poses");
    Check(cudaMalloc(&keys, sizeof(unsigned long long) * npix), "cudaMalloc keys");
    Check(cudaMalloc(&pix_to_face, sizeof(int32_t) * npix), "cudaMalloc pix_to_face");
    Check(cudaMalloc(&zbuf, sizeof(float) * npix), "cudaMalloc zbuf");
    capacity = batch;
  }
  ~Impl() {
    for (void* p : {(void*)vertices, (void*)faces, (void*)priority, (void*)cull, (void*)cap_faces,
                    (void*)cap_priority, (void*)cap_cull, (void*)poses, (void*)keys,
                    (void*)cap_bits, (void*)hole, (void*)pix_to_face, (void*)zbuf})
      cudaFree(p);
  }
};

CudaRasterizer::CudaRasterizer(const RasterMesh& mesh, const RasterSettings& settings)
    : impl_(new Impl) {
  settings.Validate();
  if (CudaDeviceCount() == 0) throw std::runtime_error("no CUDA device");
  impl_->settings = settings;
  impl_->num_vertices = mesh.num_vertices();
  impl_->num_faces = mesh.num_faces();
  Check(cudaMalloc(&impl_->vertices, sizeof(float) * mesh.vertices.size()), "cudaMalloc");
  Check(cudaMalloc(&impl_->faces, sizeof(int32_t) * mesh.faces.size()), "cudaMalloc");
  Check(cudaMalloc(&impl_->priority, mesh.face_priority.size()), "cudaMalloc");
  Check(cudaMalloc(&impl_->cull, mesh.face_cull.size()), "cudaMalloc");
  Check(
      cudaMemcpy(impl_->cull, mesh.face_cull.data(), mesh.face_cull.size(), cudaMemcpyHostToDevice),
      "upload cull flags");
  Check(cudaMemcpy(impl_->vertices, mesh.vertices.data(), sizeof(float) * mesh.vertices.size(),
                   cudaMemcpyHostToDevice),
        "upload vertices");
  Check(cudaMemcpy(impl_->faces, mesh.faces.data(), sizeof(int32_t) * mesh.faces.size(),
                   cudaMemcpyHostToDevice),
        "upload faces");
  Check(cudaMemcpy(impl_->priority, mesh.face_priority.data(), mesh.face_priority.size(),
                   cudaMemcpyHostToDevice),
        "upload priorities");
  impl_->num_caps = mesh.num_caps();
  if (mesh.num_caps() > 0) {
    Check(cudaMalloc(&impl_->cap_faces, sizeof(int32_t) * mesh.cap_faces.size()), "cudaMalloc");
    Check(cudaMalloc(&impl_->cap_priority, mesh.cap_priority.size()), "cudaMalloc");
    Check(cudaMalloc(&impl_->cap_cull, mesh.cap_cull.size()), "cudaMalloc");
    Check(cudaMemcpy(impl_->cap_faces, mesh.cap_faces.data(),
                     sizeof(int32_t) * mesh.cap_faces.size(), cudaMemcpyHostToDevice),
          "upload caps");
    Check(cudaMemcpy(impl_->cap_priority, mesh.cap_priority.data(), mesh.cap_priority.size(),
                     cudaMemcpyHostToDevice),
          "upload cap priorities");
    Check(cudaMemcpy(impl_->cap_cull, mesh.cap_cull.data(), mesh.cap_cull.size(),
                     cudaMemcpyHostToDevice),
          "upload cap cull flags");
  }
}

CudaRasterizer::~CudaRasterizer() = default;

Fragments CudaRasterizer::Rasterize(const Intrinsics& cam, const std::vector<Mat4>& poses) {
  Impl& s = *impl_;
  const int B = int(poses.size());
  Fragments out;
  out.batch = B;
  out.height = s.settings.height;
  out.width = s.settings.width;
  const size_t npix = size_t(B) * out.height * out.width;
  out.pix_to_face.resize(npix);
  out.zbuf.resize(npix);
  if (B == 0) return out;
  s.Reserve(B);
  std::vector<float> host_poses(12 * size_t(B));
  for (int b = 0; b < B; ++b) ToPoseRows(poses[b], host_poses.data() + 12 * b);
  Check(cudaMemcpy(s.poses, host_poses.data(), sizeof(float) * host_poses.size(),
                   cudaMemcpyHostToDevice),
        "upload poses");
  Check(cudaMemset(s.keys, 0xff, sizeof(unsigned long long) * npix), "clear keys");

  RasterParams p;
  p.vertices = s.vertices;
  p.faces = s.faces;
  p.priority = s.priority;
  p.cull = s.cull;
  p.cap_faces = s.cap_faces;
  p.cap_priority = s.cap_priority;
  p.cap_cull = s.cap_cull;
  p.num_caps = s.num_caps;
  p.backface_culling = s.settings.backface_culling;
  p.poses = s.poses;
  p.num_faces = s.num_faces;
  p.batch = B;
  p.height = out.height;
  p.width = out.width;
  p.k = ToPinhole(cam);
  p.znear = s.settings.znear;
  p.window = s.settings.Window();
  p.tolerance = s.settings.coincident_tolerance_mm;
  p.keys = s.keys;
  p.cap_bits = s.cap_bits;
  p.hole = s.hole;
  p.pix_to_face = s.pix_to_face;
  p.zbuf = s.zbuf;
  const int threads = 256;
  const long long draws = (long long)B * s.num_faces;
  auto blocks = [&](long long n) { return unsigned((n + threads - 1) / threads); };
  DrawKernel<<<blocks(draws), threads>>>(p, false);
  Check(cudaGetLastError(), "DrawKernel");
  if (p.backface_culling && s.num_caps > 0) {
    Check(cudaMemset(s.cap_bits, 0xff, sizeof(unsigned int) * npix), "clear cap_bits");
    CapKernel<<<blocks((long long)B * s.num_caps), threads>>>(p);
    Check(cudaGetLastError(), "CapKernel");
    HoleKernel<<<blocks((long long)npix), threads>>>(p);
    Check(cudaGetLastError(), "HoleKernel");
    DrawKernel<<<blocks(draws), threads>>>(p, true);
    Check(cudaGetLastError(), "DrawKernel (culled faces)");
  }
  ResolveKernel<<<blocks((long long)npix), threads>>>(p);
  Check(cudaGetLastError(), "ResolveKernel");
  Check(cudaMemcpy(out.pix_to_face.data(), s.pix_to_face, sizeof(int32_t) * npix,
                   cudaMemcpyDeviceToHost),
        "download pix_to_face");
  Check(cudaMemcpy(out.zbuf.data(), s.zbuf, sizeof(float) * npix, cudaMemcpyDeviceToHost),
        "download zbuf");
  return out;
}

}  // namespace lapreg
