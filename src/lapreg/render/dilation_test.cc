#include "lapreg/render/dilation.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>
#include <random>

namespace lapreg {
namespace {

TEST(DilateSquare, EqualsOpenCvsDilationForEverySizeAndRadius) {
  std::mt19937 rng(3);
  for (const auto [H, W] :
       {std::pair{1, 1}, std::pair{5, 3}, std::pair{37, 45}, std::pair{128, 128}})
    for (int radius : {0, 1, 2, 3, 7, 8, 40})
      for (double density : {0.002, 0.05, 0.5}) {
        cv::Mat src(H, W, CV_8U);
        std::bernoulli_distribution on(density);
        std::uniform_int_distribution<int> value(1, 255);
        for (int i = 0; i < H * W; ++i) src.data[i] = on(rng) ? uint8_t(value(rng)) : 0;
        cv::Mat expect;
        cv::dilate(src, expect,
                   cv::getStructuringElement(cv::MORPH_RECT, {2 * radius + 1, 2 * radius + 1}));
        cv::Mat got(H, W, CV_8U, cv::Scalar(7));
        DilateSquare(src.data, H, W, radius, got.data);
        EXPECT_EQ(cv::countNonZero(got != expect), 0)
            << W << "x" << H << ", radius " << radius << ", density " << density;
      }
}

}  // namespace
}  // namespace lapreg
