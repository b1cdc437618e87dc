// Image-space agreement of a render with a target, both in the layout of observation.h, without
// any pose: how well a render covers a target. The cost that CMA-ES (optim/cmaes_registration.h)
// and the frame search (optim/frame_search.h) minimise, and by which --init search and
// --fallback alignment rank renders.
//
//   cost = mask_weight (1 - Dice of the liver masks) + sum over the structures s compared of
//          weight_s D_s,
//   D_s  = 1/2 [mean over p in R_s of min(d_T(p), tau) + mean over q in T_s of min(d_R(q), tau)]
//          / tau, in [0, 1],
// with R_s and T_s the render's and the target's pixels of s (> 0.5), d_X the Euclidean distance
// to the nearest pixel of X_s, and tau = truncation x the image diagonal. Both directions count,
// so that a render which shows a short piece of an annotated landmark next to it is not taken
// for a match; truncation bounds what a deformed lobe or a stray stroke can cost.
// Structures: the ligament, the ridge (right and left apart, or their union when the target does
// not tell them apart: merge_ridges) and the silhouette. D_s = 1 when only the target has s. When
// only the render has it: 1 for a complete target (a render: what it lacks is not visible), and
// left out for an annotated one (annotators leave structures out). An annotated silhouette is
// the part of the outline its annotator drew, so only its coverage counts (the second mean).
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <vector>

#include "lapreg/geometry/se3.h"

namespace lapreg {

// The weights: chosen on patient 4's frames 02 and 03 from a grid of factors of two
// (BENCHMARKS.md, "Real frames"): the silhouette's term weighs twice a landmark's.
struct AlignmentSettings {
  double mask_weight = 1;  // of 1 - Dice
  double ligament_weight = 1;
  double ridge_weight = 1;  // the ridge's term, or the two ridges' together (each half of it)
  double silhouette_weight = 2;
  double truncation = 0.25;     // tau as a share of the image diagonal
  bool merge_ridges = false;    // compare the union of right and left ridges
  bool complete_target = true;  // false for annotations: see above

  /// For a real frame's annotation: ridges merged when it draws them in one colour.
  static AlignmentSettings Annotated(bool ridges_merged);
  /// InputError naming the flags when a weight is negative or the truncation not in (0, 1].
  void Validate() const;
};

struct Alignment {
  double dice = 0;  // liver masks; 1 when both are empty
  // D_s per structure, indexed by channel (kChLigament, kChRidgeRight: the union when merged,
  // kChRidgeLeft, kChSilhouette); < 0 where left out.
  std::array<double, 4> distance = {-1, -1, -1, -1};
  bool merged_ridges = false;  // distance[kChRidgeRight] is the union's
  double cost = 0;
};

/// One target compared with many renders (a search, an optimiser): the target's distance
/// transforms are computed once. Keeps a pointer to `target` ([6, H, W]), which must outlive it.
/// Compare is thread-safe.
class AlignmentTarget {
 public:
  AlignmentTarget(const float* target, int height, int width, const AlignmentSettings& settings);
  Alignment Compare(const float* render) const;
  const AlignmentSettings& settings() const { return settings_; }

 private:
  const float* target_;
  int height_, width_;
  AlignmentSettings settings_;
  double tau_;
  std::array<cv::Mat, 4> target_pixels_;  // 0/255 bytes per structure (merged ridge in [1])
  std::array<cv::Mat, 4> distance_;       // float distance to them; empty where the target has none
  std::array<cv::Rect, 4> near_target_;   // their bounding box grown by tau
};

/// The pixels of one structure of a [6, H, W] observation as 0/255 bytes: channel `channel`, or
/// for kChRidgeRight with `merged_ridges` the union of both ridges.
cv::Mat StructureMask(const float* obs, int channel, bool merged_ridges, int height, int width);

/// Euclidean distance (px) of every pixel to the nearest set pixel of `on` (0/255 bytes): exact
/// for cv::DIST_MASK_PRECISE, the 3x3 or 5x5 chamfer approximation for 3 or 5; an empty Mat when
/// no pixel is set.
cv::Mat DistanceToMask(const cv::Mat& on, int mask_size = cv::DIST_MASK_PRECISE);

/// Mean over the set pixels of `on` of min(dist, tau), `dist` of `on`'s size (either may be a view
/// into a larger image); < 0 when no pixel is set.
double MeanOverMask(const cv::Mat& on, const cv::Mat& dist, double tau = INFINITY);

/// Dice of two [H, W] masks (on above 0.5): 2 |a and b| / (|a| + |b|), 1 when both are empty.
double MaskDice(const float* a, const float* b, size_t num_pixels);

/// Compares [6, H, W] observations `render` and `target`.
Alignment CompareObservations(const float* render, const float* target, int height, int width,
                              const AlignmentSettings& settings = {});

class Renderer;

/// Indices of the `count` poses among `candidates` whose renders by `renderer` best match `target`
/// ([6, H, W] at the renderer's size), best first, by the cost above; `visibility` (H*W bytes, or
/// empty) hides the same pixels of every render. Ties keep the candidates' order.
std::vector<size_t> RankAligned(const Renderer& renderer, const std::vector<Mat4>& candidates,
                                const std::vector<float>& target,
                                const std::vector<uint8_t>& visibility,
                                const AlignmentSettings& settings, size_t count);

/// RankAligned's best (candidates not empty): --init search's start among the pose bank, and the
/// agent's fallback among the states it visited.
size_t BestAligned(const Renderer& renderer, const std::vector<Mat4>& candidates,
                   const std::vector<float>& target, const std::vector<uint8_t>& visibility,
                   const AlignmentSettings& settings = {});

}  // namespace lapreg
