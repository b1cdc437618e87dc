#include "lapreg/render/observation.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "lapreg/render/dilation.h"
#include "lapreg/render/observation_passes.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/lanes.h"
#include "lapreg/util/pixel_loops.h"
#include "lapreg/util/vector_memory.h"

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

namespace {

using namespace lanes;

// The pixel loops below are compiled per instruction set (LAPREG_PIXEL_LOOPS), and written so
// that they vectorise: branch-free, one visibility case per instantiation. Their results do
// not depend on the instruction set: each value is one comparison, conversion, product or
// quotient, rounded once whatever the vector width (no product is fused with a sum:
// -ffp-contract=off).

// The depth statistics are those of the values the liver's visible pixels hold, packed into a
// list (SeenValues): the background is most of an image.

// values[i] for the i < n where the test holds, packed in order to the front of `out` (room for
// n plus eight); how many. keep_lanes(i) tests values i..i+7 (all ones or zero per lane),
// keep_one(i) value i alone.
template <class KeepLanes, class KeepOne>
LAPREG_LANES_INLINE int PackWhere(const float* values, int n, KeepLanes keep_lanes,
                                  KeepOne keep_one, float* out) {
  int m = 0, i = 0;
  for (; i + kLanes <= n; i += kLanes)
    PackInto(LoadVector<Floats>(values + i), LaneBits(keep_lanes(i)), out, &m);
  for (; i < n; ++i) {
    out[m] = values[i];
    m += keep_one(i);
  }
  return m;
}

// The values of a depth plane that the statistics see (> 0, where visible) packed into `seen`
// (room for npix plus eight); how many.
template <bool kMasked>
LAPREG_PIXEL_LOOPS int SeenValues(const float* depth, const uint8_t* visible, int npix,
                                  float* seen) {
  auto keep_lanes = [&](int i) {
    Ints shown = LoadVector<Floats>(depth + i) > 0.0f;
    if (kMasked) shown &= VisibleAt<Ints>(visible, i);
    return shown;
  };
  auto keep_one = [&](int i) { return depth[i] > 0.0f && (!kMasked || visible[i]); };
  return PackWhere(depth, npix, keep_lanes, keep_one, seen);
}

// Their range. Positive floats order as their bits do: the range is found on integers, whose
// minimum and maximum vectorise (those of floats do not, for their NaNs).
struct DepthRange {
  float lo = 0, hi = 0;
};
LAPREG_PIXEL_LOOPS DepthRange RangeOf(const float* values, int n) {
  int32_t lo_bits = std::numeric_limits<int32_t>::max(), hi_bits = 0;
  for (int i = 0; i < n; ++i) {
    int32_t u;
    std::memcpy(&u, values + i, sizeof u);
    lo_bits = std::min(lo_bits, u);
    hi_bits = std::max(hi_bits, u);
  }
  DepthRange r;
  std::memcpy(&r.lo, &lo_bits, sizeof r.lo);
  std::memcpy(&r.hi, &hi_bits, sizeof r.hi);
  return r;
}

// Bin of each value among `bins` over the range (scale = bins / (hi - lo)), clamped before
// the conversion, which so stays in range.
LAPREG_PIXEL_LOOPS void Bins(const float* values, int n, float lo, float scale, int32_t bins,
                             int32_t* bin) {
  const float top = float(bins - 1);
  for (int i = 0; i < n; ++i)
    bin[i] = int32_t(std::min(std::max((values[i] - lo) * scale, 0.0f), top));
}

// The values of bin b packed to the front of `out` (which has room for n plus eight); how many.
LAPREG_PIXEL_LOOPS int ValuesInBin(const float* values, const int32_t* bin, int n, int32_t b,
                                   float* out) {
  return PackWhere(
      values, n, [&](int i) { return LoadVector<Ints>(bin + i) == b; },
      [&](int i) { return bin[i] == b; }, out);
}

// The k-th smallest of values[0..n), n > 0 (std::nth_element's). A histogram of 1024 bins over
// the range finds the bin that holds it, and nth_element finishes among that bin's few values:
// the bin of a value never decreases as the value grows (a difference and a product, each
// rounded monotonically), so the bins keep the values' order. nth_element over all of them
// branched on every comparison and took a third of an observation.
float KthSmallest(const float* values, int n, const DepthRange& r, size_t k) {
  thread_local std::vector<int32_t> bins;
  thread_local std::vector<float> candidates;
  if (candidates.size() < size_t(n) + kLanes) candidates.resize(size_t(n) + kLanes);
  constexpr int kBins = 1024;
  const float scale = float(kBins) / (r.hi - r.lo);
  int m = n;
  if (!(r.hi > r.lo) || !std::isfinite(scale)) {  // one value, or too narrow a range to bin
    std::copy(values, values + n, candidates.begin());
  } else {
    if (bins.size() < size_t(n)) bins.resize(n);
    int32_t* bin = bins.data();
    Bins(values, n, r.lo, scale, kBins, bin);
    // Four interleaved counts: neighbouring pixels' depths fall in the same bin, and with one
    // count each increment would wait for the previous one. Four values a step, each into its
    // own: a value's count found from i % 4 took three more instructions than its increment.
    constexpr int kWays = 4;
    uint32_t count[kWays][kBins] = {};
    int step = 0;
    for (; step + kWays <= n; step += kWays)
      for (int w = 0; w < kWays; ++w) ++count[w][bin[step + w]];
    for (int i = step; i < n; ++i) ++count[i % kWays][bin[i]];
    // The bin that holds it, counted from the nearer end: the 95th percentile lies a few
    // hundred bins from the top, and a bin a step is a sum, a test and a branch.
    auto total = [&](int b) -> size_t {
      return count[0][b] + count[1][b] + count[2][b] + count[3][b];
    };
    int b = 0;
    if (k < size_t(n) / 2) {
      for (;; ++b) {
        const size_t c = total(b);
        if (k < c) break;
        k -= c;
      }
    } else {
      size_t above = size_t(n) - 1 - k;  // values after the k-th smallest
      for (b = kBins - 1;; --b) {
        const size_t c = total(b);
        if (above < c) {
          k = c - 1 - above;
          break;
        }
        above -= c;
      }
    }
    m = ValuesInBin(values, bin, n, b, candidates.data());
  }
  std::nth_element(candidates.begin(), candidates.begin() + k, candidates.begin() + m);
  return candidates[k];
}

// The map from the n values the statistics see (n = 0: none, every value maps to 0).
DepthMap DepthMapOf(const float* values, int n, const ObservationSettings& s) {
  DepthMap map;
  if (n == 0) return map;
  const DepthRange r = RangeOf(values, n);
  if (s.depth == DepthNormalization::kPercentile) {
    const size_t k = std::min(size_t(n) - 1, size_t(std::floor(s.depth_percentile * float(n - 1))));
    map.scale = 1.0f / KthSmallest(values, n, r, k);
  } else {
    map.min_max = true;
    map.lo = r.lo;
    map.range = r.hi - r.lo;
  }
  return map;
}

// depth[i] = map(depth[i]) where depth[i] > 0, in place.
LAPREG_PIXEL_LOOPS void MapDepth(float* depth, int npix, DepthMap map) {
  const Floats zero = {};
  int i = 0;
  for (; i + kLanes <= npix; i += kLanes) {
    const Floats d = LoadVector<Floats>(depth + i);
    StoreVector(depth + i, d > zero ? MapDepthOf(map, d) : zero);
  }
  for (; i < npix; ++i)
    if (depth[i] > 0.0f) depth[i] = MapDepthOf(map, depth[i]);
}

// The same from a code per face (pixel_code[-1]: the background's), for any mesh. Without a
// branch: the test of a winner compiled to one mispredicted at every edge of the liver.
LAPREG_PIXEL_LOOPS void CodesFromTable(const float* __restrict best, const int32_t* __restrict face,
                                       const uint8_t* __restrict pixel_code, int npix,
                                       uint8_t* __restrict code) {
  for (int i = 0; i < npix; ++i) {
    const int32_t hit = -int32_t(best[i] > 0.0f);  // all ones or zero
    code[i] = pixel_code[(face[i] & hit) | ~hit];
  }
}

// The observation's passes (observation_passes.h) with eight lanes, per instruction set: on
// sixteen 32-bit lanes, the AVX2 clone fell back to bytes one at a time.
LAPREG_PIXEL_LOOPS int CodeChannelsNarrow(const ChannelPass& pass) {
  return CodeChannels<Ints>(pass);
}
LAPREG_PIXEL_LOOPS void SilhouetteAndDepthNarrow(const SilhouettePass& pass) {
  SilhouetteAndDepth<Ints>(pass);
}

// The passes that run: the sixteen-lane ones where compiled in and the rasteriser runs its
// AVX-512 code path, so that forcing another path (as tests do) runs the eight-lane ones.
struct Passes {
  int (*channels)(const ChannelPass&);
  void (*silhouette_and_depth)(const SilhouettePass&);
};
Passes PassesInUse() {
#if defined(LAPREG_OBSERVATION_WIDE)
  if (RasterCodePathIsWide()) return {CodeChannelsWide, SilhouetteAndDepthWide};
#endif
  return {CodeChannelsNarrow, SilhouetteAndDepthNarrow};
}

// Whether any of values[0..n) is positive; branch-free, so that it vectorises.
LAPREG_PIXEL_LOOPS bool AnyPositive(const float* values, int n) {
  int32_t any = 0;
  for (int i = 0; i < n; ++i) any |= values[i] > 0.0f;
  return any;
}

}  // namespace

