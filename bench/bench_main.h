// main() of every benchmark: memory kept as the lapreg command keeps it (util/allocator.h).
#pragma once

#include <benchmark/benchmark.h>

#include "lapreg/util/allocator.h"

namespace lapreg {

/// Runs the registered benchmarks; returns main's exit status.
inline int RunBenchmarks(int argc, char** argv) {
  KeepFreedMemoryInHeap();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}

}  // namespace lapreg
