#include "lapreg/render/annotation_style.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <opencv2/ximgproc.hpp>
#include <string>

#include "lapreg/util/errors.h"

namespace lapreg {
namespace {

void Check(bool ok, const char* flag, const std::string& what) {
  if (!ok) FailInput(flag, what);
}
bool Probability(double p) { return p >= 0 && p <= 1; }

double Uniform(std::mt19937_64& rng, double lo, double hi) {
  return std::uniform_real_distribution<double>(lo, hi)(rng);
}
bool Chance(std::mt19937_64& rng, double p) { return Uniform(rng, 0, 1) < p; }

// A random set pixel of a 0/255 line; false when it has none.
bool RandomPixel(const cv::Mat& line, std::mt19937_64& rng, cv::Point* p) {
  std::vector<cv::Point> on;
  cv::findNonZero(line, on);
  if (on.empty()) return false;
  *p = on[std::uniform_int_distribution<size_t>(0, on.size() - 1)(rng)];
  return true;
}

// Gaps and a truncated end in a 0/255 centre line.
void Break(cv::Mat& line, double diagonal, const AnnotationStyle& s, std::mt19937_64& rng) {
  if (Chance(rng, s.p_gaps)) {
    const int n = std::uniform_int_distribution<int>(1, 3)(rng);
    for (int k = 0; k < n; ++k) {
      cv::Point c;
      if (!RandomPixel(line, rng, &c)) return;
      const int r = int(std::lround(0.5 * Uniform(rng, 0.5, 1.0) * s.gap * diagonal));
      if (r > 0) cv::circle(line, c, r, 0, cv::FILLED);
    }
  }
  if (Chance(rng, s.p_truncate)) {
    // An end: the pixel farthest from a random one of the line; the extent: its farthest pixel.
    std::vector<cv::Point> on;
    cv::findNonZero(line, on);
    if (on.size() < 2) return;
    auto farthest = [&](cv::Point from) {
      cv::Point best = from;
      double d = -1;
      for (const cv::Point& p : on)
        if (const double e = cv::norm(p - from); e > d) d = e, best = p;
      return std::make_pair(best, d);
    };
    const cv::Point q = on[std::uniform_int_distribution<size_t>(0, on.size() - 1)(rng)];
    const cv::Point end = farthest(q).first;
    const double extent = farthest(end).second;
    const int r = int(std::lround(Uniform(rng, 0, s.truncate) * extent));
    if (r > 0) cv::circle(line, end, r, 0, cv::FILLED);
  }
}

// A 0/255 centre line drawn `width` px wide, as 0/1 bytes.
cv::Mat Widen(const cv::Mat& line, double width) {
  const int w = std::max(1, int(std::lround(width)));
  cv::Mat out;
  if (w == 1) {
    out = line.clone();
  } else {
    cv::dilate(line, out, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(w, w)));
  }
  return out / 255;
}

}  // namespace

void AnnotationStyle::Validate(const char* flag) const {
  Check(stroke > 0 && stroke <= 0.1, flag, "stroke width must lie in (0, 0.1] of the width");
  Check(stroke_jitter >= 0 && stroke_jitter < 1, flag, "stroke jitter must lie in [0, 1)");
  for (double p : {p_gaps, p_truncate, p_drop, p_merge_ridges})
    Check(Probability(p), flag, "probabilities must lie in [0, 1]");
  Check(gap >= 0 && gap <= 0.5 && truncate >= 0 && truncate <= 1, flag,
        "gap must lie in [0, 0.5] and truncate in [0, 1]");
  Check(silhouette_cut >= 0 && silhouette_cut <= 0.25, flag,
        "silhouette cut must lie in [0, 0.25]");
}

void InstrumentStyle::Validate(const char* flag) const {
  Check(Probability(p), flag, "probability must lie in [0, 1]");
  Check(max_count >= 1 && max_count <= 8, flag, "count must lie in 1..8");
  Check(min_width > 0 && min_width <= max_width && max_width <= 0.5, flag,
        "widths must satisfy 0 < min <= max <= 0.5");
  Check(min_length > 0 && min_length <= max_length && max_length <= 2, flag,
        "lengths must satisfy 0 < min <= max <= 2");
}

void DepthStyle::Validate(const char* flag) const {
  Check(Probability(p_drop), flag, "probability must lie in [0, 1]");
  Check(min_scale > 0 && min_scale <= max_scale, flag, "scales must satisfy 0 < min <= max");
  Check(min_gamma > 0 && min_gamma <= max_gamma, flag, "gammas must satisfy 0 < min <= max");
  Check(max_shift >= 0 && max_blur >= 0 && max_blur <= 0.2 && noise >= 0, flag,
        "shift, blur (<= 0.2) and noise must be >= 0");
}

cv::Mat CentreLine(const cv::Mat& on) {
  const cv::Mat binary = on > 0;
  const cv::Rect box = cv::boundingRect(binary);
  if (box.empty()) return binary;
  // Thinning decides each pixel from its 3 x 3 neighbourhood and only ever clears pixels: the
  // set pixels' bounding box with a margin of 2 px thins as the whole image does, at a fraction
  // of its cost at full resolution.
  const cv::Rect roi = cv::Rect(box.x - 2, box.y - 2, box.width + 4, box.height + 4) &
                       cv::Rect(0, 0, binary.cols, binary.rows);
  cv::Mat line = cv::Mat::zeros(binary.size(), CV_8U), thinned;
  cv::ximgproc::thinning(binary(roi), thinned);
  thinned.copyTo(line(roi));
  return cv::countNonZero(line) ? line : binary;
}

