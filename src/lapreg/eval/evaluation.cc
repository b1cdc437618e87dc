#include "lapreg/eval/evaluation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "lapreg/eval/plots.h"
#include "lapreg/geometry/mean_pose.h"
#include "lapreg/render/alignment.h"
#include "lapreg/render/annotation_style.h"
#include "lapreg/render/observation.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/json.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/seeding.h"
#include "lapreg/util/stats.h"

namespace lapreg {
namespace {

double SecondsSince(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

// The target of pair k as seen at `renderer`'s size, with the protocol's mask noise (the same
// draws for every method at a size).
std::vector<float> TargetObservation(const Renderer& renderer, const Mat4& target_pose, int k,
                                     const EvalConfig& c) {
  const int H = renderer.height(), W = renderer.width();
  std::vector<float> obs(size_t(kNumChannels) * H * W);
  renderer.Observe({target_pose}, obs.data());
  if (c.mask_noise > 0) {
    std::mt19937_64 rng(StreamSeed(c.seed ^ 0x6e015eull, uint64_t(k)));
    AddMaskNoise(obs.data(), H, W, c.mask_noise, rng);
  }
  return obs;
}

// rl+cmaes: CMA-ES from the agent's result, with its step sizes scaled by `scale`.
CmaesRegistrationConfig Refining(CmaesRegistrationConfig c, double scale) {
  c.sigma_mm *= scale;
  c.sigma_deg *= scale;
  return c;
}

std::string Fixed(double x, int digits) {
  if (!std::isfinite(x)) return "–";
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.*f", digits, x);
  return buf;
}

std::string Label(const MethodResults& r) {
  return std::isnan(r.threshold) ? r.method : r.method + " @ " + ThresholdText(r.threshold);
}

nlohmann::json NumbersOrNull(const std::vector<double>& v) {
  nlohmann::json j = nlohmann::json::array();
  for (double x : v) j.push_back(NumberOrNull(x));
  return j;
}

}  // namespace

const char* MethodName(Method method) {
  switch (method) {
    case Method::kRl:
      return "rl";
    case Method::kCmaes:
      return "cmaes";
    case Method::kRlCmaes:
      return "rl+cmaes";
  }
  return "?";
}

std::vector<Method> ParseMethods(const std::string& list, const std::string& flag) {
  std::vector<Method> out;
  std::stringstream ss(list);
  std::string name;
  while (std::getline(ss, name, ',')) {
    Method m;
    if (name == "rl")
      m = Method::kRl;
    else if (name == "cmaes")
      m = Method::kCmaes;
    else if (name == "rl+cmaes")
      m = Method::kRlCmaes;
    else
      FailInput(flag, "unknown method '" + name + "' (expected rl, cmaes or rl+cmaes)");
    if (std::find(out.begin(), out.end(), m) != out.end())
      FailInput(flag, "names '" + name + "' twice");
    out.push_back(m);
  }
  if (out.empty()) FailInput(flag, "names no method");
  return out;
}

std::vector<double> ParseThresholds(const std::string& text, const std::string& flag) {
  std::vector<double> out;
  auto number = [&](const std::string& s) {
    size_t used = 0;
    double x = NAN;
    try {
      x = std::stod(s, &used);
    } catch (const std::exception&) {
    }
    if (used != s.size() || !(x > 0 && x <= 1))
      FailInput(flag, "'" + s + "' is not a threshold in (0, 1]");
    return x;
  };
  if (text.find(':') != std::string::npos) {
    std::vector<std::string> parts;
    std::stringstream ss(text);
    std::string p;
    while (std::getline(ss, p, ':')) parts.push_back(p);
    if (parts.size() != 3) FailInput(flag, "expected FIRST:LAST:STEP, got '" + text + "'");
    const double first = number(parts[0]), last = number(parts[1]), step = number(parts[2]);
    if (last < first) FailInput(flag, "LAST is below FIRST in '" + text + "'");
    for (int k = 0; first + k * step <= last + 1e-9; ++k)
      out.push_back(std::round((first + k * step) * 1e6) / 1e6);
  } else {
    std::stringstream ss(text);
    std::string p;
    while (std::getline(ss, p, ',')) out.push_back(number(p));
  }
  if (out.empty()) FailInput(flag, "names no threshold");
  return out;
}

std::string ThresholdText(double threshold) {
  if (!std::isfinite(threshold)) return "–";
  for (int digits = 2; digits < 6; ++digits) {
    const std::string text = Fixed(threshold, digits);
    if (std::abs(std::stod(text) - threshold) < 1e-9) return text;
  }
  return Fixed(threshold, 6);
}

void AddMaskNoise(float* obs, int H, int W, double share, std::mt19937_64& rng) {
  if (!(share >= 0 && share <= 1)) FailInput("--mask-noise", "must lie in [0, 1]");
  const size_t plane = size_t(H) * W;
  const float* mask = obs + kChMask * plane;
  int x0 = W, x1 = -1, y0 = H, y1 = -1;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      if (mask[size_t(y) * W + x] > 0.5f)
        x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
  std::bernoulli_distribution drop(share);
  for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette}) {
    float* ch = obs + c * plane;
    int removed = 0;
    for (size_t i = 0; i < plane; ++i)
      if (ch[i] > 0.5f && drop(rng)) ch[i] = 0, ++removed;
    if (x1 < 0) continue;
    std::uniform_int_distribution<int> px(x0, x1), py(y0, y1);
    for (int k = 0; k < removed; ++k) ch[size_t(py(rng)) * W + px(rng)] = 1;
  }
}

