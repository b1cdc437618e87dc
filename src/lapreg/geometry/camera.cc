#include "lapreg/geometry/camera.h"

#include <cmath>

#include "lapreg/util/errors.h"

namespace lapreg {

Intrinsics Intrinsics::Scaled(int new_width, int new_height) const {
  const double sx = double(new_width) / width;
  const double sy = double(new_height) / height;
  Intrinsics k;
  k.width = new_width;
  k.height = new_height;
  k.fx = fx * sx;
  k.fy = fy * sy;
  k.cx = (cx + 0.5) * sx - 0.5;
  k.cy = (cy + 0.5) * sy - 0.5;
  return k;
}

void Intrinsics::Validate(const std::string& what) const {
  if (width <= 0 || height <= 0) FailInput(what, "image width and height must be positive");
  if (!(std::isfinite(fx) && fx > 0 && std::isfinite(fy) && fy > 0))
    FailInput(what, "focal lengths fx, fy must be positive");
  if (!(std::isfinite(cx) && std::isfinite(cy)))
    FailInput(what, "principal point cx, cy must be finite");
}

}  // namespace lapreg
