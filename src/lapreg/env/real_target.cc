#include "lapreg/env/real_target.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "lapreg/render/picture.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/npy.h"

namespace fs = std::filesystem;

namespace lapreg {

ColourMap ColourMap::Preset(const std::string& name) {
  ColourMap c;
  if (name == "patient4") {
    c.entries = {
        {255, 0, 0, kChLigament}, {0, 0, 255, kChRidgeRight}, {255, 255, 255, kChSilhouette}};
  } else if (name == "p2ilf") {
    c.entries = {{255, 0, 0, kChRidgeRight},
                 {0, 0, 255, kChLigament},
                 {255, 255, 0, kChSilhouette},
                 {0, 255, 0, kChSilhouette}};
  } else {
    FailInput("--colour-map", "unknown preset '" + name + "' (expected patient4 or p2ilf)");
  }
  return c;
}

FrameFiles FrameFiles::Find(const fs::path& dir, const std::string& frame) {
  if (!fs::is_directory(dir)) FailInput(dir, "no such frame folder");
  auto file = [&](const std::string& suffix) -> std::optional<fs::path> {
    const fs::path p = dir / (frame + "_" + suffix);
    return fs::exists(p) ? std::optional<fs::path>(p) : std::nullopt;
  };
  FrameFiles f;
  const auto mask = file("liver_mask.png");
  if (!mask) FailInput(dir / (frame + "_liver_mask.png"), "no such file (the frame's liver mask)");
  f.liver_mask = *mask;
  f.contours = file("contours.png");
  f.ligament = file("ligament.png");
  f.ridge = file("ridge.png");
  f.ridge_right = file("ridge_right.png");
  f.ridge_left = file("ridge_left.png");
  f.silhouette = file("silhouette.png");
  // Neither contours nor per-structure PNGs: the liver mask alone (a segmentation's output).
  for (const char* ext : {"depth.png", "depth.npy", "depth.exr"})
    if (!f.depth) f.depth = file(ext);
  f.visibility = file("liver_mask_without_tool.png");
  return f;
}

namespace {

cv::Mat ReadImage(const fs::path& path, int flags, const Intrinsics& camera) {
  const cv::Mat m = ReadImageFile(path, flags);
  if (m.cols != camera.width || m.rows != camera.height)
    FailInput(path, "is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) +
                        " but the camera's frames are " + std::to_string(camera.width) + "x" +
                        std::to_string(camera.height));
  return m;
}

// A full-resolution 0/1 mask as float (FloatMask) -> `size`, set where at least `fraction` is
// covered (any coverage for fraction 0).
cv::Mat Shrink(const cv::Mat& mask01_float, cv::Size size, double fraction) {
  cv::Mat small;
  cv::resize(mask01_float, small, size, 0, 0, cv::INTER_AREA);
  cv::Mat out = fraction > 0 ? (small >= fraction) : (small > 1e-6);
  return out / 255;
}

cv::Mat FloatMask(const cv::Mat& mask01) {
  cv::Mat f;
  mask01.convertTo(f, CV_32F);
  return f;
}

cv::Mat BinaryFile(const fs::path& path, const Intrinsics& camera) {
  const cv::Mat grey = ReadImage(path, cv::IMREAD_GRAYSCALE, camera);
  return (grey > 127) / 255;
}

cv::Mat ReadDepth(const fs::path& path, const Intrinsics& camera) {
  const std::string ext = path.extension().string();
  cv::Mat d;
  if (ext == ".npy") {
    const NpyArray a = ReadNpy(path);
    if (a.shape.size() != 2 || a.shape[0] != camera.height || a.shape[1] != camera.width)
      FailInput(path, "depth array must be [" + std::to_string(camera.height) + ", " +
                          std::to_string(camera.width) + "]");
    d = cv::Mat(int(a.shape[0]), int(a.shape[1]), CV_32F, const_cast<float*>(a.data.data()))
            .clone();
  } else {
    if (ext == ".exr") setenv("OPENCV_IO_ENABLE_OPENEXR", "1", 0);
    cv::Mat raw = ReadImage(path, cv::IMREAD_ANYDEPTH | cv::IMREAD_ANYCOLOR, camera);
    if (raw.channels() > 1) cv::extractChannel(raw, raw, 0);
    raw.convertTo(d, CV_32F);
  }
  cv::patchNaNs(d, 0.0);
  return d;
}

}  // namespace

struct FrameImages::Data {
  int height = 0, width = 0;        // the camera's
  cv::Mat liver;                    // 0/1 bytes
  std::vector<cv::Mat> structures;  // [kNumChannels]: 0/1 bytes for the landmarks and silhouette
  bool single_ridge = false;        // both ridges in kChRidgeRight, to be split
  cv::Mat depth;                    // float, larger = nearer; empty without a depth file
  cv::Mat tool;                     // 0/1 bytes: liver pixels under instruments; or empty

