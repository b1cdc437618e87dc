#include "lapreg/render/annotation_style.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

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

namespace {

// Zhang and Suen's thinning (CACM 27(3), 1984), as cv::ximgproc::thinning computes it, but visiting
// only the set pixels: ximgproc passes over every pixel of the image twice an iteration, which at
// 1080p made the measures of a frame (eval-frames, track) cost more than its registration. Each
// sub-iteration clears, all at once, the set pixels P1 (never on the image's border) with
//   2 <= B <= 6       B: set neighbours among P2..P9 (N, NE, E, SE, S, SW, W, NW)
//   A == 1            A: 0 -> 1 transitions around P2, P3, ..., P9, P2
//   first:  P2 P4 P6 == 0 and P4 P6 P8 == 0;  second:  P2 P4 P8 == 0 and P2 P6 P8 == 0
// until an iteration clears none. 0/255 bytes out.
cv::Mat ZhangSuenThinning(const cv::Mat& binary) {
  const int H = binary.rows, W = binary.cols;
  cv::Mat img = (binary > 0) / 255;
  uint8_t* p = img.data;
  std::vector<int> set;  // interior set pixels still set
  for (int y = 1; y < H - 1; ++y)
    for (int x = 1; x < W - 1; ++x)
      if (p[y * W + x]) set.push_back(y * W + x);
  const int offsets[8] = {-W, -W + 1, 1, W + 1, W, W - 1, -1, -W - 1};  // P2..P9
  std::vector<int> cleared;
  for (bool changed = true; changed;) {
    changed = false;
    for (int sub = 0; sub < 2; ++sub) {
      cleared.clear();
      for (const int i : set) {
        int n[8], b = 0, a = 0;
        for (int k = 0; k < 8; ++k) b += n[k] = p[i + offsets[k]];
        if (b < 2 || b > 6) continue;
        for (int k = 0; k < 8; ++k) a += !n[k] && n[(k + 1) % 8];
        if (a != 1) continue;
        // n[0] = P2, n[2] = P4, n[4] = P6, n[6] = P8.
        const bool m1 = sub == 0 ? n[0] && n[2] && n[4] : n[0] && n[2] && n[6];
        const bool m2 = sub == 0 ? n[2] && n[4] && n[6] : n[0] && n[4] && n[6];
        if (!m1 && !m2) cleared.push_back(i);
      }
      for (const int i : cleared) p[i] = 0;
      if (!cleared.empty()) {
        changed = true;
        set.erase(std::remove_if(set.begin(), set.end(), [&](int i) { return !p[i]; }), set.end());
      }
    }
  }
  return img * 255;
}

}  // namespace

cv::Mat CentreLine(const cv::Mat& on) {
  const cv::Mat line = ZhangSuenThinning(on);
  return cv::countNonZero(line) ? line : on > 0;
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
