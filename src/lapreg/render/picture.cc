#include "lapreg/render/picture.h"

#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "lapreg/render/alignment.h"
#include "lapreg/render/annotation_style.h"
#include "lapreg/render/observation.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/isolated.h"

namespace lapreg {

cv::Mat ObservationPicture(const float* obs, int H, int W) {
  const int scale = std::max(1, (256 + W - 1) / W);
  const int pw = W * scale, ph = H * scale, label_h = 28;
  cv::Mat picture(2 * (ph + label_h), 3 * pw, CV_8UC3, cv::Scalar(40, 40, 40));
  for (int c = 0; c < kNumChannels; ++c) {
    cv::Mat channel(H, W, CV_32F, const_cast<float*>(obs + size_t(c) * H * W));
    cv::Mat grey, big, colour;
    channel.convertTo(grey, CV_8U, 255.0);
    cv::resize(grey, big, {pw, ph}, 0, 0, cv::INTER_NEAREST);
    if (c == kChDepth)
      cv::applyColorMap(big, colour, cv::COLORMAP_VIRIDIS);
    else
      cv::cvtColor(big, colour, cv::COLOR_GRAY2BGR);
    const int x = (c % 3) * pw, y = (c / 3) * (ph + label_h);
    colour.copyTo(picture(cv::Rect(x, y + label_h, pw, ph)));
    cv::rectangle(picture, cv::Rect(x, y + label_h, pw, ph), cv::Scalar(90, 90, 90), 1);
    cv::putText(picture, std::to_string(c + 1) + " " + ChannelName(c), {x + 6, y + 20},
                cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(230, 230, 230), 1, cv::LINE_AA);
  }
  return picture;
}

namespace {

cv::Mat ToBgr(const cv::Mat& frame) {
  cv::Mat out;
  if (frame.channels() == 1)
    cv::cvtColor(frame, out, cv::COLOR_GRAY2BGR);
  else if (frame.channels() == 4)
    cv::cvtColor(frame, out, cv::COLOR_BGRA2BGR);
  else
    out = frame.clone();
  if (out.depth() != CV_8U) out.convertTo(out, CV_8U);
  return out;
}

// `on` widened to lines `width` px wide.
cv::Mat Thick(const cv::Mat& on, int width) {
  cv::Mat out;
  cv::dilate(on, out, cv::getStructuringElement(cv::MORPH_ELLIPSE, {width, width}));
  return out;
}

}  // namespace

cv::Mat OverlayPicture(const cv::Mat& frame, const float* obs) {
  const int H = frame.rows, W = frame.cols;
  cv::Mat out = ToBgr(frame);
  const size_t npix = size_t(H) * W;
  const cv::Vec3b colours[4] = {{0, 0, 255}, {255, 160, 60}, {160, 40, 0}, {255, 255, 255}};
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const size_t i = size_t(y) * W + x;
      cv::Vec3b& px = out.at<cv::Vec3b>(y, x);
      if (obs[kChMask * npix + i] > 0.5f)
        px =
            cv::Vec3b(uint8_t(0.7 * px[0]), uint8_t(0.7 * px[1] + 0.3 * 200), uint8_t(0.7 * px[2]));
      for (int c = 0; c < 4; ++c)
        if (obs[c * npix + i] > 0.5f) px = colours[c];
    }
  return out;
}

