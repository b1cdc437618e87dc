#include "lapreg/util/atomic_output.h"

#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <fstream>
#include <random>
#include <sstream>
#include <vector>

#include "lapreg/util/errors.h"

namespace fs = std::filesystem;

namespace lapreg {
namespace {
// "<stem>.tmp-<pid>-<n><extension>": a temporary of `destination` whose process is gone.
bool IsStaleTemporary(const fs::path& entry, const fs::path& destination) {
  const std::string name = entry.filename().string(), ext = destination.extension().string();
  const std::string prefix = destination.stem().string() + ".tmp-";
  if (name.size() <= prefix.size() + ext.size() || name.compare(0, prefix.size(), prefix) != 0 ||
      name.compare(name.size() - ext.size(), ext.size(), ext) != 0)
    return false;
  const std::string middle =
      name.substr(prefix.size(), name.size() - prefix.size() - ext.size());  // "<pid>-<n>"
  const size_t dash = middle.find('-');
  if (dash == 0 || dash == std::string::npos || dash > 9 || middle.size() - dash - 1 == 0 ||
      middle.find_first_not_of("0123456789-") != std::string::npos ||
      middle.find('-', dash + 1) != std::string::npos)
    return false;
  const pid_t pid = pid_t(std::stol(middle.substr(0, dash)));
  return ::kill(pid, 0) != 0 && errno == ESRCH;
}

void RemoveStaleTemporaries(const fs::path& destination) {
  const fs::path parent = destination.has_parent_path() ? destination.parent_path() : ".";
  std::error_code ec;
  std::vector<fs::path> stale;
  for (fs::directory_iterator it(parent, ec), end; !ec && it != end; it.increment(ec))
    if (IsStaleTemporary(it->path(), destination)) stale.push_back(it->path());
  for (const fs::path& p : stale) fs::remove_all(p, ec);
}

fs::path TemporarySibling(const fs::path& destination) {
  std::random_device rd;  // only names a temporary; no result depends on it
  const fs::path parent = destination.has_parent_path() ? destination.parent_path() : ".";
  // The extension stays last: writers such as cv::imwrite choose the format by it.
  return parent / (destination.stem().string() + ".tmp-" + std::to_string(::getpid()) + "-" +
                   std::to_string(rd() % 1000000) + destination.extension().string());
}
}  // namespace

StagedPath::StagedPath(fs::path destination, Kind kind)
    : destination_(std::move(destination)), kind_(kind) {
  const fs::path parent = destination_.has_parent_path() ? destination_.parent_path() : ".";
  std::error_code ec;
  if (!fs::is_directory(parent, ec)) {
    fs::create_directories(parent, ec);
    if (ec) FailInput(destination_, "cannot create parent folder: " + ec.message());
  }
  RemoveStaleTemporaries(destination_);
  temporary_ = TemporarySibling(destination_);
  if (kind_ == Kind::kDirectory) {
    fs::create_directory(temporary_, ec);
    if (ec) FailInput(destination_, "cannot create output folder: " + ec.message());
  }
}

StagedPath::~StagedPath() {
  if (committed_) return;
  std::error_code ec;
  fs::remove_all(temporary_, ec);
}

void StagedPath::Commit() {
  std::error_code ec;
  if (kind_ == Kind::kDirectory && fs::exists(destination_, ec)) {
    // rename() cannot replace a non-empty folder: move the old one aside first.
    const fs::path old = TemporarySibling(destination_);
    fs::rename(destination_, old, ec);
    if (ec) FailInput(destination_, "cannot replace existing output: " + ec.message());
    fs::rename(temporary_, destination_, ec);
    if (ec) {
      fs::rename(old, destination_);
      FailInput(destination_, "cannot write output: " + ec.message());
    }
    fs::remove_all(old, ec);
  } else {
    fs::rename(temporary_, destination_, ec);
    if (ec) FailInput(destination_, "cannot write output: " + ec.message());
  }
  committed_ = true;
}

void WriteFileAtomic(const fs::path& path, std::string_view bytes) {
  StagedPath staged(path, StagedPath::Kind::kFile);
  {
    std::ofstream out(staged.path(), std::ios::binary);
    out.write(bytes.data(), std::streamsize(bytes.size()));
    out.flush();
    if (!out) FailInput(path, "cannot write file");
  }
  staged.Commit();
}

std::string ReadFileOrFail(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) FailInput(path, "no such file");
  if (fs::is_directory(path, ec)) FailInput(path, "is a folder, expected a file");
  // A FIFO or a device (/dev/zero, /dev/stdin) would block or never end.
  if (!fs::is_regular_file(path, ec)) FailInput(path, "not a regular file");
  std::ifstream in(path, std::ios::binary);
  if (!in) FailInput(path, "cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) FailInput(path, "cannot read file");
  return ss.str();
}

}  // namespace lapreg
