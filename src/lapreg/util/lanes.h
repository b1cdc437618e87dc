// Eight-lane vectors in GCC's generic vector types, and the operations across their lanes that
// the rasteriser's and the observation's loops share. Always inlined (LAPREG_LANES_INLINE), so
// that each per-instruction-set clone of a caller compiles them for its own instruction set.
#pragma once

#include <cstdint>
#include <cstring>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#define LAPREG_LANES_INLINE inline __attribute__((always_inline))

namespace lapreg::lanes {

constexpr int kLanes = 8;
typedef float Floats __attribute__((vector_size(4 * kLanes)));
typedef int32_t Ints __attribute__((vector_size(4 * kLanes)));
typedef uint8_t Bytes __attribute__((vector_size(kLanes)));
// Twice as wide: AVX-512's registers, for code compiled for x86-64-v4 as a whole.
typedef float Floats16 __attribute__((vector_size(8 * kLanes)));
typedef int32_t Ints16 __attribute__((vector_size(8 * kLanes)));
typedef uint8_t Bytes16 __attribute__((vector_size(2 * kLanes)));

// The two eight-lane halves of a sixteen-lane vector, and the other way.
template <class V>
LAPREG_LANES_INLINE auto LowHalf(V v) {
  return __builtin_shufflevector(v, v, 0, 1, 2, 3, 4, 5, 6, 7);
}
template <class V>
LAPREG_LANES_INLINE auto HighHalf(V v) {
  return __builtin_shufflevector(v, v, 8, 9, 10, 11, 12, 13, 14, 15);
}
template <class V>
LAPREG_LANES_INLINE auto Joined(V lo, V hi) {
  return __builtin_shufflevector(lo, hi, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
}

// GCC's __builtin_shuffle: lanes of v (or of a then b) picked by a run-time index vector,
// indices taken modulo the lane count (twice it for two vectors). Clang has no such builtin
// (its __builtin_shufflevector takes constant indices); there, for the fuzzing and sanitizer
// builds, lane by lane.
template <class V, class I>
LAPREG_LANES_INLINE V Shuffle(V v, I index) {
#if defined(__clang__)
  constexpr int n = sizeof(V) / sizeof(v[0]);
  V out;
  for (int l = 0; l < n; ++l) out[l] = v[index[l] & (n - 1)];
  return out;
#else
  return __builtin_shuffle(v, index);
#endif
}
template <class V, class I>
LAPREG_LANES_INLINE V Shuffle(V a, V b, I index) {
#if defined(__clang__)
  constexpr int n = sizeof(V) / sizeof(a[0]);
  V out;
  for (int l = 0; l < n; ++l) {
    const int k = index[l] & (2 * n - 1);
    out[l] = k < n ? a[k] : b[k - n];
  }
  return out;
#else
  return __builtin_shuffle(a, b, index);
#endif
}

// Eight bytes in 32-bit lanes, zero-extended. Through 16-bit lanes: GCC 12 converts eight
// bytes straight to 32-bit lanes by inserting them one at a time (30 instructions on AVX2 and
// AVX-512), to 16-bit lanes and on in eight to ten.
typedef int16_t Shorts __attribute__((vector_size(2 * kLanes)));
LAPREG_LANES_INLINE Ints Widened(Bytes b) {
  return __builtin_convertvector(__builtin_convertvector(b, Shorts), Ints);
}
typedef int16_t Shorts16 __attribute__((vector_size(4 * kLanes)));
LAPREG_LANES_INLINE Ints16 Widened(Bytes16 b) {
  return __builtin_convertvector(__builtin_convertvector(b, Shorts16), Ints16);
}

// Lane order for packing the set lanes of an 8-bit mask first: four bits a lane.
struct PackTable {
  uint32_t order[256];
  constexpr PackTable() : order() {
    for (int m = 0; m < 256; ++m) {
      uint32_t o = 0;
      int n = 0;
      for (int l = 0; l < kLanes; ++l)
        if (m >> l & 1) o |= uint32_t(l) << (4 * n++);
      order[m] = o;
    }
  }
};
inline constexpr PackTable kPack;

// op(op(v[0], v[1]), ...) over the eight lanes, in three vector steps (op associative and
// commutative).
template <class Op>
LAPREG_LANES_INLINE int32_t AcrossLanes(Ints v, Op op) {
  v = op(v, Shuffle(v, Ints{4, 5, 6, 7, 0, 1, 2, 3}));
  v = op(v, Shuffle(v, Ints{2, 3, 0, 1, 6, 7, 4, 5}));
  v = op(v, Shuffle(v, Ints{1, 0, 3, 2, 5, 4, 7, 6}));
  return v[0];
}

template <class Op>
LAPREG_LANES_INLINE int32_t AcrossLanes(Ints16 v, Op op) {
  return AcrossLanes(op(LowHalf(v), HighHalf(v)), op);
}

// Bit l set where lane l of `keep` (all ones or zero) is set.
LAPREG_LANES_INLINE int LaneBits(Ints keep) {
  const Ints lane_bit = {1, 2, 4, 8, 16, 32, 64, 128};
  return AcrossLanes(keep & lane_bit, [](Ints a, Ints b) { return a | b; });
}

// The other way: lane l of I all ones where bit l of `bits` is set, zero elsewhere. (Sixteen
// lanes only in code compiled for AVX-512, below.)
template <class I = Ints>
LAPREG_LANES_INLINE I BitLanes(int bits) {
  if constexpr (sizeof(I) == sizeof(Ints)) {
    const Ints lane_bit = {1, 2, 4, 8, 16, 32, 64, 128};
    return ((Ints{} + bits) & lane_bit) != 0;
  } else {
#if defined(__AVX512F__) && defined(__AVX512DQ__)
    return I(_mm512_movm_epi32(__mmask16(bits)));
#else
    static_assert(sizeof(I) == sizeof(Ints), "sixteen lanes need AVX-512 compiled in");
#endif
  }
}

// The shuffle that moves the lanes whose bits are set in `mask` (LaneBits) to the front, in
// order.
LAPREG_LANES_INLINE Ints PackOrderOf(int mask) {
  const Ints nibble_shift = {0, 4, 8, 12, 16, 20, 24, 28};
  return ((Ints{} + int32_t(kPack.order[mask])) >> nibble_shift) & 7;
}

// The same for the lanes of `keep` (all ones or zero), and how many they are.
LAPREG_LANES_INLINE Ints PackOrder(Ints keep, int* count) {
  const int mask = LaneBits(keep);
  *count = __builtin_popcount(mask);
  return PackOrderOf(mask);
}

// The lanes of v whose bits are set in `mask` (LaneBits), stored in order at out + *m (room for
// a vector of v); *m counts them.
LAPREG_LANES_INLINE void PackInto(Floats v, int mask, float* out, int* m) {
  const Floats packed = Shuffle(v, PackOrderOf(mask));
  std::memcpy(out + *m, &packed, sizeof packed);
  *m += __builtin_popcount(mask);
}

#if defined(__AVX512F__) && defined(__AVX512DQ__)
// Sixteen lanes, in code compiled for AVX-512 as a whole: the lanes' bits in a mask register in
// one instruction (an eight-lane LaneBits is eight), and the packing by AVX-512's compression.
LAPREG_LANES_INLINE int LaneBits(Ints16 keep) { return _mm512_movepi32_mask(__m512i(keep)); }
LAPREG_LANES_INLINE void PackInto(Floats16 v, int mask, float* out, int* m) {
  const Floats16 packed = Floats16(_mm512_maskz_compress_ps(__mmask16(mask), __m512(v)));
  std::memcpy(out + *m, &packed, sizeof packed);
  *m += __builtin_popcount(mask);
}
#endif

}  // namespace lapreg::lanes
