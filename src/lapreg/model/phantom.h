// The built-in phantom: a deterministic, liver-like closed surface (about 200 x 150 x 100 mm)
// with two lobes divided by a falciform ligament, an anterior inferior ridge, a posterior-inferior
// "bottom" part and a tumour inside, so that every command runs without external data.
//
// Model frame: x from the larger (right) lobe's side (+x) to the smaller left lobe (-x), y up
// (superior), z forward (anterior). The landmarks are labelled edge paths on the liver mesh, as
// in ../shared/data/livers, and become parts through SplitLandmarks (labelled.h).
#pragma once

#include <cstdint>

#include "lapreg/model/labelled.h"

namespace lapreg {

struct Phantom {
  LabelledMesh liver;  // the surface with ligament and ridge edges labelled
  TriMesh bottom;      // faces of the liver's posterior-inferior surface (coincident with it)
  TriMesh tumour;      // a sphere inside the liver
};

/// Seed 0 is the reference phantom; other seeds vary its proportions by a few percent and move
/// the tumour, reproducibly.
Phantom MakePhantom(uint64_t seed);

}  // namespace lapreg
