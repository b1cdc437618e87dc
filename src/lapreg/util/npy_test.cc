#include "lapreg/util/npy.h"

#include <gtest/gtest.h>

#include <fstream>

#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

// A version-1.0 .npy file with the header dictionary given, then `data_bytes` zero bytes.
std::string NpyBytes(const std::string& dict, size_t data_bytes) {
  std::string header = dict;
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::string out = "\x93NUMPY\x01";
  out += '\0';
  out += char(header.size() & 0xff);
  out += char(header.size() >> 8);
  return out + header + std::string(data_bytes, '\0');
}

TEST(Npy, RoundTripsAndRefusesShapesTheFileDoesNotHold) {
  testing::TempDir tmp;
  const std::vector<float> v = {1, 2, 3, 4, 5, 6};
  WriteNpy(tmp / "a.npy", {2, 3}, v.data());
  const NpyArray a = ReadNpy(tmp / "a.npy");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.data, v);
  const std::pair<std::string, std::string> cases[] = {
      // Products that wrap around 64 bits, or ask for more than the 24 bytes the file holds.
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296, 16), }",
       "truncated .npy data: the shape holds more than the file"},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999999, ), }",
       "truncated .npy data: the shape holds more than the file"},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (7, ), }",
       "truncated .npy data: the shape holds more than the file"},
      // A scalar of 8 bytes in a file of 24 fits; with no data it does not (below).
      {"{'descr': '<f8', 'fortran_order': False, 'shape': (4, ), }",
       "truncated .npy data: the shape holds more than the file"},
      {"{'descr': '<f99999999999', 'fortran_order': False, 'shape': (2, ), }",
       "unsupported .npy dtype f99999999999"},
      {"{'descr': '<c8', 'fortran_order': False, 'shape': (2, ), }", "unsupported .npy dtype c8"},
  };
  const std::string scalar = NpyBytes("{'descr': '<f4', 'fortran_order': False, 'shape': (), }", 0);
  std::ofstream(tmp / "s.npy", std::ios::binary).write(scalar.data(), scalar.size());
  testing::ExpectInputError([&] { ReadNpy(tmp / "s.npy"); }, "s.npy: truncated .npy data");
  for (const auto& [dict, problem] : cases) {
    const std::string bytes = NpyBytes(dict, 24);
    std::ofstream(tmp / "b.npy", std::ios::binary).write(bytes.data(), bytes.size());
    testing::ExpectInputError([&] { ReadNpy(tmp / "b.npy"); }, "b.npy: " + problem);
  }
}

}  // namespace
}  // namespace lapreg