nlohmann::json EvalConfig::ToJson() const {
  nlohmann::json methods_json = nlohmann::json::array();
  for (Method m : methods) methods_json.push_back(MethodName(m));
  return {{"pairs", pairs},
          {"thresholds", thresholds},
          {"threshold", threshold},
          {"methods", methods_json},
          {"step_mode", step_mode},
          {"mask_noise", mask_noise},
          {"max_steps", max_steps},
          {"batch", batch},
          {"seed", seed},
          {"fallback", align_fallback ? "alignment" : "confidence"},
          {"cmaes",
           {{"size", cmaes.size},
            {"sigma_mm", cmaes.sigma_mm},
            {"sigma_deg", cmaes.sigma_deg},
            {"max_renders", cmaes.max_renders},
            {"population", cmaes.population},
            {"tol_step", cmaes.tol_step}}},
          {"refine_scale", refine_scale},
          {"search",
           {{"screen", search.screen},
            {"keep", search.keep},
            {"coarse_width", search.coarse_width},
            {"coarse_renders", search.coarse_renders},
            {"restarts", search.restarts},
            {"restart_renders", search.restart_renders},
            {"fine_starts", search.fine_starts},
            {"fine_width", search.fine_width},
            {"fine_renders", search.fine_renders},
            {"coarse_truncation", search.coarse_truncation},
            {"fine_truncation", search.fine_truncation},
            {"sigma_mm", search.sigma_mm},
            {"sigma_deg", search.sigma_deg},
            {"fine_scale", search.fine_scale},
            {"weights",
             {{"mask", search.alignment.mask_weight},
              {"ligament", search.alignment.ligament_weight},
              {"ridge", search.alignment.ridge_weight},
              {"silhouette", search.alignment.silhouette_weight}}}}},
          {"tail_mean", tail_mean}};
}