void NormaliseDepth(float* depth, int npix, const uint8_t* visible,
                    const ObservationSettings& settings) {
  thread_local std::vector<float> seen;
  if (seen.size() < size_t(npix) + kLanes) seen.resize(size_t(npix) + kLanes);
  const int n = visible ? SeenValues<true>(depth, visible, npix, seen.data())
                        : SeenValues<false>(depth, nullptr, npix, seen.data());
  if (n > 0) MapDepth(depth, npix, DepthMapOf(seen.data(), n, settings));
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
  for (size_t f = 0; f < patient.face_component.size(); ++f)
    if (f == 0 || pixel_code_[f + 1] != pixel_code_[f]) {
      run_first_face_.push_back(int32_t(f));
      run_code_.push_back(pixel_code_[f + 1]);
    }
  // A run costs CodesAt (observation_passes.h) three instructions per vector of pixels; the
  // table about eleven a pixel.
  if (run_code_.size() > 16) run_first_face_.clear(), run_code_.clear();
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
    RasterScratch scratch;
#pragma omp for schedule(dynamic)
    for (int b = 0; b < int(poses.size()); ++b) {
      RasterizeOne(mesh_, camera_, poses[b], r, &scratch);
      FromWinners(scratch, out + size_t(b) * kNumChannels * npix, visibility);
    }
  }
}

