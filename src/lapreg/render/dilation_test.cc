#include "lapreg/render/dilation.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <random>
#include <vector>

namespace lapreg {
namespace {

TEST(DilateSquare, EqualsOpenCvsDilationForEverySizeAndRadius) {
  // Widths below, at and across the 64-bit words, radii across a word, the fewest words a row
  // and more, sparse and dense masks; the padding bits of dst start as garbage.
  std::mt19937 rng(3);
  for (const auto [H, W] : {std::pair{1, 1}, std::pair{5, 3}, std::pair{37, 45}, std::pair{9, 64},
                            std::pair{128, 128}, std::pair{20, 130}})
    for (int radius : {0, 1, 2, 3, 7, 8, 40, 70})
      for (int extra_words : {0, 1})
        for (double density : {0.002, 0.05, 0.5}) {
          cv::Mat src(H, W, CV_8U);
          std::bernoulli_distribution on(density);
          for (int i = 0; i < H * W; ++i) src.data[i] = on(rng) ? 255 : 0;
          cv::Mat expect;
          cv::dilate(src, expect,
                     cv::getStructuringElement(cv::MORPH_RECT, {2 * radius + 1, 2 * radius + 1}));
          const int stride = BitRowStride(W, radius) + extra_words;
          std::vector<uint64_t> bits(size_t(H) * stride, 0), got(bits.size(), ~uint64_t(0));
          for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x)
              if (src.at<uint8_t>(y, x)) bits[y * stride + x / 64] |= uint64_t(1) << (x % 64);
          DilateSquare(bits.data(), H, W, stride, radius, got.data());
          int wrong = 0;
          for (int y = 0; y < H; ++y)
            for (int x = 0; x < 64 * stride; ++x) {
              const bool bit = got[y * stride + x / 64] >> (x % 64) & 1;
              wrong += bit != (x < W && expect.at<uint8_t>(y, x) != 0);
            }
          EXPECT_EQ(wrong, 0) << W << "x" << H << ", radius " << radius << ", stride " << stride
                              << ", density " << density;
        }
}

}  // namespace
}  // namespace lapreg