EvalReport Evaluate(Policy* policy, const Patient& patient, const PoseBank& bank,
                    const EvalConfig& c) {
  if (c.pairs < 1) FailInput("--pairs", "must be >= 1");
  if (c.thresholds.empty()) FailInput("--thresholds", "names no threshold");
  if (!(c.mask_noise >= 0 && c.mask_noise <= 1)) FailInput("--mask-noise", "must lie in [0, 1]");
  if (!(c.refine_scale > 0)) FailInput("--refine-scale", "must be > 0");
  if (c.tail_mean < 1) FailInput("--tail-mean", "must be >= 1");
  if (NeedsAgent(c.methods) && !policy) FailInput("--agent", "the methods need a trained agent");
  const std::vector<RegistrationTask> tasks = HeldOutPairs(bank, c.pairs, c.seed);
  const int n = int(tasks.size());
  EvalReport report;
  report.config = c.ToJson();
  for (const RegistrationTask& t : tasks)
    report.initial_m.push_back(
        PoseError(RelativePose(*t.target_pose, t.start), patient.liver_moments));
  std::optional<PointMoments> tumour;
  if (patient.tumour) tumour = PointMoments::Of(patient.tumour->vertices);
  auto fill = [&](MethodResults& r, int k, const Mat4& result) {
    r.m.push_back(PoseError(RelativePose(*tasks[k].target_pose, result), patient.liver_moments));
    if (tumour)
      r.tumour_mm.push_back(
          std::sqrt(PoseError(RelativePose(*tasks[k].target_pose, result), *tumour)));
  };
  // The agent's result for pair k: its seconds are its states at the measured seconds per
  // batched step, plus the comparisons when it was picked by alignment.
  struct AgentResult {
    Registration reg;
    int renders = 0;
    double seconds = 0;
  };
  double seconds_per_state = 0;
  auto add_rl = [&](MethodResults& r, int k, const AgentResult& a) {
    fill(r, k, a.reg.cam_from_model);
    r.steps.push_back(a.reg.steps);
    r.renders.push_back(a.renders);
    r.seconds.push_back(a.seconds);
  };
  auto as_run = [&](const Registration& s) {
    return AgentResult{s, s.steps + 1, (s.steps + 1) * seconds_per_state};
  };
  auto wants = [&](Method m) {
    return std::find(c.methods.begin(), c.methods.end(), m) != c.methods.end();
  };

  // The agent: every pair once to the step limit, `batch` pairs at a time.
  std::vector<Registration> runs;
  std::vector<AgentResult> aligned_runs;  // per pair: the visited state that aligns best
  // Pair k as registered at a threshold: the paper's stop, or the fallback when never passed.
  auto agent_at = [&](int k, double thr) {
    const Registration s = StopAtThreshold(runs[k], thr);
    return c.align_fallback && !s.confident ? aligned_runs[k] : as_run(s);
  };
  if (NeedsAgent(c.methods)) {
    const int S = (*policy)->config.input_size;
    const Renderer renderer(patient, ObservationSettings::Square(S));
    std::vector<RegistrationTask> agent_tasks = tasks;
    if (c.mask_noise > 0)
      for (int k = 0; k < n; ++k)
        agent_tasks[k].target_observation =
            TargetObservation(renderer, *tasks[k].target_pose, k, c);
    EnvConfig env;
    env.size = S;
    RegisterConfig rc;
    rc.max_steps = c.max_steps;
    rc.threshold = 1.0;  // never exceeded: the run goes on, StopAtThreshold cuts it
    rc.step_head = c.step_mode;
    rc.batch = c.batch;
    Progress progress("eval rl", int64_t(n) * (c.max_steps + 1), "steps");
    const auto t0 = std::chrono::steady_clock::now();
    int64_t states = 0;
    for (int first = 0; first < n; first += c.batch) {
      const std::vector<RegistrationTask> chunk(agent_tasks.begin() + first,
                                                agent_tasks.begin() + std::min(n, first + c.batch));
      rc.on_progress = [&](int64_t done, int64_t) {
        progress.Update(int64_t(first) * (c.max_steps + 1) + done);
      };
      for (Registration& r : Register(Controller::kAgent, policy, patient, bank, env, chunk, rc)) {
        states += int64_t(r.p_terminate.size());
        runs.push_back(std::move(r));
      }
    }
    seconds_per_state = SecondsSince(t0) / double(std::max<int64_t>(1, states));
    progress.Finish();
    auto at_state = [](const Registration& run, int t) {
      Registration r = run;
      r.chosen = r.steps = t;
      r.cam_from_model = run.poses[t];
      return r;
    };
    // Each run's visited state that best aligns with its target: the run to the step limit,
    // then every state rendered again and compared (RegisterConfig::align_fallback).
    for (int k = 0; k < n; ++k) {
      const auto t1 = std::chrono::steady_clock::now();
      std::vector<float> target = agent_tasks[k].target_observation;
      if (target.empty()) {
        target.resize(size_t(kNumChannels) * S * S);
        renderer.Observe({*tasks[k].target_pose}, target.data());
      }
      Registration a = at_state(runs[k], int(BestAligned(renderer, runs[k].poses, target, {})));
      a.steps = int(runs[k].poses.size()) - 1;
      const int visited = int(runs[k].poses.size());
      aligned_runs.push_back({a, 2 * visited, visited * seconds_per_state + SecondsSince(t1)});
    }
    for (double thr : c.thresholds) {
      MethodResults r;
      r.method = "rl";
      r.threshold = thr;
      for (int k = 0; k < n; ++k) add_rl(r, k, agent_at(k, thr));
      report.by_threshold.push_back(std::move(r));
    }
    MethodResults last, tail, best, aligned;
    last.method = "rl last state";
    tail.method = "rl mean of last " + std::to_string(c.tail_mean);
    best.method = "rl best visited";
    aligned.method = "rl best aligned";
    for (int k = 0; k < n; ++k) {
      const std::vector<double>& m = runs[k].m;
      const Registration last_state = at_state(runs[k], int(m.size()) - 1);
      add_rl(last, k, as_run(last_state));
      add_rl(best, k,
             as_run(at_state(runs[k], int(std::min_element(m.begin(), m.end()) - m.begin()))));
      const std::vector<Mat4>& p = runs[k].poses;
      Registration averaged = last_state;  // reaches the step limit, returns the tail's mean
      averaged.cam_from_model = MeanPose(
          {p.end() - std::min<ptrdiff_t>(c.tail_mean, p.size()), p.end()}, patient.liver_moments);
      add_rl(tail, k, as_run(averaged));
      add_rl(aligned, k, aligned_runs[k]);
    }
    report.trajectory = {std::move(last), std::move(tail), std::move(best), std::move(aligned)};
  }

  // CMA-ES, one pair after another, from the same starts (and refining the agent's results).
  std::optional<Renderer> cmaes_renderer;
  if (wants(Method::kCmaes) || wants(Method::kRlCmaes))
    cmaes_renderer.emplace(CmaesRenderer(patient, c.cmaes));
  const Vec3 pivot = patient.liver_moments.mean;
  for (Method method : c.methods) {
    MethodResults r;
    r.method = MethodName(method);
    if (method != Method::kCmaes) r.threshold = c.threshold;
    std::optional<Progress> progress;  // the agent's own run showed its progress above
    if (method != Method::kRl)
      progress.emplace(std::string("eval ") + r.method, n, "registrations");
    for (int k = 0; k < n; ++k) {
      std::optional<AgentResult> rl;
      if (method != Method::kCmaes) rl = agent_at(k, c.threshold);
      if (method == Method::kRl) {
        add_rl(r, k, *rl);
        continue;
      }
      const std::vector<float> target =
          TargetObservation(*cmaes_renderer, *tasks[k].target_pose, k, c);
      CmaesRegistrationConfig cc = rl ? Refining(c.cmaes, c.refine_scale) : c.cmaes;
      cc.seed = StreamSeed(c.seed ^ 0xc3a5ull, uint64_t(k));
      const Mat4 start = rl ? rl->reg.cam_from_model : tasks[k].start;
      const auto t0 = std::chrono::steady_clock::now();
      const CmaesRegistration cm = RegisterCmaes(*cmaes_renderer, pivot, start, target, {}, cc);
      const double secs = SecondsSince(t0);
      fill(r, k, cm.cam_from_model);
      if (method == Method::kCmaes) {
        std::vector<std::pair<int, double>>& trace = r.m_by_renders.emplace_back();
        for (const auto& [renders, pose] : cm.improvements)
          trace.push_back({renders, PoseError(RelativePose(*tasks[k].target_pose, pose),
                                              patient.liver_moments)});
      }
      r.steps.push_back(rl ? rl->reg.steps : NAN);
      r.renders.push_back(cm.renders + (rl ? rl->renders : 0));
      r.seconds.push_back(secs + (rl ? rl->seconds : 0.0));
      progress->Update(k + 1);
    }
    if (progress) progress->Finish();
    report.methods.push_back(std::move(r));
  }

  // CMA-ES by budget, and at the agent's accuracy.
  const auto cmaes =
      std::find_if(report.methods.begin(), report.methods.end(),
                   [](const MethodResults& r) { return r.method == MethodName(Method::kCmaes); });
  if (cmaes != report.methods.end()) {
    const double longest = *std::max_element(cmaes->renders.begin(), cmaes->renders.end());
    for (int b : {10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000})
      if (b < longest) report.cmaes_budget.push_back(CutAtBudget(*cmaes, b));
    for (const MethodResults& rl : report.by_threshold) {
      SpeedComparison s;
      s.threshold = rl.threshold;
      s.rl_m_median = Median(rl.m);
      s.rl_seconds_median = Median(rl.seconds);
      s.cmaes_renders = BudgetToReach(*cmaes, s.rl_m_median);
      if (s.cmaes_renders) {
        const MethodResults cut = CutAtBudget(*cmaes, *s.cmaes_renders);
        s.cmaes_m_median = Median(cut.m);
        s.cmaes_seconds_median = Median(cut.seconds);
        s.speedup = s.cmaes_seconds_median / s.rl_seconds_median;
      }
      report.rl_vs_cmaes.push_back(s);
    }
  }
  return report;
}

