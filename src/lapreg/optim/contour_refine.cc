#include "lapreg/optim/contour_refine.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <stdexcept>
#include <vector>

#include "lapreg/util/errors.h"

namespace lapreg {

void ContourRefineConfig::Validate() const {
  if (renders < 1) FailInput("--track-contour-renders", "must be >= 1");
  if (steps < 1) throw std::invalid_argument("ContourRefineConfig: steps must be >= 1");
  if (!(truncation > 0 && truncation <= 1))
    throw std::invalid_argument("ContourRefineConfig: truncation must lie in (0, 1]");
  if (!(stop_px >= 0)) throw std::invalid_argument("ContourRefineConfig: stop_px must be >= 0");
  if (!(stiffness >= 0)) throw std::invalid_argument("ContourRefineConfig: stiffness must be >= 0");
}

namespace {

using Vec2 = Eigen::Vector2d;
using Mat26 = Eigen::Matrix<double, 2, 6>;
using Mat66 = Eigen::Matrix<double, 6, 6>;

// The structures compared: ligament, right ridge (both when merged), left ridge, outline.
constexpr int kSlots = 4;
constexpr int kOutline = 3;

// 0/255 bytes of slot s of a [6, H, W] observation; the outline as the header defines it.
cv::Mat SlotPixels(const float* obs, int s, bool merged, int H, int W, const uint8_t* visible) {
  if (s != kOutline) return StructureMask(obs, s, merged && s == kChRidgeRight, H, W);
  const float* mask = obs + size_t(kChMask) * H * W;
  const auto in_mask = [&](int y, int x) { return mask[size_t(y) * W + x] > 0.5f; };
  const auto visible_background = [&](int y, int x) {
    return y >= 0 && y < H && x >= 0 && x < W && !in_mask(y, x) &&
           (!visible || visible[size_t(y) * W + x]);
  };
  cv::Mat on(H, W, CV_8U, cv::Scalar(0));
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      if (in_mask(y, x) && (visible_background(y - 1, x) || visible_background(y + 1, x) ||
                            visible_background(y, x - 1) || visible_background(y, x + 1)))
        on.at<uint8_t>(y, x) = 255;
  return on;
}

// The set pixels of one structure image, their curve normals and, for every pixel of the image,
// the nearest set pixel.
struct NearestPixel {
  std::vector<cv::Point> pixels;
  // Per pixel, the unit normal of the curve through it (the minor axis of the set pixels within
  // kNormalRadius), or zero where they do not draw a line (a blob, a lone pixel).
  std::vector<Vec2> normals;
  cv::Mat labels;             // CV_32S: distanceTransform's label of the nearest set pixel
  std::vector<int> of_label;  // label -> index into pixels

  static constexpr int kNormalRadius = 2;

  explicit NearestPixel(const cv::Mat& on) {
    cv::findNonZero(on, pixels);
    if (pixels.empty()) return;
    cv::Mat dist;
    // Labels need the 5x5 mask: within 2 % of Euclidean, enough to pick a neighbour.
    cv::distanceTransform(255 - on, dist, labels, cv::DIST_L2, cv::DIST_MASK_5,
                          cv::DIST_LABEL_PIXEL);
    normals.resize(pixels.size());
    for (size_t i = 0; i < pixels.size(); ++i) {
      const int label = labels.at<int>(pixels[i]);
      if (label >= int(of_label.size())) of_label.resize(label + 1, -1);
      of_label[label] = int(i);
      normals[i] = Normal(on, pixels[i]);
    }
  }
  bool empty() const { return pixels.empty(); }
  int At(int x, int y) const { return of_label[labels.at<int>(y, x)]; }

