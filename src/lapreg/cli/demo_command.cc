// Subcommand demo: first patient 4's real frames registered by the frame search (where
// ../shared/data is), then the whole method on one patient (the built-in phantom by default) in
// one command: pose bank, pre-training, PPO, evaluation against the oracle and random moves, a
// report with overlays. Each stage runs the subcommand a user would run, so the demo is also the
// worked example of the workflow; a stage whose output exists is reused.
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

}  // namespace

void AddDemoCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "demo", "The whole pipeline on the built-in phantom (or --patient): train, register, report");
  struct Args {
    std::string patient, out = "out/demo", data;
    bool no_frames = false;
    double minutes = 10;
    int pairs = 100;
    uint64_t seed = 1;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--patient", a->patient, "Patient folder (default: the built-in phantom)");
  cmd->add_option("--out", a->out, "Output folder")->capture_default_str();
  cmd->add_option("--minutes", a->minutes, "Training budget, pre-training and PPO together")
      ->capture_default_str();
  cmd->add_option("--pairs", a->pairs, "Held-out pose pairs to evaluate")->capture_default_str();
  cmd->add_option("--seed", a->seed, "Seed of every stage")->capture_default_str();
  cmd->add_option("--data", a->data,
                  "Folder holding patient4/ (default: $LAPREG_DATA, else ../shared/data)");
  cmd->add_flag("--no-frames", a->no_frames, "Skip the stage of patient 4's real frames");
  cmd->callback([=] {
    if (!(a->minutes > 0)) FailInput("--minutes", "must be > 0");
    if (a->pairs < 1) FailInput("--pairs", "must be >= 1");
    SetTorchThreads(0);  // the evaluation below runs here, also when every stage is reused
    const auto t0 = std::chrono::steady_clock::now();
    const fs::path dir(a->out);
    fs::create_directories(dir);
    const std::string seed = std::to_string(a->seed);
    const int n = 7;
    Stage(1, n, "patient 4's real frames: the frame search (no agent), overlays");
    std::optional<FrameRows> frames;
    if (a->no_frames)
      std::cout << "skipped (--no-frames)\n";
    else
      frames = RegisterPatient4Frames(DataFolder(a->data), dir, seed);
    std::string patient_dir = a->patient;
    Stage(2, n, "patient");
    if (patient_dir.empty()) {
      patient_dir = (dir / "phantom").string();
      if (fs::exists(dir / "phantom" / "patient.json"))
        std::cout << "reusing " << patient_dir << "\n";
      else
        Run({"lapreg", "phantom", "--out", patient_dir});
    }
    const std::string bank = (dir / "poses.bank").string();
    Stage(3, n, "pose bank (views around the reference pose showing the landmarks)");
    if (fs::exists(bank))
      std::cout << "reusing " << bank << "\n";
    else
      Run({"lapreg", "poses", "--patient", patient_dir, "--count", "20000", "--seed", seed, "--out",
           bank});
    const std::string encoder = (dir / "encoder.pt").string();
    const std::string pre_minutes = Minutes(0.3 * a->minutes);
    Stage(4, n,
          "warm start: pose-regression pre-training of the encoder (" + pre_minutes + " min)");
    if (fs::exists(encoder))
      std::cout << "reusing " << encoder << "\n";
    else
      Run({"lapreg", "pretrain", "--patient", patient_dir, "--poses", bank, "--preset", "lite",
           "--minutes", pre_minutes, "--steps", "1000000", "--seed", seed, "--out", encoder});
    const std::string run = (dir / "agent").string();
    const std::string rl_minutes = Minutes(0.7 * a->minutes);
    Stage(5, n, "agent: imitation of the greedy oracle, then PPO (" + rl_minutes + " min)");
    if (fs::exists(dir / "agent" / "agent.pt"))
      std::cout << "reusing " << run << "\n";
    else
      Run({"lapreg",
           "train",
           "--patient",
           patient_dir,
           "--poses",
           bank,
           "--encoder",
           encoder,
           "--out",
           run,
           "--minutes",
           rl_minutes,
           "--steps",
           "10000000",
           "--imitation-steps",
           std::to_string(int64_t(0.6 * 0.7 * a->minutes * 60 * 150)),
           "--freeze-fusion",
           "--eval-pairs",
           "0",
           "--seed",
           seed});

    Stage(6, n, "evaluation on " + std::to_string(a->pairs) + " held-out pose pairs");
    const Patient patient = LoadPatientWithReference(patient_dir);
    const PoseBank poses = ReadPoseBank(bank, patient);
    Policy policy = LoadAgent(run, "auto", false);
    const auto tasks = HeldOutPairs(poses, a->pairs, a->seed + 1000);  // not the training seed
    EnvConfig env;
    env.size = policy->config.input_size;
    RegisterConfig rc;
    std::vector<std::string> rows;
    RegistrationSummary agent;
    std::vector<Registration> agent_regs;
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
      if (c == Controller::kAgent) agent = sum, agent_regs = regs, agent_seconds = s;
    }

    Stage(7, n, "report with overlays");
    std::string md = "# lapreg demo\n\n" + (frames ? frames->md : "") +
                     "## The agent, trained here\n\nPatient `" + patient_dir + "`, " +
                     std::to_string(a->pairs) +
                     " held-out pose pairs, success = final m < 50 mm² (m: mean squared "
                     "distance of the liver's points, paper Eq. 2).\n\n| controller | success | "
                     "median final m (mm²) | median steps | s per registration (batched) |\n"
                     "|---|---|---|---|---|\n";
    for (const std::string& r : rows) md += r + "\n";
    md += "\nOverlays (grey: the target's liver; colours: the model at the agent's result):\n\n";
    for (int k = 0; k < std::min(3, a->pairs); ++k) {
      const std::string png = "overlay_" + std::to_string(k) + ".png";
      const std::string target = (dir / ("target_" + std::to_string(k) + ".json")).string();
      const std::string start = (dir / ("start_" + std::to_string(k) + ".json")).string();
      WritePoseFile(target, *tasks[k].target_pose);
      WritePoseFile(start, tasks[k].start);
      Run({"lapreg", "register", "--patient", patient_dir, "--agent", run, "--target-pose", target,
           "--init", start, "--out", (dir / ("result_" + std::to_string(k) + ".json")).string(),
           "--overlay", (dir / png).string()});
      md += "- pair " + std::to_string(k) + ": m " + std::to_string(int(agent_regs[k].m[0])) +
            " -> " + std::to_string(int(agent_regs[k].m_final())) + " mm² ![](" + png + ")\n";
    }
    const bool converged = agent.success_rate >= kConvergedRate;
    if (!converged)
      md +=
          "\n**Training did not converge**: the agent succeeds on fewer than 60 % of the pairs. "
          "Train longer (--minutes) or on a GPU.\n";
    WriteFileAtomic(dir / "report.md", md);
    const double secs =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf(
        "\ndemo done in %s: the agent registers %.0f %% of %d held-out pairs (final m < 50 "
        "mm²), median final m %.1f mm², %.3f s per registration. Report: %s\n",
        FormatDuration(secs).c_str(), 100 * agent.success_rate, a->pairs, agent.median_final_m,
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
