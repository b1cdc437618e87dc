// Pose files: JSON {"cam_from_model": [[r00, r01, r02, t0], [..], [..], [0, 0, 0, 1]]}, mm.
#pragma once

#include <filesystem>
#include <nlohmann/json_fwd.hpp>

#include "lapreg/geometry/se3.h"

namespace lapreg {

/// Parses a 4x4 rigid transform from JSON rows; `what` names the source in errors. The rotation
/// must be orthonormal to 1e-3 (it is then re-orthonormalised), the last row (0, 0, 0, 1).
Mat4 PoseFromJson(const nlohmann::json& rows, const std::string& what);
nlohmann::json PoseToJson(const Mat4& T);

/// Reads a pose file; InputError naming the file when it is missing or malformed.
Mat4 ReadPoseFile(const std::filesystem::path& path);
/// Writes a pose file atomically.
void WritePoseFile(const std::filesystem::path& path, const Mat4& cam_from_model);

}  // namespace lapreg
