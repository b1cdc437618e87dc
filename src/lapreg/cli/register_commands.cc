// Subcommand register: the trained agent on one target, a rendered pose or a real frame.
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <sstream>
#include <tuple>

#include "lapreg/cli/commands.h"
#include "lapreg/eval/evaluation.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/optim/frame_search.h"
#include "lapreg/render/alignment.h"
#include "lapreg/render/picture.h"
#include "lapreg/rl/agent.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/json.h"
#include "lapreg/util/seeding.h"

namespace fs = std::filesystem;

namespace lapreg::cli {

namespace {
cv::Mat Grey(const cv::Mat& mask255) {
  cv::Mat grey;
  mask255.convertTo(grey, CV_8U, 80.0 / 255.0);
  return grey;
}
}  // namespace

cv::Mat RenderedBackground(const Patient& patient, const Mat4& cam_from_model) {
  const FrameRenderer renderer(patient);
  std::vector<float> obs = renderer.Render(cam_from_model);
  const size_t plane = size_t(renderer.height()) * renderer.width();
  return Grey(cv::Mat(renderer.height(), renderer.width(), CV_32F, obs.data() + kChMask * plane) >
              0.5f);
}

cv::Mat AnnotationBackground(const RealTarget& full) {
  // The target hides instrument pixels in every channel; the frame's mask holds them.
  cv::Mat mask(full.height, full.width, CV_8U);
  const size_t plane = size_t(full.height) * full.width;
  const float* liver = full.obs.data() + kChMask * plane;
  for (size_t i = 0; i < plane; ++i)
    mask.data[i] = (liver[i] > 0.5f || !full.visibility[i]) ? 255 : 0;
  return Grey(mask);
}

void AddCmaesOptions(CLI::App* cmd, CmaesRegistrationConfig& c) {
  cmd->add_option("--cmaes-size", c.size, "CMA-ES: render size of its cost, px")
      ->capture_default_str();
  cmd->add_option("--cmaes-renders", c.max_renders, "CMA-ES: renders at most per start")
      ->capture_default_str();
  cmd->add_option("--cmaes-sigma-mm", c.sigma_mm, "CMA-ES: initial translation step, mm")
      ->capture_default_str();
  cmd->add_option("--cmaes-sigma-deg", c.sigma_deg, "CMA-ES: initial rotation step, degrees")
      ->capture_default_str();
}

void AddSearchOptions(CLI::App* cmd, FrameSearchConfig& c, std::string* weights) {
  cmd->add_option("--search-screen", c.screen, "Search: pose-bank poses screened")
      ->capture_default_str();
  cmd->add_option("--search-keep", c.keep, "Search: screened poses kept as starts")
      ->capture_default_str();
  cmd->add_option("--search-restarts", c.restarts, "Search: IPOP restarts of CMA-ES")
      ->capture_default_str();
  cmd->add_option("--search-fine-starts", c.fine_starts, "Search: results refined at the fine size")
      ->capture_default_str();
  cmd->add_option("--search-coarse-width", c.coarse_width, "Search: coarse render width, px")
      ->capture_default_str();
  cmd->add_option("--search-fine-width", c.fine_width, "Search: fine render width, px")
      ->capture_default_str();
  cmd->add_option("--search-coarse-renders", c.coarse_renders,
                  "Search: CMA-ES renders per coarse start")
      ->capture_default_str();
  cmd->add_option("--search-restart-renders", c.restart_renders,
                  "Search: CMA-ES renders of the first restart (doubled at each)")
      ->capture_default_str();
  cmd->add_option("--search-fine-renders", c.fine_renders, "Search: CMA-ES renders per fine start")
      ->capture_default_str();
  cmd->add_option("--search-coarse-truncation", c.coarse_truncation,
                  "Alignment cost: coarse truncation, share of the image diagonal")
      ->capture_default_str();
  cmd->add_option("--search-fine-truncation", c.fine_truncation,
                  "Alignment cost: fine truncation, share of the image diagonal")
      ->capture_default_str();
  cmd->add_option("--align-weights", *weights,
                  "Alignment cost: weights of mask,ligament,ridge,silhouette")
      ->capture_default_str();
}

nlohmann::json SearchJson(const FrameSearchResult& r) {
  nlohmann::json distance = nlohmann::json::object();
  for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette})
    if (r.alignment.distance[c] >= 0)
      distance[c == kChRidgeRight && r.alignment.merged_ridges ? "ridge" : ChannelName(c)] =
          r.alignment.distance[c];
  return {{"cost", r.alignment.cost},
          {"dice", r.alignment.dice},
          {"distance", distance},
          {"renders", r.renders},
          {"origin", r.origin}};
}

