// NumPy .npy files (format version 1.0, little-endian, C order) for float32 arrays, the format
// in which lapreg writes observations and reads depth maps.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace lapreg {

struct NpyArray {
  std::vector<int64_t> shape;
  std::vector<float> data;  // C order, converted to float32 on read
};

/// Serialises a float32 array; `data.size()` must equal the product of `shape`.
std::string EncodeNpy(const std::vector<int64_t>& shape, const float* data);
/// Writes atomically.
void WriteNpy(const std::filesystem::path& path, const std::vector<int64_t>& shape,
              const float* data);
/// Reads float32/float64/uint8/uint16/int32 arrays in C order; InputError otherwise.
NpyArray ReadNpy(const std::filesystem::path& path);

}  // namespace lapreg
