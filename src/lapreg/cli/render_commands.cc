// Subcommands that draw: render, overlay, and the demo.
#include <chrono>
#include <iostream>
#include <opencv2/imgcodecs.hpp>

#include "lapreg/cli/commands.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/render/observation.h"
#include "lapreg/render/picture.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/npy.h"

namespace fs = std::filesystem;

namespace lapreg::cli {
namespace {}  // namespace

cv::Mat ReadImage(const fs::path& path) { return ReadImageFile(path, cv::IMREAD_UNCHANGED); }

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

cv::Mat DrawComparison(const Patient& patient, const Mat4& cam_from_model,
                       const cv::Mat& background, const RealTarget& annotation,
                       const std::string& title, const std::string& what) {
  const int H = patient.intrinsics.height, W = patient.intrinsics.width;
  if (background.cols != W || background.rows != H || annotation.width != W ||
      annotation.height != H)
    FailInput(what, "frame is " + std::to_string(background.cols) + "x" +
                        std::to_string(background.rows) + " but the patient's camera is " +
                        std::to_string(W) + "x" + std::to_string(H));
  const Renderer renderer(patient, FullResolutionSettings(H, W));
  std::vector<float> obs(size_t(kNumChannels) * H * W);
  renderer.Observe({cam_from_model}, obs.data());  // the model under instruments too
  return ComparisonPicture(background, annotation.obs.data(), obs.data(), title);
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
      WritePng(a->out, DrawModelOver(patient, T, ReadImage(a->image), a->image));
      std::cout << "wrote " << a->out << "\n";
    });
  }
}

}  // namespace lapreg::cli
