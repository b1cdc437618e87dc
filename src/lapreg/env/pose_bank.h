// The pose bank (paper, Training cases and synthetic pose generation): camera poses perturbed
// around the patient's reference pose, kept only where enough of the anatomy is visible.
//
// Candidate i is drawn from its own generator (seed, i), so a bank does not depend on the number
// of threads: translations uniform in +-trans_mm per camera axis, rotations uniform in +-rot_deg
// per axis (a rotation vector), about the liver's centroid:
//   cam_from_model = Translate(t) * [rotation about the centroid] * reference.
// A structure (ligament, right ridge, left ridge, silhouette) is visible when it covers at least
// `min_pixels` pixels at `size` x `size`; a candidate is kept when at least `min_structures` are.
//
// Train/eval split, disjoint by construction: kept pose k belongs to evaluation when
// k % 10 == 9, to training otherwise; episodes draw both of their poses from one split.
//
// File: "LAPRBANK" magic, uint32 version (1), then a JSON header (its length first, uint32) with
// the parameters, the candidate count and a hash of the patient, then float64 [kept, 12] rows of
// [R | t]. Loading checks the version, the size and the patient hash.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "lapreg/model/patient.h"

namespace lapreg {

struct PoseBankParams {
  int64_t candidates = 500000;  // poses drawn; those kept are fewer
  double rot_deg = 20.0;        // per-axis rotation range, +-
  double trans_mm = 50.0;       // per-axis translation range, +-
  int min_structures = 2;       // of ligament, right ridge, left ridge, silhouette
  int min_pixels = 10;          // pixels that make a structure visible
  int size = 64;                // render size of the visibility test
  uint64_t seed = 0;

  void Validate() const;
};

enum class Split { kTrain, kEval };

struct PoseBank {
  PoseBankParams params;
  uint64_t patient_hash = 0;
  std::vector<Mat4> poses;  // kept, in candidate order

  /// Indices into `poses` of one split.
  std::vector<int> Indices(Split split) const;
  static bool IsEval(int k) { return k % 10 == 9; }
};

/// Two distinct indices in [0, n) (n >= 2), uniformly: the target and the start of a pair.
inline std::pair<size_t, size_t> DistinctPair(size_t n, std::mt19937_64& rng) {
  std::uniform_int_distribution<size_t> pick(0, n - 1);
  const size_t a = pick(rng);
  size_t b = pick(rng);
  while (b == a) b = pick(rng);
  return {a, b};
}

/// A hash of what the poses depend on: the rendered mesh, its parts and the camera.
uint64_t PatientHash(const Patient& patient);

/// The reference-pose perturbation of candidate i (deterministic in seed and i).
Mat4 CandidatePose(const Patient& patient, const PoseBankParams& params, int64_t i);

/// Draws and filters the candidates (multithreaded); `on_progress(done)` is called now and then.
PoseBank GeneratePoseBank(const Patient& patient, const PoseBankParams& params,
                          const std::function<void(int64_t done, int64_t kept)>& on_progress = {});

/// GeneratePoseBank with a progress line labelled `label`; a bank of fewer than 20 poses is an
/// InputError naming `flag`, with `advice`.
PoseBank GeneratePoseBankShown(const Patient& patient, const PoseBankParams& params,
                               const std::string& label, const std::string& flag,
                               const std::string& advice);

void WritePoseBank(const std::filesystem::path& path, const PoseBank& bank);
/// InputError naming the file when it is not a pose bank, is truncated, of another version, or
/// was made for another patient.
PoseBank ReadPoseBank(const std::filesystem::path& path, const Patient& patient);

}  // namespace lapreg
