// Binary images as rows of bits, and their dilation by a square: the observation's liver and
// excluded-part masks, for its silhouette band and landmark exclusion. A pass over bits handles
// 64 pixels a word: over a byte a pixel (OpenCV's cv::dilate, or our earlier byte loops), the
// two dilations had cost as much as writing two of the observation's float channels.
//
// Layout: `stride` 64-bit words a row; pixel x of row y is bit x % 64 of word y * stride + x / 64
// (on a little-endian machine, byte x / 8 of the row holds pixels 8 (x / 8) .. 8 (x / 8) + 7,
// the lowest bit first). Bits at and beyond the width are zero.
#pragma once

#include <cstdint>

namespace lapreg {

/// The fewest words a row of `width` pixels needs so that `radius` zero bits follow its last
/// pixel, as DilateSquare requires.
inline int BitRowStride(int width, int radius) { return (width + radius + 63) / 64; }

/// dst = src dilated by the (2 radius + 1)^2 square, pixels outside the image ignored (as
/// cv::dilate with its default border). height rows of `stride` words each, with
/// stride >= BitRowStride(width, radius); dst may not alias src; radius >= 0.
void DilateSquare(const uint64_t* src, int height, int width, int stride, int radius,
                  uint64_t* dst);

}  // namespace lapreg
