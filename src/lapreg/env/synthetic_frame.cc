#include "lapreg/env/synthetic_frame.h"

#include <opencv2/imgproc.hpp>

#include "lapreg/geometry/pose_io.h"
#include "lapreg/optim/frame_search.h"
#include "lapreg/render/picture.h"
#include "lapreg/util/npy.h"

namespace fs = std::filesystem;

namespace lapreg {

void SyntheticFrameConfig::Validate() const {
  deformation.Validate();
  annotation.Validate("--annotation-*");
  instrument.Validate("--instrument-*");
  depth_style.Validate("--depth-*");
}

namespace {
cv::Mat Plane(const std::vector<float>& obs, int channel, int H, int W) {
  const cv::Mat f(H, W, CV_32F, const_cast<float*>(obs.data()) + size_t(channel) * H * W);
  return (f > 0.5f) / 255;
}
}  // namespace

SyntheticFrame SynthesiseFrame(const Patient& patient, const Mat4& cam_from_model, int H, int W,
                               const SyntheticFrameConfig& config, std::mt19937_64& rng) {
  config.Validate();
  // The search's renders (one-pixel outline band, landmark exclusion of the agent's) at this size.
  ObservationSettings s = SearchRenderer(patient, W).settings();
  s.raster.height = H;
  const Renderer renderer(patient, s);
  std::vector<float> obs(size_t(kNumChannels) * H * W);
  renderer.Observe({cam_from_model}, obs.data());

  SyntheticFrame f;
  f.height = H, f.width = W;
  f.liver = Plane(obs, kChMask, H, W);
  const Strokes rendered{Plane(obs, kChLigament, H, W), Plane(obs, kChRidgeRight, H, W),
                         Plane(obs, kChRidgeLeft, H, W), Plane(obs, kChSilhouette, H, W), false};
  f.strokes = config.annotate ? DrawStrokes(rendered, config.annotation, rng) : rendered;
  f.tools = config.instruments ? DrawInstruments(H, W, config.instrument, rng)
                               : cv::Mat(cv::Mat::zeros(H, W, CV_8U));
  const cv::Mat clear = f.tools == 0;  // 0/255
  for (cv::Mat* m :
       {&f.strokes.ligament, &f.strokes.ridge_right, &f.strokes.ridge_left, &f.strokes.silhouette})
    m->setTo(0, ~clear);
  if (config.depth) {
    f.depth = cv::Mat(H, W, CV_32F, obs.data() + size_t(kChDepth) * H * W).clone();
    const cv::Mat visible = f.liver & clear / 255;
    if (config.style_depth) StyleDepth(f.depth, visible, config.depth_style, rng);
    f.depth.setTo(0, visible == 0);
    if (cv::countNonZero(f.depth) == 0) f.depth = cv::Mat();  // dropped
  }
  return f;
}

void WriteSyntheticFrame(const fs::path& dir, const std::string& name, const SyntheticFrame& f,
                         const Mat4& cam_from_model) {
  const std::string p = (dir / (name + "_")).string();
  WritePng(p + "liver_mask.png", f.liver * 255);
  WritePng(p + "liver_mask_without_tool.png", (f.liver & (f.tools == 0) / 255) * 255);
  const Strokes& s = f.strokes;
  if (s.ridges_merged) {
    // Patient 4's colours (ColourMap "patient4"), BGR; the ligament over the ridge over the
    // outline where strokes cross.
    cv::Mat bgr = cv::Mat::zeros(f.height, f.width, CV_8UC3);
    bgr.setTo(cv::Scalar(255, 255, 255), s.silhouette);
    bgr.setTo(cv::Scalar(255, 0, 0), s.ridge_right);
    bgr.setTo(cv::Scalar(0, 0, 255), s.ligament);
    WritePng(p + "contours.png", bgr);
  } else {
    WritePng(p + "ligament.png", s.ligament * 255);
    WritePng(p + "ridge_right.png", s.ridge_right * 255);
    WritePng(p + "ridge_left.png", s.ridge_left * 255);
    WritePng(p + "silhouette.png", s.silhouette * 255);
  }
  if (!f.depth.empty()) WriteNpy(p + "depth.npy", {f.height, f.width}, f.depth.ptr<float>());
  WritePoseFile(p + "pose.json", cam_from_model);
}

std::optional<Mat4> FramePoseFile(const fs::path& dir, const std::string& name) {
  const fs::path file = dir / (name + "_pose.json");
  if (!fs::exists(file)) return std::nullopt;
  return ReadPoseFile(file);
}

}  // namespace lapreg
