#include "lapreg/cli/frame_validation.h"

#include <chrono>

#include "lapreg/util/stats.h"

namespace lapreg::cli {

struct FrameValidation::Frame {
  TargetViews views;
  RealTarget full, fine;  // at the camera's resolution (measures) and the search's fine width
  AlignmentSettings fine_settings;
  std::vector<Mat4> starts;
};

FrameValidation::FrameValidation(const Patient& patient, const PoseBank& bank,
                                 const FrameChoice& frames, int inits, uint64_t seed,
                                 int agent_size, const FrameSearchConfig& search)
    : patient_(patient), bank_(bank), search_(search) {
  const std::vector<std::string> names = FrameList(frames, "");
  fine_ = std::make_unique<Renderer>(SearchRenderer(patient, search.fine_width));
  for (size_t fi = 0; fi < names.size(); ++fi) {
    FrameChoice fc = frames;
    fc.frame = names[fi];
    FrameTargets t = LoadFrameTargets(patient, fc, agent_size, search.alignment);
    Frame f;
    f.views = std::move(t.views);
    f.full = std::move(t.full);
    f.fine = f.views.search(search.fine_width);
    f.fine_settings = f.views.alignment;
    f.fine_settings.truncation = search.fine_truncation;
    f.starts = FrameStarts(bank, inits, seed, fi);
    frames_.push_back(std::move(f));
  }
}

FrameValidation::~FrameValidation() = default;

Validation FrameValidation::Score(Policy& policy, const RegisterConfig& config) const {
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<double> cost, dice, confident, reprojection;
  std::array<std::vector<double>, 3> px;
  for (const Frame& f : frames_) {
    const TargetRegistration r =
        RegisterTarget(Method::kRl, &policy, patient_, bank_, f.starts, f.views, config, search_);
    cost.push_back(AlignPoses(*fine_, {r.cam_from_model}, f.fine, f.fine_settings)[0].cost);
    const FrameAlignment al = MeasureFrameAlignment(patient_, r.cam_from_model, f.full);
    dice.push_back(al.dice);
    for (int k = 0; k < 3; ++k)
      if (std::isfinite(al.mean_px[k])) px[k].push_back(al.mean_px[k]);
    if (std::isfinite(al.reprojection_px)) reprojection.push_back(al.reprojection_px);
    confident.push_back(r.rl[r.rl_best].confident);
  }
  Validation v;
  v.cost = Mean(cost);
  v.metrics = {{"val/dice", Mean(dice)},
               {"val/ligament_px", Mean(px[0])},
               {"val/ridge_px", Mean(px[1])},
               {"val/silhouette_px", Mean(px[2])},
               {"val/reprojection_px", Mean(reprojection)},
               {"val/confident_rate", Mean(confident)},
               {"val/frames", double(frames_.size())},
               {"val/seconds",
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()}};
  return v;
}

MakeValidator FrameValidator(const Patient& patient, const PoseBank& bank) {
  return [&patient, &bank](const TrainConfig& config, int input_size) -> Validator {
    FrameChoice frames;
    frames.dir = config.val_frames;
    auto v = std::make_shared<const FrameValidation>(patient, bank, frames, config.val_inits,
                                                     config.seed, input_size);
    RegisterConfig rc;
    rc.max_steps = config.max_steps;
    return [v, rc](Policy& policy) { return v->Score(policy, rc); };
  };
}

}  // namespace lapreg::cli