 private:
  static Vec2 Normal(const cv::Mat& on, cv::Point p) {
    Vec2 mean = Vec2::Zero();
    Eigen::Matrix2d second = Eigen::Matrix2d::Zero();
    int n = 0;
    for (int y = std::max(0, p.y - kNormalRadius); y <= std::min(on.rows - 1, p.y + kNormalRadius);
         ++y)
      for (int x = std::max(0, p.x - kNormalRadius);
           x <= std::min(on.cols - 1, p.x + kNormalRadius); ++x)
        if (on.at<uint8_t>(y, x)) {
          const Vec2 d(x - p.x, y - p.y);
          mean += d;
          second += d * d.transpose();
          ++n;
        }
    if (n < 3) return Vec2::Zero();
    mean /= n;
    const Eigen::Matrix2d cov = second / n - mean * mean.transpose();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);  // ascending eigenvalues
    if (!(eig.eigenvalues()(1) > 4 * eig.eigenvalues()(0))) return Vec2::Zero();
    return eig.eigenvectors().col(0);
  }
};

struct Slot {
  double weight = 0;
  // Render -> target: the rendered pixels' model points; target -> render: the target pixels'
  // nearest rendered point, an index into `model`.
  std::vector<Vec3> model;
  std::vector<Vec2> normal;  // of the rendered curve at each rendered point, as rendered
  std::vector<int> nearest_rendered;
};

double Weight(int s, const AlignmentSettings& a) {
  if (s == kChLigament) return a.ligament_weight;
  if (s == kOutline) return a.mask_weight + a.silhouette_weight;
  return a.merge_ridges ? a.ridge_weight : 0.5 * a.ridge_weight;
}

// Pixel coordinates of camera-frame point P (z > 0) in camera k.
Vec2 PixelOf(const Intrinsics& k, const Vec3& P) {
  const double iz = 1 / P.z();
  return {k.fx * P.x() * iz + k.cx, k.fy * P.y() * iz + k.cy};
}

// Tukey's biweight: rho(r) and the IRLS weight psi(r) / r, scale c.
double TukeyRho(double r, double c) {
  if (r >= c) return c * c / 6;
  const double u = 1 - (r / c) * (r / c);
  return c * c / 6 * (1 - u * u * u);
}
double TukeyWeight(double r, double c) {
  if (r >= c) return 0;
  const double u = 1 - (r / c) * (r / c);
  return u * u;
}

class Problem {
 public:
  Problem(const Renderer& renderer, const RealTarget& target, const AlignmentSettings& weights,
          const ContourRefineConfig& config)
      : renderer_(renderer), target_(target), weights_(weights) {
    H_ = renderer.height();
    W_ = renderer.width();
    if (target.height != H_ || target.width != W_)
      throw std::invalid_argument("RefineByContours: the target's size is not the renderer's");
    c_ = config.truncation * std::hypot(double(H_), double(W_));
    const uint8_t* visible = target.visibility.empty() ? nullptr : target.visibility.data();
    for (int s = 0; s < kSlots; ++s) {
      slots_[s].weight = (weights.merge_ridges && s == kChRidgeLeft) ? 0 : Weight(s, weights);
      if (slots_[s].weight > 0)
        target_pixels_[s] = std::make_unique<NearestPixel>(
            SlotPixels(target.obs.data(), s, weights.merge_ridges, H_, W_, visible));
    }
  }

  // Renders `pose` and takes its structures' points: false where no structure has pixels in both.
  bool Render(const Mat4& pose) {
    const size_t plane = size_t(H_) * W_;
    obs_.resize(kNumChannels * plane);
    const uint8_t* visible = target_.visibility.empty() ? nullptr : target_.visibility.data();
    // The observation and the depth buffer side by side: each is one image on one thread.
    Fragments depth;
#pragma omp parallel sections num_threads(2)
    {
#pragma omp section
      renderer_.Observe({pose}, obs_.data(), visible);
#pragma omp section
      depth = renderer_.Rasterize({pose});
    }
    const Mat4 model_from_cam = Se3Inverse(pose);
    const Intrinsics& k = renderer_.camera();
    bool any = false;
    for (int s = 0; s < kSlots; ++s) {
      Slot& slot = slots_[s];
      slot.model.clear();
      slot.normal.clear();
      slot.nearest_rendered.clear();
      if (!target_pixels_[s] || target_pixels_[s]->empty()) continue;
      const cv::Mat on = SlotPixels(obs_.data(), s, weights_.merge_ridges, H_, W_, visible);
      std::vector<cv::Point> pixels;
      cv::findNonZero(on, pixels);
      cv::Mat kept(H_, W_, CV_8U, cv::Scalar(0));  // the pixels with a depth
      for (const cv::Point& p : pixels) {
        const float z = depth.zbuf[depth.Index(0, p.y, p.x)];
        if (!(z > 0)) continue;
        const Vec3 cam((p.x - k.cx) * z / k.fx, (p.y - k.cy) * z / k.fy, z);
        slot.model.push_back((model_from_cam * cam.homogeneous()).head<3>());
        kept.at<uint8_t>(p) = 255;
      }
      if (slot.model.empty()) continue;
      // NearestPixel lists the set pixels in the order findNonZero does, as the loop above.
      const NearestPixel rendered(kept);
      slot.normal = rendered.normals;
      for (const cv::Point& q : target_pixels_[s]->pixels)
        slot.nearest_rendered.push_back(rendered.At(q.x, q.y));
      any = true;
    }
    return any;
  }

