// Subcommand register: the trained agent on one target, a rendered pose or a real frame.
#include <chrono>
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "lapreg/cli/commands.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/render/picture.h"
#include "lapreg/rl/agent.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/seeding.h"

namespace fs = std::filesystem;

namespace lapreg::cli {
namespace {

// A grey picture of the target's liver at full resolution, for overlays without an RGB frame.
cv::Mat TargetBackground(const Patient& patient, const std::optional<Mat4>& target_pose,
                         const FrameChoice& frame) {
  cv::Mat mask;
  if (target_pose) {
    ObservationSettings s;
    s.raster.height = patient.intrinsics.height;
    s.raster.width = patient.intrinsics.width;
    const Renderer renderer(patient, s);
    const size_t plane = size_t(s.raster.height) * s.raster.width;
    std::vector<float> obs(kNumChannels * plane);
    renderer.Observe({*target_pose}, obs.data());
    mask = cv::Mat(s.raster.height, s.raster.width, CV_32F, obs.data() + kChMask * plane) > 0.5f;
  } else {
    mask = ReadImage(FrameFiles::Find(frame.dir, frame.frame).liver_mask);
    if (mask.channels() > 1) cv::cvtColor(mask, mask, cv::COLOR_BGR2GRAY);
    mask = mask > 0;
  }
  cv::Mat grey;
  mask.convertTo(grey, CV_8U, 80.0 / 255.0);
  return grey;
}

}  // namespace

void AddRegisterCommands(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "register", "Register the model to a target (a pose or a real frame) with a trained agent");
  struct Args {
    std::string patient, agent, target_pose, init, poses, out, overlay, image;
    std::string device = "auto";
    FrameChoice frame;
    int init_random = 0, threads = 0;
    bool no_step_mode = false;
    RegisterConfig rc;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--patient", a->patient, "Patient folder")->required();
  cmd->add_option("--agent", a->agent, "RUN_DIR of lapreg train (or its agent.pt)")->required();
  cmd->add_option("--target-pose", a->target_pose, "Target: the view from this pose file");
  AddFrameOptions(cmd, a->frame);
  cmd->add_option("--init", a->init,
                  "Start: a pose file, or 'search' (the pose-bank pose whose render best "
                  "matches the target)");
  cmd->add_option("--init-random", a->init_random,
                  "Start from K random pose-bank poses at once; the most confident result wins");
  cmd->add_option("--poses", a->poses, "Pose bank (for --init search and --init-random)");
  cmd->add_option("--seed", a->rc.seed, "Seed of --init-random")->capture_default_str();
  cmd->add_option("--threshold", a->rc.threshold, "Terminate probability that ends")
      ->capture_default_str();
  cmd->add_option("--max-steps", a->rc.max_steps, "Step limit")->capture_default_str();
  cmd->add_flag("--no-step-mode", a->no_step_mode, "Always coarse steps (ablation)");
  cmd->add_option("--device", a->device, "cpu, cuda or auto")->capture_default_str();
  cmd->add_option("--threads", a->threads, "CPU threads (0 = all)")->capture_default_str();
  cmd->add_option("--out", a->out, "Result JSON")->required();
  cmd->add_option("--overlay", a->overlay, "Also draw the result over the target (PNG)");
  cmd->add_option("--image", a->image, "RGB frame to draw the overlay on");
  cmd->callback([=] {
    SetTorchThreads(a->threads);
    const bool by_pose = !a->target_pose.empty(), by_frame = !a->frame.dir.empty();
    if (by_pose == by_frame)
      FailInput("--target-pose", "give either --target-pose FILE or --frame-dir DIR --frame NN");
    if (by_frame && a->frame.frame.empty()) FailInput("--frame", "--frame-dir needs --frame NN");
    const bool search = a->init == "search";
    if (a->init.empty() == (a->init_random == 0))
      FailInput("--init", "give --init POSE.json, --init search or --init-random K");
    if (a->init_random < 0) FailInput("--init-random", "must be >= 1");
    if ((search || a->init_random > 0) && a->poses.empty())
      FailInput("--poses", "--init search and --init-random need the pose bank");
    if (!a->image.empty() && a->overlay.empty())
      FailInput("--image", "is the background of --overlay; give --overlay too");

    const Patient patient = LoadPatient(a->patient);
    Policy policy = LoadPolicy(AgentCheckpoint(a->agent), ResolveDevice(a->device, "--device"));
    const int S = policy->config.input_size;
    const PoseBank bank = a->poses.empty() ? PoseBank{} : ReadPoseBank(a->poses, patient);
    RegisterConfig rc = a->rc;
    rc.step_head = !a->no_step_mode;

    // The target, as the agent sees it.
    std::optional<Mat4> target_pose;
    std::vector<float> target_obs;
    if (by_pose) {
      target_pose = ReadPoseFile(a->target_pose);
      ObservationSettings s;
      s.raster.height = s.raster.width = S;
      target_obs.resize(size_t(kNumChannels) * S * S);
      Renderer(patient, s).Observe({*target_pose}, target_obs.data());
    } else {
      RealTarget t = LoadFrameTarget(patient, a->frame, S);
      target_obs = std::move(t.obs);
      rc.visibility = std::move(t.visibility);
    }

    // The starts.
    std::vector<Mat4> starts;
    if (a->init_random > 0) {
      if (bank.poses.empty()) FailInput(a->poses, "holds no poses");
      std::mt19937_64 rng(StreamSeed(rc.seed, 0x1417ull));
      std::uniform_int_distribution<size_t> pick(0, bank.poses.size() - 1);
      for (int k = 0; k < a->init_random; ++k) starts.push_back(bank.poses[pick(rng)]);
    } else if (search) {
      starts.push_back(SearchStart(patient, bank.poses, target_obs, rc.visibility, S));
    } else {
      starts.push_back(ReadPoseFile(a->init));
    }

    std::vector<RegistrationTask> tasks;
    for (const Mat4& s : starts) tasks.push_back({s, target_pose, target_obs});
    EnvConfig env;
    env.size = S;
    const auto t0 = std::chrono::steady_clock::now();
    const std::vector<Registration> regs =
        Register(Controller::kAgent, &policy, patient, bank, env, tasks, rc);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    size_t best = 0;  // the most confident of the starts
    for (size_t k = 1; k < regs.size(); ++k)
      if (regs[k].p_terminate[regs[k].chosen] > regs[best].p_terminate[regs[best].chosen]) best = k;
    const Registration& r = regs[best];

    auto number_or_null = [](double x) {
      return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json();
    };
    nlohmann::json inits = nlohmann::json::array();
    for (size_t k = 0; k < regs.size(); ++k)
      inits.push_back({{"start", PoseToJson(starts[k])},
                       {"cam_from_model", PoseToJson(regs[k].cam_from_model)},
                       {"steps", regs[k].steps},
                       {"confident", regs[k].confident},
                       {"p_terminate", regs[k].p_terminate[regs[k].chosen]},
                       {"m_final", number_or_null(regs[k].m_final())}});
    nlohmann::json m = nlohmann::json::array();
    for (double x : r.m) m.push_back(number_or_null(x));
    const nlohmann::json result = {
        {"cam_from_model", PoseToJson(r.cam_from_model)},
        {"steps", r.steps},
        {"chosen_step", r.chosen},
        {"confident", r.confident},
        {"seconds", seconds},
        {"threshold", rc.threshold},
        {"max_steps", rc.max_steps},
        {"step_mode", rc.step_head},
        {"init", a->init_random > 0 ? "random" : (search ? "search" : "file")},
        {"p_terminate", r.p_terminate},
        {"m", target_pose ? m : nlohmann::json()},
        {"m_final", number_or_null(r.m_final())},
        {"inits", inits}};
    if (!a->overlay.empty()) {
      const cv::Mat background =
          a->image.empty() ? TargetBackground(patient, target_pose, a->frame) : ReadImage(a->image);
      const cv::Mat picture = DrawModelOver(patient, r.cam_from_model, background,
                                            a->image.empty() ? a->overlay : a->image);
      StagedPath json(a->out, StagedPath::Kind::kFile);
      WriteFileAtomic(json.path(), result.dump(2) + "\n");
      WritePng(a->overlay, picture);
      json.Commit();
    } else {
      WriteFileAtomic(a->out, result.dump(2) + "\n");
    }
    std::printf("registered in %d steps (%s, p_terminate %.2f) in %.2f s%s. Wrote %s%s%s\n",
                r.steps, r.confident ? "confident" : "most confident step of the limit",
                r.p_terminate[r.chosen], seconds,
                target_pose ? (", final m " + std::to_string(r.m_final()) + " mm^2").c_str() : "",
                a->out.c_str(), a->overlay.empty() ? "" : " and ", a->overlay.c_str());
  });
}

}  // namespace lapreg::cli
