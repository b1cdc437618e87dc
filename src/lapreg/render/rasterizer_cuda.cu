// Two kernels: (1) one thread per (image, face) sets the face up and draws its pixels with an
// atomicMin on the 64-bit fragment key, so the winner is the CPU's (key order, not arrival
// order); (2) one thread per pixel turns the winning key into pix_to_face and recomputes the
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

struct RasterParams {       // shared by both kernels; device pointers
  const float* vertices;    // [V, 3]
  const int32_t* faces;     // [F, 3]
  const uint8_t* priority;  // [F]
  const int8_t* cull;       // [F], see RasterMesh::face_cull
  bool backface_culling;
  const float* poses;  // [B, 12] row-major [R | t]
  int num_faces, batch, height, width;
  raster::Pinhole k;
  float znear, zfar, z_lo, tolerance;
  unsigned long long* keys;  // [B, H, W]
  int32_t* pix_to_face;      // [B, H, W]
  float* zbuf;               // [B, H, W]
};

// Sets up face f of image b: up to two screen triangles (two when near-clipped into a quad).
__device__ int FaceTriangles(const RasterParams& p, int b, int f, raster::Triangle tris[2]) {
  const float* m = p.poses + 12 * b;
  CamVert c[3];
  for (int i = 0; i < 3; ++i) {
    const float* v = p.vertices + 3 * p.faces[3 * f + i];
    c[i] = raster::Transform(m, v[0], v[1], v[2]);
  }
  return raster::FaceTriangles(c, p.cull[f], p.backface_culling, p.znear, p.k, p.width, p.height,
                               tris);
}

__global__ void DrawKernel(RasterParams p) {
  const long long id = blockIdx.x * (long long)blockDim.x + threadIdx.x;
  if (id >= (long long)p.batch * p.num_faces) return;
  const int b = int(id / p.num_faces), f = int(id % p.num_faces);
  raster::Triangle tris[2];
  const int n = FaceTriangles(p, b, f, tris);
  const float bias = p.tolerance * float(p.priority[f]);
  unsigned long long* keys = p.keys + (size_t)b * p.height * p.width;
  for (int t = 0; t < n; ++t)
    for (int y = tris[t].y0; y <= tris[t].y1; ++y)
      for (int x = tris[t].x0; x <= tris[t].x1; ++x) {
        float iz;
        if (!raster::Sample(tris[t], float(x), float(y), &iz)) continue;
        const float z = 1.0f / iz;
        if (!(z >= p.z_lo && z <= p.zfar)) continue;
        atomicMin(keys + (size_t)y * p.width + x,
                  (unsigned long long)raster::FragmentKey(z, bias, f));
      }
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
  raster::Triangle tris[2];
  const int n = FaceTriangles(p, b, f, tris);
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
  float* poses = nullptr;
  unsigned long long* keys = nullptr;
  int32_t* pix_to_face = nullptr;
  float* zbuf = nullptr;
  int capacity = 0;  // images the per-image buffers hold

  void Reserve(int batch) {
    if (batch <= capacity) return;
    cudaFree(poses);
    cudaFree(keys);
    cudaFree(pix_to_face);
    cudaFree(zbuf);
    const size_t npix = size_t(batch) * settings.height * settings.width;
    Check(cudaMalloc(&poses, sizeof(float) * 12 * batch), "cudaMalloc poses");
    Check(cudaMalloc(&keys, sizeof(unsigned long long) * npix), "cudaMalloc keys");
    Check(cudaMalloc(&pix_to_face, sizeof(int32_t) * npix), "cudaMalloc pix_to_face");
    Check(cudaMalloc(&zbuf, sizeof(float) * npix), "cudaMalloc zbuf");
    capacity = batch;
  }
  ~Impl() {
    for (void* p : {(void*)vertices, (void*)faces, (void*)priority, (void*)cull, (void*)poses,
                    (void*)keys, (void*)pix_to_face, (void*)zbuf})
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
  p.backface_culling = s.settings.backface_culling;
  p.poses = s.poses;
  p.num_faces = s.num_faces;
  p.batch = B;
  p.height = out.height;
  p.width = out.width;
  p.k = ToPinhole(cam);
  p.znear = s.settings.znear;
  p.zfar = s.settings.zfar;
  p.z_lo = s.settings.MinFragmentZ();
  p.tolerance = s.settings.coincident_tolerance_mm;
  p.keys = s.keys;
  p.pix_to_face = s.pix_to_face;
  p.zbuf = s.zbuf;
  const int threads = 256;
  const long long draws = (long long)B * s.num_faces;
  DrawKernel<<<unsigned((draws + threads - 1) / threads), threads>>>(p);
  Check(cudaGetLastError(), "DrawKernel");
  ResolveKernel<<<unsigned((npix + threads - 1) / threads), threads>>>(p);
  Check(cudaGetLastError(), "ResolveKernel");
  Check(cudaMemcpy(out.pix_to_face.data(), s.pix_to_face, sizeof(int32_t) * npix,
                   cudaMemcpyDeviceToHost),
        "download pix_to_face");
  Check(cudaMemcpy(out.zbuf.data(), s.zbuf, sizeof(float) * npix, cudaMemcpyDeviceToHost),
        "download zbuf");
  return out;
}

}  // namespace lapreg
