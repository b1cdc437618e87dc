// Subcommands that draw: render, overlay, synth-frames.
#include <algorithm>
#include <chrono>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "lapreg/cli/commands.h"
#include "lapreg/env/synthetic_frame.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/render/observation.h"
#include "lapreg/render/picture.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/npy.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/seeding.h"

namespace fs = std::filesystem;

namespace lapreg::cli {
namespace {}  // namespace

cv::Mat DrawModelOver(const Patient& patient, const Mat4& cam_from_model, const cv::Mat& frame,
                      const std::string& what) {
  if (frame.cols != patient.intrinsics.width || frame.rows != patient.intrinsics.height)
    FailInput(what, "frame is " + std::to_string(frame.cols) + "x" + std::to_string(frame.rows) +
                        " but the patient's camera is " + std::to_string(patient.intrinsics.width) +
                        "x" + std::to_string(patient.intrinsics.height));
  const Renderer renderer(patient, FullResolutionSettings(frame.rows, frame.cols));
  std::vector<float> obs(size_t(kNumChannels) * frame.rows * frame.cols);
  renderer.Observe({cam_from_model}, obs.data());
  return OverlayPicture(frame, obs.data());
}

cv::Mat DrawComparison(const std::vector<float>& render, const cv::Mat& background,
                       const RealTarget& annotation, const std::string& title,
                       const std::string& what) {
  const int H = annotation.height, W = annotation.width;
  if (background.cols != W || background.rows != H)
    FailInput(what, "frame is " + std::to_string(background.cols) + "x" +
                        std::to_string(background.rows) + " but the patient's camera is " +
                        std::to_string(W) + "x" + std::to_string(H));
  if (render.size() != size_t(kNumChannels) * H * W)
    throw std::invalid_argument("DrawComparison: the render is not at the annotation's size");
  return ComparisonPicture(background, annotation.obs.data(), render.data(), title);
}

namespace {
// --pose FILE or --reference, shared by the commands that draw at one pose.
struct PoseChoice {
  std::string pose;
  bool reference = false;
};

void AddPoseOptions(CLI::App* cmd, PoseChoice& choice) {
  auto* pose = cmd->add_option("--pose", choice.pose, "Pose file (cam_from_model)");
  auto* ref = cmd->add_flag("--reference", choice.reference, "Use the patient's reference pose");
  pose->excludes(ref);
}

/// The patient and the chosen pose; the view search runs only when the reference is asked for.
std::pair<Patient, Mat4> LoadPatientAndPose(const std::string& dir, const PoseChoice& choice) {
  if (choice.pose.empty() && !choice.reference)
    FailInput("--pose", "give --pose FILE or --reference");
  Patient patient = choice.reference ? LoadPatientWithReference(dir) : LoadPatient(dir);
  const Mat4 pose = choice.reference ? *patient.reference_pose : ReadPoseFile(choice.pose);
  return {std::move(patient), pose};
}
}  // namespace

void WriteObservation(const std::string& prefix, const std::vector<float>& obs, int H, int W) {
  StagedPath npy(prefix + ".npy", StagedPath::Kind::kFile);
  WriteFileAtomic(npy.path(), EncodeNpy({kNumChannels, H, W}, obs.data()));
  StagedPath png(prefix + ".png", StagedPath::Kind::kFile);
  WritePng(png.path(), ObservationPicture(obs.data(), H, W));
  npy.Commit();
  png.Commit();
}

void AddRenderCommands(CLI::App& app) {
  {
    auto* cmd = app.add_subcommand("render", "Render a patient's six-channel observation");
    struct Args {
      std::string patient, out;
      PoseChoice at;
      int size = 128;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--patient", a->patient, "Patient folder")->required();
    AddPoseOptions(cmd, a->at);
    cmd->add_option("--size", a->size, "Render size in pixels (square)")->capture_default_str();
    cmd->add_option("--out", a->out, "Output prefix: writes PREFIX.png and PREFIX.npy")->required();
    cmd->callback([=] {
      if (a->size < 8 || a->size > 4096) FailInput("--size", "must lie in 8..4096");
      const auto [patient, T] = LoadPatientAndPose(a->patient, a->at);
      WriteObservation(a->out, ObserveOne(patient, T, a->size), a->size, a->size);
      std::cout << "wrote " << a->out << ".png and " << a->out << ".npy (float32 [6, " << a->size
                << ", " << a->size << "])\n";
    });
  }
  {
    auto* cmd = app.add_subcommand("overlay", "Draw the model at a pose over a frame");
    struct Args {
      std::string patient, image, out;
      PoseChoice at;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--patient", a->patient, "Patient folder")->required();
    AddPoseOptions(cmd, a->at);
    cmd->add_option("--image", a->image, "Frame (PNG or any image OpenCV reads)")->required();
    cmd->add_option("--out", a->out, "Output PNG")->required();
    cmd->callback([=] {
      const auto [patient, T] = LoadPatientAndPose(a->patient, a->at);
      WritePng(a->out,
               DrawModelOver(patient, T, ReadImageFile(a->image, cv::IMREAD_UNCHANGED), a->image));
      std::cout << "wrote " << a->out << "\n";
    });
  }
  {
    auto* cmd = app.add_subcommand(
        "synth-frames",
        "Synthetic annotated frames with a known pose: a deformed model drawn as an annotator "
        "draws a frame, with instruments and a monocular-like depth (for eval-frames)");
    struct Args {
      std::string patient, poses, out;
      int count = 10;
      uint64_t seed = 0;
      SyntheticFrameConfig cfg;
      bool no_deform = false, plain = false, no_instruments = false, no_depth = false,
           raw_depth = false, sequence = false;
    };
    auto a = std::make_shared<Args>();
    SyntheticFrameConfig& c = a->cfg;
    cmd->add_option("--patient", a->patient, "Patient folder")->required();
    cmd->add_option("--poses", a->poses, "Pose bank: frames are drawn from its evaluation split")
        ->required();
    cmd->add_option("--count", a->count, "Frames")->capture_default_str();
    cmd->add_option("--seed", a->seed, "Seed (poses, deformations, styles)")->capture_default_str();
    cmd->add_option("--out", a->out, "Frame folder to write")->required();
    cmd->add_flag("--sequence", a->sequence,
                  "A video-like sequence: frames along a smooth camera path through nearby "
                  "evaluation poses (one key pose per 25 frames), one deformed liver throughout");
    cmd->add_flag("--no-deform", a->no_deform, "The undeformed model");
    cmd->add_option("--deform-magnitude", c.deformation.magnitude,
                    "Largest displacement, share of the liver's largest side (drawn in [m/2, m])")
        ->capture_default_str();
    cmd->add_option("--deform-bumps", c.deformation.bumps, "Gaussian bumps of the field")
        ->capture_default_str();
    cmd->add_flag("--plain", a->plain, "The render's own structures, not annotation strokes");
    cmd->add_option("--merge-ridges", c.annotation.p_merge_ridges,
                    "Probability that both ridges are drawn as one")
        ->capture_default_str();
    cmd->add_option("--drop", c.annotation.p_drop, "Probability that a structure is left out")
        ->capture_default_str();
    cmd->add_flag("--no-instruments", a->no_instruments, "No instruments");
    cmd->add_option("--instruments", c.instrument.p, "Probability of instruments in a frame")
        ->capture_default_str();
    cmd->add_flag("--no-depth", a->no_depth, "No depth files");
    cmd->add_flag("--raw-depth", a->raw_depth, "The renderer's depth, not restyled");
    cmd->callback([=] {
      if (a->count < 1 || a->count > 10000) FailInput("--count", "must lie in 1..10000");
      SyntheticFrameConfig cfg = a->cfg;
      cfg.deform = !a->no_deform;
      cfg.annotate = !a->plain;
      cfg.instruments = !a->no_instruments;
      cfg.depth = !a->no_depth;
      cfg.style_depth = !a->raw_depth;
      cfg.Validate();
      const Patient patient = LoadPatient(a->patient);
      const PoseBank bank = ReadPoseBank(a->poses, patient);
      std::vector<int> pool = bank.Indices(Split::kEval);
      const int keys = std::max(2, a->count / 25 + 1);  // of a sequence
      if (a->sequence && a->count < 2) FailInput("--count", "must be >= 2 with --sequence");
      if (int(pool.size()) < (a->sequence ? keys : a->count))
        FailInput(a->poses, "has " + std::to_string(pool.size()) +
                                " evaluation poses, fewer than " +
                                (a->sequence ? "the sequence's key poses" : "--count"));
      std::mt19937_64 draw(a->seed);
      std::shuffle(pool.begin(), pool.end(), draw);
      std::vector<Mat4> poses;
      if (a->sequence) {
        std::vector<Mat4> candidates;
        for (int k : pool) candidates.push_back(bank.poses[k]);
        poses = CameraPath(ChainedKeys(candidates, keys, patient.liver_moments, a->seed), a->count);
      } else {
        for (int i = 0; i < a->count; ++i) poses.push_back(bank.poses[pool[i]]);
      }
      const int H = patient.intrinsics.height, W = patient.intrinsics.width;
      const int digits = a->count > 100 ? int(std::to_string(a->count - 1).size()) : 2;
      StagedPath staged(a->out, StagedPath::Kind::kDirectory);
      nlohmann::json frames = nlohmann::json::array();
      Progress progress("synth-frames", a->count, "frames");
      for (int i = 0; i < a->count; ++i) {
        std::string name = std::to_string(i);
        name.insert(0, std::max(0, digits - int(name.size())), '0');
        const Mat4& pose = poses[i];
        // A sequence shows one liver; separate frames each their own.
        const uint64_t deform_seed = StreamSeed(a->seed, a->sequence ? 0 : 2 * uint64_t(i));
        const DeformedPatient deformed = cfg.deform
                                             ? DeformPatient(patient, cfg.deformation, deform_seed)
                                             : DeformedPatient{patient, 0};
        std::mt19937_64 rng(StreamSeed(a->seed, 2 * uint64_t(i) + 1));
        const SyntheticFrame f = SynthesiseFrame(deformed.patient, pose, H, W, cfg, rng);
        WriteSyntheticFrame(staged.path(), name, f, pose);
        frames.push_back({{"frame", name},
                          {"bank_index", a->sequence ? -1 : pool[i]},
                          {"cam_from_model", PoseToJson(pose)},
                          {"max_displacement_mm", deformed.max_displacement_mm},
                          {"ridges_merged", f.strokes.ridges_merged},
                          {"instrument_share", cv::countNonZero(f.tools) / double(H * W)},
                          {"depth", !f.depth.empty()}});
        progress.Update(i + 1);
      }
      progress.Finish();
      const nlohmann::json config = {{"patient", a->patient},
                                     {"poses", a->poses},
                                     {"seed", a->seed},
                                     {"sequence", a->sequence},
                                     {"deform", cfg.deform},
                                     {"deform_magnitude", cfg.deformation.magnitude},
                                     {"deform_bumps", cfg.deformation.bumps},
                                     {"deform_sigma", cfg.deformation.sigma},
                                     {"annotate", cfg.annotate},
                                     {"merge_ridges", cfg.annotation.p_merge_ridges},
                                     {"drop", cfg.annotation.p_drop},
                                     {"stroke_share_of_width", cfg.annotation.stroke},
                                     {"instruments", cfg.instruments ? cfg.instrument.p : 0.0},
                                     {"depth", cfg.depth},
                                     {"style_depth", cfg.style_depth}};
      WriteFileAtomic(staged.path() / "synth.json",
                      nlohmann::json{{"config", config}, {"frames", frames}}.dump(1) + "\n");
      staged.Commit();
      std::cout << "wrote " << a->count << " frames to " << a->out
                << " (NN_*.png, NN_depth.npy, NN_pose.json; synth.json)\n";
    });
  }
}

}  // namespace lapreg::cli
