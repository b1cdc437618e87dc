// Pinhole intrinsics (OpenCV convention: pixel (u, v) samples image point (u, v), so pixel
// centres lie at integer coordinates) and their rescaling to a render resolution.
#pragma once

#include <string>

namespace lapreg {

struct Intrinsics {
  int width = 0;   // pixels
  int height = 0;  // pixels
  double fx = 0, fy = 0, cx = 0, cy = 0;

  /// The same camera sampled on a width' x height' grid, scaled per axis:
  /// fx' = fx W'/W and cx' = (cx + 0.5) W'/W - 0.5 (likewise for y), so that pixel edges map
  /// onto pixel edges.
  Intrinsics Scaled(int new_width, int new_height) const;
  /// InputError naming `what` unless all values are finite and positive (cx, cy may be any
  /// finite value).
  void Validate(const std::string& what) const;
};

}  // namespace lapreg