MethodResults CutAtBudget(const MethodResults& cmaes, int budget) {
  if (cmaes.m_by_renders.size() != cmaes.m.size() || cmaes.renders.size() != cmaes.m.size())
    throw std::invalid_argument("CutAtBudget: the results carry no improvements");
  if (budget < 1) throw std::invalid_argument("CutAtBudget: budget < 1");
  MethodResults r;
  r.method = cmaes.method + " <= " + std::to_string(budget) + " renders";
  for (size_t k = 0; k < cmaes.m.size(); ++k) {
    const std::vector<std::pair<int, double>>& trace = cmaes.m_by_renders[k];
    if (trace.empty()) throw std::invalid_argument("CutAtBudget: a run without its start");
    double m = trace.front().second;  // the start, whose render every run spends
    for (const auto& [renders, mk] : trace)
      if (renders <= budget) m = mk;
    const double renders = std::min<double>(budget, cmaes.renders[k]);
    r.m.push_back(m);
    r.steps.push_back(NAN);
    r.renders.push_back(renders);
    r.seconds.push_back(cmaes.seconds[k] * renders / cmaes.renders[k]);
  }
  return r;
}

std::optional<int> BudgetToReach(const MethodResults& cmaes, double median_m) {
  std::set<int> budgets;  // the median changes only where some run improved
  for (const auto& trace : cmaes.m_by_renders)
    for (const auto& [renders, m] : trace) budgets.insert(renders);
  for (int b : budgets)
    if (Median(CutAtBudget(cmaes, b).m) <= median_m) return b;
  return std::nullopt;
}