  // What BuildRealTarget shrinks, at full resolution, made on its first call: a search and a
  // tracker build one frame at three or four sizes, which converted the images each time. About
  // 70 MB a 1080p frame.
  struct Sources {
    cv::Mat liver, tool;              // 0/1 as float
    std::vector<cv::Mat> structures;  // [kNumChannels]: 0/1 as float for the landmarks, silhouette
    cv::Mat depth_sum, depth_count;   // the depth on valid liver pixels, 0 elsewhere; those as 1
  };
  const Sources& sources() const {
    std::call_once(sources_made_, [this] {
      sources_.liver = FloatMask(liver);
      if (!tool.empty()) sources_.tool = FloatMask(tool);
      sources_.structures.resize(kNumChannels);
      for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette})
        sources_.structures[c] = FloatMask(structures[c]);
      if (!depth.empty()) {
        const cv::Mat valid = (depth > 0) & (liver * 255);
        depth.copyTo(sources_.depth_sum, valid);
        valid.convertTo(sources_.depth_count, CV_32F, 1.0 / 255);
      }
    });
    return sources_;
  }

 private:
  mutable std::once_flag sources_made_;
  mutable Sources sources_;
};

FrameImages FrameImages::Read(const FrameFiles& files, const Intrinsics& camera,
                              const TargetOptions& opt) {
  auto d = std::make_shared<Data>();
  d->height = camera.height;
  d->width = camera.width;
  d->liver = BinaryFile(files.liver_mask, camera);
  std::vector<cv::Mat>& full = d->structures;
  full.resize(kNumChannels);
  for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette})
    full[c] = cv::Mat::zeros(camera.height, camera.width, CV_8U);
  if (files.contours) {
    const cv::Mat bgr = ReadImage(*files.contours, cv::IMREAD_COLOR, camera);
    const int tol2 = opt.colours.tolerance * opt.colours.tolerance;
    for (int y = 0; y < bgr.rows; ++y)
      for (int x = 0; x < bgr.cols; ++x) {
        const cv::Vec3b p = bgr.at<cv::Vec3b>(y, x);
        if (p[0] < 40 && p[1] < 40 && p[2] < 40) continue;  // background, fast
        int best = -1, best_d = tol2 + 1;
        for (const auto& e : opt.colours.entries) {
          const int dist = (p[2] - e.r) * (p[2] - e.r) + (p[1] - e.g) * (p[1] - e.g) +
                           (p[0] - e.b) * (p[0] - e.b);
          if (dist < best_d) best_d = dist, best = e.channel;
        }
        if (best >= 0) full[best].at<uint8_t>(y, x) = 1;
      }
    d->single_ridge = true;
  } else {
    if (files.ligament) full[kChLigament] = BinaryFile(*files.ligament, camera);
    if (files.silhouette) full[kChSilhouette] = BinaryFile(*files.silhouette, camera);
    if (files.ridge_right) full[kChRidgeRight] = BinaryFile(*files.ridge_right, camera);
    if (files.ridge_left) full[kChRidgeLeft] = BinaryFile(*files.ridge_left, camera);
    if (files.ridge) {
      full[kChRidgeRight] = BinaryFile(*files.ridge, camera);
      d->single_ridge = true;
    }
  }
  if (files.visibility) {
    const cv::Mat without_tool = BinaryFile(*files.visibility, camera);
    d->tool = d->liver & (without_tool == 0) / 255;
  }
  if (files.depth) {
    d->depth = ReadDepth(*files.depth, camera);
    if (opt.depth_is_distance) {
      cv::Mat inv;
      cv::divide(1.0, d->depth, inv);
      d->depth = inv;
      cv::patchNaNs(d->depth, 0.0);
    }
  }
  FrameImages images;
  images.data_ = std::move(d);
  return images;
}

bool FrameImages::ridges_merged() const { return data_->single_ridge; }

namespace {
void CheckSize(const TargetOptions& opt) {
  if (!opt.full_resolution && opt.width == 0 && (opt.size < 8 || opt.size > 1024))
    FailInput("--size", "must lie in 8..1024");
  if (!opt.full_resolution && opt.width != 0 && (opt.width < 8 || opt.width > 4096))
    FailInput("--search-coarse-width / --search-fine-width", "must lie in 8..4096");
}
}  // namespace

namespace {
int AspectHeight(int camera_height, int camera_width, int width) {
  return std::max(8, int(std::lround(double(width) * camera_height / camera_width)));
}
}  // namespace

int AspectHeight(const Intrinsics& camera, int width) {
  return AspectHeight(camera.height, camera.width, width);
}

RealTarget BuildRealTarget(const FrameFiles& files, const Intrinsics& camera,
                           const TargetOptions& options) {
  CheckSize(options);  // before the files are read
  return BuildRealTarget(FrameImages::Read(files, camera, options), options);
}

