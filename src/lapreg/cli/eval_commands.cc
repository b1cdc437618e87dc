// Subcommands eval (the paper's synthetic protocol) and eval-frames (real frames, image-space
// alignment at full resolution), each method side by side.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <set>

#include "lapreg/cli/commands.h"
#include "lapreg/env/synthetic_frame.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/net/pretrain.h"
#include "lapreg/render/picture.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/json.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/seeding.h"
#include "lapreg/util/stats.h"

namespace fs = std::filesystem;

namespace lapreg::cli {

void AddMethodOptions(CLI::App* cmd, MethodArgs& a, bool one_method) {
  cmd->add_option("--patient", a.patient, "Patient folder")->required();
  cmd->add_option("--agent", a.agent, "RUN_DIR of lapreg train (or its agent.pt)");
  cmd->add_option("--poses", a.poses, "Pose bank (pairs, random initialisations)")->required();
  if (one_method)
    cmd->add_option("--method", a.methods, "rl, cmaes or rl+cmaes (default: rl with --agent)");
  else
    cmd->add_option("--methods", a.methods, "Comma list of rl, cmaes, rl+cmaes")
        ->capture_default_str();
  cmd->add_option("--threshold", a.cfg.threshold, "Terminate threshold of rl and rl+cmaes")
      ->capture_default_str();
  cmd->add_option("--max-steps", a.cfg.max_steps, "Step limit of the agent")->capture_default_str();
  cmd->add_flag("--no-step-mode", a.no_step_mode, "Always coarse steps (ablation)");
  AddFallbackOption(cmd, &a.fallback);
  cmd->add_option("--seed", a.cfg.seed, "Seed")->capture_default_str();
  AddComputeOptions(cmd, &a.device, &a.bf16);
  cmd->add_option("--threads", a.threads, "CPU threads (0 = all)")->capture_default_str();
  cmd->add_option("--out", a.out, "Report folder")->required();
}

LoadedMethods LoadMethods(MethodArgs& a) {
  SetTorchThreads(a.threads);
  a.cfg.methods = ParseMethods(a.methods, "--methods");
  a.cfg.step_mode = !a.no_step_mode;
  a.cfg.align_fallback = AlignFallback(a.fallback);
  if (!(a.cfg.threshold > 0 && a.cfg.threshold <= 1))
    FailInput("--threshold", "must lie in (0, 1]");
  if (a.cfg.max_steps < 0) FailInput("--max-steps", "must be >= 0");
  if (!(a.cfg.refine_scale > 0)) FailInput("--refine-scale", "must be > 0");
  if (NeedsAgent(a.cfg.methods) && a.agent.empty())
    FailInput("--agent", "--methods " + a.methods + " needs a trained agent");
  LoadedMethods l;
  l.patient = LoadPatientWithReference(a.patient);
  l.bank = ReadPoseBank(a.poses, l.patient);
  if (NeedsAgent(a.cfg.methods)) l.policy = LoadAgent(a.agent, a.device, a.bf16);
  CmaesRenderer(l.patient, a.cfg.cmaes);  // validates --cmaes-size before any work
  ParseAlignWeights(a.weights, a.cfg.search.alignment);
  a.cfg.search.Validate();
  return l;
}

namespace {

// The frames of a folder: every NN with an NN_liver_mask.png, in name order.
std::vector<std::string> FramesIn(const fs::path& dir) {
  if (!fs::is_directory(dir)) FailInput(dir, "no such frame folder");
  const std::string suffix = "_liver_mask.png";
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string f = e.path().filename().string();
    if (f.size() > suffix.size() && f.compare(f.size() - suffix.size(), suffix.size(), suffix) == 0)
      names.insert(f.substr(0, f.size() - suffix.size()));
  }
  if (names.empty()) FailInput(dir, "holds no NN_liver_mask.png");
  return {names.begin(), names.end()};
}

}  // namespace

std::vector<std::string> FrameList(const FrameChoice& frame, const std::string& list) {
  if (frame.dir.empty()) FailInput("--frame-dir", "is required");
  if (!frame.frame.empty()) FailInput("--frame", "use --frames for a list of frames");
  std::vector<std::string> frames;
  if (list.empty()) {
    frames = FramesIn(frame.dir);
  } else {
    std::stringstream ss(list);
    for (std::string f; std::getline(ss, f, ',');) frames.push_back(f);
  }
  for (const std::string& f : frames) FrameFiles::Find(frame.dir, f);  // fail early
  return frames;
}