void ParseAlignWeights(const std::string& text, AlignmentSettings& a) {
  std::stringstream ss(text);
  std::vector<double> w;
  for (std::string item; std::getline(ss, item, ',');) {
    try {
      size_t used = 0;
      w.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      FailInput("--align-weights", "expected four numbers mask,ligament,ridge,silhouette");
    }
  }
  if (w.size() != 4)
    FailInput("--align-weights", "expected four numbers mask,ligament,ridge,silhouette");
  a.mask_weight = w[0], a.ligament_weight = w[1], a.ridge_weight = w[2], a.silhouette_weight = w[3];
  a.Validate();
}

std::string AlignWeightsText(const AlignmentSettings& a) {
  std::ostringstream ss;
  ss << a.mask_weight << "," << a.ligament_weight << "," << a.ridge_weight << ","
     << a.silhouette_weight;
  return ss.str();
}

TargetViews LoadTargetViews(const Patient& patient, const std::optional<Mat4>& target_pose,
                            const FrameChoice& frame, int agent_size,
                            const AlignmentSettings& weights, const FrameImages* images) {
  TargetViews v;
  v.target_pose = target_pose;
  v.alignment = weights;
  v.alignment.merge_ridges = false;
  v.alignment.complete_target = target_pose.has_value();
  if (target_pose) {
    if (agent_size > 0) v.agent_obs = ObserveOne(patient, *target_pose, agent_size);
    v.search = RenderedTarget(patient, *target_pose);
    return v;
  }
  auto read = std::make_shared<FrameImages>(images ? *images : ReadFrame(patient, frame));
  if (agent_size > 0) {
    RealTarget t = LoadFrameTarget(*read, frame, agent_size);
    v.agent_obs = std::move(t.obs);
    v.agent_visibility = std::move(t.visibility);
  }
  v.alignment.merge_ridges = read->ridges_merged();
  // Built once per width: a search and a tracker ask for the same sizes again.
  auto built = std::make_shared<std::map<int, RealTarget>>();
  v.search = [read, frame, built](int width) {
    auto it = built->find(width);
    if (it == built->end())
      it = built->emplace(width, LoadFrameTargetAtWidth(*read, frame, width)).first;
    return it->second;
  };
  return v;
}

