// Subcommand demo: first patient 4's real frames registered by the frame search (where
// ../shared/data is), then held-out pose pairs of the built-in phantom registered by the agent
// that models/ ships (by CMA-ES where none is shipped), and patient 4's shipped agent on its
// pairs and frames; with --train, the whole method on one patient instead: fit-agent (pose bank,
// pre-training, imitation and PPO), evaluation against the oracle and random moves. Each stage runs
// the subcommand a user would run, so the demo is also the worked example of the workflow; a stage
// whose output exists is reused; the report has overlays.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>

#include "lapreg/cli/commands.h"
#include "lapreg/cli/patient4.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/rl/agent.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/progress.h"

namespace fs = std::filesystem;

namespace lapreg::cli {
namespace {

std::string Minutes(double m) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", m);
  return buf;
}

constexpr double kConvergedRate = 0.6;  // success below which the demo says training failed

void Stage(int k, int n, const std::string& what) {
  std::cout << "\n[" << k << "/" << n << "] " << what << std::endl;
}

void Run(const std::vector<std::string>& args) {
  if (RunCli(args) != 0) throw std::runtime_error("demo: 'lapreg " + args[1] + "' failed");
}

std::string Row(const std::string& name, const RegistrationSummary& s, double seconds) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "| %s | %.0f %% | %.1f | %.0f | %.3f |", name.c_str(),
                100 * s.success_rate, s.median_final_m, s.median_steps, seconds / s.count);
  return buf;
}

// The data folder: --data, else $LAPREG_DATA, else ../shared/data (scripts/demo runs in the
// checkout, beside which it lies).
fs::path DataFolder(const std::string& flag) {
  if (!flag.empty()) return flag;
  if (const char* env = std::getenv("LAPREG_DATA")) return env;
  return fs::path("..") / "shared" / "data";
}

// What the real-frame stage measured, for the report and the last line.
struct FrameRows {
  std::string md, summary;
};

// Patient 4's annotated frames registered by the frame search (eval-frames --methods cmaes),
// into dir/patient4 (the patient), dir/p4.bank and dir/frames (report and overlays); nullopt
// when the data folder lacks them.
std::optional<FrameRows> RegisterPatient4Frames(const fs::path& data, const fs::path& dir,
                                                const std::string& seed) {
  const fs::path frames = Patient4Frames(data);
  if (!fs::is_directory(frames)) {
    std::cout << "no " << frames.string()
              << ": the real-frame stage is skipped (give --data DIR, the folder of patient4/)\n";
    return std::nullopt;
  }
  const fs::path patient = dir / "patient4", bank = dir / "p4.bank", out = dir / "frames";
  if (fs::exists(patient / "patient.json"))
    std::cout << "reusing " << patient.string() << "\n";
  else
    Run(InitPatient4Args(data, patient));
  if (fs::exists(bank))
    std::cout << "reusing " << bank.string() << "\n";
  else  // the search screens 1,000 of them
    Run({"lapreg", "poses", "--patient", patient.string(), "--count", "20000", "--seed", seed,
         "--out", bank.string()});
  if (fs::exists(out / "report.json"))
    std::cout << "reusing " << out.string() << "\n";
  else
    Run({"lapreg", "eval-frames", "--patient", patient.string(), "--poses", bank.string(),
         "--frame-dir", frames.string(), "--methods", "cmaes", "--inits", "10", "--seed", seed,
         "--out", out.string()});
  const auto report = nlohmann::json::parse(ReadFileOrFail(out / "report.json"));
  FrameRows rows;
  rows.md =
      "## Patient 4's real frames, registered by the frame search (no agent)\n\n"
      "`lapreg eval-frames --methods cmaes --inits 10` on `" +
      frames.string() +
      "` (full report: [frames/report.md](frames/report.md)). Mean distance from the annotated "
      "to the rendered pixels at 1920×1080:\n\n"
      "| frame | Dice | ligament px | ridge px | silhouette px | seconds |\n"
      "|---|---|---|---|---|---|\n";
  std::string overlays;
  for (const auto& f : report["frames"]) {
    const auto& m = f["methods"][0];
    auto px = [&](const char* k) { return m[k].is_number() ? Px(m[k].get<double>()) : "–"; };
    const std::string frame = f["frame"];
    rows.md += "| " + frame + " | " + Px(100 * m["dice"].get<double>()) + " % | " +
               px("ligament_px") + " | " + px("ridge_px") + " | " + px("silhouette_px") + " | " +
               Px(m["seconds"].get<double>()) + " |\n";
    overlays += "![frame " + frame + "](frames/" + m["overlay"].get<std::string>() + ")\n";
    rows.summary += (rows.summary.empty() ? "" : ", ") + frame + " Dice " +
                    Px(100 * m["dice"].get<double>()) + " %, ligament " + px("ligament_px") +
                    " px, ridge " + px("ridge_px") + " px";
  }
  rows.md += "\n" + overlays + "\n";
  return rows;
}