nlohmann::json SummariseMethod(const MethodResults& r) {
  nlohmann::json j = {{"method", r.method},
                      {"threshold", NumberOrNull(r.threshold)},
                      {"count", r.m.size()},
                      {"m_mean", NumberOrNull(Mean(r.m))},
                      {"m_median", NumberOrNull(Median(r.m))},
                      {"m_q25", NumberOrNull(Quantile(r.m, 0.25))},
                      {"m_q75", NumberOrNull(Quantile(r.m, 0.75))},
                      {"below_50", NumberOrNull(ShareBelow(r.m, 50))},
                      {"below_10", NumberOrNull(ShareBelow(r.m, 10))},
                      {"steps_median", NumberOrNull(Median(r.steps))},
                      {"seconds_median", NumberOrNull(Median(r.seconds))},
                      {"seconds_mean", NumberOrNull(Mean(r.seconds))},
                      {"renders_median", NumberOrNull(Median(r.renders))}};
  if (!r.tumour_mm.empty()) j["tumour_mm_median"] = Median(r.tumour_mm);
  return j;
}

void WriteEvalReport(const EvalReport& report, const std::filesystem::path& dir) {
  StagedPath staged(dir, StagedPath::Kind::kDirectory);
  const std::filesystem::path out = staged.path();
  nlohmann::json j = {{"config", report.config}};
  MethodResults initial;
  initial.method = "initial";
  initial.m = report.initial_m;
  j["initial"] = SummariseMethod(initial);
  j["by_threshold"] = nlohmann::json::array();
  j["methods"] = nlohmann::json::array();
  nlohmann::json per_pair = {{"initial_m", NumbersOrNull(report.initial_m)}};
  j["trajectory"] = nlohmann::json::array();
  for (const auto* group : {&report.by_threshold, &report.methods, &report.trajectory})
    for (const MethodResults& r : *group) {
      (group == &report.by_threshold ? j["by_threshold"]
       : group == &report.methods    ? j["methods"]
                                     : j["trajectory"])
          .push_back(SummariseMethod(r));
      per_pair[Label(r) + " m"] = NumbersOrNull(r.m);
      per_pair[Label(r) + " steps"] = NumbersOrNull(r.steps);
      per_pair[Label(r) + " seconds"] = NumbersOrNull(r.seconds);
      if (!r.tumour_mm.empty()) per_pair[Label(r) + " tumour_mm"] = NumbersOrNull(r.tumour_mm);
    }
  j["per_pair"] = per_pair;
  j["cmaes_budget"] = nlohmann::json::array();
  for (const MethodResults& r : report.cmaes_budget)
    j["cmaes_budget"].push_back(SummariseMethod(r));
  j["rl_vs_cmaes"] = nlohmann::json::array();
  for (const SpeedComparison& s : report.rl_vs_cmaes)
    j["rl_vs_cmaes"].push_back(
        {{"threshold", s.threshold},
         {"rl_m_median", NumberOrNull(s.rl_m_median)},
         {"rl_seconds_median", NumberOrNull(s.rl_seconds_median)},
         {"cmaes_renders", s.cmaes_renders ? nlohmann::json(*s.cmaes_renders) : nlohmann::json()},
         {"cmaes_m_median", NumberOrNull(s.cmaes_m_median)},
         {"cmaes_seconds_median", NumberOrNull(s.cmaes_seconds_median)},
         {"speedup", NumberOrNull(s.speedup)}});
  WriteFileAtomic(out / "report.json", j.dump(1) + "\n");

  const bool tumour = !report.methods.empty() && !report.methods.front().tumour_mm.empty();
  auto row = [&](const MethodResults& r) {
    const nlohmann::json s = SummariseMethod(r);
    auto f = [&](const char* key, int digits, double scale = 1) {
      return s[key].is_null() ? std::string("–") : Fixed(s[key].get<double>() * scale, digits);
    };
    // m spans five decades (CMA-ES ends below 0.1 mm² on rendered targets): three digits below 1.
    auto fm = [&](const char* key) {
      if (s[key].is_null()) return std::string("–");
      const double x = s[key].get<double>();
      return Fixed(x, x < 1 ? 3 : x < 100 ? 1 : 0);
    };
    return "| " + Label(r) + " | " + fm("m_mean") + " | " + fm("m_median") + " | " + fm("m_q25") +
           " / " + fm("m_q75") + " | " + f("below_50", 1, 100) + " % | " + f("below_10", 1, 100) +
           " % | " + f("steps_median", 0) + " | " + f("seconds_median", 3) + " | " +
           f("renders_median", 0) + " |" +
           (tumour ? " " + (s.contains("tumour_mm_median") ? f("tumour_mm_median", 2) : "–") + " |"
                   : "") +
           "\n";
  };
  const std::string head =
      std::string(
          "| method | mean m | median m | quartiles | m < 50 | m < 10 | median steps | "
          "median s | median renders |") +
      (tumour ? " median tumour error (mm) |" : "") + "\n|---|---|---|---|---|---|---|---|---|" +
      (tumour ? "---|" : "") + "\n";
  const nlohmann::json& cfg = report.config;
  std::string md = "# lapreg eval\n\n" + std::to_string(report.initial_m.size()) +
                   " held-out pose pairs (seed " + cfg["seed"].dump() + "), step mode " +
                   (cfg["step_mode"].get<bool>() ? "on" : "off") + ", mask noise " +
                   cfg["mask_noise"].dump() + ", step limit " + cfg["max_steps"].dump() +
                   ". m: mean squared distance of the liver's points (paper Eq. 2), mm²; "
                   "initial m median " +
                   Fixed(Median(report.initial_m), 1) +
                   ". Seconds of rl: its steps times the measured seconds per batched step.\n\n";
  if (!report.by_threshold.empty()) {
    md += "## The agent by terminate threshold\n\n" + head;
    for (const MethodResults& r : report.by_threshold) md += row(r);
    md += "\n![m per threshold](violin_m.png)\n\n![steps per threshold](steps.png)\n\n";
  }
  md += "## Methods\n\n" + head;
  for (const MethodResults& r : report.methods) md += row(r);
  md += "\n";
  // A section of method rows, left out when it has none.
  auto section = [&](const std::string& intro, const std::vector<MethodResults>& rows) {
    if (rows.empty()) return;
    md += intro + head;
    for (const MethodResults& r : rows) md += row(r);
    md += "\n";
  };
  section(
      "## CMA-ES by render budget\n\n"
      "Each CMA-ES run cut after at most B renders: what `--cmaes-renders B` returns (the search "
      "does not depend on its budget; no generation is cut short), its seconds at the run's own "
      "seconds per render.\n\n",
      report.cmaes_budget);
  if (!report.rl_vs_cmaes.empty()) {
    md +=
        "## The agent against CMA-ES at equal median m\n\n"
        "CMA-ES cut at the fewest renders at which its median m is at most the agent's; the "
        "agent's speed-up is CMA-ES's seconds over its own (below 1: slower).\n\n"
        "| rl | rl median m | rl median s | CMA-ES renders | CMA-ES median m | CMA-ES median s | "
        "speed-up of rl |\n|---|---|---|---|---|---|---|\n";
    for (const SpeedComparison& s : report.rl_vs_cmaes)
      md += "| rl @ " + ThresholdText(s.threshold) + " | " + Fixed(s.rl_m_median, 1) + " | " +
            Fixed(s.rl_seconds_median, 3) + " | " +
            (s.cmaes_renders ? std::to_string(*s.cmaes_renders) : "not reached") + " | " +
            Fixed(s.cmaes_m_median, 1) + " | " + Fixed(s.cmaes_seconds_median, 3) + " | " +
            (std::isfinite(s.speedup) ? Fixed(s.speedup, 2) + "×" : "–") + " |\n";
    md += "\n";
  }
  section(
      "## The agent's runs apart from its terminate head\n\n"
      "Each run to the step limit: its last state, the mean pose of its last states (they dither "
      "about where the agent settles), the best state it visited (what a perfect terminate "
      "head would have returned; steps and seconds to reach it), and the visited state whose "
      "render best aligns with the target (what `--fallback alignment` returns when no start "
      "passes the threshold; the seconds of the run to the step limit, the comparison "
      "besides).\n\n",
      report.trajectory);
  if (!report.by_threshold.empty()) {
    std::vector<PlotGroup> m_groups, step_groups;
    for (const MethodResults& r : report.by_threshold) {
      m_groups.push_back({ThresholdText(r.threshold), r.m});
      step_groups.push_back({"threshold " + ThresholdText(r.threshold), r.steps});
    }
    cv::imwrite((out / "violin_m.png").string(),
                ViolinPlot("final m per terminate threshold", "m (mm^2)", m_groups, true));
    cv::imwrite((out / "steps.png").string(),
                HistogramPlot("steps per registration", "steps", step_groups, 0,
                              cfg["max_steps"].get<double>(), 32));
  }
  WriteFileAtomic(out / "report.md", md);
  staged.Commit();
}