void SplitMergedRidge(cv::Mat& right, cv::Mat& left, const cv::Mat& ligament, const cv::Mat& liver,
                      RightLobe right_lobe) {
  const int H = right.rows, W = right.cols;
  const cv::Mat ridge = right.clone();
  left = cv::Mat::zeros(H, W, CV_8U);
  std::vector<cv::Point> lig;
  cv::findNonZero(ligament, lig);
  if (lig.size() < 2) return;
  cv::Mat pts(int(lig.size()), 2, CV_32F);
  for (size_t i = 0; i < lig.size(); ++i)
    pts.at<float>(int(i), 0) = float(lig[i].x), pts.at<float>(int(i), 1) = float(lig[i].y);
  cv::PCA pca(pts, cv::Mat(), cv::PCA::DATA_AS_ROW, 1);
  const float mx = pca.mean.at<float>(0), my = pca.mean.at<float>(1);
  const float dx = pca.eigenvectors.at<float>(0, 0), dy = pca.eigenvectors.at<float>(0, 1);
  auto side = [&](int x, int y) { return dx * (y - my) - dy * (x - mx) > 0; };
  // Which side is the image's left? Compare with a point far to the left on the line's row.
  const bool left_side = side(int(mx) - 4 * W, int(my));
  bool right_side;
  if (right_lobe == RightLobe::kImageLeft) {
    right_side = left_side;
  } else if (right_lobe == RightLobe::kImageRight) {
    right_side = !left_side;
  } else {
    long balance = 0;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x)
        if (liver.at<uint8_t>(y, x)) balance += side(x, y) ? 1 : -1;
    right_side = balance >= 0;
  }
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      if (ridge.at<uint8_t>(y, x) && side(x, y) != right_side) {
        right.at<uint8_t>(y, x) = 0;
        left.at<uint8_t>(y, x) = 1;
      }
}

RealTarget BuildRealTarget(const FrameImages& frame, const TargetOptions& opt) {
  CheckSize(opt);
  const FrameImages::Data& fd = *frame.data_;
  int H = opt.size, W = opt.size;
  if (opt.full_resolution) {
    H = fd.height, W = fd.width;
  } else if (opt.width > 0) {
    W = opt.width;
    H = AspectHeight(fd.height, fd.width, W);
  }
  const cv::Size size(W, H);
  const FrameImages::Data::Sources& full = fd.sources();
  const cv::Mat liver = Shrink(full.liver, size, 0.5);
  const bool single_ridge = fd.single_ridge;

  std::vector<cv::Mat> small(kNumChannels);
  for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette})
    small[c] = Shrink(full.structures[c], size, 0.0);
  // The silhouette as the renderer draws it: outside the liver mask, next to the line.
  cv::dilate(small[kChSilhouette], small[kChSilhouette], cv::Mat::ones(3, 3, CV_8U));
  small[kChSilhouette] &= (liver == 0) / 255;

  if (single_ridge)
    SplitMergedRidge(small[kChRidgeRight], small[kChRidgeLeft], small[kChLigament], liver,
                     opt.right_lobe);

  RealTarget t;
  t.height = H;
  t.width = W;
  const size_t npix = size_t(H) * W;
  t.visibility.assign(npix, 1);
  if (!fd.tool.empty()) {
    const cv::Mat tool = Shrink(full.tool, size, 0.5);
    for (size_t i = 0; i < npix; ++i) t.visibility[i] = tool.data[i] ? 0 : 1;
  }
  t.obs.assign(kNumChannels * npix, 0.0f);
  for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette})
    for (size_t i = 0; i < npix; ++i) t.obs[c * npix + i] = small[c].data[i] ? 1.0f : 0.0f;
  for (size_t i = 0; i < npix; ++i) t.obs[kChMask * npix + i] = liver.data[i] ? 1.0f : 0.0f;

  if (!fd.depth.empty()) {
    cv::Mat sum, count;
    cv::resize(full.depth_sum, sum, size, 0, 0, cv::INTER_AREA);
    cv::resize(full.depth_count, count, size, 0, 0, cv::INTER_AREA);
    for (size_t i = 0; i < npix; ++i) {
      const float c = count.at<float>(int(i));
      const float v = c > 1e-6f ? sum.at<float>(int(i)) / c : 0.0f;  // mean over valid pixels
      t.obs[kChDepth * npix + i] = liver.data[i] ? v : 0.0f;
    }
    NormaliseDepth(t.obs.data() + kChDepth * npix, int(npix), t.visibility.data(), opt.observation);
  }
  for (int c = 0; c < kNumChannels; ++c)
    for (size_t i = 0; i < npix; ++i)
      if (!t.visibility[i]) t.obs[c * npix + i] = 0.0f;
  return t;
}

}  // namespace lapreg
