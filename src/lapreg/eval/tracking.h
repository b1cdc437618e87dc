// Registration of a video, frame after frame (`lapreg track`): the first frame registered as
// `register` does (random starts, the frame search, the agent), each later one from the previous
// result with a small budget, and registered afresh when its alignment cost says the track is lost.
//   cmaes     a later frame is refined from the previous pose by the contours' Gauss-Newton steps
//             (optim/contour_refine.h: a few renders), and where that result's cost passes the
//             lost limit, by a local frame search from it (no screening, no restarts, small
//             steps, `local` budgets); either keeps the previous pose where it aligns better.
//             `contours` false: the local search alone.
//   rl        the agent from the previous pose and `perturbed_starts` poses near it, at most
//             `local_steps` steps; the best-aligned result wins.
//   rl+cmaes  the agent's local result, then the local frame search from it.
// Lost: the frame's alignment cost (render/alignment.h, at the local search's fine size) above
// `lost_ratio` times the median cost of the frames tracked so far and above `lost_floor` after
// the local steps (the local search included); the full registration from random starts and the
// previous pose then replaces the local result where it aligns better.
#pragma once

#include <optional>
#include <vector>

#include "lapreg/eval/evaluation.h"
#include "lapreg/optim/contour_refine.h"

namespace lapreg {

struct TrackConfig {
  Method method = Method::kCmaes;
  FrameSearchConfig full;   // the first frame's and a lost frame's registration
  int full_starts = 10;     // random pose-bank starts of a full registration
  FrameSearchConfig local;  // the local search of cmaes and rl+cmaes (LocalSearch())
  // cmaes: a later frame's first step is the contours' refinement at the local search's fine
  // size, truncated as its fine stage (`contour.truncation` is set from local.fine_truncation).
  bool contours = true;
  ContourRefineConfig contour;
  RegisterConfig rl;         // the agent's inference (threshold, step head, fallback)
  int local_steps = 32;      // rl: step limit of a later frame
  int perturbed_starts = 3;  // rl: starts near the previous pose, besides it
  double perturb_mm = 3, perturb_deg = 1.5;
  double lost_ratio = 3;
  // Costs below this are never lost. The landmark terms saturate within a few pixels (a one-pixel
  // line one pixel off already costs about a tenth of its weight at the fine truncation), so a
  // local result a little less refined than a full registration's must not count as lost.
  double lost_floor = 0.3;
  uint64_t seed = 0;

  /// The local search's defaults: one start, no screening or restarts, steps of 0.5 mm and 0.25°,
  /// 20 renders at 160 px then 20 at 240 px with the full search's fine truncation. The lost test
  /// compares costs at the local fine size: a full registration's result is scored there again.
  static FrameSearchConfig LocalSearch();
  /// InputError naming the flag of a bad value.
  void Validate() const;
};

struct TrackedFrame {
  Mat4 cam_from_model;
  double seconds = 0;  // the registration: targets built, agent, search (the files read before)
  int renders = 0;
  double cost = 0;                  // alignment cost at the local search's fine size
  bool full = false;                // registered afresh: the first frame, or a lost one
  bool searched = false;            // cmaes: the contours' result passed the limit; searched
  bool lost = false;                // the local result's cost passed the limit
  double local_cost = NAN;          // a lost frame's local result's cost
  TargetRegistration registration;  // of the pose returned
};

class Tracker {
 public:
  /// Keeps references to `patient`, `bank` and `policy` (null for cmaes).
  Tracker(const Patient& patient, const PoseBank& bank, Policy* policy, const TrackConfig& config);

  /// Registers the next frame of the video.
  TrackedFrame Next(const TargetViews& target);

 private:
  TargetRegistration Local(const TargetViews& target, const Mat4& from, uint64_t seed) const;
  TargetRegistration Contours(const TargetViews& target, const Mat4& from) const;
  AlignmentSettings FineSettings(const TargetViews& target) const;  // the local fine stage's
  TargetRegistration Full(const TargetViews& target, const std::optional<Mat4>& from,
                          uint64_t seed) const;
  // r's alignment cost at the local search's fine size; `ran`: the search that made r.
  double Cost(const TargetViews& target, const TargetRegistration& r,
              const FrameSearchConfig& ran) const;

  const Patient& patient_;
  const PoseBank& bank_;
  Policy* policy_;
  TrackConfig config_;
  SearchRenderers local_renderers_;
  int frame_ = 0;
  std::optional<Mat4> previous_;
  std::vector<double> costs_;  // of the frames returned
};

/// The pose change between consecutive results: rotation (degrees) and translation of the
/// liver's centroid (mm) in the camera frame, for the report's temporal consistency.
struct PoseChange {
  double deg = 0, mm = 0;
};
PoseChange ChangeBetween(const Mat4& a, const Mat4& b, const Vec3& centroid_model);

}  // namespace lapreg