// The first `count` held-out pairs of `poses` registered by `register` (by `agent`, else by
// CMA-ES) with an overlay each, into dir: the report's lines.
std::string PairOverlays(const std::string& patient_dir, const PoseBank& poses,
                         const std::string& agent, int count, uint64_t seed, const fs::path& dir) {
  const auto tasks = HeldOutPairs(poses, count, seed + 1000);  // not the training seed
  std::string md;
  for (int k = 0; k < count; ++k) {
    const std::string i = std::to_string(k), png = "overlay_" + i + ".png";
    const std::string target = (dir / ("target_" + i + ".json")).string();
    const std::string start = (dir / ("start_" + i + ".json")).string();
    const fs::path result = dir / ("result_" + i + ".json");
    WritePoseFile(target, *tasks[k].target_pose);
    WritePoseFile(start, tasks[k].start);
    std::vector<std::string> args = {
        "lapreg", "register", "--patient", patient_dir,     "--target-pose", target,
        "--init", start,      "--out",     result.string(), "--overlay",     (dir / png).string()};
    if (agent.empty())
      args.insert(args.end(), {"--method", "cmaes"});
    else
      args.insert(args.end(), {"--agent", agent});
    Run(args);
    const auto r = nlohmann::json::parse(ReadFileOrFail(result));
    md += "- pair " + i + ": final m " + Px(r["m_final"].get<double>()) + " mm² ![](" + png + ")\n";
  }
  return md;
}

// One method's row of an `eval` report (report.json's first method).
struct PairsRow {
  double success = 0, median_m = 0, seconds = 0;
  int count = 0;
};

PairsRow EvaluatePairs(const std::string& patient_dir, const std::string& bank,
                       const std::string& agent, int pairs, const std::string& seed,
                       const fs::path& out) {
  if (fs::exists(out / "report.json")) {
    std::cout << "reusing " << out.string() << "\n";
  } else {
    std::vector<std::string> args = {"lapreg",  "eval", "--patient", patient_dir,
                                     "--poses", bank,   "--pairs",   std::to_string(pairs),
                                     "--seed",  seed,   "--out",     out.string()};
    if (agent.empty())
      args.insert(args.end(), {"--methods", "cmaes"});
    else
      args.insert(args.end(), {"--agent", agent, "--methods", "rl", "--thresholds", "0.8"});
    Run(args);
  }
  const auto m = nlohmann::json::parse(ReadFileOrFail(out / "report.json"))["methods"][0];
  return {m["below_50"].get<double>(), m["m_median"].get<double>(),
          m["seconds_median"].get<double>(), m["count"].get<int>()};
}

std::string Describe(const PairsRow& r) {
  // CMA-ES ends at hundredths of a mm² on rendered pairs: two significant digits there.
  char m[32], seconds[32];
  std::snprintf(m, sizeof m, r.median_m < 10 ? "%.2g" : "%.1f", r.median_m);
  std::snprintf(seconds, sizeof seconds, "%.2f", r.seconds);
  return Px(100 * r.success) + " % of " + std::to_string(r.count) +
         " held-out pairs below 50 mm², median final m " + m + " mm², " + seconds +
         " s a registration";
}

}  // namespace

void AddDemoCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "demo",
      "Registration out of the box: patient 4's frames, rendered pairs by the shipped agents "
      "(models/); --train: the whole pipeline on the phantom (or --patient)");
  struct Args {
    std::string patient, out = "out/demo", data, models = "models";
    bool no_frames = false, train = false;
    double minutes = 10;
    int pairs = 100, cmaes_pairs = 20;
    uint64_t seed = 1;
  };
  auto a = std::make_shared<Args>();
  cmd->add_flag("--train", a->train,
                "Train an agent here instead (pose bank, pre-training, PPO, evaluation)");
  cmd->add_option("--patient", a->patient, "Patient folder (default: the built-in phantom)");
  cmd->add_option("--out", a->out, "Output folder")->capture_default_str();
  cmd->add_option("--models", a->models, "Folder of the shipped agents (NAME/agent.pt)")
      ->capture_default_str();
  cmd->add_option("--minutes", a->minutes,
                  "With --train: fit-agent's budget (pose bank, pre-training and training)")
      ->capture_default_str();
  cmd->add_option("--pairs", a->pairs, "Held-out pose pairs an agent registers")
      ->capture_default_str();
  cmd->add_option("--cmaes-pairs", a->cmaes_pairs,
                  "Held-out pose pairs CMA-ES registers where no agent is shipped")
      ->capture_default_str();
  cmd->add_option("--seed", a->seed, "Seed of every stage")->capture_default_str();
  cmd->add_option("--data", a->data,
                  "Folder holding patient4/ (default: $LAPREG_DATA, else ../shared/data)");
  cmd->add_flag("--no-frames", a->no_frames, "Skip the stage of patient 4's real frames");
  cmd->callback([=] {
    if (!(a->minutes > 0)) FailInput("--minutes", "must be > 0");
    if (a->pairs < 1) FailInput("--pairs", "must be >= 1");
    if (a->cmaes_pairs < 1) FailInput("--cmaes-pairs", "must be >= 1");
    SetTorchThreads(0);  // the evaluation below runs here, also when every stage is reused
    const auto t0 = std::chrono::steady_clock::now();
    auto elapsed = [&] {
      return FormatDuration(
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    };
    const fs::path dir(a->out);
    fs::create_directories(dir);
    const std::string seed = std::to_string(a->seed);
    const int n = a->train ? 5 : 4;
    Stage(1, n, "patient 4's real frames: the frame search (no agent), overlays");
    std::optional<FrameRows> frames;
    if (a->no_frames)
      std::cout << "skipped (--no-frames)\n";
    else
      frames = RegisterPatient4Frames(DataFolder(a->data), dir, seed);
    std::string patient_dir = a->patient;
    Stage(2, n,
          a->train ? "patient"
                   : "patient and its pose bank (views around the reference pose showing the "
                     "landmarks)");
    if (patient_dir.empty()) {
      patient_dir = (dir / "phantom").string();
      if (fs::exists(dir / "phantom" / "patient.json"))
        std::cout << "reusing " << patient_dir << "\n";
      else
        Run({"lapreg", "phantom", "--out", patient_dir});
    }
    // With --train the fit makes its own bank (the same: 20,000 candidates, this seed).
    const std::string bank = (dir / (a->train ? "agent/poses.bank" : "poses.bank")).string();
    if (!a->train) {
      if (fs::exists(bank))
        std::cout << "reusing " << bank << "\n";
      else
        Run({"lapreg", "poses", "--patient", patient_dir, "--count", "20000", "--seed", seed,
             "--out", bank});

      // The phantom's shipped agent (another patient's would not fit it); CMA-ES without one.
      const fs::path models(a->models);
      auto shipped = [&](const std::string& name) {
        return fs::exists(models / name / "agent.pt") ? (models / name).string() : std::string();
      };
      const std::string agent = a->patient.empty() ? shipped("phantom") : "";
      const std::string by =
          agent.empty() ? "CMA-ES (no agent shipped in " + (models / "phantom").string() + ")"
                        : "the shipped agent " + agent;
      const int pairs = agent.empty() ? a->cmaes_pairs : a->pairs;
      Stage(3, n, "rendered pose pairs: " + std::to_string(pairs) + " held-out pairs by " + by);
      const PairsRow row = EvaluatePairs(patient_dir, bank, agent, pairs, seed, dir / "pairs");
      std::cout << Describe(row) << "\n";
      std::string md = "# lapreg demo\n\n" + (frames ? frames->md : "");
      std::string last = "held-out pairs of " + patient_dir + " by " + by + ": " + Describe(row);
      // Patient 4's shipped agent, where its frames' stage made the patient and its bank.
      const std::string p4_agent = frames ? shipped("patient4") : "";
      if (!p4_agent.empty()) {
        const std::string p4 = (dir / "patient4").string(), p4_bank = (dir / "p4.bank").string();
        std::cout << "patient 4's shipped agent " << p4_agent << "\n";
        const PairsRow p4_row =
            EvaluatePairs(p4, p4_bank, p4_agent, a->pairs, seed, dir / "p4_pairs");
        std::cout << Describe(p4_row) << "\n";
        md += "## Patient 4's shipped agent\n\n`" + p4_agent + "`: " + Describe(p4_row) + ".\n\n";
        last += "; patient 4 by " + p4_agent + ": " + Describe(p4_row);
      }
      Stage(4, n, "report with overlays");
      const Patient patient = LoadPatientWithReference(patient_dir);
      md += "## Rendered pose pairs of `" + patient_dir + "`\n\nBy " + by + ": " + Describe(row) +
            " (m: mean squared distance of the liver's points, paper Eq. 2; full report: "
            "[pairs/report.md](pairs/report.md)).\n\nOverlays (grey: the target's liver; colours: "
            "the model at the result):\n\n" +
            PairOverlays(patient_dir, ReadPoseBank(bank, patient), agent, std::min(3, pairs),
                         a->seed, dir);
      WriteFileAtomic(dir / "report.md", md);
      if (frames)
        last = "patient 4's real frames by the frame search: " + frames->summary +
               " (overlays in " + (dir / "frames").string() + "); " + last;
      std::printf("\ndemo done in %s: %s. Report: %s\n", elapsed().c_str(), last.c_str(),
                  (dir / "report.md").c_str());
      return;
    }

    // The user's own command for a new patient: rl/fit_agent.h splits the budget.
    const std::string run = (dir / "agent").string();
    Stage(3, n,
          "agent: fit-agent within " + Minutes(a->minutes) +
              " min (pose bank, pre-training, imitation of the greedy oracle, then PPO)");
    std::vector<std::string> fit = {
        "lapreg",       "fit-agent", "--patient", patient_dir, "--minutes", Minutes(a->minutes),
        "--eval-pairs", "0",         "--seed",    seed,        "--out",     run};
    if (fs::exists(dir / "agent" / "fit.json")) fit.push_back("--resume");  // or reuse, if done
    Run(fit);

    Stage(4, n, "evaluation on " + std::to_string(a->pairs) + " held-out pose pairs");
    const Patient patient = LoadPatientWithReference(patient_dir);
    const PoseBank poses = ReadPoseBank(bank, patient);
    Policy policy = LoadAgent(run, "auto", false);
    const auto tasks = HeldOutPairs(poses, a->pairs, a->seed + 1000);  // not the training seed
    EnvConfig env;
    env.size = policy->config.input_size;
    RegisterConfig rc;
    std::vector<std::string> rows;
    RegistrationSummary agent;
    double agent_seconds = 0;
    struct Controlled {
      Controller controller;
      const char* name;   // the report's row
      const char* meter;  // the progress line's label
    };
    for (const auto& [c, name, meter] :
         {Controlled{Controller::kAgent, "agent", "eval agent"},
          Controlled{Controller::kOracle, "greedy oracle (sees the true pose)", "eval oracle"},
          Controlled{Controller::kRandom, "random moves", "eval random"}}) {
      Progress progress(meter, int64_t(tasks.size()) * (rc.max_steps + 1), "steps");
      rc.on_progress = [&](int64_t done, int64_t) { progress.Update(done); };
      const auto regs = Register(c, &policy, patient, poses, env, tasks, rc);
      progress.Finish();
      rc.on_progress = nullptr;  // the meter ends with this controller
      const double s = progress.Seconds();
      const RegistrationSummary sum = Summarise(regs, kTerminateBelowM);
      rows.push_back(Row(name, sum, s));
      std::cout << rows.back() << "\n";
      if (c == Controller::kAgent) agent = sum, agent_seconds = s;
    }

    Stage(5, n, "report with overlays");
    std::string md = "# lapreg demo\n\n" + (frames ? frames->md : "") +
                     "## The agent, trained here\n\nPatient `" + patient_dir + "`, " +
                     std::to_string(a->pairs) +
                     " held-out pose pairs, success = final m < 50 mm² (m: mean squared "
                     "distance of the liver's points, paper Eq. 2).\n\n| controller | success | "
                     "median final m (mm²) | median steps | s per registration (batched) |\n"
                     "|---|---|---|---|---|\n";
    for (const std::string& r : rows) md += r + "\n";
    md += "\nOverlays (grey: the target's liver; colours: the model at the agent's result):\n\n";
    md += PairOverlays(patient_dir, poses, run, std::min(3, a->pairs), a->seed, dir);
    const bool converged = agent.success_rate >= kConvergedRate;
    if (!converged)
      md +=
          "\n**Training did not converge**: the agent succeeds on fewer than 60 % of the pairs. "
          "Train longer (--minutes) or on a GPU.\n";
    WriteFileAtomic(dir / "report.md", md);
    std::printf(
        "\ndemo done in %s: the agent registers %.0f %% of %d held-out pairs (final m < 50 "
        "mm²), median final m %.1f mm², %.3f s per registration. Report: %s\n",
        elapsed().c_str(), 100 * agent.success_rate, a->pairs, agent.median_final_m,
        agent_seconds / a->pairs, (dir / "report.md").c_str());
    if (frames)
      std::printf("Patient 4's real frames by the frame search: %s (overlays in %s).\n",
                  frames->summary.c_str(), (dir / "frames").c_str());
    if (!converged)
      std::printf(
          "Training did not converge (success below %.0f %%): train longer with "
          "--minutes, or on a GPU.\n",
          100 * kConvergedRate);
  });
}

}  // namespace lapreg::cli
