// Brute-force reference rasteriser for tests: one ray per pixel centre against every triangle
// (Moller-Trumbore, double precision). Slow and obviously right.
#pragma once

#include "lapreg/render/rasterizer.h"

namespace lapreg {

Fragments RasterizeReference(const RasterMesh& mesh, const Intrinsics& render_camera,
                             const Mat4& cam_from_model, const RasterSettings& settings);

}  // namespace lapreg
