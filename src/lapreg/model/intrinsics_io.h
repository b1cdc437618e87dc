// Camera intrinsics from files: a 3x3 camera-matrix text file (like
// ../shared/data/patient4/intrinsics.txt) or an OpenCV calibration XML/YAML (keys camera_matrix,
// cameraMatrix or K, and image_width/image_height or image_size).
#pragma once

#include <filesystem>
#include <optional>

#include "lapreg/geometry/camera.h"

namespace lapreg {

/// `width`/`height` give the image size when the file holds none (a bare 3x3 matrix) and
/// override the file's otherwise. InputError naming the file when malformed or non-positive.
Intrinsics ReadIntrinsicsFile(const std::filesystem::path& path, std::optional<int> width,
                              std::optional<int> height);

}  // namespace lapreg