  // The robust sum at `pose` and, where asked, the normal equations of a step about `pivot`
  // (camera frame of `pose`) and the residuals' count and squared lengths.
  double Evaluate(const Mat4& pose, const Vec3& pivot_cam, Mat66* h, Vec6* g, int* count,
                  double* squared) const {
    if (h) h->setZero(), g->setZero();
    int n = 0;
    double sum = 0, sq = 0;
    const Intrinsics& k = renderer_.camera();
    const Mat3 R = pose.topLeftCorner<3, 3>();
    const Vec3 t = pose.topRightCorner<3, 1>();
    // A residual: the distance from q along the curve's normal (point to line), or where that is
    // zero the whole offset (point to point).
    // P: the point in the camera frame (z > 0), u: its pixel.
    const auto add = [&](const Vec3& P, const Vec2& u, const Vec2& q, const Vec2& normal,
                         double w) {
      const Vec2 e = u - q;
      const bool line = normal.squaredNorm() > 0;
      const double r = line ? std::abs(normal.dot(e)) : e.norm();
      sum += w * TukeyRho(r, c_);
      ++n;
      sq += r * r;
      if (!h) return;
      const double irls = w * TukeyWeight(r, c_);
      if (irls == 0) return;
      const double iz = 1 / P.z();
      Eigen::Matrix<double, 2, 3> du;
      du << k.fx * iz, 0, -k.fx * P.x() * iz * iz, 0, k.fy * iz, -k.fy * P.y() * iz * iz;
      Mat26 J;
      J.leftCols<3>() = du;
      J.rightCols<3>() = -du * Hat(P - pivot_cam);
      if (line) {
        const Eigen::Matrix<double, 1, 6> Jn = normal.transpose() * J;
        *h += irls * Jn.transpose() * Jn;
        *g += irls * Jn.transpose() * normal.dot(e);
      } else {
        *h += irls * J.transpose() * J;
        *g += irls * J.transpose() * e;
      }
    };
    for (int s = 0; s < kSlots; ++s) {
      const Slot& slot = slots_[s];
      if (slot.model.empty()) continue;
      const NearestPixel& target = *target_pixels_[s];
      // Render -> target: each rendered point to the nearest target pixel where it projects.
      const double w_render = 0.5 * slot.weight / double(slot.model.size());
      for (const Vec3& x : slot.model) {
        const Vec3 P = R * x + t;
        const Vec2 u = P.z() > 1e-6 ? PixelOf(k, P) : Vec2(-1, -1);
        const int px = int(std::lround(u.x())), py = int(std::lround(u.y()));
        if (px < 0 || py < 0 || px >= W_ || py >= H_) {
          sum += w_render * c_ * c_ / 6;  // behind the camera or out of the image: truncated
          continue;
        }
        const int i = target.At(px, py);
        add(P, u, Vec2(target.pixels[i].x, target.pixels[i].y), target.normals[i], w_render);
      }
      // Target -> render: each target pixel to its nearest rendered point (as rendered).
      const double w_target = 0.5 * slot.weight / double(target.pixels.size());
      for (size_t j = 0; j < target.pixels.size(); ++j) {
        const int i = slot.nearest_rendered[j];
        const Vec3 P = R * slot.model[i] + t;
        if (!(P.z() > 1e-6)) {
          sum += w_target * c_ * c_ / 6;
          continue;
        }
        add(P, PixelOf(k, P), Vec2(target.pixels[j].x, target.pixels[j].y), slot.normal[i],
            w_target);
      }
    }
    if (count) *count = n, *squared = sq;
    return sum;
  }

  // Mean squared distance of the rendered points from `pivot_model`, mm^2.
  double MeanSquaredRadius(const Vec3& pivot_model) const {
    double sum = 0;
    int n = 0;
    for (const Slot& slot : slots_)
      for (const Vec3& x : slot.model) sum += (x - pivot_model).squaredNorm(), ++n;
    return n ? sum / n : 0;
  }

  // Mean image motion of the rendered points between two poses, px.
  double MeanMotion(const Mat4& a, const Mat4& b) const {
    const Intrinsics& k = renderer_.camera();
    double sum = 0;
    int n = 0;
    for (const Slot& slot : slots_)
      for (const Vec3& x : slot.model) {
        const Vec3 pa = (a * x.homogeneous()).head<3>(), pb = (b * x.homogeneous()).head<3>();
        if (!(pa.z() > 1e-6 && pb.z() > 1e-6)) continue;
        sum += (PixelOf(k, pa) - PixelOf(k, pb)).norm();
        ++n;
      }
    return n ? sum / n : 0;
  }