Strokes DrawStrokes(const Strokes& rendered, const AnnotationStyle& s, std::mt19937_64& rng) {
  s.Validate("AnnotationStyle");
  const int H = rendered.ligament.rows, W = rendered.ligament.cols;
  const double diagonal = std::hypot(double(H), double(W));
  const bool merge = Chance(rng, s.p_merge_ridges);
  cv::Mat ligament = CentreLine(rendered.ligament), silhouette = CentreLine(rendered.silhouette);
  std::vector<cv::Mat> ridges;
  if (merge) {
    ridges = {CentreLine(rendered.ridge_right | rendered.ridge_left)};
  } else {
    ridges = {CentreLine(rendered.ridge_right), CentreLine(rendered.ridge_left)};
  }
  // The outline stops short of the image border and of the ligament.
  const int cut = int(std::lround(s.silhouette_cut * W));
  if (cut > 0) {
    cv::Mat keep = cv::Mat::zeros(H, W, CV_8U);
    if (H > 2 * cut && W > 2 * cut) keep(cv::Rect(cut, cut, W - 2 * cut, H - 2 * cut)).setTo(255);
    cv::Mat near_ligament;
    cv::dilate(rendered.ligament > 0, near_ligament,
               cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * cut + 1, 2 * cut + 1)));
    silhouette &= keep & ~near_ligament;
  }
  // Each structure: skipped, or broken, then drawn at its own width.
  auto draw = [&](cv::Mat line) {
    if (Chance(rng, s.p_drop)) return cv::Mat(cv::Mat::zeros(H, W, CV_8U));
    Break(line, diagonal, s, rng);
    const double width = s.stroke * W * Uniform(rng, 1 - s.stroke_jitter, 1 + s.stroke_jitter);
    return Widen(line, width);
  };
  Strokes out;
  out.ridges_merged = merge;
  out.ligament = draw(ligament);
  out.ridge_right = draw(ridges[0]);
  out.ridge_left = merge ? cv::Mat(cv::Mat::zeros(H, W, CV_8U)) : draw(ridges[1]);
  out.silhouette = draw(silhouette);
  return out;
}

cv::Mat DrawInstruments(int height, int width, const InstrumentStyle& s, std::mt19937_64& rng) {
  s.Validate("InstrumentStyle");
  cv::Mat tools = cv::Mat::zeros(height, width, CV_8U);
  if (!Chance(rng, s.p)) return tools;
  const double diagonal = std::hypot(double(height), double(width));
  const int n = std::uniform_int_distribution<int>(1, s.max_count)(rng);
  for (int k = 0; k < n; ++k) {
    // Entry point on a random side; direction: the inward normal turned by up to 50 degrees.
    const int side = std::uniform_int_distribution<int>(0, 3)(rng);
    const double t = Uniform(rng, 0.1, 0.9);
    cv::Point2d entry;
    double normal;  // radians, image coordinates (y down)
    switch (side) {
      case 0:
        entry = {t * width, 0}, normal = M_PI / 2;
        break;  // top
      case 1:
        entry = {t * width, double(height)}, normal = -M_PI / 2;
        break;  // bottom
      case 2:
        entry = {0, t * height}, normal = 0;
        break;  // left
      default:
        entry = {double(width), t * height}, normal = M_PI;
        break;  // right
    }
    const double angle = normal + Uniform(rng, -1, 1) * 50 * M_PI / 180;
    const double length = Uniform(rng, s.min_length, s.max_length) * diagonal;
    const double half = 0.5 * Uniform(rng, s.min_width, s.max_width) * width;
    const cv::Point2d along(std::cos(angle), std::sin(angle)), across(-along.y, along.x);
    const cv::Point2d start = entry - along * half * 2;  // from just outside the image
    const cv::Point2d tip = entry + along * length;
    const std::vector<cv::Point> bar = {start + across * half, tip + across * half,
                                        tip - across * half, start - across * half};
    cv::fillConvexPoly(tools, bar, 1, cv::LINE_8);
    cv::circle(tools, tip, int(std::lround(half)), 1, cv::FILLED);  // the rounded jaws
  }
  return tools;
}

void StyleDepth(cv::Mat& depth, const cv::Mat& mask, const DepthStyle& s, std::mt19937_64& rng) {
  s.Validate("DepthStyle");
  CV_Assert(depth.type() == CV_32F && mask.type() == CV_8U && depth.size() == mask.size());
  if (Chance(rng, s.p_drop)) {
    depth.setTo(0);
    return;
  }
  const double scale = Uniform(rng, s.min_scale, s.max_scale);
  const double shift = Uniform(rng, -s.max_shift, s.max_shift);
  const double gamma = Uniform(rng, s.min_gamma, s.max_gamma);
  const double blur = Uniform(rng, 0, s.max_blur) * depth.cols;
  cv::Mat d;
  cv::max(depth, 0, d);
  cv::pow(d, gamma, d);
  d = d * scale + shift;
  if (blur > 0.3) cv::GaussianBlur(d, d, cv::Size(0, 0), blur);
  if (s.noise > 0) {
    cv::Mat noise(d.size(), CV_32F);
    std::normal_distribution<float> normal(0.0f, float(s.noise));
    for (float* p = noise.ptr<float>(); p != noise.ptr<float>() + noise.total(); ++p)
      *p = normal(rng);
    d += noise;
  }
  // Positive inside the liver (a depth estimate has no holes there), nothing outside.
  cv::max(d, 1e-3, d);
  depth.setTo(0);
  d.copyTo(depth, mask);
}

}  // namespace lapreg
