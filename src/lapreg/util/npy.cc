#include "lapreg/util/npy.h"

#include <cstring>
#include <limits>
#include <numeric>
#include <regex>

#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"

namespace lapreg {

std::string EncodeNpy(const std::vector<int64_t>& shape, const float* data) {
  std::string dims;
  for (size_t i = 0; i < shape.size(); ++i) dims += std::to_string(shape[i]) + ",";
  if (shape.size() > 1) dims.pop_back();  // (n,) keeps its comma, (a,b) does not
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + dims + "), }";
  // Magic (6) + version (2) + length (2) + header + '\n' must be a multiple of 64.
  const size_t unpadded = 10 + header.size() + 1;
  header += std::string((64 - unpadded % 64) % 64, ' ') + '\n';
  const int64_t count =
      std::accumulate(shape.begin(), shape.end(), int64_t{1}, std::multiplies<int64_t>());
  std::string out = std::string("\x93NUMPY\x01\x00", 8);
  out += char(header.size() & 0xff);
  out += char(header.size() >> 8);
  out += header;
  out.append(reinterpret_cast<const char*>(data), size_t(count) * sizeof(float));
  return out;
}

void WriteNpy(const std::filesystem::path& path, const std::vector<int64_t>& shape,
              const float* data) {
  WriteFileAtomic(path, EncodeNpy(shape, data));
}

NpyArray ReadNpy(const std::filesystem::path& path) {
  const std::string bytes = ReadFileOrFail(path);
  if (bytes.size() < 10 || bytes.compare(0, 6, "\x93NUMPY") != 0)
    FailInput(path, "not a NumPy .npy file");
  const int major = uint8_t(bytes[6]);
  size_t header_len, offset;
  if (major == 1) {
    header_len = uint8_t(bytes[8]) | (size_t(uint8_t(bytes[9])) << 8);
    offset = 10;
  } else if ((major == 2 || major == 3) && bytes.size() >= 12) {
    header_len = 0;
    for (int i = 0; i < 4; ++i) header_len |= size_t(uint8_t(bytes[8 + i])) << (8 * i);
    offset = 12;
  } else {
    FailInput(path, "unsupported .npy version " + std::to_string(major));
  }
  if (offset + header_len > bytes.size()) FailInput(path, "truncated .npy header");
  const std::string header = bytes.substr(offset, header_len);
  std::smatch m;
  if (!std::regex_search(header, m, std::regex("'descr':\\s*'([<>|=]?)([a-z])(\\d+)'")))
    FailInput(path, "no dtype in .npy header");
  const std::string endian = m[1], kind = m[2], digits = m[3];
  // Sizes and dimensions are bounded by the file's own length before any product is formed, so
  // that no header can overflow them or ask for more memory than the file holds.
  const int size = digits.size() == 1 ? digits[0] - '0' : 0;
  if (endian == ">") FailInput(path, "big-endian .npy arrays are not supported");
  if (std::regex_search(header, std::regex("'fortran_order':\\s*True")))
    FailInput(path, "Fortran-order .npy arrays are not supported");
  if (!std::regex_search(header, m, std::regex("'shape':\\s*\\(([^)]*)\\)")))
    FailInput(path, "no shape in .npy header");
  if (size == 0) FailInput(path, "unsupported .npy dtype " + kind + digits);
  NpyArray arr;
  const std::string dims = m[1];
  const std::regex number("\\d+");
  const size_t data_offset = offset + header_len;
  const size_t capacity = (bytes.size() - data_offset) / size;  // elements the file holds
  int64_t count = 1;
  for (std::sregex_iterator it(dims.begin(), dims.end(), number), end; it != end; ++it) {
    const std::string d = it->str();
    const int64_t dim = d.size() > 15 ? std::numeric_limits<int64_t>::max() : std::stoll(d);
    if (dim != 0 && count > int64_t(capacity) / dim)
      FailInput(path, "truncated .npy data: the shape holds more than the file");
    arr.shape.push_back(dim);
    count *= dim;
  }
  if (count > int64_t(capacity))  // a scalar (shape ()) needs one element too
    FailInput(path, "truncated .npy data: the shape holds more than the file");
  const char* p = bytes.data() + data_offset;
  arr.data.resize(count);
  auto convert = [&](auto tag) {
    using T = decltype(tag);
    for (int64_t i = 0; i < count; ++i) {
      T v;
      std::memcpy(&v, p + i * sizeof(T), sizeof(T));
      arr.data[i] = float(v);
    }
  };
  if (kind == "f" && size == 4)
    convert(float{});
  else if (kind == "f" && size == 8)
    convert(double{});
  else if (kind == "u" && size == 1)
    convert(uint8_t{});
  else if (kind == "u" && size == 2)
    convert(uint16_t{});
  else if (kind == "i" && size == 4)
    convert(int32_t{});
  else
    FailInput(path, "unsupported .npy dtype " + kind + std::to_string(size));
  return arr;
}

}  // namespace lapreg
