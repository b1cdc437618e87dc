// The paper's evaluation protocols (Synthetic data evaluation, Real-data evaluation, Table 2) and
// the CMA-ES baseline beside the agent.
//
// Methods: "rl" (the agent, paper inference), "cmaes" (optim/cmaes_registration.h from the same
// start) and "rl+cmaes" (CMA-ES refining the agent's result, its step sizes scaled by
// refine_scale).
//
// Synthetic protocol: pose pairs of the bank's evaluation split (never trained on). The agent runs
// every pair once to the step limit; the result at each threshold is the state its inference
// would have stopped at (StopAtThreshold), and its seconds are the steps to that state times the
// measured seconds per batched step. CMA-ES runs one pair after another and is timed directly.
#pragma once

#include <array>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "lapreg/env/pose_bank.h"
#include "lapreg/env/real_target.h"
#include "lapreg/net/networks.h"
#include "lapreg/optim/cmaes_registration.h"
#include "lapreg/optim/frame_search.h"
#include "lapreg/rl/agent.h"

namespace lapreg {

enum class Method { kRl, kCmaes, kRlCmaes };
const char* MethodName(Method method);
/// "rl,cmaes,rl+cmaes" (any non-empty subset, no repeats); InputError naming `flag` otherwise.
std::vector<Method> ParseMethods(const std::string& list, const std::string& flag);
inline bool NeedsAgent(const std::vector<Method>& methods) {
  for (Method m : methods)
    if (m != Method::kCmaes) return true;
  return false;
}

/// "0.5:0.9:0.1" (first:last:step, last included) or a comma list; each in (0, 1].
std::vector<double> ParseThresholds(const std::string& text, const std::string& flag);
/// A threshold as reports name it: two decimals, more where needed ("0.80", "0.995").
std::string ThresholdText(double threshold);

/// Paper Table 2's segmentation noise on a target observation ([6, H, W]): each landmark pixel
/// (ligament, ridges, silhouette) is removed with probability `share`, and as many false positives
/// per channel are set at random pixels of the liver mask's bounding box.
void AddMaskNoise(float* obs, int height, int width, double share, std::mt19937_64& rng);

struct EvalConfig {
  int pairs = 1000;                                            // held-out pose pairs
  std::vector<double> thresholds = {0.5, 0.6, 0.7, 0.8, 0.9};  // terminate thresholds of rl
  double threshold = 0.8;  // the threshold of rl+cmaes and of the methods' comparison
  std::vector<Method> methods = {Method::kRl};
  bool step_mode = true;  // false: always coarse steps (ablation "w/o st")
  double mask_noise = 0;  // AddMaskNoise's share on every target (ablation "noise")
  int max_steps = 256;
  int batch = 64;     // agent registrations side by side
  uint64_t seed = 0;  // pairs and noise
  CmaesRegistrationConfig cmaes;
  double refine_scale = 0.3;    // rl+cmaes: CMA-ES's step sizes relative to cmaes.sigma_*
  int tail_mean = 64;           // the "rl mean of last K" row: MeanPose of a run's last K states
  bool align_fallback = false;  // rl and rl+cmaes: RegisterConfig::align_fallback (--fallback)
  FrameSearchConfig search;     // eval-frames' cmaes and rl+cmaes (optim/frame_search.h)

