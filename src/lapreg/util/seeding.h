// Seeds for independent random streams derived from one run seed, so that a result does not
// depend on threads, batch order or where a run was resumed.
#pragma once

#include <cstdint>

namespace lapreg {

/// SplitMix64's finaliser: a well-mixed 64-bit value from any input.
inline uint64_t SplitMix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

/// The seed of stream `index` (a candidate, a step) of the run seeded `seed`.
inline uint64_t StreamSeed(uint64_t seed, uint64_t index) {
  return SplitMix64(seed ^ SplitMix64(index));
}

}  // namespace lapreg
