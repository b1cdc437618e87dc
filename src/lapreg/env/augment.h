// Augmentation of simulated targets during training (paper, Observation space), so that the
// agent copes with what real frames do: imperfect masks, instruments hiding landmarks, partial
// depth, the laparoscope's circular field of view. Each augmentation fires with its probability;
// all draws come from the environment's own generator, so a seed reproduces them.
//
// Sim-to-real (issue 35), each off unless asked for (their value is to be measured by ablation):
// targets rendered from deformed copies of the patient (model/deformation.h), landmarks redrawn
// as an annotator draws them, both ridges merged and split again as a real frame's are,
// instruments hiding every channel, and the depth restyled as a monocular estimate
// (render/annotation_style.h). They come before the paper's augmentations.
#pragma once

#include <torch/types.h>

#include <nlohmann/json.hpp>
#include <random>
#include <vector>

#include "lapreg/model/deformation.h"
#include "lapreg/render/annotation_style.h"
#include "lapreg/render/observation.h"

namespace lapreg {

struct AugmentConfig {
  bool enabled = false;            // off for evaluation, on for training
  double p_morphology = 0.5;       // 3x3 dilation or erosion (even odds) of channels 1-4 and 6
  double p_erase = 0.5;            // 1-3 rectangles (10-30% of each side) erased in channels 1-4
  double p_depth_occlusion = 0.3;  // an ellipse removed from channel 5, which is renormalised
  double p_fov = 0.3;              // a circular field of view (radius 50-75% of the width)
  // Sim-to-real
  int deformed_models = 0;  // deformed copies made at start; a target draws one or the original
  DeformationConfig deformation;
  double p_annotation = 0;  // structures redrawn as annotation strokes
  AnnotationStyle annotation;
  double p_instruments = 0;  // instruments over the target (style.p is not used here)
  InstrumentStyle instruments;
  double p_depth_style = 0;  // depth restyled or dropped
  DepthStyle depth;

  /// InputError naming the flag of a bad value.
  void Validate() const;
  /// The sim-to-real settings (written to config.json; read back with defaults for older runs).
  nlohmann::json SimToRealJson() const;
  void ReadSimToReal(const nlohmann::json& j);
};

/// The models that targets are rendered from: the patient (its caller's renderer) and, with
/// `deformed_models` (when `enabled`), its deformed copies (seeds StreamSeed(seed, k)); each
/// target draws one of them uniformly.
class TargetModels {
 public:
  TargetModels(const Patient& patient, const ObservationSettings& settings,
               const AugmentConfig& config, uint64_t seed);
  /// Renders targets[i] ([B, 6, H, W] into `out`) by `original` (the patient's, at the copies'
  /// settings) or, with deformed copies, by the model that *rngs[i] draws (no draw without them,
  /// so that runs without copies keep their streams).
  void Observe(const Renderer& original, const std::vector<Mat4>& targets,
               const std::vector<std::mt19937_64*>& rngs, float* out,
               const uint8_t* visibility) const;
  size_t copies() const { return copies_.size(); }

 private:
  std::vector<Renderer> copies_;
};

/// Augments `targets` ([B, 6, H, W] float32, CPU) in place; row b draws from *rngs[b].
void AugmentTargets(torch::Tensor targets, const AugmentConfig& config,
                    const std::vector<std::mt19937_64*>& rngs);

}  // namespace lapreg
