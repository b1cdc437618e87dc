// The rasteriser alone on an analytic mesh, CPU and CUDA side by side: needs no patient, so it
// builds in the device kit (scripts/device-check) as well. Fragments of a level-4 icosphere
// (5,120 faces, about the 4k-face liver's count) of radius 40 mm, 64 poses at 150-250 mm that
// fill about a fifth of the image; the CUDA rows include copying the Fragments back.
//
//   build/bench/raster_bench --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

#include <random>

#include "bench/bench_main.h"
#include "lapreg/model/shapes.h"
#include "lapreg/render/rasterizer.h"
#include "lapreg/render/rasterizer_cuda.h"

namespace lapreg {
namespace {

constexpr int kBatch = 64;

std::vector<Mat4> Poses() {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> angle(-0.5, 0.5), lateral(-20, 20), depth(150, 250);
  std::vector<Mat4> poses;
  for (int i = 0; i < kBatch; ++i)
    poses.push_back(Se3Exp(
        (Vec6() << lateral(rng), lateral(rng), depth(rng), angle(rng), angle(rng), angle(rng))
            .finished()));
  return poses;
}

RasterSettings Settings(int px, int threads) {
  RasterSettings s;
  s.height = s.width = px;
  s.num_threads = threads;
  return s;
}

Intrinsics Camera(int px) {
  Intrinsics k;
  k.width = k.height = px;
  k.fx = k.fy = px * 1.2;
  k.cx = k.cy = (px - 1) / 2.0;
  return k;
}

void SetImageCounters(benchmark::State& state) {
  state.counters["images_per_s"] =
      benchmark::Counter(double(state.iterations()) * kBatch, benchmark::Counter::kIsRate);
}

// px = range(0), threads = range(1).
void BM_CpuFragments(benchmark::State& state) {
  const RasterMesh mesh = RasterMesh::From(MakeIcosphere({0, 0, 0}, 40.f, 4));
  const RasterSettings s = Settings(int(state.range(0)), int(state.range(1)));
  const Intrinsics k = Camera(s.width);
  const std::vector<Mat4> poses = Poses();
  for (auto _ : state) benchmark::DoNotOptimize(Rasterize(mesh, k, poses, s).pix_to_face.data());
  SetImageCounters(state);
}
BENCHMARK(BM_CpuFragments)
    ->ArgsProduct({{64, 128}, {1, 2}})
    ->ArgNames({"px", "threads"})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

void BM_CudaFragments(benchmark::State& state) {
  if (CudaDeviceCount() == 0) {
    state.SkipWithError("no CUDA device (or a build without CUDA)");
    return;
  }
  const RasterMesh mesh = RasterMesh::From(MakeIcosphere({0, 0, 0}, 40.f, 4));
  const RasterSettings s = Settings(int(state.range(0)), 0);
  const Intrinsics k = Camera(s.width);
  const std::vector<Mat4> poses = Poses();
  CudaRasterizer gpu(mesh, s);
  for (auto _ : state) benchmark::DoNotOptimize(gpu.Rasterize(k, poses).pix_to_face.data());
  SetImageCounters(state);
}
BENCHMARK(BM_CudaFragments)
    ->Arg(64)
    ->Arg(128)
    ->ArgName("px")
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace lapreg

int main(int argc, char** argv) { return lapreg::RunBenchmarks(argc, argv); }
