// Loads and stores of GCC's generic vectors (vector_size) at any address: through memcpy, so
// that neither alignment nor the element type's aliasing is assumed. Always inlined, so that
// each per-instruction-set clone of a caller compiles them for its own instruction set.
#pragma once

#include <cstring>

namespace lapreg {

template <class V, class T>
inline __attribute__((always_inline)) V LoadVector(const T* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

template <class V, class T>
inline __attribute__((always_inline)) void StoreVector(T* p, const V& v) {
  std::memcpy(p, &v, sizeof v);
}

}  // namespace lapreg
