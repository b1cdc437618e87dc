#include "lapreg/eval/tracking.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "lapreg/cli/commands.h"
#include "lapreg/env/moves.h"
#include "lapreg/env/synthetic_frame.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

const testing::PhantomWithBank& Data() { return testing::SharedPhantom(); }

// A rendered target of the phantom, as `register --target-pose` sees one.
TargetViews Rendered(const Mat4& pose) {
  TargetViews v;
  v.target_pose = pose;
  v.search = RenderedTarget(Data().patient, pose);
  return v;
}

// Small budgets at small sizes, so that a test registers a frame in about a second.
TrackConfig SmallTrack() {
  TrackConfig c;
  c.full.screen = 300;
  c.full.keep = 2;
  c.full.coarse_width = 96;
  c.full.fine_width = 192;
  c.full.restarts = 1;
  c.full.restart_renders = 300;
  c.full_starts = 2;
  c.local = TrackConfig::LocalSearch();
  c.local.coarse_width = 96;
  c.local.fine_width = 192;
  c.seed = 7;
  return c;
}

double M(const Mat4& truth, const Mat4& found) {
  return PoseError(RelativePose(truth, found), Data().patient.liver_moments);
}

TEST(Tracking, FollowsASmoothSequenceFromTheLastPose) {
  // 48 frames along a smooth camera path, about 0.5 mm apart (m 0.3 mm² between neighbours): the
  // first is registered in full, each later one from the last result, at a fraction of the
  // renders, as precisely: by the contours' refinement (the default), or by the local search.
  const auto& f = Data();
  std::vector<Mat4> candidates(f.bank.poses.begin(), f.bank.poses.begin() + 200);
  const std::vector<Mat4> path =
      CameraPath(ChainedKeys(candidates, 2, f.patient.liver_moments, 4), 48);
  for (const bool contours : {true, false}) {
    SCOPED_TRACE(contours ? "contours" : "local search");
    TrackConfig config = SmallTrack();
    config.contours = contours;
    Tracker tracker(f.patient, f.bank, nullptr, config);
    std::vector<TrackedFrame> frames;
    for (const Mat4& pose : path) frames.push_back(tracker.Next(Rendered(pose)));
    ASSERT_EQ(frames.size(), 48u);
    EXPECT_TRUE(frames[0].full);
    EXPECT_LT(M(path[0], frames[0].cam_from_model), 10);
    // Contours: its renders and the two poses scored. The search: each CMA-ES run within a
    // generation of its budget, the final alignment and the previous pose.
    const int local_budget =
        contours ? 2 * config.contour.renders + 2
                 : config.local.coarse_renders + config.local.fine_renders + 2 * 9 + 2;
    for (size_t i = 1; i < frames.size(); ++i) {
      EXPECT_FALSE(frames[i].full) << "frame " << i;
      EXPECT_FALSE(frames[i].lost) << "frame " << i;
      EXPECT_FALSE(frames[i].searched) << "frame " << i;
      EXPECT_LT(M(path[i], frames[i].cam_from_model), 10) << "frame " << i;
      EXPECT_LE(frames[i].renders, local_budget);
      EXPECT_LT(frames[i].renders * 5, frames[0].renders);
      const std::string& origin = frames[i].registration.search->origin;
      if (contours)
        EXPECT_TRUE(origin == "contours" || origin == "previous pose") << origin;
      else
        EXPECT_NE(origin, "contours");
    }
    // The same seed, the same track.
    Tracker again(f.patient, f.bank, nullptr, config);
    for (size_t i = 0; i < 3; ++i)
      EXPECT_TRUE(
          again.Next(Rendered(path[i])).cam_from_model.isApprox(frames[i].cam_from_model, 0));
  }
}

TEST(Tracking, RegistersAfreshWhenTheTrackIsLost) {
  // A cut in the video: the third frame shows a pose far from the second. The local search
  // cannot reach it, its alignment cost says so, and the full registration finds it.
  const auto& f = Data();
  std::mt19937_64 rng(3);
  const Mat4 a = f.bank.poses[123];
  const Mat4 b = NearPose(a, f.patient.liver_moments.mean, 2, 3, rng);
  const Mat4 far = f.bank.poses[2345];
  ASSERT_GT(M(b, far), 300);
  Tracker tracker(f.patient, f.bank, nullptr, SmallTrack());
  const TrackedFrame t0 = tracker.Next(Rendered(a));
  const TrackedFrame t1 = tracker.Next(Rendered(b));
  const TrackedFrame t2 = tracker.Next(Rendered(far));
  EXPECT_FALSE(t1.lost);
  EXPECT_FALSE(t1.searched);
  EXPECT_TRUE(t2.searched);  // the contours' result passed the limit, then the local search's
  EXPECT_TRUE(t2.lost);
  EXPECT_TRUE(t2.full);
  EXPECT_GT(t2.local_cost, 3 * t1.cost);
  EXPECT_LT(t2.cost, t2.local_cost);
  EXPECT_LT(M(a, t0.cam_from_model), 10);
  EXPECT_LT(M(b, t1.cam_from_model), 10);
  EXPECT_LT(M(far, t2.cam_from_model), 10);
  EXPECT_GT(t2.renders, t0.renders);  // the local search's renders and the full registration's
}

