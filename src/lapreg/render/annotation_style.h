// Renders made to look like annotated laparoscopic frames (issue 35), for training targets and
// for synthetic frames with a known pose (`lapreg synth-frames`). Three kinds of difference from a
// render, each drawn from the caller's generator (a seed reproduces it), at any resolution:
//   - Strokes: an annotator draws each landmark and the liver's outline as a line of roughly
//     constant width (9-15 px at 1080p in patient 4's and P2ILF's frames, about 1 px at 128 px),
//     with gaps, ends left out, whole structures skipped, both ridges in one colour, and the
//     outline broken at the image border and where the ligament meets it.
//   - Instruments: laparoscopic tools, bars entering from the image border, hide the liver, its
//     lines and its depth alike.
//   - Depth: a monocular estimate is right up to an unknown affine map and a smooth distortion:
//     random scale, shift, gamma, blur and noise, or no depth at all.
// Sizes are shares of the image width (or diagonal), so one style serves 128 px and 1920 px.
#pragma once

#include <cstdint>
#include <opencv2/core.hpp>
#include <random>
#include <vector>

namespace lapreg {

struct AnnotationStyle {
  double stroke = 12.0 / 1920;   // stroke width, share of the image width (at least 1 px)
  double stroke_jitter = 0.3;    // each structure's width drawn in (1 +- jitter) x stroke
  double p_gaps = 0.5;           // a structure gets 1-3 gaps ...
  double gap = 0.04;             // ... each up to this share of the image diagonal long
  double p_truncate = 0.5;       // one end of a structure cut off ...
  double truncate = 0.25;        // ... by up to this share of the structure's extent
  double p_drop = 0.1;           // each structure (ligament, ridge, silhouette) left out
  double p_merge_ridges = 1.0;   // both ridges drawn as one (patient 4's, P2ILF's annotations)
  double silhouette_cut = 0.03;  // outline removed this near (share of width) the border, ligament

  /// InputError naming `flag` when a value is out of range.
  void Validate(const char* flag) const;
};

struct InstrumentStyle {
  double p = 0.5;                             // a target has instruments at all
  int max_count = 2;                          // 1..max_count of them
  double min_width = 0.04, max_width = 0.09;  // bar width, share of the image width
  double min_length = 0.3, max_length = 0.7;  // reach into the image, share of the diagonal
  void Validate(const char* flag) const;
};

struct DepthStyle {
  double p_drop = 0.2;  // no depth at all
  double min_scale = 0.6, max_scale = 1.4;
  double max_shift = 0.2;  // added: uniform in [-max_shift, max_shift]
  double min_gamma = 0.6, max_gamma = 1.6;
  double max_blur = 0.02;  // Gaussian sigma up to this share of the width
  double noise = 0.03;     // Gaussian noise, standard deviation
  void Validate(const char* flag) const;
};

/// The structures an annotator draws, each 0/1 bytes [H, W].
struct Strokes {
  cv::Mat ligament, ridge_right, ridge_left, silhouette;
  bool ridges_merged = false;  // both ridges are in ridge_right; ridge_left is empty
};

/// Annotation-like strokes from rendered structure masks (0/1 bytes, the render's visible
/// landmarks and silhouette band).
Strokes DrawStrokes(const Strokes& rendered, const AnnotationStyle& style, std::mt19937_64& rng);

/// 0/1 bytes [H, W]: the instruments' pixels; all zero when none were drawn.
cv::Mat DrawInstruments(int height, int width, const InstrumentStyle& style, std::mt19937_64& rng);

/// Restyles a depth map in place (float [H, W], values in about [0, 1] inside `mask` (0/1 bytes),
/// 0 outside): the result stays >= 0 inside the mask and 0 outside; all 0 when dropped.
void StyleDepth(cv::Mat& depth, const cv::Mat& mask, const DepthStyle& style, std::mt19937_64& rng);

/// `on` (0/1 or 0/255 bytes) thinned to its centre line (Zhang-Suen), as 0/255 bytes; `on`
/// itself where thinning leaves nothing (a blob of a few pixels, which it can erase whole).
cv::Mat CentreLine(const cv::Mat& on);

}  // namespace lapreg
