// Target observations built from the files of a real frame, in the layout of observation.h, so
// that the agent sees a real frame as it sees a render.
//
// A frame folder holds, for frame NN (the layout of ../shared/data/patient4/frames):
//   NN_liver_mask.png              liver mask (non-zero = liver)                  required
//   NN_contours.png                colour-coded landmark contours                 or, instead:
//   NN_ligament.png, NN_ridge.png (or NN_ridge_right.png and NN_ridge_left.png),
//   NN_silhouette.png              one binary PNG per structure   (neither: the mask alone)
//   NN_depth.png | .npy | .exr     depth estimate, larger = nearer unless told    optional
//   NN_liver_mask_without_tool.png the liver minus instruments: the visibility    optional
//
// Resizing follows the renderer: every axis is scaled on its own, pixel edges onto pixel edges
// (cv::INTER_AREA); a mask pixel is set when at least half of it is covered, a contour pixel when
// any of it is, so that 10-px-wide annotation lines become the 1-2 px lines that rendered
// landmarks are at 64-128 px. The silhouette is taken as the rendered one is: the annotated
// line's pixels and their 3x3 neighbours that lie outside the liver mask.
//
// Ridge split rule, for contour files that draw both ridges in one colour: a line is fitted
// through the ligament's pixels (their principal axis); ridge pixels on each side of it form the
// two ridges; the right ridge is on the side with more liver pixels (the right lobe is the
// larger), unless `right_lobe` names the image side. Without ligament pixels the whole ridge is
// taken as the right one.
//
// Depth: converted to "larger = nearer" (1/d when the file holds distances), then normalised as
// the renderer's channel 5 is, over the visible liver. Instrument pixels (liver mask minus the
// tool-free mask) are invisible: the visibility mask zeroes them in every channel.
#pragma once

#include <filesystem>
#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "lapreg/geometry/camera.h"
#include "lapreg/render/observation.h"

namespace lapreg {

struct ColourMap {
  struct Entry {
    int r, g, b;
    int channel;  // kChLigament, kChRidgeRight (a single ridge, split later) or kChSilhouette
  };
  std::vector<Entry> entries;
  int tolerance = 100;  // max RGB distance to a colour; anti-aliased edges carry near-pure colours

  /// "patient4" (red ligament, blue ridge, white silhouette: ../shared/data/patient4) or "p2ilf"
  /// (red ridge, blue ligament, yellow or green silhouette: the P2ILF challenge's drawings).
  static ColourMap Preset(const std::string& name);
};

enum class RightLobe { kAuto, kImageLeft, kImageRight };

struct FrameFiles {
  std::filesystem::path liver_mask;
  std::optional<std::filesystem::path> contours;
  std::optional<std::filesystem::path> ligament, ridge, ridge_right, ridge_left, silhouette;
  std::optional<std::filesystem::path> depth;
  std::optional<std::filesystem::path> visibility;

  /// The files of frame `frame` ("02") in `dir`; InputError naming what is missing.
  static FrameFiles Find(const std::filesystem::path& dir, const std::string& frame);
};

struct TargetOptions {
  int size = 128;                // px, square like the agent's renders
  int width = 0;                 // > 0: width x height px of the camera's aspect instead
  bool full_resolution = false;  // the camera's width x height instead (eval-frames' metrics)
  ColourMap colours = ColourMap::Preset("patient4");
  RightLobe right_lobe = RightLobe::kAuto;
  bool depth_is_distance = false;   // the depth file holds distances (larger = farther)
  ObservationSettings observation;  // depth normalisation (raster size is ignored)
};

struct RealTarget {
  int height = 0, width = 0;
  std::vector<float> obs;           // [6, height, width]
  std::vector<uint8_t> visibility;  // [height, width], 1 = visible
};

/// The height of images `width` px wide at the aspect of a camera's images (at least 8 px).
int AspectHeight(const Intrinsics& camera, int width);

/// A frame's files read and decoded once, at full resolution: register and eval-frames make
/// targets of two or three sizes from one frame.
class FrameImages {
 public:
  /// Reads with `options.colours` and `options.depth_is_distance`. InputError naming the file
  /// when one is unreadable or its size differs from `camera`'s.
  static FrameImages Read(const FrameFiles& files, const Intrinsics& camera,
                          const TargetOptions& options);
  /// The files draw both ridges alike (one colour or one file): the split is a guess.
  bool ridges_merged() const;
  struct Data;  // real_target.cc

 private:
  FrameImages() = default;  // only Read makes one, so data_ is never null
  friend RealTarget BuildRealTarget(const FrameImages&, const TargetOptions&);
  std::shared_ptr<const Data> data_;
};

/// The target at `options.size` (or the camera's resolution) from frame images read earlier.
RealTarget BuildRealTarget(const FrameImages& frame, const TargetOptions& options);

/// The ridge split rule above, in place, at any size: `right` (0/1 bytes) holds both ridges on
/// entry; the pixels on the left lobe's side of the ligament's line move to `left` (made anew).
/// Synthetic annotations with merged ridges (env/augment.h) are split by it as real frames are.
void SplitMergedRidge(cv::Mat& right, cv::Mat& left, const cv::Mat& ligament, const cv::Mat& liver,
                      RightLobe right_lobe);

/// Read and build in one: InputError as FrameImages::Read.
RealTarget BuildRealTarget(const FrameFiles& files, const Intrinsics& camera,
                           const TargetOptions& options);

}  // namespace lapreg