void AddRegisterCommands(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "register", "Register the model to a target (a pose or a real frame): agent or CMA-ES");
  struct Args {
    std::string patient, agent, target_pose, init, poses, out, overlay, image,
        method = "rl", refine, fallback = "confidence";
    std::string device = "auto";
    FrameChoice frame;
    int init_random = 0, threads = 0;
    bool no_step_mode = false, bf16 = false;
    RegisterConfig rc;
    FrameSearchConfig search;
    std::string weights = AlignWeightsText(FrameSearchConfig{}.alignment);
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--patient", a->patient, "Patient folder")->required();
  cmd->add_option("--agent", a->agent, "RUN_DIR of lapreg train (or its agent.pt)");
  cmd->add_option("--method", a->method, "rl (the agent), cmaes (no agent) or rl+cmaes")
      ->capture_default_str();
  cmd->add_option("--refine", a->refine, "cmaes: refine the agent's result (= --method rl+cmaes)");
  cmd->add_option("--target-pose", a->target_pose, "Target: the view from this pose file");
  AddFrameOptions(cmd, a->frame);
  cmd->add_option("--init", a->init,
                  "Start: a pose file, or 'search' (the pose-bank pose whose render best "
                  "matches the target)");
  cmd->add_option("--init-random", a->init_random,
                  "Start from K random pose-bank poses at once; the most confident (rl) or "
                  "lowest-cost (cmaes) result wins");
  cmd->add_option("--poses", a->poses, "Pose bank (for --init search and --init-random)");
  cmd->add_option("--seed", a->rc.seed, "Seed of --init-random and of the search")
      ->capture_default_str();
  cmd->add_option("--threshold", a->rc.threshold, "Terminate probability that ends")
      ->capture_default_str();
  cmd->add_option("--max-steps", a->rc.max_steps, "Step limit")->capture_default_str();
  cmd->add_flag("--no-step-mode", a->no_step_mode, "Always coarse steps (ablation)");
  AddFallbackOption(cmd, &a->fallback);
  AddSearchOptions(cmd, a->search, &a->weights);
  AddComputeOptions(cmd, &a->device, &a->bf16);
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
    if (!a->refine.empty() && a->refine != "cmaes") FailInput("--refine", "expected cmaes");
    std::string method_name = a->method;
    if (!a->refine.empty()) {
      if (a->method != "rl") FailInput("--refine", "refines the agent; leave --method at rl");
      method_name = "rl+cmaes";
    }
    const std::vector<Method> methods = ParseMethods(method_name, "--method");
    if (methods.size() != 1) FailInput("--method", "give one method");
    const Method method = methods[0];
    if (NeedsAgent(methods) && a->agent.empty())
      FailInput("--agent", "--method " + method_name + " needs a trained agent");
    const bool search = a->init == "search";
    if (a->init.empty() == (a->init_random == 0))
      FailInput("--init", "give --init POSE.json, --init search or --init-random K");
    if (a->init_random < 0) FailInput("--init-random", "must be >= 1");
    if ((search || a->init_random > 0) && a->poses.empty())
      FailInput("--poses", "--init search and --init-random need the pose bank");
    if (!a->image.empty() && a->overlay.empty())
      FailInput("--image", "is the background of --overlay; give --overlay too");
    const bool align_fallback = AlignFallback(a->fallback);
    FrameSearchConfig sc = a->search;
    ParseAlignWeights(a->weights, sc.alignment);
    sc.seed = StreamSeed(a->rc.seed, 0xc3a5ull);
    sc.Validate();

    const Patient patient = LoadPatient(a->patient);
    std::optional<Policy> policy;
    if (NeedsAgent(methods)) policy = LoadAgent(a->agent, a->device, a->bf16);
    const int S = policy ? (*policy)->config.input_size : 0;
    const PoseBank bank = a->poses.empty() ? PoseBank{} : ReadPoseBank(a->poses, patient);
    RegisterConfig rc = a->rc;
    rc.step_head = !a->no_step_mode;
    rc.align_fallback = align_fallback;

    // The target, as each method sees it.
    const std::optional<Mat4> target_pose =
        by_pose ? std::optional<Mat4>(ReadPoseFile(a->target_pose)) : std::nullopt;
    // A real frame's files, read once for the target's views and the overlay.
    const std::optional<FrameImages> images =
        by_frame ? std::optional<FrameImages>(ReadFrame(patient, a->frame)) : std::nullopt;
    const TargetViews views = LoadTargetViews(patient, target_pose, a->frame, S, sc.alignment,
                                              images ? &*images : nullptr);

    // The starts.
    std::vector<Mat4> starts;
    if (a->init_random > 0) {
      starts = RandomStarts(bank, a->init_random, rc.seed);
    } else if (search) {
      if (bank.poses.empty()) FailInput("--poses", "the pose bank holds no poses");
      // Matched at the agent's size, or at the search's coarse size without an agent.
      if (S) {
        const Renderer renderer(patient, ObservationSettings::Square(S));
        starts.push_back(bank.poses[BestAligned(renderer, bank.poses, views.agent_obs,
                                                views.agent_visibility, views.alignment)]);
      } else {
        const RealTarget t = views.search(sc.coarse_width);
        AlignmentSettings coarse = views.alignment;
        coarse.truncation = sc.coarse_truncation;
        starts.push_back(bank.poses[BestAligned(SearchRenderer(patient, sc.coarse_width),
                                                bank.poses, t.obs, t.visibility, coarse)]);
      }
    } else {
      starts.push_back(ReadPoseFile(a->init));
    }

    const TargetRegistration result =
        RegisterTarget(method, policy ? &*policy : nullptr, patient, bank, starts, views, rc, sc);
    const double m_final =
        target_pose
            ? PoseError(RelativePose(*target_pose, result.cam_from_model), patient.liver_moments)
            : NAN;
    nlohmann::json out = {{"method", MethodName(method)},
                          {"cam_from_model", PoseToJson(result.cam_from_model)},
                          {"seconds", result.seconds},
                          {"renders", result.renders},
                          {"init", a->init_random > 0 ? "random" : (search ? "search" : "file")},
                          {"m_final", NumberOrNull(m_final)}};
    std::string summary;
    if (!result.rl.empty()) {
      const Registration& r = result.rl[result.rl_best];
      nlohmann::json inits = nlohmann::json::array();
      for (size_t k = 0; k < result.rl.size(); ++k)
        inits.push_back({{"start", PoseToJson(starts[k])},
                         {"cam_from_model", PoseToJson(result.rl[k].cam_from_model)},
                         {"steps", result.rl[k].steps},
                         {"confident", result.rl[k].confident},
                         {"p_terminate", result.rl[k].p_terminate[result.rl[k].chosen]},
                         {"m_final", NumberOrNull(result.rl[k].m_final())}});
      nlohmann::json m = nlohmann::json::array();
      for (double x : r.m) m.push_back(NumberOrNull(x));
      out["steps"] = r.steps;
      out["chosen_step"] = r.chosen;
      out["confident"] = r.confident;
      out["threshold"] = rc.threshold;
      out["max_steps"] = rc.max_steps;
      out["step_mode"] = rc.step_head;
      out["fallback"] = a->fallback;
      out["p_terminate"] = r.p_terminate;
      out["m"] = target_pose ? m : nlohmann::json();
      out["inits"] = inits;
      char buf[160];
      std::snprintf(buf, sizeof buf, "the agent in %d steps (%s, p_terminate %.2f)", r.steps,
                    r.confident         ? "confident"
                    : rc.align_fallback ? "best-aligned visited state, none confident"
                                        : "most confident step of the limit",
                    r.p_terminate[r.chosen]);
      summary = buf;
    }
    if (result.search) {
      out["search"] = SearchJson(*result.search);
      char buf[160];
      std::snprintf(buf, sizeof buf, "%sthe frame search (cost %.3f from %s, %d renders)",
                    summary.empty() ? "" : "; refined by ", result.search->alignment.cost,
                    result.search->origin.c_str(), result.search->renders);
      summary += buf;
    }
    if (!a->overlay.empty()) {
      const std::string what = a->image.empty() ? a->overlay : a->image;
      const cv::Mat image =
          a->image.empty() ? cv::Mat() : ReadImageFile(a->image, cv::IMREAD_UNCHANGED);
      // A real frame's overlay shows its annotation beside the model; a rendered target's, the
      // model over the target's liver. Without an RGB frame, the liver's grey is the target's.
      cv::Mat picture;
      if (target_pose) {
        picture =
            DrawModelOver(patient, result.cam_from_model,
                          image.empty() ? RenderedBackground(patient, *target_pose) : image, what);
      } else {
        const RealTarget full = LoadFrameTarget(*images, a->frame, 0);
        picture = DrawComparison(FrameRenderer(patient).Render(result.cam_from_model),
                                 image.empty() ? AnnotationBackground(full) : image, full,
                                 a->frame.frame + ", " + MethodName(method), what);
      }
      StagedPath json(a->out, StagedPath::Kind::kFile);
      WriteFileAtomic(json.path(), out.dump(2) + "\n");
      WritePng(a->overlay, picture);
      json.Commit();
    } else {
      WriteFileAtomic(a->out, out.dump(2) + "\n");
    }
    std::printf("registered by %s in %.2f s%s. Wrote %s%s%s\n", summary.c_str(), result.seconds,
                target_pose ? (", final m " + std::to_string(m_final) + " mm^2").c_str() : "",
                a->out.c_str(), a->overlay.empty() ? "" : " and ", a->overlay.c_str());
  });
}

}  // namespace lapreg::cli
