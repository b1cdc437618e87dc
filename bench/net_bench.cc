// Network forward cost per preset, precision, batch and thread count (no gradient), on the CPU
// and, where LibTorch and the machine have one, on a CUDA device (its rows wait for the device
// at the end of each iteration; threads do not apply):
//   Encoder      one view through the shared encoder
//   PolicyStep   one agent step with the target's encoding cached: encode the current view,
//                fuse, heads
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

torch::Tensor Observations(benchmark::State& state, const NetConfig& c,
                           const torch::Device& device) {
  return torch::rand({state.range(0), 6, c.input_size, c.input_size}).to(device);
}

// The device's queued work done, so that an iteration times its kernels and not their launch.
void Wait(const torch::Device& device) {
  if (device.is_cuda()) torch::cuda::synchronize();
}

void BM_Encoder(benchmark::State& state, const std::string& preset, bool bf16,
                const torch::Device& device) {
  if (!Prepare(state, device)) return;
  torch::NoGradGuard no_grad;
  const NetConfig c = NetConfig::Preset(preset);
  Policy policy(c);  // its encoder, with the bfloat16 switch of the agent
  policy->eval();
  policy->bf16 = bf16;
  policy->to(device);
  const torch::Tensor obs = Observations(state, c, device);
  for (auto _ : state) {
    benchmark::DoNotOptimize(policy->Encode(obs).data_ptr());
    Wait(device);
  }
  SetSampleCounters(state);
}

void BM_PolicyStep(benchmark::State& state, const std::string& preset, bool bf16,
                   const torch::Device& device) {
  if (!Prepare(state, device)) return;
  torch::NoGradGuard no_grad;
  const NetConfig c = NetConfig::Preset(preset);
  Policy policy(c);
  policy->eval();
  policy->bf16 = bf16;
  policy->to(device);
  const torch::Tensor obs = Observations(state, c, device);
  const torch::Tensor target_enc = policy->Encode(obs);  // once per episode
  for (auto _ : state) {
    const PolicyOutput out = policy(policy->Encode(obs), target_enc);
    benchmark::DoNotOptimize(out.logits.data_ptr());
    Wait(device);
  }
  SetSampleCounters(state);
}

#define LAPREG_NET_BENCH(fn, preset, precision, bf16)                                          \
  BENCHMARK_CAPTURE(fn, preset##_##precision, std::string(#preset), bf16, torch::kCPU)         \
      ->ArgsProduct({{1, 64}, {1, 2}})                                                         \
      ->ArgNames({"batch", "threads"})                                                         \
      ->UseRealTime()                                                                          \
      ->Unit(benchmark::kMillisecond);                                                         \
  BENCHMARK_CAPTURE(fn, preset##_##precision##_cuda, std::string(#preset), bf16, torch::kCUDA) \
      ->ArgsProduct({{1, 64, 1024}, {1}})                                                      \
      ->ArgNames({"batch", "threads"})                                                         \
      ->UseRealTime()                                                                          \
      ->Unit(benchmark::kMillisecond);

LAPREG_NET_BENCH(BM_Encoder, lite, fp32, false)
LAPREG_NET_BENCH(BM_Encoder, lite, bf16, true)
LAPREG_NET_BENCH(BM_Encoder, paper, fp32, false)
LAPREG_NET_BENCH(BM_Encoder, paper, bf16, true)
LAPREG_NET_BENCH(BM_PolicyStep, lite, fp32, false)
LAPREG_NET_BENCH(BM_PolicyStep, lite, bf16, true)
LAPREG_NET_BENCH(BM_PolicyStep, paper, fp32, false)
LAPREG_NET_BENCH(BM_PolicyStep, paper, bf16, true)

}  // namespace
}  // namespace lapreg

int main(int argc, char** argv) { return lapreg::RunBenchmarks(argc, argv); }
