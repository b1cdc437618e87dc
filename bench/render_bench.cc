// Rendering throughput: observations per second, Fragments only and full six-channel
// observation, at 128 and 64 px, on 1 and 2 threads, for
//   patient4  ../shared/data/patient4, all five parts (2520-vertex liver; 17k faces in all)
//   liver4k   ../shared/data/livers/obj/3Dircadb-11 with its landmark strips (3914-face liver)
//   phantom   the built-in phantom (5120-face liver), always available
// Poses: 64 per batch, perturbed around each patient's reference pose as the pose bank will be
// (rotations within +-20 degrees, translations within +-50 mm).
//
//   build/bench/render_bench --benchmark_counters_tabular=true
//
// BM_ObservationMasked_* is the full observation with a visibility mask, as renders for a real
// frame's target have (its field of view without the tool: here a tool's shaft across the lower
// right quarter of the image). BM_NormaliseDepth_liver4k times the depth channel's
// normalisation alone, per image.
//
// LAPREG_RASTER_PATH=avx2 (or any name of RasterCodePaths()) runs that rasteriser code path
// instead of the best this CPU runs, to compare them on one machine.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <map>
#include <random>

#include "bench/bench_patients.h"
#include "lapreg/render/observation.h"

namespace lapreg {
namespace {

std::vector<Mat4> Poses(const Mat4& reference, int count) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> rot(-20 * M_PI / 180, 20 * M_PI / 180), tr(-50, 50);
  std::vector<Mat4> poses;
  for (int i = 0; i < count; ++i)
    poses.push_back(
        Se3Exp((Vec6() << tr(rng), tr(rng), tr(rng), rot(rng), rot(rng), rot(rng)).finished()) *
        reference);
  return poses;
}

// The visibility mask of BM_ObservationMasked_*: 0 on a band a sixth of the image wide from the
// bottom right corner towards the centre, 1 elsewhere.
std::vector<uint8_t> ToolMask(int size) {
  std::vector<uint8_t> visible(size_t(size) * size, 1);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x)
      if (x + y > size && std::abs(x - y) < size / 12) visible[size_t(y) * size + x] = 0;
  return visible;
}

enum class Output { kFragments, kObservation, kMaskedObservation };

void Run(benchmark::State& state, const std::string& name, Output output) {
  const Patient* patient = GetPatient(name);
  if (!patient) {
    state.SkipWithError("../shared/data is absent");
    return;
  }
  ObservationSettings s;
  s.raster.height = s.raster.width = int(state.range(0));
  s.raster.num_threads = int(state.range(1));
  if (const char* path = std::getenv("LAPREG_RASTER_PATH")) ForceRasterCodePath(path);
  const Renderer renderer(*patient, s);
  const std::vector<Mat4> poses = Poses(*patient->reference_pose, 64);
  std::vector<float> obs(poses.size() * kNumChannels * s.raster.height * s.raster.width);
  const std::vector<uint8_t> visible = ToolMask(s.raster.height);
  for (auto _ : state) {
    if (output != Output::kFragments) {
      renderer.Observe(poses, obs.data(),
                       output == Output::kMaskedObservation ? visible.data() : nullptr);
      benchmark::DoNotOptimize(obs.data());
    } else {
      Fragments f = renderer.Rasterize(poses);
      benchmark::DoNotOptimize(f.pix_to_face.data());
    }
  }
  state.counters["obs_per_s"] =
      benchmark::Counter(double(state.iterations()) * poses.size(), benchmark::Counter::kIsRate);
  state.counters["faces"] = double(renderer.mesh().num_faces());
}

void Args(benchmark::internal::Benchmark* b) {
  for (int size : {128, 64})
    for (int threads : {1, 2}) b->Args({size, threads});
  b->ArgNames({"px", "threads"})->UseRealTime()->Unit(benchmark::kMillisecond);
}

#define LAPREG_RENDER_BENCH(patient)                                                             \
  void BM_Fragments_##patient(benchmark::State& s) { Run(s, #patient, Output::kFragments); }     \
  void BM_Observation_##patient(benchmark::State& s) { Run(s, #patient, Output::kObservation); } \
  void BM_ObservationMasked_##patient(benchmark::State& s) {                                     \
    Run(s, #patient, Output::kMaskedObservation);                                                \
  }                                                                                              \
  BENCHMARK(BM_Fragments_##patient)->Apply(Args);                                                \
  BENCHMARK(BM_Observation_##patient)->Apply(Args);                                              \
  BENCHMARK(BM_ObservationMasked_##patient)->Apply(Args);

// The depth channel's normalisation alone (its 95th percentile), on the planes of the same
// poses at 128 px: the one stage of an observation whose cost depends on the data.
void BM_NormaliseDepth_liver4k(benchmark::State& state) {
  const Patient* patient = GetPatient("liver4k");
  if (!patient) {
    state.SkipWithError("../shared/data is absent");
    return;
  }
  const ObservationSettings s = ObservationSettings::Square(128);
  const Renderer renderer(*patient, s);
  const std::vector<Mat4> poses = Poses(*patient->reference_pose, 64);
  const int npix = s.raster.height * s.raster.width;
  // Channel 4 before its normalisation: 1/z on the liver mask, zero elsewhere.
  const Fragments f = renderer.Rasterize(poses);
  std::vector<float> planes(f.pix_to_face.size());
  for (size_t i = 0; i < planes.size(); ++i)
    planes[i] = f.pix_to_face[i] >= 0 ? 1.0f / f.zbuf[i] : 0.0f;
  std::vector<float> depth(npix);
  size_t b = 0;
  for (auto _ : state) {
    std::copy_n(planes.begin() + b * npix, npix, depth.begin());
    NormaliseDepth(depth.data(), npix, nullptr, s);
    benchmark::DoNotOptimize(depth.data());
    b = (b + 1) % poses.size();
  }
  state.counters["per_s"] =
      benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_NormaliseDepth_liver4k)->Unit(benchmark::kMicrosecond);

LAPREG_RENDER_BENCH(patient4)
LAPREG_RENDER_BENCH(liver4k)
LAPREG_RENDER_BENCH(phantom)

}  // namespace
}  // namespace lapreg

LAPREG_BENCH_MAIN()
