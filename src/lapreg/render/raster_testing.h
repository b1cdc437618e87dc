// Test helper: the CPU rasteriser against its definition (raster_reference.h), bit for bit.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <string>
#include <vector>

#include "lapreg/render/raster_reference.h"

namespace lapreg {

// Fragments `f` of `poses` against RasterizeDefinition, bit for bit.
inline void ExpectEqualsDefinitionOn(const Fragments& f, const RasterMesh& m, const Intrinsics& k,
                                     const std::vector<Mat4>& poses, const RasterSettings& s) {
  const size_t npix = size_t(s.height) * s.width;
  for (size_t b = 0; b < poses.size(); ++b) {
    const Fragments d = RasterizeDefinition(m, k, poses[b], s);
    size_t face_diff = 0, depth_diff = 0;
    for (size_t i = 0; i < npix; ++i) {
      face_diff += f.pix_to_face[b * npix + i] != d.pix_to_face[i];
      depth_diff += std::memcmp(&f.zbuf[b * npix + i], &d.zbuf[i], sizeof(float)) != 0;
    }
    EXPECT_EQ(face_diff, 0u) << "image " << b << " at " << s.width << "x" << s.height;
    EXPECT_EQ(depth_diff, 0u) << "image " << b << " at " << s.width << "x" << s.height;
  }
}

// Rasterize against RasterizeDefinition, bit for bit, on every image of `poses` and on every
// code path this CPU runs; returns the share of pixels covered, so that a test can tell that
// the scene was in view.
inline double ExpectEqualsDefinition(const RasterMesh& m, const Intrinsics& k,
                                     const std::vector<Mat4>& poses, const RasterSettings& s) {
  Fragments f;
  for (const std::string& path : RasterCodePaths()) {
    SCOPED_TRACE("code path " + path);
    ForceRasterCodePath(path);
    f = Rasterize(m, k, poses, s);
    ForceRasterCodePath("");
    ExpectEqualsDefinitionOn(f, m, k, poses, s);
  }
  return double(std::count_if(f.pix_to_face.begin(), f.pix_to_face.end(),
                              [](int32_t face) { return face >= 0; })) /
         f.pix_to_face.size();
}

}  // namespace lapreg
