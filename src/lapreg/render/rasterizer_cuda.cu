// Each stage of rasterizer_cuda_stages.h runs as one kernel, a CUDA thread per stage thread.
// Compiled with -fmad=false so that the float arithmetic rounds as the CPU's does.
#include <cuda_runtime.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "lapreg/render/rasterizer_cuda.h"
#include "lapreg/render/rasterizer_cuda_stages.h"

namespace lapreg {
namespace {

using raster::StageParams;

void Check(cudaError_t e, const char* what) {
  if (e != cudaSuccess) throw std::runtime_error(std::string(what) + ": " + cudaGetErrorString(e));
}

// One kernel per stage, so that each uses the registers its own stage needs.
template <raster::Stage S>
__global__ void StageKernel(StageParams p, long long threads) {
  const long long id = blockIdx.x * (long long)blockDim.x + threadIdx.x;
  if (id < threads) raster::RunStageThread(p, S, id);
}

using Kernel = void (*)(StageParams, long long);
// Indexed by raster::Stage.
const Kernel kStageKernels[] = {
    StageKernel<raster::Stage::kClear>,      StageKernel<raster::Stage::kDraw>,
    StageKernel<raster::Stage::kCaps>,       StageKernel<raster::Stage::kHoles>,
    StageKernel<raster::Stage::kDrawCulled>, StageKernel<raster::Stage::kResolve>};
static_assert(sizeof(kStageKernels) / sizeof(Kernel) == raster::kNumStages);

// A device copy of `v` (nullptr when empty); freed by Impl.
template <class T>
T* Upload(const std::vector<T>& v, const char* what) {
  if (v.empty()) return nullptr;
  T* d = nullptr;
  Check(cudaMalloc(&d, sizeof(T) * v.size()), what);
  const cudaError_t copied = cudaMemcpy(d, v.data(), sizeof(T) * v.size(), cudaMemcpyHostToDevice);
  if (copied != cudaSuccess) cudaFree(d);
  Check(copied, what);
  return d;
}

template <class T>
void Allocate(T** d, size_t n, const char* what) {
  Check(cudaMalloc(d, sizeof(T) * n), what);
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
  raster::StageMesh mesh;      // device arrays
  raster::StageImages images;  // device arrays for `capacity` images
  int capacity = 0;

  void Reserve(int batch) {
    if (batch <= capacity) return;
    FreeImages();
    const size_t npix = size_t(batch) * settings.height * settings.width;
    if (mesh.num_caps > 0) {
      Allocate(&images.cap_bits, npix, "cudaMalloc cap_bits");
      Allocate(&images.hole, npix, "cudaMalloc hole");
    }
    Allocate(&images.poses, 12 * size_t(batch), "cudaMalloc poses");
    Allocate(&images.keys, npix, "cudaMalloc keys");
    Allocate(&images.pix_to_face, npix, "cudaMalloc pix_to_face");
    Allocate(&images.zbuf, npix, "cudaMalloc zbuf");
    capacity = batch;
  }
  void FreeImages() {
    for (void* p : {(void*)images.poses, (void*)images.keys, (void*)images.cap_bits,
                    (void*)images.hole, (void*)images.pix_to_face, (void*)images.zbuf})
      cudaFree(p);
    images = {};
    capacity = 0;
  }
  ~Impl() {
    FreeImages();
    for (const void* p :
         {(const void*)mesh.vertices, (const void*)mesh.faces, (const void*)mesh.priority,
          (const void*)mesh.cull, (const void*)mesh.cap_faces, (const void*)mesh.cap_priority,
          (const void*)mesh.cap_cull})
      cudaFree(const_cast<void*>(p));
  }
};

CudaRasterizer::CudaRasterizer(const RasterMesh& mesh, const RasterSettings& settings)
    : impl_(new Impl) {
  settings.Validate();
  if (CudaDeviceCount() == 0) throw std::runtime_error("no CUDA device");
  Impl& s = *impl_;
  s.settings = settings;
  s.mesh.num_faces = mesh.num_faces();
  s.mesh.num_caps = mesh.num_caps();
  s.mesh.vertices = Upload(mesh.vertices, "upload vertices");
  s.mesh.faces = Upload(mesh.faces, "upload faces");
  s.mesh.priority = Upload(mesh.face_priority, "upload priorities");
  s.mesh.cull = Upload(mesh.face_cull, "upload cull flags");
  s.mesh.cap_faces = Upload(mesh.cap_faces, "upload caps");
  s.mesh.cap_priority = Upload(mesh.cap_priority, "upload cap priorities");
  s.mesh.cap_cull = Upload(mesh.cap_cull, "upload cap cull flags");
}

CudaRasterizer::~CudaRasterizer() = default;

Fragments CudaRasterizer::Rasterize(const Intrinsics& cam, const std::vector<Mat4>& poses) {
  Impl& s = *impl_;
  StageParams p = raster::MakeStageParams(s.settings, cam, int(poses.size()));
  Fragments out = Fragments::Background(p.batch, p.height, p.width);
  if (p.batch == 0) return out;
  s.Reserve(p.batch);
  const std::vector<float> host_poses = raster::PoseRowsOf(poses);
  Check(cudaMemcpy(s.images.poses, host_poses.data(), sizeof(float) * host_poses.size(),
                   cudaMemcpyHostToDevice),
        "upload poses");
  p.mesh = s.mesh;
  p.images = s.images;
  raster::StageRun runs[raster::kNumStages];
  const int n = raster::StagesOf(p, runs);
  const int threads = 256;
  for (int r = 0; r < n; ++r) {
    if (runs[r].threads == 0) continue;
    kStageKernels[int(
        runs[r].stage)]<<<unsigned((runs[r].threads + threads - 1) / threads), threads>>>(
        p, runs[r].threads);
    Check(cudaGetLastError(), "rasteriser stage");
  }
  Check(cudaMemcpy(out.pix_to_face.data(), s.images.pix_to_face,
                   sizeof(int32_t) * out.pix_to_face.size(), cudaMemcpyDeviceToHost),
        "download pix_to_face");
  Check(cudaMemcpy(out.zbuf.data(), s.images.zbuf, sizeof(float) * out.zbuf.size(),
                   cudaMemcpyDeviceToHost),
        "download zbuf");
  return out;
}

}  // namespace lapreg