  nlohmann::json ToJson() const;
};

/// One method (at one threshold for rl and rl+cmaes) over all pairs, per pair.
struct MethodResults {
  std::string method;
  double threshold = NAN;  // NaN for cmaes
  std::vector<double> m, steps, seconds, renders;
  std::vector<double> tumour_mm;  // RMSE of the tumour's points (mm); empty without a tumour
  // cmaes: per pair, (renders spent, m) each time its best pose improved, the start first
  // (CmaesRegistration::improvements); empty for the other methods.
  std::vector<std::vector<std::pair<int, double>>> m_by_renders;
};

/// `cmaes` (m_by_renders filled) as if every run had been given at most `budget` renders
/// (--cmaes-renders budget): m of its best pose by then; its renders cut to the budget, its
/// seconds at the run's own seconds per render.
MethodResults CutAtBudget(const MethodResults& cmaes, int budget);

/// The smallest budget at which CutAtBudget's median m is at most `median_m`; nullopt when the
/// whole runs do not reach it.
std::optional<int> BudgetToReach(const MethodResults& cmaes, double median_m);

/// The agent at one threshold against CMA-ES cut where it first matches the agent's median m
/// (issue 7's speed goal compares their seconds).
struct SpeedComparison {
  double threshold = NAN;  // the agent's terminate threshold
  double rl_m_median = NAN, rl_seconds_median = NAN;
  std::optional<int> cmaes_renders;  // BudgetToReach(rl_m_median); nullopt: never reached
  double cmaes_m_median = NAN, cmaes_seconds_median = NAN;
  double speedup = NAN;  // cmaes_seconds_median / rl_seconds_median
};

struct EvalReport {
  nlohmann::json config;                    // EvalConfig plus patient and agent
  std::vector<double> initial_m;            // per pair, mm^2
  std::vector<MethodResults> by_threshold;  // rl at every threshold
  std::vector<MethodResults> methods;       // each method (rl at config.threshold)
  // The agent's runs apart from its terminate head: "rl last state" (the step limit's state),
  // "rl mean of last K" (MeanPose of the last tail_mean states, which dither about the agent's
  // optimum), "rl best visited" (the lowest m visited: what a perfect terminate head would
  // return) and "rl best aligned" (the visited state whose render best aligns with the target:
  // RegisterConfig::align_fallback's pick).
  std::vector<MethodResults> trajectory;
  // When cmaes ran: CMA-ES cut at render budgets 10, 20, 50, 100, ... below its longest run
  // (CutAtBudget), and each rl threshold against it at equal median m.
  std::vector<MethodResults> cmaes_budget;
  std::vector<SpeedComparison> rl_vs_cmaes;
};

/// Runs the synthetic protocol. `policy` may be null when no method needs the agent.
EvalReport Evaluate(Policy* policy, const Patient& patient, const PoseBank& bank,
                    const EvalConfig& config);

/// Mean, median, quartiles and the shares below 50 and 10 mm^2 of m; medians of the rest.
nlohmann::json SummariseMethod(const MethodResults& r);

/// REPORT_DIR with report.json, report.md, violin_m.png (m per threshold) and steps.png (a
/// histogram of steps per threshold), written whole or not at all.
void WriteEvalReport(const EvalReport& report, const std::filesystem::path& dir);

/// One target as each method sees it: at the agent's size with the real frame's visibility
/// (empty: all visible), at any width of the camera's aspect for the frame search, the cost's
/// settings (a real frame's annotation or a complete render), and its pose when known.
struct TargetViews {
  std::vector<float> agent_obs;  // [6, S, S]; empty when unused
  std::vector<uint8_t> agent_visibility;
  TargetAtWidth search;
  AlignmentSettings alignment;
  std::optional<Mat4> target_pose;
};

/// One target registered from K starts by one method: rl keeps its most confident result
/// (batched), cmaes is the frame search from the starts and the pose bank, rl+cmaes the frame
/// search from the agent's results (every start's) and the pose bank.
struct TargetRegistration {
  Mat4 cam_from_model;
  double seconds = 0;
  int renders = 0;                          // observations rendered, the agent's included
  std::vector<Registration> rl;             // per start; empty for cmaes
  size_t rl_best = 0;                       // the most confident of them
  std::optional<FrameSearchResult> search;  // cmaes and rl+cmaes
};
/// `renderers`: the search's, of search_config's sizes, or null for its own.
TargetRegistration RegisterTarget(Method method, Policy* policy, const Patient& patient,
                                  const PoseBank& bank, const std::vector<Mat4>& starts,
                                  const TargetViews& target, const RegisterConfig& rl_config,
                                  const FrameSearchConfig& search_config,
                                  const SearchRenderers* renderers = nullptr);

/// Image-space agreement of a registered pose with a real frame's annotation, at the camera's
/// full resolution; instrument pixels are left out of both images. Per structure (ligament,
/// ridge: both ridges together, silhouette), NaN where the frame lacks it:
///   mean_px       mean distance from the annotated pixels to the nearest rendered one;
///   hausdorff_px  symmetric Hausdorff distance between the annotated and the rendered curves
///                 (both thinned to their centre lines): P2ILF's reprojection error per contour;
///   precision, sensitivity  of contours 12 px wide (each centre line widened to the pixels
///                 within 6 px of it): overlap / rendered band, overlap / annotated band. (P2ILF's
///                 2D measures draw both contours 12 px wide and then thin the prediction, which
///                 caps sensitivity near 1/12; here both stay 12 px wide.)
/// reprojection_px is P2ILF's reprojection error: the mean of hausdorff_px over the ligament and
/// the ridge. A structure that the render lacks counts H + W px, precision and sensitivity 0.
inline constexpr int kFrameStructures[3] = {kChLigament, kChRidgeRight, kChSilhouette};
inline constexpr double kContourHalfWidth = 6;  // px: P2ILF's 12-px-wide contours
struct FrameAlignment {
  double dice = 0;
  std::array<double, 3> mean_px = {NAN, NAN, NAN};  // ligament, ridge, silhouette
  std::array<double, 3> hausdorff_px = {NAN, NAN, NAN};
  std::array<double, 3> precision = {NAN, NAN, NAN};
  std::array<double, 3> sensitivity = {NAN, NAN, NAN};
  double reprojection_px = NAN;
};
/// The model at the camera's full resolution, as the frame measures and the overlays see it: one
/// renderer for a command's poses (building one at 1080p costs about as much as a render), one
/// render of a pose for its measures and its overlay.
class FrameRenderer {
 public:
  explicit FrameRenderer(const Patient& patient);
  /// [6, H, W]: the model under instruments too (an overlay shows it there; the measures leave
  /// the target's instrument pixels out themselves).
  std::vector<float> Render(const Mat4& cam_from_model) const;
  int height() const { return renderer_.height(); }
  int width() const { return renderer_.width(); }

 private:
  Renderer renderer_;
};
/// Of `render` (FrameRenderer::Render) against the full-resolution target.
FrameAlignment MeasureFrameAlignment(const std::vector<float>& render,
                                     const RealTarget& full_resolution_target);
/// The same, rendering `cam_from_model` first.
FrameAlignment MeasureFrameAlignment(const Patient& patient, const Mat4& cam_from_model,
                                     const RealTarget& full_resolution_target);
/// MeasureFrameAlignment's Dice alone (eval-frames' row of the starts).
double FrameDice(const std::vector<float>& render, const RealTarget& full_resolution_target);
/// Its report fields: dice, ligament_px, ridge_px, silhouette_px (mean_px), reprojection_px,
/// and per structure hausdorff_px, precision and sensitivity (null for NaN).
nlohmann::json FrameAlignmentJson(const FrameAlignment& alignment);

}  // namespace lapreg
