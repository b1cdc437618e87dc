// Reference rasterisers for tests, slow and obviously right.
#pragma once

#include "lapreg/render/rasterizer.h"

namespace lapreg {

/// Brute force: one ray per pixel centre against every triangle (Moller-Trumbore, double
/// precision). Independent of raster_geometry.h, so it checks the geometry itself.
Fragments RasterizeReference(const RasterMesh& mesh, const Intrinsics& render_camera,
                             const Mat4& cam_from_model, const RasterSettings& settings);

/// The definition the fast rasterisers implement, one pixel at a time: raster_geometry.h's
/// clipping, setup and Sample per face and pixel, the least FragmentKey winning, culled faces
/// drawn only where a cap shows (RasterMesh). The CPU rasteriser must equal it bit for bit
/// (pix_to_face and zbuf).
Fragments RasterizeDefinition(const RasterMesh& mesh, const Intrinsics& render_camera,
                              const Mat4& cam_from_model, const RasterSettings& settings);

}  // namespace lapreg
