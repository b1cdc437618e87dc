// The observation's two passes over the pixels (Renderer::FromWinners), written once for
// vectors of eight or sixteen lanes: observation.cc compiles the eight-lane ones per instruction
// set (LAPREG_PIXEL_LOOPS), observation_wide.cc the sixteen-lane ones for x86-64-v4 as a whole,
// where a comparison's lanes become bits in one instruction (a mask register) instead of the
// eight of an eight-lane reduction, and the channels' stores and tests are half as many.
//
// Internal to the observation. The pass structs are plain data; the functions are always
// inlined and have internal linkage (the unnamed namespace), so that each file, and each clone
// in it, compiles its own copy for its own instruction set. Every value is one comparison,
// conversion, product or quotient, rounded once, so the result does not depend on the width
// (-ffp-contract=off in both files).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <type_traits>

#include "lapreg/util/lanes.h"
#include "lapreg/util/vector_memory.h"

// observation_wide.cc exists where the rasteriser's sixteen-lane file does (CMakeLists.txt).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(LAPREG_NO_SIMD_CLONES)
#define LAPREG_OBSERVATION_WIDE 1
#endif

namespace lapreg {

// Slack that the passes' packed lists need beyond their values: one vector of the widest.
constexpr int kPassSlack = 16;

// Each pixel's code (Renderer::pixel_code_) from its winner, 0 (the background's) where it
// has none. Where the faces' codes come in a few runs of consecutive faces (a patient's parts
// are merged one after another), a vector of pixels at a time by comparing the face with the
// runs' first faces: a gather of the code, a pixel at a time, had cost more than the channels
// made from it. Otherwise from a code per pixel, into `code` beforehand (CodesFromTable).
struct PixelCodes {
  const float* best;          // RasterScratch::best, from the first pixel
  const int32_t* face;        // RasterScratch::face, likewise
  const int32_t* first_face;  // runs: the first face of each
  const int32_t* run_code;    // runs: the code of each
  int runs;                   // 0: from `code`
  const uint8_t* code;        // runs == 0: each pixel's code
};

// Channel 4's value for an inverse depth v > 0, from the statistics of the values seen:
// min(v scale, 1) (kPercentile), or clamp((v - lo) / range, 0, 1), 1 where range is 0 (kMinMax).
struct DepthMap {
  bool min_max = false;
  float scale = 0, lo = 0, range = 0;
};

// The first pass (CodeChannels): from the pixel codes, the liver and excluded masks as rows of
// bits (dilation.h), the landmark channels and the liver mask (zero where not visible), and the
// inverse depths that the depth statistics see. Pixels from the first of the rows computed.
struct ChannelPass {
  PixelCodes codes;
  const float* inverse_depth;  // RasterScratch::iz; meaningless where the code is 0
  const uint8_t* visible;      // non-zero = visible, or null
  int height, width;
  int stride;         // words per row of the masks
  uint64_t* liver;    // [height, stride] words, zero beforehand
  uint64_t* exclude;  // likewise: the codes with excluded_bit
  uint8_t excluded_bit;
  int32_t first_landmark;  // the code of landmark channel 0; channels 1, 2 the next codes
  float* landmark[3];      // [height, width] each
  float* mask;             // [height, width]
  float* seen;             // room for height * width + kPassSlack
};

// The last pass (SilhouetteAndDepth): the silhouette from its rows of bits and the inverse
// depth inside the liver, mapped (zero where not visible).
struct SilhouettePass {
  const uint64_t* silhouette;  // [height, stride] words
  const uint64_t* liver;       // likewise
  const uint8_t* visible;      // non-zero = visible, or null
  int height, width, stride;
  const float* inverse_depth;  // meaningless outside the liver
  DepthMap map;
  float* silhouette_out;  // [height, width]
  float* depth_out;       // [height, width]
};

// Sixteen-lane versions (observation_wide.cc): only for CPUs with AVX-512 (x86-64-v4);
// defined only where LAPREG_OBSERVATION_WIDE is. CodeChannelsWide returns how many values it
// packed into pass.seen.
int CodeChannelsWide(const ChannelPass& pass);
void SilhouetteAndDepthWide(const SilhouettePass& pass);

namespace {

using namespace lanes;

// The float and byte vectors of as many lanes as the integer vector I.
template <class I>
using FloatsOf = std::conditional_t<sizeof(I) == sizeof(Ints), Floats, Floats16>;
template <class I>
using BytesOf = std::conditional_t<sizeof(I) == sizeof(Ints), Bytes, Bytes16>;

// A row's bits for the lanes of a vector at pixel x (a multiple of the lanes), in and out.
template <class I>
LAPREG_LANES_INLINE void StoreRowBits(uint8_t* row, int x, int bits) {
  if constexpr (sizeof(I) == sizeof(Ints)) {
    row[x / 8] = uint8_t(bits);
  } else {
    const uint16_t b = uint16_t(bits);
    std::memcpy(row + x / 8, &b, sizeof b);
  }
}
template <class I>
LAPREG_LANES_INLINE int RowBits(const uint8_t* row, int x) {
  if constexpr (sizeof(I) == sizeof(Ints)) {
    return row[x / 8];
  } else {
    uint16_t b;
    std::memcpy(&b, row + x / 8, sizeof b);
    return b;
  }
}

// The runs' codes of faces f, where hit (all ones or zero per lane), else 0.
template <class I>
LAPREG_LANES_INLINE I InRuns(const PixelCodes& c, I hit, I f) {
  I code = I{} + c.run_code[0];
  for (int r = 1; r < c.runs; ++r) code = f >= c.first_face[r] ? c.run_code[r] : code;
  return code & hit;
}

// The codes of the vector of pixels from i (kFromRuns: from the runs, else from `code`).
template <class I, bool kFromRuns>
LAPREG_LANES_INLINE I CodesAt(const PixelCodes& c, int i) {
  if constexpr (!kFromRuns) {
    return Widened(LoadVector<BytesOf<I>>(c.code + i));
  } else {
    return InRuns(c, I(LoadVector<FloatsOf<I>>(c.best + i) > 0.0f), LoadVector<I>(c.face + i));
  }
}
// Pixel i's alone.
template <bool kFromRuns>
LAPREG_LANES_INLINE uint8_t CodeAt(const PixelCodes& c, int i) {
  if constexpr (!kFromRuns) {
    return c.code[i];
  } else {
    return uint8_t(InRuns(c, Ints{} - (c.best[i] > 0.0f), Ints{} + c.face[i])[0]);
  }
}

// DepthMap m's values of the lanes of v, or of one value.
template <class F>
LAPREG_LANES_INLINE F MapDepthOf(const DepthMap& m, F v) {
  const F one = F{} + 1.0f, zero = {};
  if (!m.min_max) {
    const F x = v * m.scale;
    return x > one ? one : x;  // std::min(x, 1)
  }
  if (!(m.range > 0)) return one;
  const F q = (v - m.lo) / m.range;
  return q < zero ? zero : q > one ? one : q;  // std::clamp(q, 0, 1)
}
LAPREG_LANES_INLINE float MapDepthOf(const DepthMap& m, float v) {
  return MapDepthOf(m, Floats{} + v)[0];
}

// The lanes of the vector of pixels from i that are visible (all ones or zero).
template <class I>
LAPREG_LANES_INLINE I VisibleAt(const uint8_t* visible, int i) {
  return Widened(LoadVector<BytesOf<I>>(visible + i)) != 0;
}

// A row at a time, so that a vector's pixels are a whole number of bytes of their row's bits;
// a float channel's 1.0 or 0 is the bits of 1.0 masked by the tests. (Written as a plain loop,
// its selects stayed branches.) Channel 4 waits for the statistics (SilhouetteAndDepth):
// written here and scaled in place, it had been written twice and read twice. The visibility
// masks the channels as they are stored, not the masks' bits, from which the silhouette is
// dilated: a pass of its own over the six planes had cost a third of an observation. The pass
// by value: through a reference, every store could have changed it.
template <class I, bool kFromRuns, bool kMasked>
LAPREG_LANES_INLINE int CodeChannelsOf(const ChannelPass p) {
  using F = FloatsOf<I>;
  constexpr int kWidth = sizeof(I) / sizeof(int32_t);
  const int32_t not_excluded = uint8_t(~p.excluded_bit);
  constexpr int32_t kOneBits = 0x3f800000;  // 1.0f
  int m = 0;
  for (int y = 0; y < p.height; ++y) {
    uint8_t* liver_row = reinterpret_cast<uint8_t*>(p.liver + size_t(y) * p.stride);
    uint8_t* exclude_row = reinterpret_cast<uint8_t*>(p.exclude + size_t(y) * p.stride);
    int x = 0;
    for (; x + kWidth <= p.width; x += kWidth) {
      const int i = y * p.width + x;
      const I code = CodesAt<I, kFromRuns>(p.codes, i);
      const I liver_pixel = code != 0;
      const int liver_bits = LaneBits(liver_pixel);
      StoreRowBits<I>(liver_row, x, liver_bits);
      StoreRowBits<I>(exclude_row, x, LaneBits((code & p.excluded_bit) != 0));
      const I part = code & not_excluded;
      I one = I{} + kOneBits;
      int shown = liver_bits;
      if (kMasked) {
        const I visible = VisibleAt<I>(p.visible, i);
        one &= visible;
        shown &= LaneBits(visible);
      }
      for (int k = 0; k < 3; ++k)
        StoreVector(p.landmark[k] + i, (part == p.first_landmark + k) & one);
      StoreVector(p.mask + i, liver_pixel & one);
      PackInto(LoadVector<F>(p.inverse_depth + i), shown, p.seen, &m);
    }
    for (; x < p.width; ++x) {  // the same, a pixel at a time
      const int i = y * p.width + x;
      const uint8_t c = CodeAt<kFromRuns>(p.codes, i), part = c & not_excluded;
      const bool shown = !kMasked || p.visible[i];
      liver_row[x / 8] |= uint8_t((c != 0) << (x % 8));
      exclude_row[x / 8] |= uint8_t(((c & p.excluded_bit) != 0) << (x % 8));
      for (int k = 0; k < 3; ++k)
        p.landmark[k][i] = shown && part == p.first_landmark + k ? 1.0f : 0.0f;
      p.mask[i] = shown && c ? 1.0f : 0.0f;
      p.seen[m] = p.inverse_depth[i];
      m += c && shown;
    }
  }
  return m;
}

// The first pass with I's lanes; how many values it packed into p.seen.
template <class I>
LAPREG_LANES_INLINE int CodeChannels(const ChannelPass& p) {
  const bool runs = p.codes.runs > 0, masked = p.visible != nullptr;
  if (runs) return masked ? CodeChannelsOf<I, true, true>(p) : CodeChannelsOf<I, true, false>(p);
  return masked ? CodeChannelsOf<I, false, true>(p) : CodeChannelsOf<I, false, false>(p);
}

template <class I, bool kMasked>
LAPREG_LANES_INLINE void SilhouetteAndDepthOf(const SilhouettePass p) {
  constexpr int kWidth = sizeof(I) / sizeof(int32_t);
  constexpr int32_t kOneBits = 0x3f800000;  // 1.0f
  for (int y = 0; y < p.height; ++y) {
    const uint8_t* band = reinterpret_cast<const uint8_t*>(p.silhouette + size_t(y) * p.stride);
    const uint8_t* liver = reinterpret_cast<const uint8_t*>(p.liver + size_t(y) * p.stride);
    int x = 0;
    for (; x + kWidth <= p.width; x += kWidth) {
      const int i = y * p.width + x;
      I band_lanes = BitLanes<I>(RowBits<I>(band, x));
      I liver_lanes = BitLanes<I>(RowBits<I>(liver, x));
      if (kMasked) {
        const I visible = VisibleAt<I>(p.visible, i);
        band_lanes &= visible;
        liver_lanes &= visible;
      }
      StoreVector(p.silhouette_out + i, band_lanes & kOneBits);
      const I depth = I(MapDepthOf(p.map, LoadVector<FloatsOf<I>>(p.inverse_depth + i)));
      StoreVector(p.depth_out + i, liver_lanes & depth);
    }
    for (; x < p.width; ++x) {
      const int i = y * p.width + x;
      const bool shown = !kMasked || p.visible[i];
      p.silhouette_out[i] = shown && band[x / 8] >> (x % 8) & 1 ? 1.0f : 0.0f;
      p.depth_out[i] =
          shown && liver[x / 8] >> (x % 8) & 1 ? MapDepthOf(p.map, p.inverse_depth[i]) : 0.0f;
    }
  }
}

// The last pass with I's lanes.
template <class I>
LAPREG_LANES_INLINE void SilhouetteAndDepth(const SilhouettePass& p) {
  if (p.visible)
    SilhouetteAndDepthOf<I, true>(p);
  else
    SilhouetteAndDepthOf<I, false>(p);
}

}  // namespace
}  // namespace lapreg