 private:
  const Renderer& renderer_;
  const RealTarget& target_;
  AlignmentSettings weights_;
  int H_ = 0, W_ = 0;
  double c_ = 0;
  std::array<std::unique_ptr<NearestPixel>, kSlots> target_pixels_;
  std::array<Slot, kSlots> slots_;
  std::vector<float> obs_;
};

// The pose moved by xi = (v, omega) about `pivot_cam`: P' = Exp(omega) (P - c) + c + v.
Mat4 Step(const Mat4& pose, const Vec6& xi, const Vec3& pivot_cam) {
  const Mat3 R = So3Exp(xi.tail<3>());
  Mat4 delta = Mat4::Identity();
  delta.topLeftCorner<3, 3>() = R;
  delta.topRightCorner<3, 1>() = pivot_cam + xi.head<3>() - R * pivot_cam;
  return Orthonormalize(Mat4(delta * pose));
}

}  // namespace

ContourRefinement RefineByContours(const Renderer& renderer, const Mat4& start,
                                   const RealTarget& target, const AlignmentSettings& weights,
                                   const Vec3& pivot_model, const ContourRefineConfig& config) {
  config.Validate();
  weights.Validate();
  Problem problem(renderer, target, weights, config);
  ContourRefinement out;
  out.cam_from_model = start;
  Mat4 pose = start;
  // The prior: 1/2 xi^T P xi for the motion xi from the start (the pivot's translation, the
  // rotation), P = stiffness x the data's mean translational curvature at the start x
  // diag(1, 1, 1, r^2, r^2, r^2), r^2 the rendered points' mean squared distance from the pivot,
  // so that a rotation weighs as the motion it gives the points.
  Vec6 prior = Vec6::Zero();
  const Vec3 pivot_start = (start * pivot_model.homogeneous()).head<3>();
  const auto motion = [&](const Mat4& p) {
    Vec6 xi;
    xi.head<3>() = (p * pivot_model.homogeneous()).head<3>() - pivot_start;
    xi.tail<3>() = So3Log(p.topLeftCorner<3, 3>() * start.topLeftCorner<3, 3>().transpose());
    return xi;
  };
  const auto prior_cost = [&](const Mat4& p) {
    const Vec6 xi = motion(p);
    return 0.5 * xi.dot(prior.asDiagonal() * xi);
  };
  for (int render = 0; render < config.renders; ++render) {
    out.renders += 2;
    if (!problem.Render(pose)) break;
    double lambda = 1e-4;
    bool converged = false;  // this render's first step moved nothing, or found no descent
    for (int step = 0; step < config.steps; ++step) {
      const Vec3 pivot = (pose * pivot_model.homogeneous()).head<3>();
      Mat66 h;
      Vec6 g;
      double before = problem.Evaluate(pose, pivot, &h, &g, &out.points, &out.rms_px);
      if (h.diagonal().maxCoeff() <= 0) {  // every residual beyond the truncation
        converged = true;
        break;
      }
      if (render == 0 && step == 0) {
        const double r2 = problem.MeanSquaredRadius(pivot_model);
        const double scale = config.stiffness * h.diagonal().head<3>().mean();
        prior << scale, scale, scale, scale * r2, scale * r2, scale * r2;
      }
      before += prior_cost(pose);
      h.diagonal() += prior;
      g += prior.asDiagonal() * motion(pose);
      std::optional<Mat4> next;
      for (int attempt = 0; attempt < 6 && !next; ++attempt) {
        Mat66 damped = h;
        damped.diagonal() += lambda * h.diagonal() + Vec6::Constant(1e-12);
        const Vec6 xi = -damped.ldlt().solve(g);
        if (xi.allFinite()) {
          const Mat4 candidate = Step(pose, xi, pivot);
          if (problem.Evaluate(candidate, pivot, nullptr, nullptr, nullptr, nullptr) +
                  prior_cost(candidate) <
              before)
            next = candidate;
        }
        if (!next) lambda *= 10;
      }
      if (!next) {
        converged = step == 0;
        break;
      }
      const double moved = problem.MeanMotion(pose, *next);
      pose = *next;
      ++out.steps;
      lambda = std::max(lambda / 10, 1e-6);
      if (moved < config.stop_px) {
        converged = step == 0;
        break;
      }
    }
    out.cam_from_model = pose;
    if (converged) break;
  }
  if (out.points > 0) out.rms_px = std::sqrt(out.rms_px / out.points);
  return out;
}

}  // namespace lapreg