FrameTargets LoadFrameTargets(const Patient& patient, const FrameChoice& frame, int agent_size,
                              const AlignmentSettings& weights) {
  const FrameImages images = ReadFrame(patient, frame);
  FrameTargets t;
  t.views = LoadTargetViews(patient, std::nullopt, frame, agent_size, weights, &images);
  t.full = LoadFrameTarget(images, frame, 0);
  t.truth = FramePoseFile(frame.dir, frame.frame);
  return t;
}

std::vector<Mat4> FrameStarts(const PoseBank& bank, int inits, uint64_t seed, size_t index) {
  return RandomStarts(bank, inits, StreamSeed(seed, index));
}

std::string Px(double x) {
  if (!std::isfinite(x)) return "–";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", x);
  return buf;
}

std::string FrameMeasuresLegend() {
  return "- **Dice**: of the annotated and the rendered liver masks.\n"
         "- **mean px**: mean distance from the annotated pixels of a structure (ligament, ridge: "
         "both ridges together, silhouette) to the nearest rendered pixel of it.\n"
         "- **RPE px**: P2ILF's reprojection error: the symmetric Hausdorff distance between the "
         "annotated and the rendered curve (each thinned to its centre line), averaged over the "
         "ligament and the ridge; per structure in report.json (`hausdorff_px`).\n"
         "- **P / S**: precision and sensitivity of contours 12 px wide (P2ILF's width: each "
         "centre line widened to the pixels within 6 px of it), overlap over the rendered and "
         "over the annotated band; L ligament, R ridge, S silhouette. (The organisers thin the "
         "prediction before counting, which caps sensitivity near 1/12; here both bands stay 12 "
         "px wide.)\n\n"
         "- **m mm²**: where the frame has its true pose (NN_pose.json, as `lapreg synth-frames` "
         "writes), the pose error of the paper's Eq. 2 against it; \"the truth\" rows measure "
         "the true pose itself against the (deformed, annotated) frame.\n\n"
         "A structure that the render lacks counts W + H px and P = S = 0.\n\n";
}

std::string FrameAlignmentCells(const FrameAlignment& al) {
  auto ps = [&](int k) { return Px(100 * al.precision[k]) + " / " + Px(100 * al.sensitivity[k]); };
  return Px(100 * al.dice) + " % | " + Px(al.mean_px[0]) + " | " + Px(al.mean_px[1]) + " | " +
         Px(al.mean_px[2]) + " | " + Px(al.reprojection_px) + " | " + ps(0) + " | " + ps(1) +
         " | " + ps(2) + " | ";
}

