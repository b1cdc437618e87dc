#include "lapreg/render/dilation.h"

#include <algorithm>
#include <cstring>
#include <utility>
#include <vector>

#include "lapreg/util/pixel_loops.h"

namespace lapreg {

namespace {

// out[k] = in[k] | (the bits of `in` from bit 64 k + shift on), for k < count: `in`, a bit
// sequence, shifted down by `shift` >= 0 bits and or-ed in. Reads in[k + shift / 64 + 1].
// (x << 1) << (63 - b) is x << (64 - b), and 0 for b = 0, without an undefined shift by 64.
LAPREG_PIXEL_LOOPS void OrShiftedDown(const uint64_t* __restrict in, size_t count, int shift,
                                      uint64_t* __restrict out) {
  const size_t q = size_t(shift) / 64;
  const int b = shift % 64;
  for (size_t k = 0; k < count; ++k)
    out[k] = in[k] | (in[k + q] >> b) | ((in[k + q + 1] << 1) << (63 - b));
}

// out[k] = in[k] | in[k + offset] for k < count: the rows' pass, whole rows of words at a time.
LAPREG_PIXEL_LOOPS void OrWithShifted(const uint64_t* __restrict in, size_t count, size_t offset,
                                      uint64_t* __restrict out) {
  for (size_t k = 0; k < count; ++k) out[k] = in[k] | in[k + offset];
}

}  // namespace

void DilateSquare(const uint64_t* src, int height, int width, int stride, int radius,
                  uint64_t* dst) {
  const int window = 2 * radius + 1;
  const size_t words = size_t(height) * stride;
  // Along the rows: the rows one after another as one bit sequence, between zero words. Bit x
  // of the window maxima is the or of bits x .. x + window - 1, by doubling (a window of 2^k
  // the or of two of 2^(k-1), any window that of the two largest powers of two at its ends);
  // the dilation's bit x is the maxima's bit x - radius. A row's windows reach `radius` bits
  // into the zeros after it (the stride leaves them) and no further: the next row's bits only
  // meet windows that start in that padding, whose bits are cleared at the end.
  const size_t lead = size_t(radius) / 64 + 1, tail = size_t(window) / 64 + 2;
  thread_local std::vector<uint64_t> seq[2], rows[2];
  for (auto& s : seq) s.assign(lead + words + tail, 0);
  std::memcpy(seq[0].data() + lead, src, words * sizeof(uint64_t));
  // The windows that start in the zeros before the first row too: the dilation's first bits.
  uint64_t* a = seq[0].data();
  uint64_t* b = seq[1].data();
  int len = 1;
  for (; 2 * len <= window; len *= 2) {
    OrShiftedDown(a, lead + words, len, b);
    std::swap(a, b);
  }
  if (len < window) {
    OrShiftedDown(a, lead + words, window - len, b);
    std::swap(a, b);
  }
  // Shifted up by `radius` bits (down by 64 lead - radius from the sequence's start), into the
  // rows' buffer between `radius` zero rows above and below.
  for (auto& r : rows) r.assign((size_t(height) + 2 * radius) * stride, 0);
  uint64_t* r0 = rows[0].data() + size_t(radius) * stride;
  const int up = 64 * int(lead) - radius;
  const size_t q = size_t(up) / 64;
  const int bit = up % 64;
  for (size_t k = 0; k < words; ++k)
    r0[k] = (a[k + q] >> bit) | ((a[k + q + 1] << 1) << (63 - bit));
  // Across the rows: the same doubling, a row of words a line.
  uint64_t* c = rows[0].data();
  uint64_t* d = rows[1].data();
  len = 1;
  for (; 2 * len <= window; len *= 2) {
    OrWithShifted(c, size_t(height + window - 1 - len) * stride, size_t(len) * stride, d);
    std::swap(c, d);
  }
  if (len < window) {
    OrWithShifted(c, size_t(height) * stride, size_t(window - len) * stride, d);
    std::swap(c, d);
  }
  // The bits at and beyond the width cleared.
  const int full = width / 64, rest = width % 64;
  for (int y = 0; y < height; ++y) {
    const uint64_t* in = c + size_t(y) * stride;
    uint64_t* out = dst + size_t(y) * stride;
    std::memcpy(out, in, size_t(full) * sizeof(uint64_t));
    for (int k = full; k < stride; ++k) out[k] = 0;
    if (rest) out[full] = in[full] & ((uint64_t(1) << rest) - 1);
  }
}

}  // namespace lapreg
