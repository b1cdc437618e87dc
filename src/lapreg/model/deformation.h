// Smooth non-rigid deformations of a patient model, so that training and test targets show a liver
// deformed as in surgery (insufflation, retraction) rather than the CT's shape (issue 35).
//
// The displacement field u(x) = sum_k A_k exp(-|x - c_k|^2 / (2 sigma^2)) has `bumps` Gaussian
// bumps whose centres c_k lie near one random point of the liver's surface (one region moves, the
// rest follows smoothly), with random directions A_k. It is evaluated at every vertex of every
// part, so that a landmark lying on the liver's surface stays on the deformed surface (up to the
// field's curvature across one triangle). Its largest displacement over the liver's vertices is
// drawn in [magnitude / 2, magnitude] x the largest side of the liver's bounding box (12 %: the
// size of published liver deformation benchmarks). The field's Jacobian is kept within 0.5 of the
// identity (|grad u| <= sum_k |A_k| / (sigma sqrt(e))), so x + u(x) is one-to-one: no surface
// folds through itself. Last, the best rigid fit of the deformed liver onto the original
// (Umeyama, without scaling) is undone, so that the rigid pose of the original model remains the
// deformed target's pose label.
#pragma once

#include <cstdint>

#include "lapreg/model/patient.h"

namespace lapreg {

struct DeformationConfig {
  double magnitude = 0.12;  // largest displacement, share of the liver's largest bounding-box side
  int bumps = 3;            // Gaussian bumps of the field
  double sigma = 0.25;      // their width, share of that side
  double spread = 0.15;     // their centres' spread around the chosen surface point, share of it

  /// InputError naming the flag (--deform-*) of a value out of range.
  void Validate() const;
};

struct DeformedPatient {
  Patient patient;                 // same parts, faces and liver moments; vertices moved
  double max_displacement_mm = 0;  // over the liver's vertices, after the rigid fit is undone
};

/// A deformed copy of `patient` (its tumour too); the same seed gives the same copy.
DeformedPatient DeformPatient(const Patient& patient, const DeformationConfig& config,
                              uint64_t seed);

}  // namespace lapreg
