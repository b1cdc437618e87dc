#include "lapreg/eval/tracking.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>
#include <stdexcept>

#include "lapreg/env/moves.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/seeding.h"
#include "lapreg/util/stats.h"

namespace lapreg {

FrameSearchConfig TrackConfig::LocalSearch() {
  FrameSearchConfig c;
  c.screen = 0;
  c.keep = 0;
  c.restarts = 0;
  c.coarse_renders = 20;
  c.fine_starts = 1;
  c.fine_renders = 20;
  // Consecutive video frames move the camera by about a millimetre; a six-dimensional CMA-ES
  // sample lies about 2.5 sigma from its mean, so sigma is a fraction of that (the step size
  // grows by itself where the camera moved more).
  c.sigma_mm = 0.5;
  c.sigma_deg = 0.25;
  c.fine_scale = 0.5;
  // 240 px, not the full search's 320: a later frame starts within a millimetre of its pose, and
  // at 240 px 194 of 200 tracked frames stayed below 10 mm^2, in 60 % of 320 px's time
  // (BENCHMARKS.md, "Video tracking").
  c.fine_width = 240;
  return c;
}

void TrackConfig::Validate() const {
  full.Validate();
  local.Validate();
  contour.Validate();
  if (full_starts < 1) FailInput("--inits", "must be >= 1");
  if (local_steps < 1) FailInput("--track-steps", "must be >= 1");
  if (perturbed_starts < 0) FailInput("--track-starts", "must be >= 0");
  if (!(perturb_mm >= 0) || !(perturb_deg >= 0))  // no flag: the library's own settings
    throw std::invalid_argument("TrackConfig: perturb_mm and perturb_deg must be >= 0");
  if (!(lost_ratio > 1)) FailInput("--lost-ratio", "must be > 1");
  if (!(lost_floor >= 0)) throw std::invalid_argument("TrackConfig: lost_floor must be >= 0");
}

namespace {
const TrackConfig& Validated(const TrackConfig& config) {
  config.Validate();
  return config;
}
}  // namespace

Tracker::Tracker(const Patient& patient, const PoseBank& bank, Policy* policy,
                 const TrackConfig& config)
    : patient_(patient),
      bank_(bank),
      policy_(policy),
      config_(Validated(config)),
      local_renderers_(patient, config.local) {
  if (config_.method != Method::kCmaes && !policy_)
    FailInput("--agent",
              std::string("--method ") + MethodName(config_.method) + " needs a trained agent");
}

AlignmentSettings Tracker::FineSettings(const TargetViews& target) const {
  AlignmentSettings settings = target.alignment;
  settings.truncation = config_.local.fine_truncation;
  return settings;
}

TargetRegistration Tracker::Local(const TargetViews& target, const Mat4& from,
                                  uint64_t seed) const {
  std::vector<Mat4> starts = {from};
  if (config_.method != Method::kCmaes) {
    std::mt19937_64 rng(StreamSeed(seed, 1));
    for (int k = 0; k < config_.perturbed_starts; ++k)
      starts.push_back(NearPose(from, patient_.liver_moments.mean, config_.perturb_deg,
                                config_.perturb_mm, rng));
  }
  RegisterConfig rc = config_.rl;
  rc.max_steps = config_.local_steps;
  rc.align_fallback = true;  // the best-aligned state when no start is confident
  rc.seed = StreamSeed(seed, 2);
  FrameSearchConfig sc = config_.local;
  sc.seed = StreamSeed(seed, 3);
  TargetRegistration r = RegisterTarget(config_.method, policy_, patient_, bank_, starts, target,
                                        rc, sc, &local_renderers_);
  // CMA-ES returns the best pose it sampled, never its start: where the camera barely moved,
  // the previous pose may align better than every sample. Never worse than standing still.
  if (r.search) {
    const Alignment still = AlignPoses(local_renderers_.fine, {from}, target.search(sc.fine_width),
                                       FineSettings(target))[0];
    ++r.renders;
    if (still.cost < r.search->alignment.cost) {
      r.cam_from_model = r.search->cam_from_model = from;
      r.search->alignment = still;
      r.search->origin = "previous pose";
    }
  }
  return r;
}

TargetRegistration Tracker::Contours(const TargetViews& target, const Mat4& from) const {
  const RealTarget fine = target.search(config_.local.fine_width);
  const AlignmentSettings settings = FineSettings(target);
  ContourRefineConfig cc = config_.contour;
  cc.truncation = config_.local.fine_truncation;
  const ContourRefinement c = RefineByContours(local_renderers_.fine, from, fine, settings,
                                               patient_.liver_moments.mean, cc);
  // The result and the previous pose scored in one batch (two images, both cores): the result
  // where it aligns better, never worse than standing still.
  const std::vector<Alignment> scored =
      AlignPoses(local_renderers_.fine, {c.cam_from_model, from}, fine, settings);
  const Alignment &refined = scored[0], &still = scored[1];
  TargetRegistration r;
  r.search.emplace();
  const bool moved = refined.cost <= still.cost;
  r.cam_from_model = r.search->cam_from_model = moved ? c.cam_from_model : from;
  r.search->alignment = moved ? refined : still;
  r.search->origin = moved ? "contours" : "previous pose";
  r.renders = r.search->renders = c.renders + 2;
  return r;
}

TargetRegistration Tracker::Full(const TargetViews& target, const std::optional<Mat4>& from,
                                 uint64_t seed) const {
  std::vector<Mat4> starts = RandomStarts(bank_, config_.full_starts, StreamSeed(seed, 4));
  if (from) starts.push_back(*from);
  RegisterConfig rc = config_.rl;
  rc.seed = StreamSeed(seed, 5);
  FrameSearchConfig sc = config_.full;
  sc.seed = StreamSeed(seed, 6);
  return RegisterTarget(config_.method, policy_, patient_, bank_, starts, target, rc, sc);
}

double Tracker::Cost(const TargetViews& target, const TargetRegistration& r,
                     const FrameSearchConfig& ran) const {
  const FrameSearchConfig& l = config_.local;
  // The search's own final cost where it was computed as the local search's is.
  if (r.search && ran.fine_width == l.fine_width && ran.fine_truncation == l.fine_truncation)
    return r.search->alignment.cost;
  return AlignPoses(local_renderers_.fine, {r.cam_from_model}, target.search(l.fine_width),
                    FineSettings(target))[0]
      .cost;
}

TrackedFrame Tracker::Next(const TargetViews& target) {
  const auto t0 = std::chrono::steady_clock::now();
  const uint64_t seed = StreamSeed(config_.seed, uint64_t(frame_));
  TrackedFrame out;
  if (!previous_) {
    out.registration = Full(target, std::nullopt, seed);
    out.full = true;
    out.cost = Cost(target, out.registration, config_.full);
    out.renders = out.registration.renders;
  } else {
    const double limit = std::max(config_.lost_ratio * Median(costs_), config_.lost_floor);
    const bool contours = config_.contours && config_.method == Method::kCmaes;
    out.registration = contours ? Contours(target, *previous_) : Local(target, *previous_, seed);
    out.cost = Cost(target, out.registration, config_.local);
    out.renders = out.registration.renders;
    if (contours && out.cost > limit) {
      out.searched = true;
      TargetRegistration searched = Local(target, out.registration.cam_from_model, seed);
      const double cost = Cost(target, searched, config_.local);
      out.renders += searched.renders;
      if (cost < out.cost) out.registration = std::move(searched), out.cost = cost;
    }
    if (out.cost > limit) {
      out.lost = out.full = true;
      out.local_cost = out.cost;
      TargetRegistration again = Full(target, out.registration.cam_from_model, seed);
      const double cost = Cost(target, again, config_.full);
      out.renders += again.renders;
      if (cost < out.cost) out.registration = std::move(again), out.cost = cost;
    }
  }
  out.cam_from_model = out.registration.cam_from_model;
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  previous_ = out.cam_from_model;
  costs_.push_back(out.cost);
  ++frame_;
  return out;
}

PoseChange ChangeBetween(const Mat4& a, const Mat4& b, const Vec3& centroid_model) {
  const Mat4 b_from_a = b * Se3Inverse(a);
  PoseChange c;
  c.deg = So3Log(b_from_a.topLeftCorner<3, 3>()).norm() * 180.0 / M_PI;
  const Vec3 in_a = (a * centroid_model.homogeneous()).head<3>();
  const Vec3 in_b = (b * centroid_model.homogeneous()).head<3>();
  c.mm = (in_b - in_a).norm();
  return c;
}

}  // namespace lapreg