TEST(Tracking, ConfigRefusesBadValuesNamingTheFlag) {
  TrackConfig c = SmallTrack();
  c.lost_ratio = 1;
  EXPECT_THROW(c.Validate(), InputError);
  c = SmallTrack();
  c.local_steps = 0;
  EXPECT_THROW(c.Validate(), InputError);
  c = SmallTrack();
  c.method = Method::kRl;
  EXPECT_THROW(Tracker(Data().patient, Data().bank, nullptr, c), InputError);  // needs an agent
}

TEST(Tracking, PoseChangeMeasuresRotationAndTheCentroidsMotion) {
  const Vec3 centroid(10, -20, 30);
  std::mt19937_64 rng(5);
  for (int k = 0; k < 20; ++k) {
    const Mat4 a = Data().bank.poses[size_t(k) * 97];
    const PoseChange none = ChangeBetween(a, a, centroid);
    EXPECT_NEAR(none.deg, 0, 1e-6);
    EXPECT_NEAR(none.mm, 0, 1e-6);
    // A rotation about the centroid moves it by nothing; a camera translation by its length.
    Vec6 xi = Vec6::Zero();
    xi.tail<3>() = Vec3(0.1, -0.05, 0.02);
    const PoseChange turn = ChangeBetween(a, MoveAboutPivot(a, xi, centroid), centroid);
    EXPECT_NEAR(turn.deg, xi.tail<3>().norm() * 180 / M_PI, 1e-6);
    EXPECT_NEAR(turn.mm, 0, 1e-6);
    Mat4 shift = Mat4::Identity();
    shift.topRightCorner<3, 1>() = Vec3(3, 4, 12);
    const PoseChange moved = ChangeBetween(a, shift * a, centroid);
    EXPECT_NEAR(moved.deg, 0, 1e-6);
    EXPECT_NEAR(moved.mm, 13, 1e-9);
  }
}

