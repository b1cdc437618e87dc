// The readers of user files as fuzzing reaches them: each takes one file, written into a private
// folder beside the small valid files it refers to (part meshes, a liver mask), and reads it
// through lapreg's public reader, as a user's file is read. An InputError is the reader's
// expected refusal. The libFuzzer harness (fuzz_readers.cc) and the ordinary test suite
// (readers_test.cc, which replays fuzz/corpus/) share this one table.
//
// Inputs of several files are one byte string: labelled is obj NUL edges NUL eseg; frame's first
// byte picks which of the frame's files the rest is (0 contours, 1 liver mask, 2 PNG depth,
// 3 EXR depth), the others being the fixtures'.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "lapreg/model/patient.h"

namespace lapreg::fuzz {

/// A binary STL file's bytes for `mesh` (zero normals), as seeds and the truncation tests use.
std::string BinaryStl(const TriMesh& mesh);

class Readers {
 public:
  /// Makes the fixtures in `work` (created; removed by the destructor).
  explicit Readers(std::filesystem::path work);
  ~Readers();
  Readers(const Readers&) = delete;
  Readers& operator=(const Readers&) = delete;

  std::vector<std::string> Names() const;
  bool Has(const std::string& reader) const { return table_.count(reader) > 0; }
  /// Writes `input` as the reader's file and reads it; InputError when the reader refuses it.
  void Read(const std::string& reader, const std::string& input) const;
  /// Inputs made by lapreg's own writers (and VTK's, OpenCV's), each one the reader accepts.
  std::vector<std::string> Seeds(const std::string& reader) const;

 private:
  struct Entry {
    std::string file;  // the input's path in work_
    std::function<void(const std::filesystem::path&)> read;
    std::function<std::vector<std::string>()> seeds;
  };
  std::filesystem::path work_, parts_;
  Patient patient_;  // the pose banks' patient
  std::string mask_png_, contours_png_;
  std::map<std::string, Entry> table_;
};

}  // namespace lapreg::fuzz
