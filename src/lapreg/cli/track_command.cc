// Subcommand track: a video's frames registered in order, each from the last (eval/tracking.h),
// measured as eval-frames measures a frame, with the pose change between frames and an overlay
// per frame (PNGs, and overlay.avi where OpenCV's Motion-JPEG writer opens).
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <future>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/videoio.hpp>

#include "lapreg/cli/commands.h"
#include "lapreg/env/synthetic_frame.h"
#include "lapreg/eval/tracking.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/render/picture.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/json.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/stats.h"

namespace lapreg::cli {

void AddTrackCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "track", "Register a video's frames in order, each from the last; per-frame measures");
  struct Args : MethodArgs {
    FrameChoice frame;
    std::string frames;
    int inits = 10, track_renders = 40, track_steps = 32, track_starts = 3;
    double lost_ratio = 3, fps = 10;
    double sigma_mm = TrackConfig::LocalSearch().sigma_mm;
    double sigma_deg = TrackConfig::LocalSearch().sigma_deg;
    int track_width = TrackConfig::LocalSearch().fine_width;
    std::string track_refine = "contours";
    int contour_renders = ContourRefineConfig{}.renders;
    bool no_video = false;
  };
  auto a = std::make_shared<Args>();
  a->methods.clear();  // cmaes without --agent, rl with one
  AddMethodOptions(cmd, *a, /*one_method=*/true);
  AddSearchOptions(cmd, a->cfg.search, &a->weights);
  AddFrameOptions(cmd, a->frame);
  cmd->add_option("--frames", a->frames, "Comma list of frames in order (default: all, by name)");
  cmd->add_option("--inits", a->inits, "Random starts of a full registration (the first frame's)")
      ->capture_default_str();
  cmd->add_option("--track-renders", a->track_renders,
                  "cmaes, rl+cmaes: renders of a later frame's local search")
      ->capture_default_str();
  cmd->add_option("--track-steps", a->track_steps, "rl: step limit of a later frame")
      ->capture_default_str();
  cmd->add_option("--track-starts", a->track_starts,
                  "rl: starts near the previous pose, besides it")
      ->capture_default_str();
  cmd->add_option("--lost-ratio", a->lost_ratio,
                  "Lost when a frame's alignment cost passes this times the median so far")
      ->capture_default_str();
  cmd->add_option("--track-sigma-mm", a->sigma_mm,
                  "cmaes, rl+cmaes: initial translation step of the local search, mm")
      ->capture_default_str();
  cmd->add_option("--track-sigma-deg", a->sigma_deg,
                  "cmaes, rl+cmaes: initial rotation step of the local search, degrees")
      ->capture_default_str();
  cmd->add_option("--track-width", a->track_width,
                  "cmaes, rl+cmaes: render width of a later frame's local search and lost test, px")
      ->capture_default_str();
  cmd->add_option("--track-refine", a->track_refine,
                  "cmaes: a later frame's first step, contours (Gauss-Newton on the contours' "
                  "distances, the local search only where its result looks lost) or search (the "
                  "local search alone)")
      ->capture_default_str();
  cmd->add_option("--track-contour-renders", a->contour_renders,
                  "cmaes with contours: renders of the Gauss-Newton refinement at most")
      ->capture_default_str();
  cmd->add_option("--fps", a->fps, "Frame rate of overlay.avi")->capture_default_str();
  cmd->add_flag("--no-video", a->no_video, "PNG overlays only");
  cmd->callback([=] {
    const std::vector<std::string> frames = FrameList(a->frame, a->frames);
    if (a->methods.empty()) a->methods = a->agent.empty() ? "cmaes" : "rl";
    if (a->track_renders < 2) FailInput("--track-renders", "must be >= 2");
    if (!(a->fps > 0)) FailInput("--fps", "must be > 0");
    if (!(a->sigma_mm > 0)) FailInput("--track-sigma-mm", "must be > 0");
    if (!(a->sigma_deg > 0)) FailInput("--track-sigma-deg", "must be > 0");
    if (a->track_width < 16 || a->track_width > 4096)
      FailInput("--track-width", "must lie in 16..4096");
    if (a->track_refine != "contours" && a->track_refine != "search")
      FailInput("--track-refine", "must be contours or search, not '" + a->track_refine + "'");
    LoadedMethods l = LoadMethods(*a);
    if (a->cfg.methods.size() != 1) FailInput("--method", "give one method");
    TrackConfig tc;
    tc.method = a->cfg.methods[0];
    tc.full = a->cfg.search;
    tc.full_starts = a->inits;
    tc.local = TrackConfig::LocalSearch();
    tc.local.alignment = tc.full.alignment;
    tc.local.fine_width = a->track_width;
    tc.local.coarse_width = std::min(tc.local.coarse_width, a->track_width);
    tc.local.fine_truncation = tc.full.fine_truncation;
    tc.local.coarse_renders = a->track_renders / 2;
    tc.local.fine_renders = a->track_renders - a->track_renders / 2;
    tc.local.sigma_mm = a->sigma_mm;
    tc.local.sigma_deg = a->sigma_deg;
    tc.rl.threshold = a->cfg.threshold;
    tc.rl.max_steps = a->cfg.max_steps;
    tc.rl.step_head = a->cfg.step_mode;
    tc.rl.align_fallback = a->cfg.align_fallback;
    tc.local_steps = a->track_steps;
    tc.perturbed_starts = a->track_starts;
    tc.lost_ratio = a->lost_ratio;
    tc.contours = a->track_refine == "contours";
    tc.contour.renders = a->contour_renders;
    tc.seed = a->cfg.seed;
    Tracker tracker(l.patient, l.bank, l.policy ? &*l.policy : nullptr, tc);
    const int S = l.policy ? (*l.policy)->config.input_size : 0;
    const char* method = MethodName(tc.method);
    const FrameRenderer full_renderer(l.patient);

    StagedPath staged(a->out, StagedPath::Kind::kDirectory);
    const int H = l.patient.intrinsics.height, W = l.patient.intrinsics.width;
    cv::VideoWriter video;
    if (!a->no_video)
      video.open((staged.path() / "overlay.avi").string(), cv::CAP_OPENCV_MJPEG,
                 cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), a->fps, cv::Size(W, H));
    nlohmann::json config = {{"patient", a->patient},
                             {"agent", a->agent},
                             {"method", method},
                             {"frame_dir", a->frame.dir},
                             {"inits", a->inits},
                             {"track_renders", a->track_renders},
                             {"track_steps", a->track_steps},
                             {"track_starts", a->track_starts},
                             {"track_sigma_mm", a->sigma_mm},
                             {"track_sigma_deg", a->sigma_deg},
                             {"track_width", a->track_width},
                             {"track_refine", a->track_refine},
                             {"track_contour_renders", a->contour_renders},
                             {"lost_ratio", a->lost_ratio},
                             {"align_weights", AlignWeightsText(tc.full.alignment)},
                             {"seed", a->cfg.seed}};
    nlohmann::json per_frame = nlohmann::json::array();
    std::string rows;
    std::vector<double> later_seconds, m_all, dice, lig, ridge, sil, change_deg, change_mm,
        true_deg, true_mm;
    int full_count = 0, lost_count = 0;
    double first_seconds = NAN;
    std::optional<Mat4> previous, previous_truth;
    const Vec3& centroid = l.patient.liver_moments.mean;
    Progress progress("track", int64_t(frames.size()), "frames");
    auto choice = [&](size_t i) {
      FrameChoice fc = a->frame;
      fc.frame = frames[i];
      return fc;
    };
    // A frame's measures, overlay and JSON, in frame order (one at a time).
    auto emit = [&](size_t i, const FrameTargets& ft, const TrackedFrame& t) {
      const FrameChoice fc = choice(i);
      // Measures: full resolution, as eval-frames; the overlay draws the same render.
      const std::vector<float> render = full_renderer.Render(t.cam_from_model);
      const FrameAlignment al = MeasureFrameAlignment(render, ft.full);
      const std::optional<Mat4>& truth = ft.truth;
      const double m =
          truth ? PoseError(RelativePose(*truth, t.cam_from_model), l.patient.liver_moments) : NAN;
      nlohmann::json fj = {{"frame", fc.frame},
                           {"method", method},
                           {"cam_from_model", PoseToJson(t.cam_from_model)},
                           {"seconds", t.seconds},
                           {"renders", t.renders},
                           {"cost", t.cost},
                           {"full_registration", t.full},
                           {"searched", t.searched},
                           {"lost", t.lost},
                           {"local_cost", NumberOrNull(t.local_cost)},
                           {"m_final", NumberOrNull(m)}};
      fj.update(FrameAlignmentJson(al));
      if (t.registration.search) fj["search"] = SearchJson(*t.registration.search);
      if (!t.registration.rl.empty()) {
        const Registration& best = t.registration.rl[t.registration.rl_best];
        fj["steps"] = best.steps;
        fj["confident"] = best.confident;
        fj["p_terminate"] = best.p_terminate[best.chosen];
      }
      PoseChange change{NAN, NAN};
      if (previous) {
        change = ChangeBetween(*previous, t.cam_from_model, centroid);
        change_deg.push_back(change.deg), change_mm.push_back(change.mm);
        fj["change"] = {{"deg", change.deg}, {"mm", change.mm}};
      }
      if (truth && previous_truth) {
        const PoseChange true_change = ChangeBetween(*previous_truth, *truth, centroid);
        true_deg.push_back(true_change.deg), true_mm.push_back(true_change.mm);
        fj["true_change"] = {{"deg", true_change.deg}, {"mm", true_change.mm}};
      }
      previous = t.cam_from_model;
      previous_truth = truth;
      if (i == 0)
        first_seconds = t.seconds;
      else
        later_seconds.push_back(t.seconds);
      full_count += t.full;
      lost_count += t.lost;
      if (truth) m_all.push_back(m);
      dice.push_back(al.dice);
      lig.push_back(al.mean_px[0]), ridge.push_back(al.mean_px[1]), sil.push_back(al.mean_px[2]);

      const std::string png = fc.frame + ".png";
      const cv::Mat picture = DrawComparison(render, AnnotationBackground(ft.full), ft.full,
                                             fc.frame + ", track " + method, png);
      WritePng(staged.path() / png, picture);
      if (video.isOpened()) video.write(picture);
      fj["overlay"] = png;
      WriteFileAtomic(staged.path() / (fc.frame + ".json"), fj.dump(1) + "\n");
      per_frame.push_back(fj);
      rows += "| " + fc.frame + " | " +
              (t.lost       ? "lost, registered afresh"
               : t.full     ? "full"
               : t.searched ? "from the last, searched"
                            : "from the last") +
              " | " + FrameAlignmentCells(al) + Px(m) + " | " + Px(change.deg) + " / " +
              Px(change.mm) + " | " + Px(1000 * t.seconds) + " | " + std::to_string(t.renders) +
              " |\n";
      std::printf(
          "frame %s %s  Dice %5.1f %%  ligament %s  ridge %s  silhouette %s px%s  %.0f ms\n",
          fc.frame.c_str(),
          t.lost   ? "lost "
          : t.full ? "full "
                   : "track",
          100 * al.dice, Px(al.mean_px[0]).c_str(), Px(al.mean_px[1]).c_str(),
          Px(al.mean_px[2]).c_str(), truth ? ("  m " + Px(m) + " mm^2").c_str() : "",
          1000 * t.seconds);
      progress.Update(int64_t(i + 1));
    };
    // Three stages overlapped: frame i+1's files are read and frame i-1's measures and overlay
    // made while frame i is registered (the registration is a twentieth of a frame's work at
    // 1080p: BENCHMARKS.md, "Video tracking"). An error of any stage ends the command as before.
    // Both helper stages yield to the registration (nice 19 on their own threads, and on the
    // OpenMP workers they start), so that they fill the cores' idle time instead of slowing the
    // pose that a live overlay waits for.
    auto yielding = [] { ::setpriority(PRIO_PROCESS, pid_t(::syscall(SYS_gettid)), 19); };
    auto load = [&](size_t i) {
      yielding();
      FrameTargets ft = LoadFrameTargets(l.patient, choice(i), S, tc.full.alignment);
      // The later frames' target at the track width, built here (and kept by the views) rather
      // than in the registration's time.
      if (i > 0) ft.views.search(tc.local.fine_width);
      return ft;
    };
    std::future<FrameTargets> loading = std::async(std::launch::async, load, 0);
    std::future<void> emitting;
    for (size_t i = 0; i < frames.size(); ++i) {
      auto ft = std::make_shared<const FrameTargets>(loading.get());
      if (i + 1 < frames.size()) loading = std::async(std::launch::async, load, i + 1);
      // The tracker's clock: this call alone.
      auto t = std::make_shared<const TrackedFrame>(tracker.Next(ft->views));
      if (emitting.valid()) emitting.get();
      emitting = std::async(std::launch::async, [&emit, &yielding, i, ft, t] {
        yielding();
        emit(i, *ft, *t);
      });
    }
    if (emitting.valid()) emitting.get();
    progress.Finish();
    const bool wrote_video = video.isOpened();
    video.release();

    const nlohmann::json summary = {
        {"frames", frames.size()},
        {"full_registrations", full_count},
        {"lost", lost_count},
        {"first_seconds", first_seconds},
        {"later_seconds_median", NumberOrNull(Median(later_seconds))},
        {"later_seconds_p90", NumberOrNull(Quantile(later_seconds, 0.9))},
        {"m_median", NumberOrNull(Median(m_all))},
        {"m_below_50", NumberOrNull(ShareBelow(m_all, 50))},
        {"m_below_10", NumberOrNull(ShareBelow(m_all, 10))},
        {"dice_median", NumberOrNull(Median(dice))},
        {"ligament_px_median", NumberOrNull(Median(lig))},
        {"ridge_px_median", NumberOrNull(Median(ridge))},
        {"silhouette_px_median", NumberOrNull(Median(sil))},
        {"change_deg_median", NumberOrNull(Median(change_deg))},
        {"change_deg_max", NumberOrNull(Quantile(change_deg, 1))},
        {"change_mm_median", NumberOrNull(Median(change_mm))},
        {"change_mm_max", NumberOrNull(Quantile(change_mm, 1))},
        {"true_change_deg_median", NumberOrNull(Median(true_deg))},
        {"true_change_mm_median", NumberOrNull(Median(true_mm))},
        {"video", wrote_video ? "overlay.avi" : ""}};
    std::string md =
        "# lapreg track\n\nFrames of `" + a->frame.dir + "` in order, by `" + method +
        "`: the first registered from " + std::to_string(a->inits) +
        " random starts and the pose bank (as `register`), each later one from the previous "
        "result (eval/tracking.h), registered afresh when its alignment cost passes " +
        Px(a->lost_ratio) +
        " times the median of the frames before. Seconds: the registration alone (targets "
        "built, search, agent), not reading the files or measuring. Measured at the camera's "
        "full resolution, instrument pixels left out of both images:\n\n" +
        FrameMeasuresLegend() +
        "- **change**: the pose change from the previous frame's result: rotation (°) and the "
        "liver centroid's displacement in the camera frame (mm); its temporal consistency.\n\n"
        "| frame | registration | Dice | ligament px | ridge px | silhouette px | RPE px | P / S L "
        "| "
        "P / S R | P / S S | m mm² | change ° / mm | ms | renders |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n" +
        rows;
    char buf[1024];
    std::snprintf(
        buf, sizeof buf,
        "\n%zu frames: %d full registrations (%d after a lost track); first frame %.2f s, later "
        "frames median %.0f ms (90th percentile %.0f ms); median Dice %.1f %%, ligament %s, ridge "
        "%s, silhouette %s px; pose change between frames median %s° / %s mm (largest %s° / %s "
        "mm)%s.\n",
        frames.size(), full_count, lost_count, first_seconds, 1000 * Median(later_seconds),
        1000 * Quantile(later_seconds, 0.9), 100 * Median(dice), Px(Median(lig)).c_str(),
        Px(Median(ridge)).c_str(), Px(Median(sil)).c_str(), Px(Median(change_deg)).c_str(),
        Px(Median(change_mm)).c_str(), Px(Quantile(change_deg, 1)).c_str(),
        Px(Quantile(change_mm, 1)).c_str(),
        true_deg.empty() ? ""
                         : (", true motion median " + Px(Median(true_deg)) + "° / " +
                            Px(Median(true_mm)) + " mm")
                               .c_str());
    md += buf;
    if (!m_all.empty()) {
      std::snprintf(buf, sizeof buf,
                    "Against the true poses (%zu frames): median m %.1f mm², %.0f %% below 50 "
                    "mm², %.0f %% below 10 mm².\n",
                    m_all.size(), Median(m_all), 100 * ShareBelow(m_all, 50),
                    100 * ShareBelow(m_all, 10));
      md += buf;
    }
    md += wrote_video ? "\nOverlays: NN.png per frame and overlay.avi (Motion JPEG).\n"
                      : "\nOverlays: NN.png per frame.\n";
    WriteFileAtomic(
        staged.path() / "track.json",
        nlohmann::json{{"config", config}, {"summary", summary}, {"frames", per_frame}}.dump(1) +
            "\n");
    WriteFileAtomic(staged.path() / "report.md", md);
    staged.Commit();
    std::printf(
        "tracked %zu frames: first %.2f s, then median %.0f ms a frame; %d full registrations%s. "
        "Wrote %s/report.md\n",
        frames.size(), first_seconds, 1000 * Median(later_seconds), full_count,
        m_all.empty() ? ""
                      : (", median m " + Px(Median(m_all)) + " mm^2 against the truth").c_str(),
        a->out.c_str());
  });
}

}  // namespace lapreg::cli