void Renderer::FromWinners(const RasterScratch& winners, float* out,
                           const uint8_t* visibility) const {
  const int H = height(), W = width();
  const size_t plane = size_t(H) * W;
  // The rows [top, bottom) that hold a winner. Every channel is zero beyond the band radius
  // around them (the silhouette's reach), so only rows [y0, y1) are computed; the others are
  // zero-filled (at the benchmark's poses, 15 % of the rows).
  const float* best = winners.best.data();
  int top = 0, bottom = H;
  while (top < H && !AnyPositive(best + size_t(top) * W, W)) ++top;
  while (bottom > top && !AnyPositive(best + size_t(bottom - 1) * W, W)) --bottom;
  const int rb = settings_.BandRadius();
  const int y0 = top < bottom ? std::max(0, top - rb) : 0;
  const int y1 = top < bottom ? std::min(H, bottom + rb) : 0;
  for (int c = 0; c < kNumChannels; ++c) {
    float* channel = out + c * plane;
    std::fill(channel, channel + size_t(y0) * W, 0.0f);
    std::fill(channel + size_t(y1) * W, channel + plane, 0.0f);
  }
  if (y0 == y1) return;
  const int h = y1 - y0, npix = h * W;
  const size_t first = size_t(y0) * W;
  out += first;
  if (visibility) visibility += first;
  // The thread's images, allocated once: pixel codes (where not from runs), masks as rows of
  // bits, the depth statistics' values.
  const int re = settings_.ExclusionRadius();
  const int stride = BitRowStride(W, std::max(rb, re));
  const size_t words = size_t(h) * stride;
  thread_local std::vector<uint8_t> code;
  thread_local std::vector<uint64_t> liver, exclude, band, excl_dilated;
  thread_local std::vector<float> seen;
  for (auto* m : {&liver, &exclude}) m->assign(words, 0);
  for (auto* m : {&band, &excl_dilated}) m->resize(words);
  if (seen.size() < size_t(npix) + kPassSlack) seen.resize(size_t(npix) + kPassSlack);
  ChannelPass channels{
      {best + first, winners.face.data() + first, run_first_face_.data(), run_code_.data(),
       int(run_code_.size()), nullptr},
      winners.iz.data() + first,  // the image's 1/z wherever the code is not 0
      visibility,
      h,
      W,
      stride,
      liver.data(),
      exclude.data(),
      kExcludedBit,
      kLigament + 1,
      {out + kChLigament * plane, out + kChRidgeRight * plane, out + kChRidgeLeft * plane},
      out + kChMask * plane,
      seen.data()};
  if (run_code_.empty()) {  // pixel_code_[0] is the background's
    code.resize(npix);
    CodesFromTable(channels.codes.best, channels.codes.face, pixel_code_.data() + 1, npix,
                   code.data());
    channels.codes.code = code.data();
  }
  const Passes passes = PassesInUse();
  const int num_seen = passes.channels(channels);
  // The rows beyond [y0, y1) hold no winner: the dilations of rows [y0, y1) alone are those of
  // the whole image there. The silhouette: the band outside the liver, clear of the excluded
  // parts' dilation.
  DilateSquare(liver.data(), h, W, stride, rb, band.data());
  DilateSquare(exclude.data(), h, W, stride, re, excl_dilated.data());
  for (size_t k = 0; k < words; ++k) band[k] &= ~(liver[k] | excl_dilated[k]);
  const SilhouettePass last{band.data(),
                            liver.data(),
                            visibility,
                            h,
                            W,
                            stride,
                            channels.inverse_depth,
                            DepthMapOf(seen.data(), num_seen, settings_),
                            out + kChSilhouette * plane,
                            out + kChDepth * plane};
  passes.silhouette_and_depth(last);
}

}  // namespace lapreg
