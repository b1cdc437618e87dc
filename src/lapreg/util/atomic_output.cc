#include "lapreg/util/atomic_output.h"

#include <unistd.h>

#include <fstream>
#include <random>
#include <sstream>

#include "lapreg/util/errors.h"

namespace fs = std::filesystem;

namespace lapreg {
namespace {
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
  std::ifstream in(path, std::ios::binary);
  if (!in) FailInput(path, "cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) FailInput(path, "cannot read file");
  return ss.str();
}

}  // namespace lapreg
