#include "lapreg/render/picture.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "lapreg/render/observation.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"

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

cv::Mat OverlayPicture(const cv::Mat& frame, const float* obs) {
  const int H = frame.rows, W = frame.cols;
  cv::Mat out;
  if (frame.channels() == 1)
    cv::cvtColor(frame, out, cv::COLOR_GRAY2BGR);
  else if (frame.channels() == 4)
    cv::cvtColor(frame, out, cv::COLOR_BGRA2BGR);
  else
    out = frame.clone();
  if (out.depth() != CV_8U) out.convertTo(out, CV_8U);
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
