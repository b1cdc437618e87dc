// Subcommands of the registration environment: poses, rollout, target.
#include <algorithm>
#include <iostream>
#include <nlohmann/json.hpp>
#include <random>

#include "lapreg/cli/commands.h"
#include "lapreg/env/batch_env.h"
#include "lapreg/env/oracle.h"
#include "lapreg/env/real_target.h"
#include "lapreg/render/picture.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/npy.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/stats.h"

namespace fs = std::filesystem;

namespace lapreg::cli {

RolloutSummary Rollout(const Patient& patient, const PoseBank& bank, const std::string& policy,
                       int episodes, uint64_t seed, EnvConfig config) {
  if (policy != "oracle" && policy != "random")
    FailInput("--policy", "expected oracle or random, got '" + policy + "'");
  if (episodes < 1) FailInput("--episodes", "must be >= 1");
  config.seed = seed;
  config.num_envs = std::min(config.num_envs, episodes);
  BatchEnv env(patient, bank, config);
  env.Reset();
  std::mt19937_64 rng(seed ^ 0x5eedull);
  std::uniform_int_distribution<int> move(0, kNumMoves - 1), mode(0, 1);
  RolloutSummary s;
  // Only episodes that started before `episodes` were reached are counted, so that the result
  // does not favour short episodes.
  std::vector<int> episode_of(env.size());
  int started = env.size();
  for (int i = 0; i < env.size(); ++i) episode_of[i] = i;
  std::vector<Action> actions(env.size());
  while (int(s.final_m.size()) < episodes) {
    for (int i = 0; i < env.size(); ++i) {
      if (policy == "oracle") {
        const OracleChoice c = GreedyOracle(env.pose(i), env.target_pose(i), env.liver_moments(),
                                            config.steps, env.liver_centroid(), config.pivot);
        actions[i] = {c.move, c.mode, !c.improves};
      } else {
        actions[i] = {move(rng), StepMode(mode(rng)), false};
      }
    }
    env.Step(actions);
    const bool* done = env.done.data_ptr<bool>();
    for (int i = 0; i < env.size(); ++i) {
      if (!done[i]) continue;
      if (episode_of[i] < episodes && int(s.final_m.size()) < episodes) {
        s.final_m.push_back(env.m.data_ptr<double>()[i]);
        s.steps.push_back(env.steps.data_ptr<int32_t>()[i]);
      }
      episode_of[i] = started++;
    }
  }
  int successes = 0;
  for (double m : s.final_m) successes += m < 10.0;
  s.success_rate = double(successes) / s.final_m.size();
  s.median_final_m = Median(s.final_m);
  s.median_steps = Median(std::vector<double>(s.steps.begin(), s.steps.end()));
  return s;
}

void AddEnvCommands(CLI::App& app) {
  {
    auto* cmd = app.add_subcommand("poses", "Generate a pose bank around the reference pose");
    struct Args {
      std::string patient, out;
      PoseBankParams p;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--patient", a->patient, "Patient folder")->required();
    cmd->add_option("--count", a->p.candidates, "Candidate poses to draw")->capture_default_str();
    cmd->add_option("--rot-deg", a->p.rot_deg, "Rotation range per axis, +-")
        ->capture_default_str();
    cmd->add_option("--trans-mm", a->p.trans_mm, "Translation range per axis, +-")
        ->capture_default_str();
    cmd->add_option("--min-structures", a->p.min_structures,
                    "Visible structures a pose needs (of ligament, ridges, silhouette)")
        ->capture_default_str();
    cmd->add_option("--min-pixels", a->p.min_pixels, "Pixels that make a structure visible")
        ->capture_default_str();
    cmd->add_option("--size", a->p.size, "Render size of the visibility test")
        ->capture_default_str();
    cmd->add_option("--seed", a->p.seed, "Seed")->capture_default_str();
    cmd->add_option("--out", a->out, "Output pose bank file")->required();
    cmd->callback([=] {
      a->p.Validate();
      const Patient patient = LoadPatientWithReference(a->patient);
      Progress progress("poses", a->p.candidates, "candidates");
      int64_t kept = 0;
      const PoseBank bank = GeneratePoseBank(patient, a->p, [&](int64_t done, int64_t k) {
        kept = k;
        progress.Update(done, "kept " + std::to_string(k));
      });
      progress.Finish("kept " + std::to_string(kept));
      if (bank.poses.size() < 20)
        FailInput("--min-structures", "only " + std::to_string(bank.poses.size()) +
                                          " poses passed the visibility filter; relax it");
      WritePoseBank(a->out, bank);
      std::cout << "wrote " << a->out << ": " << bank.poses.size() << " of " << a->p.candidates
                << " poses (" << bank.Indices(Split::kTrain).size() << " training, "
                << bank.Indices(Split::kEval).size() << " evaluation)\n";
    });
  }
  {
    auto* cmd = app.add_subcommand("rollout", "Run a fixed policy in the environment");
    struct Args {
      std::string patient, poses, policy = "oracle";
      int episodes = 100, envs = 16, size = 64;
      uint64_t seed = 0;
      bool json = false;
      std::string pivot = "liver";
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--patient", a->patient, "Patient folder")->required();
    cmd->add_option("--poses", a->poses, "Pose bank file")->required();
    cmd->add_option("--policy", a->policy, "oracle or random")->capture_default_str();
    cmd->add_option("--episodes", a->episodes, "Episodes to run")->capture_default_str();
    cmd->add_option("--envs", a->envs, "Batched environments")->capture_default_str();
    cmd->add_option("--size", a->size, "Observation size")->capture_default_str();
    cmd->add_option("--pivot", a->pivot, "Rotation pivot: liver or camera")->capture_default_str();
    cmd->add_option("--seed", a->seed, "Seed")->capture_default_str();
    cmd->add_flag("--json", a->json, "Print JSON");
    cmd->callback([=] {
      const Patient patient = LoadPatientWithReference(a->patient);
      const PoseBank bank = ReadPoseBank(a->poses, patient);
      EnvConfig config;
      config.num_envs = a->envs;
      config.size = a->size;
      config.split = Split::kEval;
      if (a->pivot == "camera")
        config.pivot = Pivot::kCamera;
      else if (a->pivot != "liver")
        FailInput("--pivot", "expected liver or camera");
      const RolloutSummary s = Rollout(patient, bank, a->policy, a->episodes, a->seed, config);
      nlohmann::json j = {{"episodes", s.final_m.size()},
                          {"success_rate", s.success_rate},
                          {"median_final_m", s.median_final_m},
                          {"median_steps", s.median_steps}};
      if (a->json)
        std::cout << j.dump() << "\n";
      else
        std::cout << a->policy << ": " << s.final_m.size() << " episodes, success (m < 10 mm^2) "
                  << 100 * s.success_rate << "%, median final m " << s.median_final_m
                  << " mm^2, median steps " << s.median_steps << "\n";
    });
  }
  {
    auto* cmd = app.add_subcommand("target", "Build the target observation of a real frame");
    struct Args {
      std::string patient, frame_dir, frame, out, colours = "patient4", right_lobe = "auto";
      int size = 128;
      bool distance = false;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--patient", a->patient, "Patient folder (for the camera)")->required();
    cmd->add_option("--frame-dir", a->frame_dir, "Folder of the frame's files")->required();
    cmd->add_option("--frame", a->frame, "Frame name, e.g. 02")->required();
    cmd->add_option("--size", a->size, "Observation size")->capture_default_str();
    cmd->add_option("--colour-map", a->colours, "patient4 or p2ilf")->capture_default_str();
    cmd->add_option("--right-lobe", a->right_lobe,
                    "auto, left or right: image side of the "
                    "right lobe, for splitting the ridge")
        ->capture_default_str();
    cmd->add_flag("--depth-is-distance", a->distance, "The depth file holds distances");
    cmd->add_option("--out", a->out, "Output prefix: PREFIX.png, PREFIX.npy")->required();
    cmd->callback([=] {
      const Patient patient = LoadPatient(a->patient);
      TargetOptions opt;
      opt.size = a->size;
      opt.colours = ColourMap::Preset(a->colours);
      opt.depth_is_distance = a->distance;
      if (a->right_lobe == "left")
        opt.right_lobe = RightLobe::kImageLeft;
      else if (a->right_lobe == "right")
        opt.right_lobe = RightLobe::kImageRight;
      else if (a->right_lobe != "auto")
        FailInput("--right-lobe", "expected auto, left or right");
      const RealTarget t =
          BuildRealTarget(FrameFiles::Find(a->frame_dir, a->frame), patient.intrinsics, opt);
      WriteObservation(a->out, t.obs, t.size, t.size);
      std::cout << "wrote " << a->out << ".png and " << a->out << ".npy (float32 [6, " << t.size
                << ", " << t.size << "])\n";
    });
  }
}

}  // namespace lapreg::cli