TargetRegistration RegisterTarget(Method method, Policy* policy, const Patient& patient,
                                  const PoseBank& bank, const std::vector<Mat4>& starts,
                                  const TargetViews& target, const RegisterConfig& rl_config,
                                  const FrameSearchConfig& search_config,
                                  const SearchRenderers* renderers) {
  if (starts.empty()) throw std::invalid_argument("RegisterTarget: no start");
  if (method != Method::kCmaes && !policy) FailInput("--agent", "this method needs an agent");
  TargetRegistration out;
  const auto t0 = std::chrono::steady_clock::now();
  if (method != Method::kCmaes) {
    std::vector<RegistrationTask> tasks;
    for (const Mat4& s : starts) tasks.push_back({s, target.target_pose, target.agent_obs});
    RegisterConfig rc = rl_config;
    rc.visibility = target.agent_visibility;
    EnvConfig env;
    env.size = (*policy)->config.input_size;
    out.rl = Register(Controller::kAgent, policy, patient, bank, env, tasks, rc);
    out.rl_best = MostConfident(out.rl);
    for (const Registration& r : out.rl) out.renders += int(r.p_terminate.size());
    if (rc.align_fallback && !out.rl[out.rl_best].confident) {
      // The head recognised no state as the target (on real frames it may never): let the
      // renders of every visited state be compared with the target instead.
      std::vector<Mat4> visited;
      std::vector<std::pair<size_t, int>> where;  // (start, state)
      for (size_t k = 0; k < out.rl.size(); ++k)
        for (size_t t = 0; t < out.rl[k].poses.size(); ++t) {
          visited.push_back(out.rl[k].poses[t]);
          where.emplace_back(k, int(t));
        }
      const Renderer renderer(patient, ObservationSettings::Square(env.size));
      const auto [k, t] = where[BestAligned(renderer, visited, target.agent_obs,
                                            target.agent_visibility, target.alignment)];
      out.rl_best = k;
      out.rl[k].chosen = t;
      out.rl[k].cam_from_model = out.rl[k].poses[t];
      out.renders += int(visited.size());
    }
    out.cam_from_model = out.rl[out.rl_best].cam_from_model;
  }
  if (method != Method::kRl) {
    std::vector<Mat4> from = starts;
    if (method == Method::kRlCmaes) {
      from.clear();
      for (const Registration& r : out.rl) from.push_back(r.cam_from_model);
    }
    FrameSearchConfig sc = search_config;
    sc.alignment = target.alignment;
    out.search = SearchFrame(patient, from, bank.poses, target.search, sc, renderers);
    out.renders += out.search->renders;
    out.cam_from_model = out.search->cam_from_model;
  }
  out.seconds = SecondsSince(t0);
  return out;
}

