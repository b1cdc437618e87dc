#include "lapreg/env/synthetic_frame.h"

#include <algorithm>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

#include "lapreg/geometry/pose_io.h"
#include "lapreg/optim/frame_search.h"
#include "lapreg/render/alignment.h"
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

SyntheticFrame SynthesiseFrame(const Patient& patient, const Mat4& cam_from_model, int H, int W,
                               const SyntheticFrameConfig& config, std::mt19937_64& rng) {
  config.Validate();
  // The search's renders (one-pixel outline band, landmark exclusion of the agent's) at this size.
  const Renderer renderer(patient, SearchSettings(H, W));
  std::vector<float> obs(size_t(kNumChannels) * H * W);
  renderer.Observe({cam_from_model}, obs.data());
  auto plane = [&](int c) { return cv::Mat(StructureMask(obs.data(), c, false, H, W) / 255); };

  SyntheticFrame f;
  f.height = H, f.width = W;
  f.liver = plane(kChMask);
  const Strokes rendered{plane(kChLigament), plane(kChRidgeRight), plane(kChRidgeLeft),
                         plane(kChSilhouette), false};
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

std::vector<Mat4> CameraPath(const std::vector<Mat4>& keys, int count) {
  if (keys.size() < 2 || count < int(keys.size()))
    throw std::invalid_argument("CameraPath: needs 2 keys and at least as many frames");
  const size_t S = keys.size() - 1;
  std::vector<Vec6> steps(S);
  std::vector<double> length(S + 1, 0.0);  // cumulative, in twist norm (rad + mm/100)
  for (size_t k = 0; k < S; ++k) {
    steps[k] = Se3Log(keys[k + 1] * Se3Inverse(keys[k]));
    Vec6 scaled = steps[k];
    scaled.tail<3>() /= 100.0;  // 1 rad weighs as 100 mm
    length[k + 1] = length[k] + scaled.norm() + 1e-12;
  }
  std::vector<Mat4> path;
  for (int i = 0; i < count; ++i) {
    const double at = length[S] * i / (count - 1);
    size_t k = 0;
    while (k + 1 < S && at > length[k + 1]) ++k;
    const double t = std::clamp((at - length[k]) / (length[k + 1] - length[k]), 0.0, 1.0);
    path.push_back(i == count - 1 ? keys[S] : Mat4(Se3Exp(t * steps[k]) * keys[k]));
  }
  return path;
}

std::vector<Mat4> ChainedKeys(const std::vector<Mat4>& candidates, int count,
                              const PointMoments& moments, uint64_t seed) {
  if (count < 2 || int(candidates.size()) < count)
    throw std::invalid_argument("ChainedKeys: needs 2 keys and as many candidates");
  std::mt19937_64 rng(seed);
  std::vector<char> used(candidates.size(), 0);
  size_t cur = std::uniform_int_distribution<size_t>(0, candidates.size() - 1)(rng);
  std::vector<Mat4> keys = {candidates[cur]};
  used[cur] = 1;
  while (int(keys.size()) < count) {
    size_t best = cur;
    double best_m = INFINITY;
    for (size_t j = 0; j < candidates.size(); ++j)
      if (!used[j])
        if (const double m = PoseError(RelativePose(candidates[cur], candidates[j]), moments);
            m < best_m)
          best_m = m, best = j;
    used[best] = 1;
    cur = best;
    keys.push_back(candidates[cur]);
  }
  return keys;
}

std::optional<Mat4> FramePoseFile(const fs::path& dir, const std::string& name) {
  const fs::path file = dir / (name + "_pose.json");
  if (!fs::exists(file)) return std::nullopt;
  return ReadPoseFile(file);
}

}  // namespace lapreg