// `lapreg track` on a synthetic sequence: a JSON and an overlay per frame, the track's report
// with the pose error against the truth and the pose change between frames; bad input refused.
TEST(Tracking, TrackCommandFollowsASyntheticSequence) {
  const auto& f = Data();
  testing::TempDir tmp;
  const std::string patient = f.patient.dir.string(), bank = (f.tmp / "bank").string();
  const std::string frames = (tmp / "seq").string(), out = (tmp / "track").string();
  // 20 frames on the path, of which the first six are tracked: about a millimetre apart.
  ASSERT_EQ(RunCli({"lapreg", "synth-frames", "--patient", patient, "--poses", bank, "--count",
                    "20", "--sequence", "--seed", "2", "--no-deform", "--plain", "--no-instruments",
                    "--out", frames}),
            0);
  const std::vector<std::string> common = {"lapreg",
                                           "track",
                                           "--patient",
                                           patient,
                                           "--poses",
                                           bank,
                                           "--frame-dir",
                                           frames,
                                           "--inits",
                                           "2",
                                           "--search-screen",
                                           "300",
                                           "--search-coarse-width",
                                           "96",
                                           "--search-fine-width",
                                           "192",
                                           "--search-restart-renders",
                                           "300",
                                           "--seed",
                                           "1"};
  auto run = [&](std::vector<std::string> extra) {
    std::vector<std::string> args = common;
    args.insert(args.end(), extra.begin(), extra.end());
    return RunCli(args);
  };
  EXPECT_EQ(run({"--lost-ratio", "1", "--out", out}), 2);
  EXPECT_EQ(run({"--track-sigma-mm", "0", "--out", out}), 2);
  EXPECT_EQ(run({"--track-width", "8", "--out", out}), 2);
  EXPECT_EQ(run({"--track-refine", "gauss", "--out", out}), 2);
  EXPECT_EQ(run({"--track-contour-renders", "0", "--out", out}), 2);
  EXPECT_EQ(run({"--method", "rl", "--out", out}), 2);  // no agent
  EXPECT_EQ(run({"--frame", "00", "--out", out}), 2);
  EXPECT_FALSE(std::filesystem::exists(out));
  ASSERT_EQ(run({"--frames", "00,01,02,03,04,05", "--out", out}), 0);
  const auto report = nlohmann::json::parse(ReadFileOrFail(tmp / "track" / "track.json"));
  const auto& s = report["summary"];
  EXPECT_EQ(report["config"]["track_width"].get<int>(), TrackConfig::LocalSearch().fine_width);
  EXPECT_EQ(report["config"]["track_refine"].get<std::string>(), "contours");
  const std::string origin = report["frames"][1]["search"]["origin"].get<std::string>();
  EXPECT_TRUE(origin == "contours" || origin == "previous pose") << origin;
  EXPECT_EQ(s["frames"].get<int>(), 6);
  EXPECT_GE(s["full_registrations"].get<int>(), 1);
  EXPECT_LT(s["m_median"].get<double>(), 10);
  EXPECT_GT(s["dice_median"].get<double>(), 0.95);
  EXPECT_GE(s["change_mm_median"].get<double>(), 0);
  ASSERT_EQ(report["frames"].size(), 6u);
  EXPECT_TRUE(report["frames"][0]["full_registration"].get<bool>());
  for (const char* name : {"00", "01", "02", "03", "04", "05"}) {
    EXPECT_TRUE(std::filesystem::exists(tmp / "track" / (std::string(name) + ".json")));
    EXPECT_TRUE(std::filesystem::exists(tmp / "track" / (std::string(name) + ".png")));
  }
  const std::string video = s["video"].get<std::string>();
  if (!video.empty()) EXPECT_GT(std::filesystem::file_size(tmp / "track" / video), 1000u);
  const std::string md = ReadFileOrFail(tmp / "track" / "report.md");
  EXPECT_NE(md.find("| from the last |"), std::string::npos);
  EXPECT_NE(md.find("Against the true poses"), std::string::npos);
  // Frames of the liver mask alone (a segmentation's output): tracked by its outline.
  const std::filesystem::path masks = tmp / "masks";
  std::filesystem::create_directories(masks);
  for (const char* name : {"00", "01", "02", "03"})
    for (const char* suffix : {"_liver_mask.png", "_pose.json"})
      std::filesystem::copy_file(std::filesystem::path(frames) / (std::string(name) + suffix),
                                 masks / (std::string(name) + suffix));
  std::vector<std::string> mask_args = common;
  *(std::find(mask_args.begin(), mask_args.end(), "--frame-dir") + 1) = masks.string();
  for (const char* a : {"--no-video", "--out"}) mask_args.push_back(a);
  mask_args.push_back((tmp / "masks_track").string());
  ASSERT_EQ(RunCli(mask_args), 0);
  const auto mr = nlohmann::json::parse(ReadFileOrFail(tmp / "masks_track" / "track.json"));
  EXPECT_EQ(mr["summary"]["frames"].get<int>(), 4);
  EXPECT_TRUE(mr["summary"]["ligament_px_median"].is_null());
  EXPECT_LT(mr["summary"]["m_median"].get<double>(), 50);
  EXPECT_GT(mr["summary"]["dice_median"].get<double>(), 0.95);
  // A frame damaged past the early check (its file is there) fails the command from the reading
  // stage, which runs beside the registration of the frame before: exit 2, nothing written.
  std::ofstream(masks / "02_liver_mask.png", std::ios::binary) << "\x89PNG damaged";
  mask_args.back() = (tmp / "damaged_track").string();
  EXPECT_EQ(RunCli(mask_args), 2);
  EXPECT_FALSE(std::filesystem::exists(tmp / "damaged_track"));

  // The agent's way (an untrained one here): its local steps, then the local search.
  const std::string agent = testing::UntrainedEncoder(tmp).string();
  ASSERT_EQ(run({"--method", "rl+cmaes", "--agent", agent, "--track-steps", "4", "--track-starts",
                 "2", "--frames", "00,01,02", "--no-video", "--out", (tmp / "rl").string()}),
            0);
  const auto rl = nlohmann::json::parse(ReadFileOrFail(tmp / "rl" / "track.json"));
  ASSERT_EQ(rl["frames"].size(), 3u);
  int tracked = 0;
  for (size_t i = 1; i < 3; ++i)
    if (!rl["frames"][i]["full_registration"].get<bool>()) {
      ++tracked;
      EXPECT_LE(rl["frames"][i]["steps"].get<int>(), 4);
    }
  EXPECT_GE(tracked, 1);
  EXPECT_EQ(rl["summary"]["video"].get<std::string>(), "");
  EXPECT_FALSE(std::filesystem::exists(tmp / "rl" / "overlay.avi"));
}

}  // namespace
}  // namespace lapreg
