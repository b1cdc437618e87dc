// Helpers for lapreg's tests only.
#pragma once

#include <unistd.h>

#ifndef LAPREG_SOURCE_DIR
#error "define LAPREG_SOURCE_DIR (the checkout) to find ../shared/data"
#endif

#include <cstdlib>
#include <filesystem>
#include <optional>
#include <random>
#include <string>

namespace lapreg::testing {

/// ../shared/data beside the checkout, or $LAPREG_DATA; nullopt when absent (tests then skip).
inline std::optional<std::filesystem::path> SharedData() {
  if (const char* env = std::getenv("LAPREG_DATA"))
    if (std::filesystem::is_directory(env)) return std::filesystem::path(env);
  const std::filesystem::path p =
      std::filesystem::path(LAPREG_SOURCE_DIR) / ".." / "shared" / "data";
  if (std::filesystem::is_directory(p)) return p.lexically_normal();
  return std::nullopt;
}

#define LAPREG_REQUIRE_SHARED_DATA(var)                                                     \
  const auto var##_opt = ::lapreg::testing::SharedData();                                   \
  if (!var##_opt) GTEST_SKIP() << "../shared/data is absent (set LAPREG_DATA to run this)"; \
  const std::filesystem::path var = *var##_opt

/// A fresh folder removed at scope exit.
class TempDir {
 public:
  TempDir() {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() /
            ("lapreg-test-" + std::to_string(::getpid()) + "-" + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

}  // namespace lapreg::testing