namespace {

double MaxOver(const cv::Mat& on, const cv::Mat& dist) {
  double m = 0;
  for (int y = 0; y < on.rows; ++y) {
    const uint8_t* o = on.ptr<uint8_t>(y);
    const float* d = dist.ptr<float>(y);
    for (int x = 0; x < on.cols; ++x)
      if (o[x]) m = std::max(m, double(d[x]));
  }
  return m;
}

}  // namespace

FrameRenderer::FrameRenderer(const Patient& patient)
    : renderer_(patient,
                FullResolutionSettings(patient.intrinsics.height, patient.intrinsics.width)) {}

std::vector<float> FrameRenderer::Render(const Mat4& cam_from_model) const {
  std::vector<float> obs(size_t(kNumChannels) * height() * width());
  renderer_.Observe({cam_from_model}, obs.data());
  return obs;
}

namespace {

void CheckFullResolution(const std::vector<float>& render, const RealTarget& t) {
  if (render.size() != size_t(kNumChannels) * t.height * t.width)
    throw std::invalid_argument("the target is not at the render's full resolution");
}

// The target's visible pixels (255): its instruments are left out of the render as they are of
// its own channels.
cv::Mat Visible(const RealTarget& t) {
  return cv::Mat(t.height, t.width, CV_8U, const_cast<uint8_t*>(t.visibility.data())) > 0;
}

// StructureMask of the render's channel c where the target is visible.
cv::Mat VisibleStructure(const std::vector<float>& render, int c, const cv::Mat& visible) {
  cv::Mat on = StructureMask(render.data(), c, true, visible.rows, visible.cols);
  return on & visible;
}

// The liver masks' Dice over the visible pixels (the target's own mask is zero elsewhere).
double VisibleDice(const std::vector<float>& render, const RealTarget& t, const cv::Mat& visible) {
  const cv::Mat rendered = VisibleStructure(render, kChMask, visible);
  const cv::Mat annotated = StructureMask(t.obs.data(), kChMask, true, t.height, t.width);
  const double both = cv::countNonZero(rendered & annotated);
  const double sum = cv::countNonZero(rendered) + cv::countNonZero(annotated);
  return sum > 0 ? 2 * both / sum : 1.0;
}

}  // namespace

