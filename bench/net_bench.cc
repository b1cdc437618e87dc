// Network forward cost per preset, precision, batch and thread count (no gradient), on the CPU
// and, where LibTorch and the machine have one, on a CUDA device (its rows wait for the device
// at the end of each iteration; threads do not apply):
//   Encoder      one view through the shared encoder
//   PolicyStep   one agent step with the target's encoding cached: encode the current view,
//                fuse, heads
// Precisions: fp32; bf16, autocast over float32 weights (training's); bf16_inference, the
// bfloat16 channels-last copy that registration uses (Bf16InferencePolicy), its encoder and
// fusion through oneDNN's fused convolutions where the build and the CPU have them
// (OnednnTrunk); bf16_inference_torch, the same copy through LibTorch's modules alone.
//
//   build/bench/net_bench --benchmark_counters_tabular=true
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>
#include <torch/cuda.h>

#include "bench/bench_main.h"
#include "lapreg/net/networks.h"

namespace lapreg {
namespace {

// samples_per_s, and time_per_sample (an inverted rate, printed in seconds); batch = range(0).
void SetSampleCounters(benchmark::State& state) {
  const double samples = double(state.iterations() * state.range(0));
  state.counters["samples_per_s"] = benchmark::Counter(samples, benchmark::Counter::kIsRate);
  state.counters["time_per_sample"] =
      benchmark::Counter(samples, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}

// LibTorch's thread count is process-wide (and 1 by default in this build): set it per case.
// False (the row skipped) when the device is CUDA and there is none.
bool Prepare(benchmark::State& state, const torch::Device& device) {
  at::set_num_threads(int(state.range(1)));
  if (device.is_cuda() && !torch::cuda::is_available()) {
    state.SkipWithError("no CUDA device (or LibTorch without CUDA)");
    return false;
  }
  return true;
}

enum class Precision { kFp32, kBf16, kBf16Inference, kBf16InferenceTorch };

// A lite or paper policy at `precision`, on `device`, in evaluation mode.
Policy MakePolicy(const NetConfig& c, Precision precision, const torch::Device& device) {
  Policy policy(c);
  policy->eval();
  policy->bf16 = precision == Precision::kBf16;
  policy->to(device);
  if (precision == Precision::kFp32 || precision == Precision::kBf16) return policy;
  Policy copy = Bf16InferencePolicy(policy);
  if (precision == Precision::kBf16InferenceTorch) copy->trunk.reset();
  return copy;
}

torch::Tensor Observations(benchmark::State& state, const NetConfig& c,
                           const torch::Device& device) {
  return torch::rand({state.range(0), 6, c.input_size, c.input_size}).to(device);
}

// The device's queued work done, so that an iteration times its kernels and not their launch.
void Wait(const torch::Device& device) {
  if (device.is_cuda()) torch::cuda::synchronize();
}

void BM_Encoder(benchmark::State& state, const std::string& preset, Precision precision,
                const torch::Device& device) {
  if (!Prepare(state, device)) return;
  torch::NoGradGuard no_grad;
  const NetConfig c = NetConfig::Preset(preset);
  Policy policy = MakePolicy(c, precision, device);  // its encoder, as the agent computes
  const torch::Tensor obs = Observations(state, c, device);
  for (auto _ : state) {
    benchmark::DoNotOptimize(policy->Encode(obs).data_ptr());
    Wait(device);
  }
  SetSampleCounters(state);
}

void BM_PolicyStep(benchmark::State& state, const std::string& preset, Precision precision,
                   const torch::Device& device) {
  if (!Prepare(state, device)) return;
  torch::NoGradGuard no_grad;
  const NetConfig c = NetConfig::Preset(preset);
  Policy policy = MakePolicy(c, precision, device);
  const torch::Tensor obs = Observations(state, c, device);
  const torch::Tensor target_enc = policy->Encode(obs);  // once per episode
  for (auto _ : state) {
    const PolicyOutput out = policy(policy->Encode(obs), target_enc);
    benchmark::DoNotOptimize(out.logits.data_ptr());
    Wait(device);
  }
  SetSampleCounters(state);
}

#define LAPREG_NET_BENCH(fn, preset, precision, p)                                          \
  BENCHMARK_CAPTURE(fn, preset##_##precision, std::string(#preset), p, torch::kCPU)         \
      ->ArgsProduct({{1, 64}, {1, 2}})                                                      \
      ->ArgNames({"batch", "threads"})                                                      \
      ->UseRealTime()                                                                       \
      ->Unit(benchmark::kMillisecond);                                                      \
  BENCHMARK_CAPTURE(fn, preset##_##precision##_cuda, std::string(#preset), p, torch::kCUDA) \
      ->ArgsProduct({{1, 64, 1024}, {1}})                                                   \
      ->ArgNames({"batch", "threads"})                                                      \
      ->UseRealTime()                                                                       \
      ->Unit(benchmark::kMillisecond);

#define LAPREG_NET_BENCH_PRECISIONS(fn, preset)                           \
  LAPREG_NET_BENCH(fn, preset, fp32, Precision::kFp32)                    \
  LAPREG_NET_BENCH(fn, preset, bf16, Precision::kBf16)                    \
  LAPREG_NET_BENCH(fn, preset, bf16_inference, Precision::kBf16Inference) \
  LAPREG_NET_BENCH(fn, preset, bf16_inference_torch, Precision::kBf16InferenceTorch)

LAPREG_NET_BENCH_PRECISIONS(BM_Encoder, lite)
LAPREG_NET_BENCH_PRECISIONS(BM_Encoder, paper)
LAPREG_NET_BENCH_PRECISIONS(BM_PolicyStep, lite)
LAPREG_NET_BENCH_PRECISIONS(BM_PolicyStep, paper)

}  // namespace
}  // namespace lapreg

int main(int argc, char** argv) { return lapreg::RunBenchmarks(argc, argv); }
