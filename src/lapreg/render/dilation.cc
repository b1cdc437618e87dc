#include "lapreg/render/dilation.h"

#include <algorithm>
#include <cstring>
#include <vector>

#include "lapreg/util/pixel_loops.h"

namespace lapreg {

namespace {

// out[j] = max(in[j], in[j + offset]) for j < count: the loop the passes below are made of,
// between two buffers, so that it vectorises whatever the offset.
LAPREG_PIXEL_LOOPS void MaxWithShifted(const uint8_t* __restrict in, size_t count, size_t offset,
                                       uint8_t* __restrict out) {
  for (size_t j = 0; j < count; ++j) out[j] = std::max(in[j], in[j + offset]);
}

// Window maxima by doubling: of the n + window - 1 lines of `unit` bytes in a, line i becomes
// the maximum of lines i .. i + window - 1, for i < n, in a or b (returned; the other is
// overwritten). A window of 2^k lines is the maximum of two of 2^(k-1), and any window the
// maximum of the two largest power-of-two windows at its ends, which overlap: log2(window) + 1
// passes instead of window - 1.
uint8_t* WindowMaxima(uint8_t* a, uint8_t* b, int n, int window, size_t unit) {
  int len = 1;
  for (; 2 * len <= window; len *= 2) {
    MaxWithShifted(a, size_t(n + window - 1 - len) * unit, len * unit, b);
    std::swap(a, b);
  }
  if (len < window) {
    MaxWithShifted(a, size_t(n) * unit, (window - len) * unit, b);
    std::swap(a, b);
  }
  return a;
}

}  // namespace

void DilateSquare(const uint8_t* src, int height, int width, int radius, uint8_t* dst) {
  const int window = 2 * radius + 1;
  const size_t padded_width = size_t(width) + 2 * radius;
  // The rows, each between radius zeros on either side (zero is no-one's maximum), one after
  // the other: one sequence for the row pass, whose windows cross into the next row only where
  // they start in the padding, which is dropped. Then the columns, between radius zero rows
  // above and below.
  thread_local std::vector<uint8_t> rows[2], columns[2];
  for (auto& r : rows) r.resize(height * padded_width);
  for (auto& c : columns) c.resize((size_t(height) + 2 * radius) * width);
  for (int y = 0; y < height; ++y) {
    uint8_t* row = rows[0].data() + y * padded_width;
    std::fill(row, row + radius, 0);
    std::memcpy(row + radius, src + size_t(y) * width, width);
    std::fill(row + radius + width, row + padded_width, 0);
  }
  const uint8_t* row_maxima = WindowMaxima(rows[0].data(), rows[1].data(),
                                           int(height * padded_width) - 2 * radius, window, 1);
  uint8_t* column = columns[0].data();
  std::fill(column, column + size_t(radius) * width, 0);
  for (int y = 0; y < height; ++y)
    std::memcpy(column + size_t(y + radius) * width, row_maxima + y * padded_width, width);
  std::fill(column + size_t(height + radius) * width, column + columns[0].size(), 0);
  std::memcpy(dst, WindowMaxima(column, columns[1].data(), height, window, width),
              size_t(height) * width);
}

}  // namespace lapreg
