// The reference pose of a patient: the view from which its landmarks are all best visible.
// View directions are sampled evenly on the sphere around the liver (a Fibonacci lattice); for
// each, the camera stands 100, 150 or 200 mm from the liver's surface along that direction,
// looking at the liver's centroid, at two rolls 90 degrees apart. Each view is rendered at the
// observation size; its score is the least, over ligament, right ridge, left ridge and
// silhouette, of that structure's visible pixels relative to its best view, times (1 - c)^2,
// where c is the share of the liver's outline that the image border cuts off, times 0.9 unless
// the ridges lie below the liver's centre in the image (the laparoscopic convention, which the
// counts alone cannot tell from the view rolled by 180 degrees).
#pragma once

#include <array>

#include "lapreg/model/patient.h"
#include "lapreg/render/observation.h"

namespace lapreg {

struct ViewSearchSettings {
  int directions = 200;                                // view directions on the sphere
  std::vector<double> distances_mm = {100, 150, 200};  // camera to liver surface
  ObservationSettings observation = Small();           // 64 px: fast, and enough to rank views

  static ObservationSettings Small() {
    ObservationSettings s;
    s.raster.height = s.raster.width = 64;
    return s;
  }
};

struct ViewSearchResult {
  Mat4 cam_from_model = Mat4::Identity();
  double score = 0;
  std::array<int, 4> pixels{};  // ligament, right ridge, left ridge, silhouette (at search size)
  int views = 0;                // views rendered
};

ViewSearchResult FindReferencePose(const Patient& patient, const ViewSearchSettings& settings = {});

}  // namespace lapreg
