// The CUDA rasteriser: the same geometry (raster_geometry.h) and the same Fragments as the CPU
// one. Built only when CMake finds CUDA (LAPREG_HAVE_CUDA); elsewhere CudaDeviceCount() is 0 and
// constructing a CudaRasterizer throws.
#pragma once

#include <memory>

#include "lapreg/render/rasterizer.h"

namespace lapreg {

/// Number of usable CUDA devices (0 without a CUDA build, a driver or a device).
int CudaDeviceCount();

/// Keeps the mesh and the buffers on the GPU between calls.
class CudaRasterizer {
 public:
  CudaRasterizer(const RasterMesh& mesh, const RasterSettings& settings);
  ~CudaRasterizer();
  CudaRasterizer(const CudaRasterizer&) = delete;
  CudaRasterizer& operator=(const CudaRasterizer&) = delete;

  /// Rasterises on the GPU and copies the Fragments back.
  Fragments Rasterize(const Intrinsics& render_camera, const std::vector<Mat4>& cam_from_model);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace lapreg
