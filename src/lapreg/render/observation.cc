#include "lapreg/render/observation.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "lapreg/util/errors.h"

namespace lapreg {

const char* ChannelName(int channel) {
  static const char* const kNames[kNumChannels] = {"ligament",   "ridge right", "ridge left",
                                                   "silhouette", "inv. depth",  "liver mask"};
  return channel >= 0 && channel < kNumChannels ? kNames[channel] : "?";
}

void ObservationSettings::Validate() const {
  raster.Validate();
  if (!(depth_percentile > 0.0f && depth_percentile <= 1.0f))
    FailInput("depth_percentile", "must lie in (0, 1]");
  if (band_radius < 0 || exclusion_radius < 0)
    FailInput("observation settings", "band and exclusion radii must be >= 0");
}

namespace {
int ScaledRadius(const RasterSettings& r, double radius_at_128) {
  const double scale = std::sqrt(double(r.height) * r.width) / 128.0;
  return std::max(1, int(std::lround(radius_at_128 * scale)));
}
}  // namespace

ObservationSettings FullResolutionSettings(int height, int width) {
  ObservationSettings s;
  s.raster.height = height;
  s.raster.width = width;
  s.band_radius = std::max(1, width / 640);
  s.exclusion_radius = std::max(1, width / 200);
  return s;
}

std::vector<float> ObserveOne(const Patient& patient, const Mat4& cam_from_model, int size) {
  std::vector<float> obs(size_t(kNumChannels) * size * size);
  Renderer(patient, ObservationSettings::Square(size)).Observe({cam_from_model}, obs.data());
  return obs;
}

int ObservationSettings::BandRadius() const {
  return band_radius > 0 ? band_radius : ScaledRadius(raster, 1.0);
}
int ObservationSettings::ExclusionRadius() const {
  return exclusion_radius > 0 ? exclusion_radius : ScaledRadius(raster, 7.0);
}

void NormaliseDepth(float* depth, int npix, const uint8_t* visible,
                    const ObservationSettings& settings) {
  // Compacted without branches: which pixels are liver is unpredictable along a row. Into a
  // buffer of the thread's that only grows: zero-filling a fresh one cost more than selecting.
  thread_local std::vector<float> scratch;
  if (scratch.size() < size_t(npix)) scratch.resize(npix);
  float* values = scratch.data();
  size_t n = 0;
  for (int i = 0; i < npix; ++i) {
    values[n] = depth[i];
    n += depth[i] > 0.0f && (!visible || visible[i]);
  }
  if (n == 0) return;
  if (settings.depth == DepthNormalization::kPercentile) {
    const size_t k = std::min(n - 1, size_t(std::floor(settings.depth_percentile * float(n - 1))));
    std::nth_element(values, values + k, values + n);
    const float scale = 1.0f / values[k];
    for (int i = 0; i < npix; ++i) depth[i] = std::min(depth[i] * scale, 1.0f);
  } else {
    const auto [lo, hi] = std::minmax_element(values, values + n);
    const float low = *lo, range = *hi - *lo;
    for (int i = 0; i < npix; ++i)
      if (depth[i] > 0.0f)
        depth[i] = range > 0 ? std::clamp((depth[i] - low) / range, 0.0f, 1.0f) : 1.0f;
  }
}

Renderer::Renderer(const Patient& patient, const ObservationSettings& settings)
    : settings_(settings), face_component_(patient.face_component) {
  settings_.Validate();
  camera_ = RenderIntrinsics(patient.intrinsics, settings_.raster);
  if (patient.components.size() >= kExcludedBit)
    FailInput("patient", "more than 127 parts cannot be rendered");
  std::vector<uint8_t> priority(patient.face_component.size());
  for (size_t f = 0; f < priority.size(); ++f)
    priority[f] = uint8_t(patient.components[patient.face_component[f]].priority);
  mesh_ = RasterMesh::From(patient.mesh, std::move(priority), patient.face_component);
  pixel_code_.assign(patient.face_component.size() + 1, 0);
  for (size_t f = 0; f < patient.face_component.size(); ++f) {
    const int c = patient.face_component[f];
    const bool excluded = patient.components[c].is_landmark || c >= kFirstExtraPart;
    pixel_code_[f + 1] = uint8_t(c + 1) | (excluded ? kExcludedBit : 0);
  }
}

Fragments Renderer::Rasterize(const std::vector<Mat4>& poses) const {
  return lapreg::Rasterize(mesh_, camera_, poses, settings_.raster);
}

void Renderer::Observe(const std::vector<Mat4>& poses, float* out,
                       const uint8_t* visibility) const {
  const RasterSettings& r = settings_.raster;
  const size_t npix = size_t(r.height) * r.width;
  const int threads = r.num_threads > 0 ? r.num_threads : omp_get_max_threads();
#pragma omp parallel num_threads(threads)
  {
    std::vector<int32_t> pix_to_face(npix);
    std::vector<float> zbuf(npix);
    RasterScratch scratch;
#pragma omp for schedule(dynamic)
    for (int b = 0; b < int(poses.size()); ++b) {
      RasterizeOne(mesh_, camera_, poses[b], r, pix_to_face.data(), zbuf.data(), &scratch);
      FromBuffers(pix_to_face.data(), zbuf.data(), out + size_t(b) * kNumChannels * npix,
                  visibility);
    }
  }
}

void Renderer::FromBuffers(const int32_t* pix_to_face, const float* zbuf, float* out,
                           const uint8_t* visibility) const {
  const int H = height(), W = width();
  const int npix = H * W;
  // The one gather, of each pixel's code; everything after it is a branch-free loop over bytes.
  cv::Mat code(H, W, CV_8U);
  uint8_t* cd = code.ptr<uint8_t>();
  const uint8_t* pixel_code = pixel_code_.data() + 1;  // [-1] is the background's
  for (int i = 0; i < npix; ++i) cd[i] = pixel_code[pix_to_face[i]];
  // Masks as 0/255 bytes for OpenCV's morphology.
  cv::Mat liver(H, W, CV_8U), exclude(H, W, CV_8U);
  uint8_t* lv = liver.ptr<uint8_t>();
  uint8_t* ex = exclude.ptr<uint8_t>();
  for (int i = 0; i < npix; ++i) {
    lv[i] = cd[i] ? 255 : 0;
    ex[i] = cd[i] & kExcludedBit ? 255 : 0;
  }
  for (int k = 0; k < 3; ++k) {
    float* ch = out + (kChLigament + k) * npix;
    const uint8_t landmark = uint8_t(kLigament + k + 1);
    for (int i = 0; i < npix; ++i) ch[i] = (cd[i] & ~kExcludedBit) == landmark ? 1.0f : 0.0f;
  }
  float* depth = out + kChDepth * npix;
  float* mask = out + kChMask * npix;
  for (int i = 0; i < npix; ++i) {
    // Divided everywhere and masked by a product, so that it vectorises; |zbuf| keeps the
    // background's product (zbuf is -1 there) at +0.
    const float liver_pixel = cd[i] ? 1.0f : 0.0f;
    mask[i] = liver_pixel;
    depth[i] = liver_pixel * (1.0f / std::fabs(zbuf[i]));
  }

  const int rb = settings_.BandRadius(), re = settings_.ExclusionRadius();
  cv::Mat band, excl_dilated;
  cv::dilate(liver, band, cv::getStructuringElement(cv::MORPH_RECT, {2 * rb + 1, 2 * rb + 1}));
  cv::dilate(exclude, excl_dilated,
             cv::getStructuringElement(cv::MORPH_RECT, {2 * re + 1, 2 * re + 1}));
  const uint8_t* bd = band.ptr<uint8_t>();
  const uint8_t* xd = excl_dilated.ptr<uint8_t>();
  float* sil = out + kChSilhouette * npix;
  for (int i = 0; i < npix; ++i) sil[i] = (bd[i] & ~(lv[i] | xd[i])) ? 1.0f : 0.0f;

  NormaliseDepth(depth, npix, visibility, settings_);
  if (visibility)
    for (int c = 0; c < kNumChannels; ++c)
      for (int i = 0; i < npix; ++i)
        if (!visibility[i]) out[c * npix + i] = 0.0f;
}

}  // namespace lapreg
