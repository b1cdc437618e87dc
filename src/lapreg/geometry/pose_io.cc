#include "lapreg/geometry/pose_io.h"

#include <cmath>
#include <nlohmann/json.hpp>

#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"

namespace lapreg {

Mat4 PoseFromJson(const nlohmann::json& rows, const std::string& what) {
  if (!rows.is_array() || rows.size() != 4) FailInput(what, "pose must be 4 rows of 4 numbers");
  Mat4 T;
  for (int r = 0; r < 4; ++r) {
    if (!rows[r].is_array() || rows[r].size() != 4)
      FailInput(what, "pose must be 4 rows of 4 numbers");
    for (int c = 0; c < 4; ++c) {
      if (!rows[r][c].is_number()) FailInput(what, "pose entries must be numbers");
      T(r, c) = rows[r][c].get<double>();
      if (!std::isfinite(T(r, c))) FailInput(what, "pose has a non-finite entry");
    }
  }
  if ((T.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9)
    FailInput(what, "pose's last row must be 0 0 0 1");
  const Mat3 R = T.topLeftCorner<3, 3>();
  if ((R * R.transpose() - Mat3::Identity()).norm() > 1e-3 || R.determinant() < 0)
    FailInput(what, "pose's rotation block is not a rotation");
  return Orthonormalize(T);
}

nlohmann::json PoseToJson(const Mat4& T) {
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({T(r, 0), T(r, 1), T(r, 2), T(r, 3)});
  return rows;
}

Mat4 ReadPoseFile(const std::filesystem::path& path) {
  const std::string text = ReadFileOrFail(path);
  nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded()) FailInput(path, "not valid JSON");
  if (!j.is_object() || !j.contains("cam_from_model"))
    FailInput(path, "missing key \"cam_from_model\"");
  return PoseFromJson(j["cam_from_model"], path.string());
}

void WritePoseFile(const std::filesystem::path& path, const Mat4& cam_from_model) {
  nlohmann::json j;
  j["cam_from_model"] = PoseToJson(cam_from_model);
  WriteFileAtomic(path, j.dump(2) + "\n");
}

}  // namespace lapreg
