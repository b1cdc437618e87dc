// The agent's view of a pose (paper, Observation space): a 6 x H x W float32 tensor.
//   channel 0  ligament mask
//   channel 1  right ridge mask
//   channel 2  left ridge mask
//   channel 3  liver silhouette: the outer boundary band of the liver mask (a 3x3 dilation minus
//              the mask, at 128 px), minus a 15x15 dilation of the landmarks and of the further
//              liver parts such as "bottom" (the paper's code); sizes scale with resolution
//   channel 4  inverse depth inside the liver mask, divided by its 95th percentile and clipped to
//              [0, 1] (or min-max normalised); 0 outside
//   channel 5  liver mask: every pixel of a liver part or of a landmark. Landmark parts lie on
//              the liver's surface, so a real frame's liver mask covers them; without them the
//              mask would have holes along every ridge.
// An optional visibility mask (H x W, non-zero = visible: the real frame's field of view)
// multiplies every channel; the depth normalisation then uses the visible liver only.
#pragma once

#include <cstdint>
#include <vector>

#include "lapreg/model/patient.h"
#include "lapreg/render/rasterizer.h"

namespace lapreg {

inline constexpr int kNumChannels = 6;
enum Channel : int {
  kChLigament = 0,
  kChRidgeRight = 1,
  kChRidgeLeft = 2,
  kChSilhouette = 3,
  kChDepth = 4,
  kChMask = 5,
};
/// Short names of the channels, for pictures and logs.
const char* ChannelName(int channel);

enum class DepthNormalization { kPercentile, kMinMax };

struct ObservationSettings {
  RasterSettings raster;  // size, clipping, coincidence
  DepthNormalization depth = DepthNormalization::kPercentile;
  float depth_percentile = 0.95f;  // kPercentile: channel 4 = (1/z) / percentile(1/z), clipped
  int band_radius = 0;             // silhouette band half-width, px; 0 = scaled from 1 px at 128 px
  int exclusion_radius = 0;  // landmark exclusion half-width, px; 0 = scaled from 7 px at 128 px

  /// Defaults for square size x size renders, as the agent and the baselines see them.
  static ObservationSettings Square(int size) {
    ObservationSettings s;
    s.raster.height = s.raster.width = size;
    return s;
  }
  void Validate() const;
  /// Half-widths of the silhouette band and of the landmark exclusion at this resolution:
  /// 1 and 7 px at 128 px (3x3 and 15x15 kernels), scaled by sqrt(H W) / 128, at least 1.
  int BandRadius() const;
  int ExclusionRadius() const;
};

/// Settings for drawing and measuring at a camera's full resolution: thin lines (a silhouette
/// band of width/640 px, a landmark exclusion of width/200 px, at least 1) instead of the sizes
/// scaled from 128 px, which would be 11 and 79 px wide at 1920x1080.
ObservationSettings FullResolutionSettings(int height, int width);

/// Pixels of `channel` set (> 0.5) in one observation (6 x num_pixels floats).
inline int ChannelPixels(const float* observation, int channel, int num_pixels) {
  const float* c = observation + size_t(channel) * num_pixels;
  int n = 0;
  for (int i = 0; i < num_pixels; ++i) n += c[i] > 0.5f;
  return n;
}

/// Channel 5's normalisation, in place: statistics over the pixels with depth > 0 (the liver)
/// that are visible (`visible` null or non-zero); zero pixels stay zero.
void NormaliseDepth(float* depth, int num_pixels, const uint8_t* visible,
                    const ObservationSettings& settings);

/// Renders observations of one patient. Holds the merged mesh in rasteriser layout; const
/// methods are thread-safe.
class Renderer {
 public:
  Renderer(const Patient& patient, const ObservationSettings& settings);

  const ObservationSettings& settings() const { return settings_; }
  const Intrinsics& camera() const { return camera_; }  // at the render resolution
  const RasterMesh& mesh() const { return mesh_; }
  int height() const { return settings_.raster.height; }
  int width() const { return settings_.raster.width; }
  /// Component id of each face (patient.face_component).
  const std::vector<uint8_t>& face_component() const { return face_component_; }

  Fragments Rasterize(const std::vector<Mat4>& cam_from_model) const;
  /// Writes [B, 6, H, W] float32 to `out`; `visibility` is null or H*W bytes.
  void Observe(const std::vector<Mat4>& cam_from_model, float* out,
               const uint8_t* visibility = nullptr) const;

 private:
  // The observation from one image's winners (RasterScratch).
  void FromWinners(const RasterScratch& winners, float* out, const uint8_t* visibility) const;

  ObservationSettings settings_;
  Intrinsics camera_;
  RasterMesh mesh_;
  std::vector<uint8_t> face_component_;
  // Per face + 1 (0: background): component + 1, with kExcludedBit for the landmarks and extra
  // parts that the silhouette keeps clear of.
  std::vector<uint8_t> pixel_code_;
  // The codes as runs of consecutive faces (a patient's parts are merged one after another):
  // faces from run_first_face_[r] on have run_code_[r]. Empty where there are more than 16.
  std::vector<int32_t> run_first_face_, run_code_;
  static constexpr uint8_t kExcludedBit = 0x80;
};

/// One observation ([6, size, size]) of `patient` at `cam_from_model`, square like the agent's:
/// for a single target or a test, where keeping a Renderer is not worth it.
std::vector<float> ObserveOne(const Patient& patient, const Mat4& cam_from_model, int size);

}  // namespace lapreg
