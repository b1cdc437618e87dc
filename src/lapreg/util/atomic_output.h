// Outputs that appear whole or not at all: a file or folder is written under a temporary name
// beside its destination and renamed into place by Commit(). Destruction without Commit()
// (an error, an exception) removes the temporary, so a failed command leaves nothing behind. A
// process killed outright (SIGKILL, power) cannot: the next StagedPath for the same destination
// removes the temporaries of processes that no longer run.
#pragma once

#include <filesystem>
#include <string_view>

namespace lapreg {

class StagedPath {
 public:
  enum class Kind { kFile, kDirectory };
  /// For kDirectory the temporary folder is created at once.
  StagedPath(std::filesystem::path destination, Kind kind);
  ~StagedPath();
  StagedPath(const StagedPath&) = delete;
  StagedPath& operator=(const StagedPath&) = delete;

  /// Where to write now.
  const std::filesystem::path& path() const { return temporary_; }
  const std::filesystem::path& destination() const { return destination_; }
  /// Renames the temporary onto the destination, replacing an existing one.
  void Commit();

 private:
  std::filesystem::path destination_;
  std::filesystem::path temporary_;
  Kind kind_;
  bool committed_ = false;
};

/// Writes `bytes` to `path` atomically.
void WriteFileAtomic(const std::filesystem::path& path, std::string_view bytes);
/// Reads a whole file; InputError when it is missing, not a regular file, or unreadable.
std::string ReadFileOrFail(const std::filesystem::path& path);

}  // namespace lapreg
