// Network forward cost per preset at batch 1 and 64 (CPU, no gradient):
//   Encoder      one view through the shared encoder
//   PolicyStep   one agent step with the target's encoding cached: encode the current view,
//                fuse, heads
//
//   build/bench/net_bench --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>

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

void BM_Encoder(benchmark::State& state, const std::string& preset) {
  torch::NoGradGuard no_grad;
  const NetConfig c = NetConfig::Preset(preset);
  Encoder enc(c);
  enc->eval();
  const torch::Tensor obs = torch::rand({state.range(0), 6, c.input_size, c.input_size});
  for (auto _ : state) benchmark::DoNotOptimize(enc(obs).data_ptr());
  SetSampleCounters(state);
}

void BM_PolicyStep(benchmark::State& state, const std::string& preset) {
  torch::NoGradGuard no_grad;
  const NetConfig c = NetConfig::Preset(preset);
  Policy policy(c);
  policy->eval();
  const torch::Tensor obs = torch::rand({state.range(0), 6, c.input_size, c.input_size});
  const torch::Tensor target_enc = policy->Encode(obs);  // once per episode
  for (auto _ : state) {
    const PolicyOutput out = policy(policy->Encode(obs), target_enc);
    benchmark::DoNotOptimize(out.logits.data_ptr());
  }
  SetSampleCounters(state);
}

#define LAPREG_NET_BENCH(fn, preset)                  \
  BENCHMARK_CAPTURE(fn, preset, std::string(#preset)) \
      ->Arg(1)                                        \
      ->Arg(64)                                       \
      ->ArgName("batch")                              \
      ->UseRealTime()                                 \
      ->Unit(benchmark::kMillisecond);

LAPREG_NET_BENCH(BM_Encoder, lite)
LAPREG_NET_BENCH(BM_Encoder, paper)
LAPREG_NET_BENCH(BM_PolicyStep, lite)
LAPREG_NET_BENCH(BM_PolicyStep, paper)

}  // namespace
}  // namespace lapreg

BENCHMARK_MAIN();
