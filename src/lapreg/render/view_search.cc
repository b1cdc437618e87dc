#include "lapreg/render/view_search.h"

#include <cmath>

namespace lapreg {

ViewSearchResult FindReferencePose(const Patient& patient, const ViewSearchSettings& settings) {
  const Renderer renderer(patient, settings.observation);
  const std::vector<Eigen::Vector3f> liver = patient.LiverVertices();
  Vec3 centre = Vec3::Zero();
  for (const auto& v : liver) centre += v.cast<double>();
  centre /= double(liver.size());

  std::vector<Mat4> poses;
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < settings.directions; ++i) {
    const double y = 1.0 - 2.0 * (i + 0.5) / settings.directions;
    const double r = std::sqrt(1.0 - y * y);
    const Vec3 dir(r * std::cos(golden * i), y, r * std::sin(golden * i));
    double reach = 0;  // support function: how far the surface extends towards dir
    for (const auto& v : liver) reach = std::max(reach, (v.cast<double>() - centre).dot(dir));
    Vec3 up = Vec3::UnitY() - dir * dir.y();
    if (up.norm() < 1e-6) up = Vec3::UnitZ();
    up.normalize();
    const Vec3 side = dir.cross(up);
    for (double d : settings.distances_mm)
      for (int roll = 0; roll < 8; ++roll) {  // every 45 degrees
        const double a = roll * M_PI / 4;
        poses.push_back(
            LookAt(centre + dir * (reach + d), centre, std::cos(a) * up + std::sin(a) * side));
      }
  }

  const int H = renderer.height(), W = renderer.width(), npix = H * W;
  std::vector<std::array<int, 4>> counts(poses.size());
  std::vector<double> border_free(poses.size());
  std::array<int, 4> best{1, 1, 1, 1};
  constexpr int kChunk = 64;  // bounds memory: 64 observations at a time
  std::vector<float> obs(size_t(kChunk) * kNumChannels * npix);
  for (size_t start = 0; start < poses.size(); start += kChunk) {
    const std::vector<Mat4> chunk(poses.begin() + start,
                                  poses.begin() + std::min(poses.size(), start + kChunk));
    renderer.Observe(chunk, obs.data());
    for (size_t j = 0; j < chunk.size(); ++j) {
      const size_t b = start + j;
      const float* o = obs.data() + j * kNumChannels * npix;
      const int channels[4] = {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette};
      for (int s = 0; s < 4; ++s) {
        counts[b][s] = ChannelPixels(o, channels[s], npix);
        best[s] = std::max(best[s], counts[b][s]);
      }
      // Share of the liver's outline that the image border cuts off.
      int outline = 0, on_border = 0;
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const bool liver = o[kChMask * npix + y * W + x] > 0.5f;
          const bool edge = y == 0 || x == 0 || y == H - 1 || x == W - 1;
          on_border += liver && edge;
          outline += (liver && edge) || o[kChSilhouette * npix + y * W + x] > 0.5f;
        }
      const double cut = outline ? double(on_border) / outline : 1.0;
      border_free[b] = (1.0 - cut) * (1.0 - cut);
      // Laparoscopic convention: the anterior (inferior) ridge below the liver's centre.
      double ridge_y = 0, liver_y = 0;
      int ridge_n = 0, liver_n = 0;
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const int i = y * W + x;
          if (o[kChRidgeRight * npix + i] > 0.5f || o[kChRidgeLeft * npix + i] > 0.5f)
            ridge_y += y, ++ridge_n;
          if (o[kChMask * npix + i] > 0.5f) liver_y += y, ++liver_n;
        }
      if (ridge_n && liver_n && ridge_y / ridge_n < liver_y / liver_n) border_free[b] *= 0.9;
    }
  }
  ViewSearchResult result;
  result.views = int(poses.size());
  result.score = -1;
  for (size_t b = 0; b < poses.size(); ++b) {
    double worst = 1.0;
    for (int s = 0; s < 4; ++s) worst = std::min(worst, double(counts[b][s]) / best[s]);
    const double score = worst * border_free[b];
    if (score > result.score) {
      result.score = score;
      result.cam_from_model = poses[b];
      result.pixels = counts[b];
    }
  }
  return result;
}

}  // namespace lapreg
