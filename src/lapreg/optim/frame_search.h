// Registration of one target image by a global search over camera poses, coarse to fine: how
// `register --method cmaes` and eval-frames register real frames, and how --refine cmaes refines
// the agent's results. It escapes the local minima where the liver mask fits and the landmarks
// do not by many starts, restarts and a landmark-aware cost (render/alignment.h):
//   1. Screening: `screen` poses of the pose bank (drawn by the seed) are rendered at the coarse
//      size and ranked by the cost; the `keep` best that lie apart join the given starts (random
//      starts, the agent's results).
//   2. Coarse: CMA-ES from every start at `coarse_width` px, truncation `coarse_truncation`.
//   3. Restarts (IPOP, Auger and Hansen 2005): CMA-ES again from the best coarse result with the
//      initial step sizes, the population and the budget doubled each time, `restarts` times.
//   4. Fine: the `fine_starts` best coarse results that lie apart, refined by CMA-ES at
//      `fine_width` px (where a 12-px annotation stroke at 1080p is still 2 px) with steps scaled
//      by `fine_scale` and truncation `fine_truncation`. The lowest fine cost wins.
// The budgets: about 10 s a frame on 2 cores of the slowest machine we run (BENCHMARKS.md).
// Renders keep the camera's aspect. "Apart": pose error m (se3.h) above `apart_m` mm^2.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "lapreg/env/real_target.h"
#include "lapreg/model/patient.h"
#include "lapreg/render/alignment.h"

namespace lapreg {

struct FrameSearchConfig {
  int screen = 1000;          // pose-bank poses screened (all when the bank is smaller)
  int keep = 6;               // screened poses kept as starts
  int coarse_width = 160;     // px
  int coarse_renders = 150;   // CMA-ES renders per coarse start: a short run, to rank them
  int restarts = 2;           // IPOP restarts from the best coarse result
  int restart_renders = 600;  // renders of the first restart, doubled at each
  int fine_starts = 2;        // coarse results refined at the fine size
  int fine_width = 320;       // px
  int fine_renders = 400;     // CMA-ES renders per fine start
  double coarse_truncation = 0.2;
  double fine_truncation = 0.05;
  double sigma_mm = 20, sigma_deg = 10;  // coarse initial steps
  double fine_scale = 0.25;              // fine steps relative to them
  double apart_m = 400;                  // mm^2
  AlignmentSettings alignment;           // weights and ridge merging; truncation set per stage
  uint64_t seed = 0;

  /// InputError naming the flag of a bad value.
  void Validate() const;
};

/// The target at `width` px of the camera's aspect ([6, H, W] with its visibility).
using TargetAtWidth = std::function<RealTarget(int width)>;

/// A rendered target: the patient at `cam_from_model`, as the search renders it. Keeps a reference
/// to `patient`.
TargetAtWidth RenderedTarget(const Patient& patient, const Mat4& cam_from_model);

struct FrameSearchResult {
  Mat4 cam_from_model;
  Alignment alignment;  // at the fine size
  int renders = 0;
  std::string origin;  // where the winner started: "start K", "bank K" or "restart K"
};

/// The search's renders at `width` px: the camera's aspect, a one-pixel silhouette band (as a
/// real target's), the landmark exclusion scaled from 128 px as the agent's (annotators draw no
/// silhouette along a ridge or the ligament).
Renderer SearchRenderer(const Patient& patient, int width);
/// Their settings at `height` x `width` px.
ObservationSettings SearchSettings(int height, int width);

/// The alignment of each pose's render by `renderer` with `target` (at the renderer's size; its
/// visibility hides the same pixels of the renders), the poses rendered in one batch.
std::vector<Alignment> AlignPoses(const Renderer& renderer, const std::vector<Mat4>& cam_from_model,
                                  const RealTarget& target, const AlignmentSettings& settings);

/// The search's renderers at its coarse and fine sizes, built once for many searches of one
/// config (a tracker's frames: building one costs more than a local search's renders).
struct SearchRenderers {
  SearchRenderers(const Patient& patient, const FrameSearchConfig& config);
  Renderer coarse, fine;
};

/// Searches from `starts` and `bank` (either may be empty, not both) for the pose whose render
/// best matches the target, with `renderers` (of config's sizes) or its own. Deterministic for a
/// seed.
FrameSearchResult SearchFrame(const Patient& patient, const std::vector<Mat4>& starts,
                              const std::vector<Mat4>& bank, const TargetAtWidth& target,
                              const FrameSearchConfig& config,
                              const SearchRenderers* renderers = nullptr);

}  // namespace lapreg
