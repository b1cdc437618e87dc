#include "lapreg/model/intrinsics_io.h"

#include <cstring>
#include <opencv2/core.hpp>
#include <sstream>

#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/isolated.h"

namespace fs = std::filesystem;

namespace lapreg {
namespace {

bool IsOpenCvStorage(const fs::path& path) {
  const std::string ext = path.extension().string();
  return ext == ".xml" || ext == ".yml" || ext == ".yaml";
}

Intrinsics FromMatrix(const cv::Mat& K, const fs::path& path) {
  if (K.rows != 3 || K.cols != 3 || K.channels() != 1) FailInput(path, "camera matrix must be 3x3");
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

// OpenCV's storage parser throws on malformed files, and crashed on some (scripts/fuzz): it runs
// isolated, in one child for the process (IsolatedDecoder), handing back the matrix (9 doubles, or
// none) and the image size.
struct ParsedCalibration {
  int rows = 0, cols = 0, channels = 0, width = 0, height = 0;
  double k[9] = {};
};

std::string ParseCalibration(const std::string& file) {
  const fs::path path = file;
  ParsedCalibration out;
  cv::setNumThreads(0);  // the child has none of the parent's worker threads
  try {
    cv::FileStorage fs(path.string(), cv::FileStorage::READ);
    if (!fs.isOpened()) FailInput(path, "not a valid OpenCV calibration file");
    cv::Mat K;
    for (const char* key : {"camera_matrix", "cameraMatrix", "K", "intrinsics"}) {
      if (!fs[key].empty()) {
        fs[key] >> K;
        break;
      }
    }
    out.rows = K.rows, out.cols = K.cols, out.channels = K.channels();
    if (out.rows == 3 && out.cols == 3 && out.channels == 1) {
      cv::Mat Kd;
      K.convertTo(Kd, CV_64F);
      for (int i = 0; i < 9; ++i) out.k[i] = Kd.at<double>(i / 3, i % 3);
    }
    auto integer = [&](const char* key, int* value) {
      const cv::FileNode node = fs[key];
      if (node.empty()) return;
      if (!node.isInt()) FailInput(path, std::string(key) + " must be an integer");
      node >> *value;
    };
    integer("image_width", &out.width);
    integer("image_height", &out.height);
    const cv::FileNode size = fs["image_size"];
    if (!size.empty()) {
      if (!size.isSeq() || size.size() != 2 || !size[0].isInt() || !size[1].isInt())
        FailInput(path, "image_size must be [width, height]");
      size[0] >> out.width;
      size[1] >> out.height;
    }
  } catch (const cv::Exception&) {
    FailInput(path, "not a valid OpenCV calibration file");
  }
  return std::string(reinterpret_cast<const char*>(&out), sizeof out);
}

}  // namespace

Intrinsics ReadIntrinsicsFile(const fs::path& path, std::optional<int> width,
                              std::optional<int> height) {
  Intrinsics k;
  int file_w = 0, file_h = 0;
  if (IsOpenCvStorage(path)) {
    ReadFileOrFail(path);  // existence and readability, with our message
    static IsolatedDecoder parser(ParseCalibration);
    ParsedCalibration parsed;
    const std::string bytes = parser.Run(path, path.string());
    if (bytes.size() != sizeof parsed) FailInput(path, "not a valid OpenCV calibration file");
    std::memcpy(&parsed, bytes.data(), sizeof parsed);
    file_w = parsed.width;
    file_h = parsed.height;
    cv::Mat K;
    if (parsed.rows > 0)
      K = parsed.rows == 3 && parsed.cols == 3 && parsed.channels == 1
              ? cv::Mat(3, 3, CV_64F, parsed.k).clone()
              : cv::Mat(1, 1, CV_64F);  // not 3x3: refused below
    if (K.empty()) FailInput(path, "no camera_matrix (or cameraMatrix, K) in calibration file");
    k = FromMatrix(K, path);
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
