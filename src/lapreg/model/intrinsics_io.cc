#include "lapreg/model/intrinsics_io.h"

#include <opencv2/core.hpp>
#include <sstream>

#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"

namespace fs = std::filesystem;

namespace lapreg {
namespace {

bool IsOpenCvStorage(const fs::path& path) {
  const std::string ext = path.extension().string();
  return ext == ".xml" || ext == ".yml" || ext == ".yaml";
}

Intrinsics FromMatrix(const cv::Mat& K, const fs::path& path) {
  if (K.rows != 3 || K.cols != 3) FailInput(path, "camera matrix must be 3x3");
  cv::Mat Kd;
  K.convertTo(Kd, CV_64F);
  Intrinsics k;
  k.fx = Kd.at<double>(0, 0);
  k.fy = Kd.at<double>(1, 1);
  k.cx = Kd.at<double>(0, 2);
  k.cy = Kd.at<double>(1, 2);
  if (std::abs(Kd.at<double>(2, 2) - 1.0) > 1e-9 || Kd.at<double>(1, 0) != 0 ||
      Kd.at<double>(2, 0) != 0 || Kd.at<double>(2, 1) != 0)
    FailInput(path, "camera matrix must have the form [fx s cx; 0 fy cy; 0 0 1]");
  return k;
}

}  // namespace

Intrinsics ReadIntrinsicsFile(const fs::path& path, std::optional<int> width,
                              std::optional<int> height) {
  Intrinsics k;
  int file_w = 0, file_h = 0;
  if (IsOpenCvStorage(path)) {
    ReadFileOrFail(path);  // existence and readability, with our message
    cv::FileStorage fs;
    try {
      fs.open(path.string(), cv::FileStorage::READ);
    } catch (const cv::Exception& e) {
      FailInput(path, "not a valid OpenCV calibration file");
    }
    if (!fs.isOpened()) FailInput(path, "not a valid OpenCV calibration file");
    cv::Mat K;
    for (const char* key : {"camera_matrix", "cameraMatrix", "K", "intrinsics"}) {
      if (!fs[key].empty()) {
        fs[key] >> K;
        break;
      }
    }
    if (K.empty()) FailInput(path, "no camera_matrix (or cameraMatrix, K) in calibration file");
    k = FromMatrix(K, path);
    if (!fs["image_width"].empty()) fs["image_width"] >> file_w;
    if (!fs["image_height"].empty()) fs["image_height"] >> file_h;
    if (!fs["image_size"].empty()) {
      std::vector<int> size;
      fs["image_size"] >> size;
      if (size.size() == 2) file_w = size[0], file_h = size[1];
    }
  } else {
    std::istringstream in(ReadFileOrFail(path));
    std::vector<double> values;
    std::string token;
    while (in >> token) {
      try {
        size_t used = 0;
        values.push_back(std::stod(token, &used));
        if (used != token.size()) throw std::invalid_argument(token);
      } catch (const std::exception&) {
        FailInput(path, "expected 9 numbers of a 3x3 camera matrix, found '" + token + "'");
      }
    }
    if (values.size() != 9)
      FailInput(path, "expected 9 numbers of a 3x3 camera matrix, found " +
                          std::to_string(values.size()));
    cv::Mat K(3, 3, CV_64F, values.data());
    k = FromMatrix(K, path);
  }
  k.width = width.value_or(file_w);
  k.height = height.value_or(file_h);
  if (k.width <= 0 || k.height <= 0)
    FailInput(path, "no image size in the file: give the width and height of the frames");
  k.Validate(path.string());
  return k;
}

}  // namespace lapreg
