// Network forward cost per preset, precision, batch and thread count (CPU, no gradient):
//   Encoder      one view through the shared encoder
//   PolicyStep   one agent step with the target's encoding cached: encode the current view,
//                fuse, heads
//
//   build/bench/net_bench --benchmark_counters_tabular=true
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>

#include "lapreg/net/networks.h"
#include "lapreg/util/allocator.h"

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
torch::Tensor Observations(benchmark::State& state, const NetConfig& c) {
  at::set_num_threads(int(state.range(1)));
  return torch::rand({state.range(0), 6, c.input_size, c.input_size});
}

void BM_Encoder(benchmark::State& state, const std::string& preset, bool bf16) {
  torch::NoGradGuard no_grad;
  const NetConfig c = NetConfig::Preset(preset);
  Policy policy(c);  // its encoder, with the bfloat16 switch of the agent
  policy->eval();
  policy->bf16 = bf16;
  const torch::Tensor obs = Observations(state, c);
  for (auto _ : state) benchmark::DoNotOptimize(policy->Encode(obs).data_ptr());
  SetSampleCounters(state);
}

void BM_PolicyStep(benchmark::State& state, const std::string& preset, bool bf16) {
  torch::NoGradGuard no_grad;
  const NetConfig c = NetConfig::Preset(preset);
  Policy policy(c);
  policy->eval();
  policy->bf16 = bf16;
  const torch::Tensor obs = Observations(state, c);
  const torch::Tensor target_enc = policy->Encode(obs);  // once per episode
  for (auto _ : state) {
    const PolicyOutput out = policy(policy->Encode(obs), target_enc);
    benchmark::DoNotOptimize(out.logits.data_ptr());
  }
  SetSampleCounters(state);
}

#define LAPREG_NET_BENCH(fn, preset, precision, bf16)                     \
  BENCHMARK_CAPTURE(fn, preset##_##precision, std::string(#preset), bf16) \
      ->ArgsProduct({{1, 64}, {1, 2}})                                    \
      ->ArgNames({"batch", "threads"})                                    \
      ->UseRealTime()                                                     \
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

int main(int argc, char** argv) {
  lapreg::KeepFreedMemoryInHeap();  // as the lapreg command does
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