cv::Mat ComparisonPicture(const cv::Mat& background, const float* annotation, const float* render,
                          const std::string& title) {
  const int H = background.rows, W = background.cols;
  cv::Mat out = ToBgr(background);
  const int line = std::max(2, W / 640);  // 3 px at 1920
  // The annotation: translucent, as wide as drawn.
  cv::Mat strokes = out.clone();
  const std::pair<int, cv::Scalar> annotated[3] = {{kChLigament, {40, 40, 230}},
                                                   {kChRidgeRight, {230, 90, 40}},
                                                   {kChSilhouette, {235, 235, 235}}};
  for (const auto& [c, colour] : annotated) {
    cv::Mat on = StructureMask(annotation, c, true, H, W);
    if (c == kChSilhouette) on = Thick(on, 3 * line);  // the target keeps its outer half only
    strokes.setTo(colour, on);
  }
  cv::addWeighted(strokes, 0.8, out, 0.2, 0, out);
  // The model: its liver's outline, then its structures, thin and opaque.
  const cv::Mat mask = StructureMask(render, kChMask, false, H, W);
  cv::Mat inner;
  cv::erode(mask, inner, cv::Mat::ones(3, 3, CV_8U));
  out.setTo(cv::Scalar(150, 200, 150), Thick(mask - inner, line));
  const std::pair<int, cv::Scalar> model[4] = {{kChLigament, {0, 230, 255}},
                                               {kChRidgeRight, {60, 220, 60}},
                                               {kChRidgeLeft, {230, 230, 0}},
                                               {kChSilhouette, {230, 60, 230}}};
  for (const auto& [c, colour] : model) {
    cv::Mat on = StructureMask(render, c, false, H, W);
    // Landmarks render as bands as wide as their tubes; their centre lines read better.
    if (c != kChSilhouette) on = CentreLine(on);
    out.setTo(colour, Thick(on, line));
  }
  // Legend.
  const double scale = std::max(0.5, W / 2400.0);
  const int row = int(34 * scale), pad = int(12 * scale);
  const std::pair<std::string, cv::Scalar> entries[] = {
      {title, {255, 255, 255}},
      {"annotation: ligament", annotated[0].second},
      {"annotation: ridge", annotated[1].second},
      {"annotation: silhouette", annotated[2].second},
      {"model: liver outline", {150, 200, 150}},
      {"model: ligament", model[0].second},
      {"model: right ridge", model[1].second},
      {"model: left ridge", model[2].second},
      {"model: silhouette", model[3].second}};
  const int n = int(std::size(entries));
  cv::Mat box = out(cv::Rect(0, 0, std::min(W, int(430 * scale)), std::min(H, n * row + 2 * pad)));
  box *= 0.35;
  for (int k = 0; k < n; ++k) {
    const int y = pad + k * row + row * 3 / 4;
    int x = pad;
    if (k > 0) {
      cv::rectangle(out, cv::Rect(x, y - row / 2, row, row / 3), entries[k].second, cv::FILLED);
      x += row + pad;
    }
    cv::putText(out, entries[k].first, {x, y}, cv::FONT_HERSHEY_SIMPLEX, 0.8 * scale,
                k ? cv::Scalar(235, 235, 235) : entries[k].second, std::max(1, int(2 * scale)),
                cv::LINE_AA);
  }
  return out;
}

cv::Mat ReadImageFile(const std::filesystem::path& path, int flags) {
  ReadFileOrFail(path);  // existence and readability, with our message
  // One decoding child for the process: a video's frames are several images each. The request:
  // the flags, then the path; the answer: rows, cols and type, then the pixels.
  static IsolatedDecoder decoder([](const std::string& request) {
    int read_flags = 0;
    std::memcpy(&read_flags, request.data(), sizeof read_flags);
    const std::string file = request.substr(sizeof read_flags);
    cv::Mat m;
    cv::setNumThreads(0);  // the child has none of the parent's worker threads
    try {
      m = cv::imread(file, read_flags);
    } catch (const cv::Exception&) {
    }
    if (m.empty()) FailInput(file, "not a readable image");
    m = m.isContinuous() ? m : m.clone();
    const int header[3] = {m.rows, m.cols, m.type()};
    return std::string(reinterpret_cast<const char*>(header), sizeof header) +
           std::string(reinterpret_cast<const char*>(m.data), m.total() * m.elemSize());
  });
  const std::string bytes = decoder.Run(
      path, std::string(reinterpret_cast<const char*>(&flags), sizeof flags) + path.string());
  int header[3] = {0, 0, 0};
  if (bytes.size() >= sizeof header) std::memcpy(header, bytes.data(), sizeof header);
  const cv::Mat view(header[0], header[1], header[2],
                     const_cast<char*>(bytes.data() + sizeof header));
  if (bytes.size() < sizeof header || view.empty() ||
      bytes.size() - sizeof header != view.total() * view.elemSize())
    FailInput(path, "not a readable image");
  return view.clone();
}

void WritePng(const std::filesystem::path& path, const cv::Mat& image) {
  StagedPath staged(path, StagedPath::Kind::kFile);
  bool ok = false;
  try {
    ok = cv::imwrite(staged.path().string(), image);
  } catch (const cv::Exception&) {
    ok = false;
  }
  if (!ok) FailInput(path, "cannot write PNG");
  staged.Commit();
}

}  // namespace lapreg
