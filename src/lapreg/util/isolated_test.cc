#include "lapreg/util/isolated.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <stdexcept>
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

TEST(IsolatedDecoder, OneChildServesEveryCallUntilACallEndsIt) {
  // The child answers with its process id and the request: one child for many calls.
  IsolatedDecoder decoder([](const std::string& request) {
    if (request == "crash") std::raise(SIGSEGV);
    if (request == "bad") FailInput("x.png", "bad");
    if (request == "throw") throw std::runtime_error("decoder's own");
    return std::to_string(::getpid()) + " " + request;
  });
  auto pid_of = [](const std::string& answer) { return answer.substr(0, answer.find(' ')); };
  const std::string first = decoder.Run("a.png", "one");
  EXPECT_EQ(first.substr(first.find(' ')), " one");
  EXPECT_NE(pid_of(first), std::to_string(::getpid()));
  for (int k = 0; k < 20; ++k)
    EXPECT_EQ(decoder.Run("a.png", std::to_string(k)), pid_of(first) + " " + std::to_string(k));
  // Larger than a socket's buffer, both ways.
  EXPECT_EQ(decoder.Run("a.png", std::string(3 << 20, 'x')).size(),
            pid_of(first).size() + 1 + (size_t(3) << 20));
  // A crash names the file of its call, and the next call gets a fresh child.
  ExpectInputError([&] { decoder.Run("b.png", "crash"); },
                   "b.png: malformed: its reader crashed on it (signal 11)");
  const std::string after_crash = decoder.Run("a.png", "two");
  EXPECT_NE(pid_of(after_crash), pid_of(first));
  // An InputError (lapreg's own refusal) keeps its message and the child; another exception
  // names the file, and a fresh child serves the next call.
  ExpectInputError([&] { decoder.Run("x.png", "bad"); }, "x.png: bad");
  EXPECT_EQ(pid_of(decoder.Run("a.png", "three")), pid_of(after_crash));
  ExpectInputError([&] { decoder.Run("y.png", "throw"); }, "y.png: malformed: decoder's own");
  EXPECT_NE(pid_of(decoder.Run("a.png", "four")), pid_of(after_crash));
  // Calls from several threads take turns.
  std::vector<std::thread> threads;
  std::vector<std::string> answers(4);
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] { answers[t] = decoder.Run("a.png", "t" + std::to_string(t)); });
  for (auto& t : threads) t.join();
  for (int t = 0; t < 4; ++t)
    EXPECT_EQ(answers[t].substr(answers[t].find(' ')), " t" + std::to_string(t));
}

TEST(IsolatedDecoder, EachCallHasTheTimeLimitAndAHangEndsOnlyThatCall) {
  IsolationLimits limits;
  limits.seconds = 1;
  IsolatedDecoder decoder(
      [](const std::string& request) {
        // Calls of 0.6 s each: only the time of one call counts against the limit.
        std::this_thread::sleep_for(std::chrono::milliseconds(request == "hang" ? 30000 : 600));
        return request;
      },
      limits);
  EXPECT_EQ(decoder.Run("f.png", "a"), "a");
  EXPECT_EQ(decoder.Run("f.png", "b"), "b");
  ExpectInputError([&] { decoder.Run("g.png", "hang"); },
                   "g.png: malformed: reading it took over 1 s");
  EXPECT_EQ(decoder.Run("f.png", "c"), "c");
}

}  // namespace
}  // namespace lapreg
