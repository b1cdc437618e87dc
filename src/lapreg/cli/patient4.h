// Patient 4 of ../shared/data (the paper's patient with two annotated frames) as lapreg knows
// it: where its files lie in the data folder, and the init-patient command that makes its folder.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace lapreg::cli {

/// `lapreg init-patient` of patient 4 from `data` (../shared/data) into `out`, as the README's
/// workflow makes it: its liver (and bottom), ligament and ridges, its laparoscope, 1920x1080.
inline std::vector<std::string> InitPatient4Args(const std::filesystem::path& data,
                                                 const std::filesystem::path& out) {
  const std::filesystem::path P = data / "patient4";
  return {"lapreg",        "init-patient",
          "--liver",       (P / "model/liver.ply").string(),
          "--ligament",    (P / "model/ligament.vtk").string(),
          "--ridge-right", (P / "model/right_ridge.vtk").string(),
          "--ridge-left",  (P / "model/left_ridge.vtk").string(),
          "--part",        "bottom=" + (P / "model/bottom.vtk").string(),
          "--intrinsics",  (P / "intrinsics.txt").string(),
          "--image-size",  "1920x1080",
          "--out",         out.string()};
}

/// Patient 4's annotated frames in `data`.
inline std::filesystem::path Patient4Frames(const std::filesystem::path& data) {
  return data / "patient4" / "frames";
}

}  // namespace lapreg::cli