void AddEvalCommands(CLI::App& app) {
  {
    auto* cmd = app.add_subcommand(
        "eval", "The paper's synthetic protocol on held-out pose pairs; methods side by side");
    struct Args : MethodArgs {
      std::string thresholds = "0.5:0.9:0.1";
    };
    auto a = std::make_shared<Args>();
    AddMethodOptions(cmd, *a);
    AddCmaesOptions(cmd, a->cfg.cmaes);
    cmd->add_option("--refine-scale", a->cfg.refine_scale,
                    "rl+cmaes: CMA-ES's initial steps relative to --cmaes-sigma-*")
        ->capture_default_str();
    cmd->add_option("--pairs", a->cfg.pairs, "Held-out pose pairs")->capture_default_str();
    cmd->add_option("--thresholds", a->thresholds, "Terminate thresholds of rl, FIRST:LAST:STEP")
        ->capture_default_str();
    cmd->add_option("--mask-noise", a->cfg.mask_noise,
                    "Share of landmark pixels removed (and as many false ones added) in every "
                    "target (paper Table 2)")
        ->capture_default_str();
    cmd->add_option("--batch", a->cfg.batch, "Agent registrations side by side")
        ->capture_default_str();
    cmd->add_option("--tail-mean", a->cfg.tail_mean,
                    "The diagnostic row \"rl mean of last K\": the mean pose of a run's last K "
                    "states")
        ->capture_default_str();
    cmd->callback([=] {
      a->cfg.thresholds = ParseThresholds(a->thresholds, "--thresholds");
      if (a->cfg.pairs < 1) FailInput("--pairs", "must be >= 1");
      if (a->cfg.batch < 1) FailInput("--batch", "must be >= 1");
      if (!(a->cfg.mask_noise >= 0 && a->cfg.mask_noise <= 1))
        FailInput("--mask-noise", "must lie in [0, 1]");
      LoadedMethods l = LoadMethods(*a);
      EvalReport report = Evaluate(l.policy ? &*l.policy : nullptr, l.patient, l.bank, a->cfg);
      report.config["patient"] = a->patient;
      report.config["agent"] = a->agent;
      WriteEvalReport(report, a->out);
      for (const auto* group : {&report.by_threshold, &report.methods, &report.trajectory})
        for (const MethodResults& r : *group) {
          const nlohmann::json s = SummariseMethod(r);
          const std::string threshold =
              std::isnan(r.threshold) ? "" : "@" + ThresholdText(r.threshold);
          std::printf(
              "%-18s %-6s  median m %8.1f mm^2  m<50 %5.1f %%  m<10 %5.1f %%  median %.3f s\n",
              r.method.c_str(), threshold.c_str(), s["m_median"].get<double>(),
              100 * s["below_50"].get<double>(), 100 * s["below_10"].get<double>(),
              s["seconds_median"].get<double>());
        }
      for (const SpeedComparison& s : report.rl_vs_cmaes) {
        std::printf("rl@%s against cmaes at its median m %.1f mm^2: ",
                    ThresholdText(s.threshold).c_str(), s.rl_m_median);
        if (s.cmaes_renders)
          std::printf("%.3f s against %.3f s (%d renders): speed-up of rl %.2fx\n",
                      s.rl_seconds_median, s.cmaes_seconds_median, *s.cmaes_renders, s.speedup);
        else
          std::printf("cmaes never reaches it\n");
      }
      std::cout << "wrote " << a->out << "/report.md (with report.json, violin_m.png, steps.png)\n";
    });
  }
  {
    auto* cmd = app.add_subcommand(
        "eval-frames",
        "Register every real frame of a folder from random starts; full-resolution alignment");
    struct Args : MethodArgs {
      FrameChoice frame;
      std::string frames;
      int inits = 10;
    };
    auto a = std::make_shared<Args>();
    AddMethodOptions(cmd, *a);
    AddSearchOptions(cmd, a->cfg.search, &a->weights);
    AddFrameOptions(cmd, a->frame);
    cmd->add_option("--frames", a->frames, "Comma list of frames (default: all in --frame-dir)");
    cmd->add_option("--inits", a->inits, "Random initialisations per frame")->capture_default_str();
    cmd->callback([=] {
      const std::vector<std::string> frames = FrameList(a->frame, a->frames);
      if (a->inits < 1) FailInput("--inits", "must be >= 1");
      LoadedMethods l = LoadMethods(*a);
      const EvalConfig& cfg = a->cfg;
      RegisterConfig rc;
      rc.threshold = cfg.threshold;
      rc.max_steps = cfg.max_steps;
      rc.step_head = cfg.step_mode;
      rc.align_fallback = cfg.align_fallback;
      const int S = l.policy ? (*l.policy)->config.input_size : 0;
      const FrameRenderer full_renderer(l.patient);

      StagedPath staged(a->out, StagedPath::Kind::kDirectory);
      nlohmann::json report = {{"config", cfg.ToJson()}, {"frames", nlohmann::json::array()}};
      report["config"]["patient"] = a->patient;
      report["config"]["agent"] = a->agent;
      report["config"]["inits"] = a->inits;
      report["config"]["frame_dir"] = a->frame.dir;
      std::string md =
          "# lapreg eval-frames\n\nFrames of `" + a->frame.dir + "`, " + std::to_string(a->inits) +
          " random initialisations each (seed " + std::to_string(cfg.seed) +
          "); cmaes and rl+cmaes are the frame search "
          "(optim/frame_search.h), which adds the pose bank's best-matching poses to the starts. "
          "Measured at the camera's full resolution, instrument pixels left out of both "
          "images:\n\n" +
          FrameMeasuresLegend() +
          "| frame | method | Dice | ligament px | ridge px | silhouette px | RPE px | "
          "P / S L | P / S R | P / S S | m mm² | seconds | renders |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
      std::map<std::string, std::vector<double>> truth_m;  // per method, frames with a truth
      Progress progress("eval-frames", int64_t(frames.size() * cfg.methods.size()),
                        "registrations");
      int done = 0;
      for (size_t fi = 0; fi < frames.size(); ++fi) {
        FrameChoice fc = a->frame;
        fc.frame = frames[fi];
        const FrameTargets ft = LoadFrameTargets(l.patient, fc, S, cfg.search.alignment);
        const TargetViews& views = ft.views;
        const RealTarget& full_target = ft.full;
        const std::vector<Mat4> starts = FrameStarts(l.bank, a->inits, cfg.seed, fi);
        // The starts themselves, as a reference row.
        std::vector<double> start_dice;
        for (const Mat4& s : starts)
          start_dice.push_back(FrameDice(full_renderer.Render(s), full_target));
        nlohmann::json fj = {{"frame", fc.frame},
                             {"start_dice_median", Median(start_dice)},
                             {"methods", nlohmann::json::array()}};
        md += "| " + fc.frame + " | the starts (median) | " + Px(100 * Median(start_dice)) +
              " % | | | | | | | | | | |\n";
        const std::optional<Mat4>& truth = ft.truth;
        if (truth) {
          const FrameAlignment al =
              MeasureFrameAlignment(full_renderer.Render(*truth), full_target);
          fj["truth"] = FrameAlignmentJson(al);
          fj["truth"]["cam_from_model"] = PoseToJson(*truth);
          md += "| " + fc.frame + " | the truth | " + FrameAlignmentCells(al) + "0 | | |\n";
        }
        const cv::Mat background = AnnotationBackground(full_target);
        for (Method method : cfg.methods) {
          FrameSearchConfig sc = cfg.search;
          sc.seed = StreamSeed(cfg.seed ^ 0xc3a5ull, fi);
          const TargetRegistration r = RegisterTarget(method, l.policy ? &*l.policy : nullptr,
                                                      l.patient, l.bank, starts, views, rc, sc);
          const std::vector<float> render = full_renderer.Render(r.cam_from_model);
          const FrameAlignment al = MeasureFrameAlignment(render, full_target);
          const std::string png = fc.frame + "_" + MethodName(method) + ".png";
          WritePng(staged.path() / png, DrawComparison(render, background, full_target,
                                                       fc.frame + ", " + MethodName(method), png));
          nlohmann::json mj = {{"method", MethodName(method)},
                               {"cam_from_model", PoseToJson(r.cam_from_model)},
                               {"seconds", r.seconds},
                               {"renders", r.renders},
                               {"overlay", png}};
          mj.update(FrameAlignmentJson(al));
          if (!r.rl.empty()) {
            const Registration& best = r.rl[r.rl_best];
            mj["steps"] = best.steps;
            mj["confident"] = best.confident;
            mj["p_terminate"] = best.p_terminate[best.chosen];
          }
          if (r.search) mj["search"] = SearchJson(*r.search);
          double m = NAN;
          if (truth) {
            m = PoseError(RelativePose(*truth, r.cam_from_model), l.patient.liver_moments);
            mj["m"] = m;
            truth_m[MethodName(method)].push_back(m);
          }
          fj["methods"].push_back(mj);
          md += "| " + fc.frame + " | " + MethodName(method) + " | " + FrameAlignmentCells(al) +
                Px(m) + " | " + Px(r.seconds) + " | " + std::to_string(r.renders) + " |\n";
          std::printf(
              "frame %s %-9s Dice %5.1f %%  ligament %s px  ridge %s px  silhouette %s px  "
              "RPE %s px%s  %.1f s\n",
              fc.frame.c_str(), MethodName(method), 100 * al.dice, Px(al.mean_px[0]).c_str(),
              Px(al.mean_px[1]).c_str(), Px(al.mean_px[2]).c_str(), Px(al.reprojection_px).c_str(),
              truth ? ("  m " + Px(m) + " mm^2").c_str() : "", r.seconds);
          progress.Update(++done);
        }
        report["frames"].push_back(fj);
      }
      progress.Finish();
      if (!truth_m.empty()) {
        md +=
            "\nAgainst the true poses:\n\n| method | frames | median m mm² | m < 50 mm² | m < 10 "
            "mm² |\n|---|---|---|---|---|\n";
        nlohmann::json summary = nlohmann::json::object();
        for (const auto& [method, ms] : truth_m) {
          const double below50 = ShareBelow(ms, 50), below10 = ShareBelow(ms, 10);
          summary[method] = {{"frames", ms.size()},
                             {"m_median", Median(ms)},
                             {"below_50", below50},
                             {"below_10", below10}};
          md += "| " + method + " | " + std::to_string(ms.size()) + " | " + Px(Median(ms)) + " | " +
                Px(100 * below50) + " % | " + Px(100 * below10) + " % |\n";
          std::printf(
              "%-9s against the true poses: median m %.1f mm^2, m<50 %.0f %%, m<10 %.0f %% "
              "(%zu frames)\n",
              method.c_str(), Median(ms), 100 * below50, 100 * below10, ms.size());
        }
        report["truth"] = summary;
      }
      md +=
          "\nOverlays: the annotation in its own colours (ligament red, ridge blue, silhouette "
          "white) under the rendered model's outlines (ligament yellow, ridges green, "
          "silhouette magenta), a legend in each: ";
      for (const std::string& f : frames)
        for (Method m : cfg.methods) {
          const std::string png = f + "_" + MethodName(m) + ".png";
          md += "[" + png + "](" + png + ") ";
        }
      md += "\n";
      WriteFileAtomic(staged.path() / "report.json", report.dump(1) + "\n");
      WriteFileAtomic(staged.path() / "report.md", md);
      staged.Commit();
      std::cout << "wrote " << a->out << "/report.md (with report.json and overlays)\n";
    });
  }
}

}  // namespace lapreg::cli
