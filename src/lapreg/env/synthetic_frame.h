// Synthetic annotated frames with a known pose: a patient (usually a deformed copy,
// model/deformation.h) rendered at a pose and drawn as an annotator draws a laparoscopic frame
// (render/annotation_style.h): strokes, instruments, a monocular-like depth. Written in the frame
// layout of real_target.h plus NN_pose.json (the truth, cam_from_model of the undeformed model),
// so that eval-frames and register measure on them everything they measure on real frames, and the
// pose error too (`lapreg synth-frames`).
#pragma once

#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "lapreg/model/deformation.h"
#include "lapreg/render/annotation_style.h"
#include "lapreg/render/observation.h"

namespace lapreg {

struct SyntheticFrameConfig {
  bool deform = true;
  DeformationConfig deformation;
  bool annotate = true;  // strokes as an annotator draws them; else the render's own structures
  AnnotationStyle annotation;
  bool instruments = true;
  InstrumentStyle instrument;
  bool depth = true;  // a depth file at all
  bool style_depth = true;
  DepthStyle depth_style;

  /// InputError naming the flag of a value out of range.
  void Validate() const;
};

struct SyntheticFrame {
  int height = 0, width = 0;
  cv::Mat liver;    // 0/1 bytes: the liver, under instruments too (as annotators draw it)
  cv::Mat tools;    // 0/1 bytes: instrument pixels
  Strokes strokes;  // 0/1 bytes, none under instruments
  cv::Mat depth;    // float, larger = nearer, 0 outside the visible liver; empty: no depth file
};

/// `patient` (deformed or not) at `cam_from_model`, `height` x `width` px (the camera's aspect),
/// styled by `config` with draws from `rng`.
SyntheticFrame SynthesiseFrame(const Patient& patient, const Mat4& cam_from_model, int height,
                               int width, const SyntheticFrameConfig& config, std::mt19937_64& rng);

/// Writes frame `name` to `dir`: NN_liver_mask.png, NN_liver_mask_without_tool.png, the strokes
/// (NN_contours.png in patient 4's colours when the ridges are merged, else NN_ligament.png,
/// NN_ridge_right.png, NN_ridge_left.png, NN_silhouette.png), NN_depth.npy, NN_pose.json.
void WriteSyntheticFrame(const std::filesystem::path& dir, const std::string& name,
                         const SyntheticFrame& frame, const Mat4& cam_from_model);

/// A smooth camera path for synthetic sequences (video tracking): `count` poses, constant speed
/// along the geodesic between each pair of consecutive `keys` (T(t) = exp(t log(T_b T_a^-1)) T_a),
/// the keys themselves included, the segments given frames in proportion to their length.
std::vector<Mat4> CameraPath(const std::vector<Mat4>& keys, int count);

/// Key poses for CameraPath: `count` of `candidates` (at least 2), a random one first, then each
/// time the nearest unused one (pose error m on `moments`), so that the path does not jump.
std::vector<Mat4> ChainedKeys(const std::vector<Mat4>& candidates, int count,
                              const PointMoments& moments, uint64_t seed);

/// The truth of a frame, NN_pose.json beside its mask, when there is one.
std::optional<Mat4> FramePoseFile(const std::filesystem::path& dir, const std::string& name);

}  // namespace lapreg