double FrameDice(const std::vector<float>& render, const RealTarget& t) {
  CheckFullResolution(render, t);
  return VisibleDice(render, t, Visible(t));
}

FrameAlignment MeasureFrameAlignment(const Patient& patient, const Mat4& cam_from_model,
                                     const RealTarget& t) {
  return MeasureFrameAlignment(FrameRenderer(patient).Render(cam_from_model), t);
}

FrameAlignment MeasureFrameAlignment(const std::vector<float>& obs, const RealTarget& t) {
  CheckFullResolution(obs, t);
  const int H = t.height, W = t.width;
  const cv::Mat visible = Visible(t);
  const float* tgt = t.obs.data();
  FrameAlignment a;
  a.dice = VisibleDice(obs, t, visible);
  double reprojection_sum = 0;
  int reprojection_count = 0;
  for (int k = 0; k < 3; ++k) {
    const int c = kFrameStructures[k];
    const cv::Mat annotated_full = StructureMask(tgt, c, true, H, W);
    if (cv::countNonZero(annotated_full) == 0) continue;  // NaN: the frame lacks it
    const cv::Mat rendered_full = VisibleStructure(obs, c, visible);
    if (cv::countNonZero(rendered_full) == 0) {
      a.mean_px[k] = a.hausdorff_px[k] = H + W;
      a.precision[k] = a.sensitivity[k] = 0;
    } else {
      // Each measure looks no farther than the two structures' bounding box grown by a band's
      // half width (and CentreLine's margin): the nearest pixel of one to a pixel of the other
      // lies in it, and so does every band pixel. There the exact distance transforms give the
      // full image's values, at a fraction of its cost (a ligament covers a few % of a frame).
      const int margin = int(std::ceil(kContourHalfWidth)) + 2;
      const cv::Rect box = cv::boundingRect(annotated_full) | cv::boundingRect(rendered_full);
      const cv::Rect roi = cv::Rect(box.x - margin, box.y - margin, box.width + 2 * margin,
                                    box.height + 2 * margin) &
                           cv::Rect(0, 0, W, H);
      const cv::Mat annotated = annotated_full(roi), rendered = rendered_full(roi);
      a.mean_px[k] = MeanOverMask(annotated, DistanceToMask(rendered));
      // The P2ILF measures, on the curves' centre lines.
      const cv::Mat annotated_line = CentreLine(annotated), rendered_line = CentreLine(rendered);
      const cv::Mat to_annotated_line = DistanceToMask(annotated_line);
      const cv::Mat to_rendered_line = DistanceToMask(rendered_line);
      a.hausdorff_px[k] = std::max(MaxOver(annotated_line, to_rendered_line),
                                   MaxOver(rendered_line, to_annotated_line));
      const cv::Mat annotated_band = to_annotated_line <= kContourHalfWidth;
      const cv::Mat rendered_band = to_rendered_line <= kContourHalfWidth;
      const double overlap = cv::countNonZero(annotated_band & rendered_band);
      a.precision[k] = overlap / cv::countNonZero(rendered_band);
      a.sensitivity[k] = overlap / cv::countNonZero(annotated_band);
    }
    if (c != kChSilhouette) reprojection_sum += a.hausdorff_px[k], ++reprojection_count;
  }
  if (reprojection_count) a.reprojection_px = reprojection_sum / reprojection_count;
  return a;
}

nlohmann::json FrameAlignmentJson(const FrameAlignment& a) {
  nlohmann::json j = {{"dice", a.dice},
                      {"ligament_px", NumberOrNull(a.mean_px[0])},
                      {"ridge_px", NumberOrNull(a.mean_px[1])},
                      {"silhouette_px", NumberOrNull(a.mean_px[2])},
                      {"reprojection_px", NumberOrNull(a.reprojection_px)}};
  const char* names[3] = {"ligament", "ridge", "silhouette"};
  for (int k = 0; k < 3; ++k)
    j["p2ilf"][names[k]] = {{"hausdorff_px", NumberOrNull(a.hausdorff_px[k])},
                            {"precision", NumberOrNull(a.precision[k])},
                            {"sensitivity", NumberOrNull(a.sensitivity[k])}};
  return j;
}

}  // namespace lapreg
