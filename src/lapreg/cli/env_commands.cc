// Subcommands of the registration environment: poses, rollout, target.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>

#include "lapreg/cli/commands.h"
#include "lapreg/env/batch_env.h"
#include "lapreg/env/oracle.h"
#include "lapreg/env/real_target.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/render/picture.h"
#include "lapreg/rl/agent.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/npy.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/stats.h"

namespace fs = std::filesystem;

namespace lapreg::cli {

void AddFrameOptions(CLI::App* cmd, FrameChoice& f) {
  cmd->add_option("--frame-dir", f.dir, "Folder of the frame's files");
  cmd->add_option("--frame", f.frame, "Frame name, e.g. 02");
  cmd->add_option("--colour-map", f.colours, "Contour colours: patient4 or p2ilf")
      ->capture_default_str();
  cmd->add_option("--right-lobe", f.right_lobe,
                  "auto, left or right: image side of the right lobe, for splitting the ridge")
      ->capture_default_str();
  cmd->add_flag("--depth-is-distance", f.depth_is_distance, "The depth file holds distances");
}

namespace {
TargetOptions FrameTargetOptions(const FrameChoice& f, int size) {
  TargetOptions opt;
  opt.size = size;
  opt.full_resolution = size == 0;
  opt.colours = ColourMap::Preset(f.colours);
  opt.depth_is_distance = f.depth_is_distance;
  if (f.right_lobe == "left")
    opt.right_lobe = RightLobe::kImageLeft;
  else if (f.right_lobe == "right")
    opt.right_lobe = RightLobe::kImageRight;
  else if (f.right_lobe != "auto")
    FailInput("--right-lobe", "expected auto, left or right");
  return opt;
}
}  // namespace

FrameImages ReadFrame(const Patient& patient, const FrameChoice& f) {
  const TargetOptions opt = FrameTargetOptions(f, 0);  // validates the flags first
  return FrameImages::Read(FrameFiles::Find(f.dir, f.frame), patient.intrinsics, opt);
}

RealTarget LoadFrameTarget(const FrameImages& images, const FrameChoice& f, int size) {
  return BuildRealTarget(images, FrameTargetOptions(f, size));
}

RealTarget LoadFrameTargetAtWidth(const FrameImages& images, const FrameChoice& f, int width) {
  TargetOptions opt = FrameTargetOptions(f, 128);
  opt.width = width;
  return BuildRealTarget(images, opt);
}

RealTarget LoadFrameTarget(const Patient& patient, const FrameChoice& f, int size) {
  return LoadFrameTarget(ReadFrame(patient, f), f, size);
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
      const PoseBank bank =
          GeneratePoseBankShown(patient, a->p, "poses", "--min-structures", "relax it");
      WritePoseBank(a->out, bank);
      std::cout << "wrote " << a->out << ": " << bank.poses.size() << " of " << a->p.candidates
                << " poses (" << bank.Indices(Split::kTrain).size() << " training, "
                << bank.Indices(Split::kEval).size() << " evaluation)\n";
    });
  }
  {
    auto* cmd = app.add_subcommand(
        "rollout",
        "Register held-out pose pairs with the agent, the greedy oracle or random moves");
    struct Args {
      std::string patient, poses, policy = "oracle", agent, pivot = "liver", device = "auto";
      int episodes = 100, envs = 64, size = 64;
      RegisterConfig rc;
      double success_m = 50;
      int threads = 0;
      bool bf16 = false;
      bool json = false;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--patient", a->patient, "Patient folder")->required();
    cmd->add_option("--poses", a->poses, "Pose bank file")->required();
    cmd->add_option("--policy", a->policy, "agent, oracle or random")->capture_default_str();
    cmd->add_option("--agent", a->agent,
                    "For --policy agent: RUN_DIR of lapreg train, or a checkpoint file");
    cmd->add_option("--episodes", a->episodes, "Pose pairs to register")->capture_default_str();
    cmd->add_option("--envs", a->envs, "Registrations run side by side")->capture_default_str();
    cmd->add_option("--size", a->size, "Observation size (the agent's own for --policy agent)")
        ->capture_default_str();
    cmd->add_option("--pivot", a->pivot, "Rotation pivot: liver or camera")->capture_default_str();
    cmd->add_option("--max-steps", a->rc.max_steps, "Step limit")->capture_default_str();
    cmd->add_option("--threshold", a->rc.threshold, "Terminate probability that ends (agent)")
        ->capture_default_str();
    cmd->add_option("--success-m", a->success_m, "Success: final m below this, mm^2")
        ->capture_default_str();
    AddComputeOptions(cmd, &a->device, &a->bf16);
    cmd->add_option("--seed", a->rc.seed, "Seed of the pairs and of random moves")
        ->capture_default_str();
    cmd->add_option("--threads", a->threads, "CPU threads (0 = all)")->capture_default_str();
    cmd->add_flag("--json", a->json, "Print JSON");
    cmd->callback([=] {
      SetTorchThreads(a->threads);
      const Controller controller = ParseController(a->policy, "--policy");
      if (a->episodes < 1) FailInput("--episodes", "must be >= 1");
      const Patient patient = LoadPatientWithReference(a->patient);
      const PoseBank bank = ReadPoseBank(a->poses, patient);
      EnvConfig config;
      config.size = a->size;
      if (a->pivot == "camera")
        config.pivot = Pivot::kCamera;
      else if (a->pivot != "liver")
        FailInput("--pivot", "expected liver or camera");
      std::optional<Policy> policy;
      if (controller == Controller::kAgent) {
        if (a->agent.empty()) FailInput("--agent", "--policy agent needs --agent");
        policy = LoadAgent(a->agent, a->device, a->bf16);
        config.size = (*policy)->config.input_size;
      }
      a->rc.batch = a->envs;
      const auto t0 = std::chrono::steady_clock::now();
      const auto regs = Register(controller, policy ? &*policy : nullptr, patient, bank, config,
                                 HeldOutPairs(bank, a->episodes, a->rc.seed), a->rc);
      const double secs =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const RegistrationSummary s = Summarise(regs, a->success_m);
      nlohmann::json j = {{"policy", a->policy},
                          {"episodes", s.count},
                          {"success_below_m", a->success_m},
                          {"success_rate", s.success_rate},
                          {"median_final_m", s.median_final_m},
                          {"q25_final_m", s.q25_final_m},
                          {"q75_final_m", s.q75_final_m},
                          {"median_steps", s.median_steps},
                          {"confident_rate", s.confident_rate},
                          {"seconds", secs}};
      if (a->json)
        std::cout << j.dump() << "\n";
      else
        std::printf(
            "%s: %d pairs, success (m < %g mm^2) %.1f%%, final m median %.1f mm^2 "
            "(quartiles %.1f / %.1f), median steps %.0f, %.1f%% ended confident, "
            "%.1f s\n",
            a->policy.c_str(), s.count, a->success_m, 100 * s.success_rate, s.median_final_m,
            s.q25_final_m, s.q75_final_m, s.median_steps, 100 * s.confident_rate, secs);
    });
  }
  {
    auto* cmd = app.add_subcommand("target", "Build the target observation of a real frame");
    struct Args {
      std::string patient, out;
      FrameChoice frame;
      int size = 128;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--patient", a->patient, "Patient folder (for the camera)")->required();
    AddFrameOptions(cmd, a->frame);
    cmd->add_option("--size", a->size, "Observation size")->capture_default_str();
    cmd->add_option("--out", a->out, "Output prefix: PREFIX.png, PREFIX.npy")->required();
    cmd->callback([=] {
      if (a->frame.dir.empty() || a->frame.frame.empty())
        FailInput("--frame-dir", "give --frame-dir DIR and --frame NN");
      const Patient patient = LoadPatient(a->patient);
      const RealTarget t = LoadFrameTarget(patient, a->frame, a->size);
      WriteObservation(a->out, t.obs, t.height, t.width);
      std::cout << "wrote " << a->out << ".png and " << a->out << ".npy (float32 [6, " << t.height
                << ", " << t.width << "])\n";
    });
  }
}

}  // namespace lapreg::cli
