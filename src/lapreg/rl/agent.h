// The agent at work (paper, Inference): registering batches of pose pairs with the trained policy,
// and the same loop driven by the greedy oracle or by random moves, so that all three are measured
// on the same pairs in the same way.
//
// Inference as the paper runs it: at every state the terminate head gives a probability; the
// registration ends as soon as it exceeds the threshold. Otherwise the actor's most likely move is
// taken in the step mode of the step head (> 0.5: fine). Past the step limit the result is the
// visited state with the highest terminate probability. The oracle sees the true poses and stops
// when no move improves m; random moves run to the step limit and keep the last state.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "lapreg/env/batch_env.h"
#include "lapreg/net/checkpoint.h"  // LoadPolicy
#include "lapreg/net/networks.h"

namespace lapreg {

/// Labels of the auxiliary heads (paper, Auxiliary heads supervision), mm^2. The paper's text
/// labels fine at m <= 200, its code below 100. We take 100, from what the greedy oracle does on
/// patient 4 (BENCHMARKS.md): above 100 mm^2 the coarse step is the better one in more than 99 %
/// of states; below it the fine step increasingly wins (24 % of states in 50-100, 63 % in 25-50,
/// 98 % below 25).
inline constexpr double kFineAtOrBelowM = 100.0;
inline constexpr double kTerminateBelowM = 50.0;

inline StepMode LabelledStepMode(double m) {
  return m <= kFineAtOrBelowM ? StepMode::kFine : StepMode::kCoarse;
}

enum class Controller { kAgent, kOracle, kRandom };
/// "agent", "oracle" or "random"; InputError naming `flag` otherwise.
Controller ParseController(const std::string& name, const std::string& flag);

struct RegisterConfig {
  int max_steps = 256;     // moves at most; then the most confident visited state is returned
  double threshold = 0.8;  // terminate probability that ends a registration
  bool step_head = true;   // the step head picks coarse or fine; false: always coarse (ablation)
  int batch = 64;          // registrations run side by side
  uint64_t seed = 0;       // the random controller's moves
  std::vector<uint8_t> visibility;  // a real frame's visible pixels (S*S bytes); empty = all
  // When no start passes the threshold: false (the paper) returns the most confident visited
  // state; true (beyond the paper) the visited state, of any start, whose render best aligns
  // with the target (render/alignment.h). Applied by RegisterTarget, where the K starts meet.
  bool align_fallback = false;
  // The caller's progress meter (util/progress.h), called after every batched step with the
  // registration steps done of the most there can be, pairs x (max_steps + 1): a finished
  // registration counts all its max_steps + 1, so the count ends at the total and its ETA is an
  // upper bound. Empty: none.
  std::function<void(int64_t done, int64_t total)> on_progress;
};

/// One registration: a start pose and a target, given by its pose (rendered, so m is known) or
/// as an observation ([6, S, S], a real frame's; its pose may still be known, for tests).
struct RegistrationTask {
  Mat4 start;
  std::optional<Mat4> target_pose;
  std::vector<float> target_observation;  // empty: render target_pose
};

struct Registration {
  Mat4 cam_from_model;             // the result
  int steps = 0;                   // moves made
  bool confident = false;          // ended on the threshold (agent) or on no improvement (oracle)
  int chosen = 0;                  // index of the returned state among the visited ones
  std::vector<float> p_terminate;  // agent: per visited state, the start included
  std::vector<double> m;           // per visited state, mm^2; NaN when the target pose is unknown
  std::vector<Mat4> poses;         // per visited state
  double m_final() const { return m[chosen]; }
};

/// The registration the paper's inference would have returned at `threshold` from an agent's
/// run that went on past it (run at threshold 1, it visits the same states up to any stop):
/// the first state whose terminate probability exceeds `threshold`, else the most confident.
/// So one run per pair measures every threshold.
Registration StopAtThreshold(const Registration& run, double threshold);

/// The index of the most confident registration (highest terminate probability at its result):
/// the winner among K initialisations of one target.
size_t MostConfident(const std::vector<Registration>& regs);

/// Runs the registrations, `config.batch` at a time. `policy` only for kAgent; the oracle needs
/// target poses. `env` gives the render size, step sizes and pivot; its episode ends, batch size
/// and augmentation are overridden. `bank` is only needed to build the environments.
std::vector<Registration> Register(Controller controller, Policy* policy, const Patient& patient,
                                   const PoseBank& bank, EnvConfig env,
                                   const std::vector<RegistrationTask>& tasks,
                                   const RegisterConfig& config);

/// `k` poses drawn from the whole bank, fixed by `seed`: random initialisations (paper, Inference).
std::vector<Mat4> RandomStarts(const PoseBank& bank, int k, uint64_t seed);

/// `n` pose pairs (target, start) of distinct poses of the bank's evaluation split, fixed by
/// `seed`, as tasks.
std::vector<RegistrationTask> HeldOutPairs(const PoseBank& bank, int n, uint64_t seed);

struct RegistrationSummary {
  int count = 0;
  double success_rate = 0;  // share with final m below `success_m`
  double median_final_m = 0, q25_final_m = 0, q75_final_m = 0;  // mm^2
  double median_steps = 0;
  double confident_rate = 0;  // share that ended on the threshold
};
RegistrationSummary Summarise(const std::vector<Registration>& regs, double success_m);

}  // namespace lapreg
