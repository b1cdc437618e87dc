// Batched environment steps per second, rendering included: N = 1, 16, 64 environments taking
// random coarse moves, at 64 px (the lite preset) and 128 px (the paper's), 2 threads.
//
//   build/bench/env_bench --benchmark_counters_tabular=true
#include <random>

#include "bench/bench_patients.h"
#include "lapreg/cli/commands.h"
#include "lapreg/env/batch_env.h"

namespace lapreg {
namespace {

void BM_EnvStep(benchmark::State& state, const std::string& name) {
  // Every core, as the commands' --threads 0: LibTorch may otherwise leave OpenMP, and with it
  // the renderer, one thread (it did on the family-26 machine, where OMP_NUM_THREADS was unset).
  cli::SetTorchThreads(0);
  const Patient* patient = GetPatient(name);
  if (!patient) {
    state.SkipWithError("../shared/data is absent");
    return;
  }
  static std::map<std::string, PoseBank> banks;
  if (!banks.count(name)) {
    PoseBankParams p;
    p.candidates = 2000;
    banks[name] = GeneratePoseBank(*patient, p);
  }
  EnvConfig c;
  c.num_envs = int(state.range(0));
  c.size = int(state.range(1));
  BatchEnv env(*patient, banks[name], c);
  env.Reset();
  std::mt19937 rng(0);
  std::vector<Action> actions(c.num_envs);
  for (auto _ : state) {
    for (auto& a : actions) a.move = int(rng() % kNumMoves);
    env.Step(actions);
  }
  state.counters["env_steps_per_s"] =
      benchmark::Counter(double(state.iterations()) * c.num_envs, benchmark::Counter::kIsRate);
}

void Args(benchmark::internal::Benchmark* b) {
  for (int size : {64, 128})
    for (int n : {1, 16, 64}) b->Args({n, size});
  b->ArgNames({"envs", "px"})->UseRealTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK_CAPTURE(BM_EnvStep, patient4, std::string("patient4"))->Apply(Args);
BENCHMARK_CAPTURE(BM_EnvStep, phantom, std::string("phantom"))->Apply(Args);

}  // namespace
}  // namespace lapreg

LAPREG_BENCH_MAIN()
