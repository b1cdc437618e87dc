// Patients for the benchmarks, made once through the CLI (the same path as a user's):
//   patient4  ../shared/data/patient4, all five parts
//   liver4k   ../shared/data/livers/obj/3Dircadb-11 with its landmark strips (3914-face liver)
//   phantom   the built-in phantom, always available
#pragma once

#include <benchmark/benchmark.h>
#include <unistd.h>

#include <map>
#include <memory>

#include "bench/bench_main.h"
#include "lapreg/cli/commands.h"
#include "lapreg/util/testing.h"

namespace lapreg {

namespace fs = std::filesystem;

inline const fs::path& Scratch() {
  static const fs::path dir =
      fs::temp_directory_path() / ("lapreg-bench-" + std::to_string(::getpid()));
  return dir;
}

/// The named patient, or null when ../shared/data is absent.
inline const Patient* GetPatient(const std::string& name) {
  static std::map<std::string, std::unique_ptr<Patient>> cache;
  auto it = cache.find(name);
  if (it != cache.end()) return it->second.get();
  const fs::path out = Scratch() / name;
  const auto data = testing::SharedData();
  int rc = 2;
  if (name == "phantom") {
    rc = RunCli({"lapreg", "phantom", "--out", out.string()});
  } else if (name == "patient4" && data) {
    const fs::path P = *data / "patient4";
    rc = RunCli({"lapreg", "init-patient", "--liver", (P / "model/liver.ply").string(),
                 "--ligament", (P / "model/ligament.vtk").string(), "--ridge-right",
                 (P / "model/right_ridge.vtk").string(), "--ridge-left",
                 (P / "model/left_ridge.vtk").string(), "--part",
                 "bottom=" + (P / "model/bottom.vtk").string(), "--intrinsics",
                 (P / "intrinsics.txt").string(), "--image-size", "1920x1080", "--out",
                 out.string()});
  } else if (name == "liver4k" && data) {
    const fs::path L = *data / "livers";
    rc = RunCli({"lapreg", "import-labelled", "--obj", (L / "obj/3Dircadb-11.obj").string(),
                 "--edges", (L / "edges/3Dircadb-11.edges").string(), "--seg",
                 (L / "seg/3Dircadb-11.eseg").string(), "--out", out.string()});
  }
  cache[name] = rc == 0 ? std::make_unique<Patient>(LoadPatient(out)) : nullptr;
  return cache[name].get();
}

}  // namespace lapreg

// main() that removes the scratch patients afterwards.
#define LAPREG_BENCH_MAIN()                               \
  int main(int argc, char** argv) {                       \
    const int status = lapreg::RunBenchmarks(argc, argv); \
    std::error_code ec;                                   \
    std::filesystem::remove_all(lapreg::Scratch(), ec);   \
    return status;                                        \
  }
