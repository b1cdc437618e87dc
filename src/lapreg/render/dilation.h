// Dilation of byte masks by a square, for the observation's silhouette band and landmark
// exclusion. OpenCV's cv::dilate gives the same result, but at 128 px its per-call set-up (a
// filter object, its buffers, borders) took longer than the filtering: an eighth of the time
// of a whole observation went to its two calls. Here each pass is a plain loop over bytes that
// the compiler vectorises.
#pragma once

#include <cstdint>

namespace lapreg {

/// dst[y, x] = the maximum of src over the (2 radius + 1)^2 square around (y, x), pixels
/// outside the image ignored (as cv::dilate with its default border). Row-major images of
/// height x width bytes; dst may not alias src; radius >= 0.
void DilateSquare(const uint8_t* src, int height, int width, int radius, uint8_t* dst);

}  // namespace lapreg
