#include "lapreg/util/isolated.h"

#include <gtest/gtest.h>

#include <csignal>
#include <thread>
#include <vector>

#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

using testing::ExpectInputError;

TEST(RunIsolated, ReturnsTheChildsBytesAndLeavesTheParentAlone) {
  int touched = 0;
  const std::string bytes = RunIsolated("f.vtk", [&] {
    touched = 1;  // the child's copy
    return std::string("abc\0def", 7);
  });
  EXPECT_EQ(bytes, std::string("abc\0def", 7));
  EXPECT_EQ(touched, 0);
  // Larger than a pipe's buffer.
  EXPECT_EQ(RunIsolated("f", [] { return std::string(5 << 20, 'x'); }).size(), size_t(5) << 20);
}

TEST(RunIsolated, CrashesLimitsAndThrowsBecomeOneInputErrorNamingTheFile) {
  ExpectInputError([] { RunIsolated("a.vtk", []() -> std::string { FailInput("a.vtk", "bad"); }); },
                   "a.vtk: bad");
  ExpectInputError(
      [] {
        RunIsolated("b.stl", []() -> std::string {
          std::raise(SIGSEGV);
          return "";
        });
      },
      "b.stl: malformed: its reader crashed on it (signal 11)");
  ExpectInputError([] { RunIsolated("c.ply", []() -> std::string { std::abort(); }); },
                   "c.ply: malformed: its reader crashed on it (signal 6)");
  IsolationLimits small;
  small.memory_bytes = size_t(64) << 20;
  ExpectInputError(
      [&] {
        RunIsolated(
            "d.exr",
            [] {
              std::vector<char> big(size_t(1) << 30, 1);  // 1 GiB against a 64 MiB limit
              return std::string(1, big[12345]);
            },
            small);
      },
      "d.exr: malformed: ");
  small.seconds = 1;
  ExpectInputError(
      [&] {
        RunIsolated(
            "e.yaml",
            [] {
              std::this_thread::sleep_for(std::chrono::seconds(30));
              return std::string();
            },
            small);
      },
      "e.yaml: malformed: reading it took over 1 s");
}

}  // namespace
}  // namespace lapreg
