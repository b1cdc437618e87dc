// Pictures a person reads: the six observation channels side by side, and the model's landmarks
// and silhouette drawn over a frame. Colours follow ../shared/data/patient4's contour files:
// red ligament, blue ridges (right light, left dark), white silhouette.
#pragma once

#include <filesystem>
#include <opencv2/core.hpp>

namespace lapreg {

/// A 3 x 2 grid of the channels of one observation (6 x H x W floats), each panel scaled up to
/// at least 256 px wide and labelled with its channel name.
cv::Mat ObservationPicture(const float* observation, int height, int width);

/// Draws a full-resolution observation (6 x H x W, H x W = the frame's size) over `frame`
/// (8-bit grey, BGR or BGRA): landmarks and silhouette in colour, the liver mask tinted.
cv::Mat OverlayPicture(const cv::Mat& frame, const float* observation);

/// Writes a PNG atomically; InputError naming the file when it cannot.
void WritePng(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace lapreg
