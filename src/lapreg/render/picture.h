// Pictures a person reads: the six observation channels side by side, and the model's landmarks
// and silhouette drawn over a frame. Colours follow ../shared/data/patient4's contour files:
// red ligament, blue ridges (right light, left dark), white silhouette.
#pragma once

#include <filesystem>
#include <opencv2/core.hpp>
#include <string>

namespace lapreg {

/// A 3 x 2 grid of the channels of one observation (6 x H x W floats), each panel scaled up to
/// at least 256 px wide and labelled with its channel name.
cv::Mat ObservationPicture(const float* observation, int height, int width);

/// Draws a full-resolution observation (6 x H x W, H x W = the frame's size) over `frame`
/// (8-bit grey, BGR or BGRA): landmarks and silhouette in colour, the liver mask tinted.
cv::Mat OverlayPicture(const cv::Mat& frame, const float* observation);

/// A registration's result against a real frame's annotation, both full-resolution observations
/// of `background`'s size (8-bit grey, BGR or BGRA: the RGB frame, or a grey liver mask): the
/// annotation as wide translucent strokes in its files' colours (ligament red, ridge blue,
/// silhouette white), the model's liver outline and structures as thin lines in colours of their
/// own (liver outline grey-green, ligament yellow, right ridge green, left ridge cyan, silhouette
/// magenta), with a legend and `title` in the top-left corner.
cv::Mat ComparisonPicture(const cv::Mat& background, const float* annotation, const float* render,
                          const std::string& title);

/// Reads an image file with cv::imread's `flags`, its decoder in an isolated child process
/// (util/isolated.h: the EXR and other decoders crashed or asked for gigabytes on damaged files);
/// InputError naming the file when it is missing or not a readable image.
cv::Mat ReadImageFile(const std::filesystem::path& path, int flags);

/// Writes a PNG atomically; InputError naming the file when it cannot.
void WritePng(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace lapreg
