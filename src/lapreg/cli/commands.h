// The lapreg command line: one executable, one subcommand per job. RunCli is the whole program
// (main() only calls it), so tests run commands in-process.
#pragma once

#include <CLI/CLI.hpp>
#include <filesystem>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "lapreg/env/batch_env.h"
#include "lapreg/env/real_target.h"
#include "lapreg/eval/evaluation.h"
#include "lapreg/model/patient.h"

namespace lapreg {

/// Parses and runs a command; returns the exit code: 0 success, 2 bad input (one line on
/// stderr naming the file or flag), 1 an internal failure.
int RunCli(int argc, const char* const* argv);
int RunCli(const std::vector<std::string>& args);  // args[0] is the program name

namespace cli {
// Each Add* registers a subcommand whose callback does the work.
void AddPatientCommands(CLI::App& app);   // info, phantom, import-labelled, init-patient
void AddRenderCommands(CLI::App& app);    // render, overlay, synth-frames
void AddEnvCommands(CLI::App& app);       // poses, rollout, target
void AddNetCommands(CLI::App& app);       // pretrain, train
void AddRegisterCommands(CLI::App& app);  // register
void AddEvalCommands(CLI::App& app);      // eval, eval-frames
void AddTrackCommand(CLI::App& app);      // track
void AddDemoCommand(CLI::App& app);       // demo

/// PREFIX.png (six labelled panels) and PREFIX.npy (float32 [6, H, W]), both or neither.
void WriteObservation(const std::string& prefix, const std::vector<float>& obs, int height,
                      int width);

/// A real frame: its folder and name (real_target.h) and how to read its files.
struct FrameChoice {
  std::string dir, frame;
  std::string colours = "patient4";  // ColourMap preset
  std::string right_lobe = "auto";   // auto, left or right
  bool depth_is_distance = false;
};
void AddFrameOptions(CLI::App* cmd, FrameChoice& frame);  // --frame-dir, --frame, ...
/// The frame as a size x size target, or at the camera's full resolution for size 0.
RealTarget LoadFrameTarget(const Patient& patient, const FrameChoice& frame, int size);
/// The frame's files read once, for targets of several sizes.
FrameImages ReadFrame(const Patient& patient, const FrameChoice& frame);
RealTarget LoadFrameTarget(const FrameImages& images, const FrameChoice& frame, int size);
/// The frame at `width` px of the camera's aspect (the frame search's targets).
RealTarget LoadFrameTargetAtWidth(const FrameImages& images, const FrameChoice& frame, int width);

/// --cmaes-size, --cmaes-renders, --cmaes-sigma-mm, --cmaes-sigma-deg.
void AddCmaesOptions(CLI::App* cmd, CmaesRegistrationConfig& config);

/// --search-* and --align-weights (into `weights`, which ParseAlignWeights reads).
void AddSearchOptions(CLI::App* cmd, FrameSearchConfig& config, std::string* weights);
/// "mask,ligament,ridge,silhouette" into `alignment`'s weights; InputError otherwise.
void ParseAlignWeights(const std::string& text, AlignmentSettings& alignment);
std::string AlignWeightsText(const AlignmentSettings& alignment);
/// A search's result for JSON reports: its cost and terms at the fine size, renders, origin.
nlohmann::json SearchJson(const FrameSearchResult& result);

/// A target (`target_pose` rendered, or else the real `frame`, read from `images` when given)
/// at the agent's size (<= 0: none) and for the frame search, whose cost takes `weights` (and
/// the target's kind: a complete render, or an annotation with its ridges merged or not). Keeps
/// a reference to `patient`.
TargetViews LoadTargetViews(const Patient& patient, const std::optional<Mat4>& target_pose,
                            const FrameChoice& frame, int agent_size,
                            const AlignmentSettings& weights, const FrameImages* images = nullptr);

/// Grey pictures of a target's liver at full resolution, for overlays without an RGB frame: the
/// patient rendered at `cam_from_model`, or a frame's full-resolution target (its mask as the
/// alignment reads it: values over 127, and the instruments' pixels).
cv::Mat RenderedBackground(const Patient& patient, const Mat4& cam_from_model);
cv::Mat AnnotationBackground(const RealTarget& full);

/// The model's landmarks and silhouette at `cam_from_model`, rendered at full resolution and
/// drawn over `frame` (the camera's size; InputError naming `what` otherwise).
cv::Mat DrawModelOver(const Patient& patient, const Mat4& cam_from_model, const cv::Mat& frame,
                      const std::string& what);

/// The model's full-resolution `render` (FrameRenderer::Render) against a real frame's
/// `annotation` at the same size, over `background` (the RGB frame or AnnotationBackground):
/// render/picture.h's ComparisonPicture; InputError naming `what` where the sizes differ.
cv::Mat DrawComparison(const std::vector<float>& render, const cv::Mat& background,
                       const RealTarget& annotation, const std::string& title,
                       const std::string& what);

/// Options eval, eval-frames and track share: the agent and how the methods run.
struct MethodArgs {
  std::string patient, agent, poses, out, methods = "rl", device = "auto", fallback = "confidence";
  int threads = 0;
  bool no_step_mode = false, bf16 = false;
  EvalConfig cfg;
  std::string weights = AlignWeightsText(FrameSearchConfig{}.alignment);
};
/// --patient, --agent, --poses, --methods (--method for `one_method`), --threshold, --max-steps,
/// --no-step-mode, --fallback, --seed, --device, --bf16, --threads, --out.
void AddMethodOptions(CLI::App* cmd, MethodArgs& args, bool one_method = false);
/// What the shared options name, validated and loaded; fills args.cfg.methods.
struct LoadedMethods {
  Patient patient;
  PoseBank bank;
  std::optional<Policy> policy;
};
LoadedMethods LoadMethods(MethodArgs& args);
/// The frames of `frame.dir`: `list` ("02,03") or every NN with an NN_liver_mask.png, in name
/// order; InputError naming --frame-dir or --frames where one is missing.
std::vector<std::string> FrameList(const FrameChoice& frame, const std::string& list);
/// Frame `frame.frame` of `frame.dir`, read once for its registration and its measures.
struct FrameTargets {
  TargetViews views;          // LoadTargetViews at `agent_size`, the search's cost of `weights`
  RealTarget full;            // at the camera's full resolution (MeasureFrameAlignment)
  std::optional<Mat4> truth;  // its NN_pose.json, where it has one (synth-frames)
};
FrameTargets LoadFrameTargets(const Patient& patient, const FrameChoice& frame, int agent_size,
                              const AlignmentSettings& weights);
/// The random starts of the `index`-th frame of a folder (eval-frames' and train --val-frames').
std::vector<Mat4> FrameStarts(const PoseBank& bank, int inits, uint64_t seed, size_t index);
/// A report's cell: one decimal, "–" for NaN.
std::string Px(double x);
/// The definitions of the real-frame measures (eval/evaluation.h's FrameAlignment and the pose
/// error against a true pose), as Markdown bullets for the reports that show them.
std::string FrameMeasuresLegend();
/// A FrameAlignment as the report tables' cells: Dice | ligament | ridge | silhouette px | RPE |
/// P / S of ligament, ridge, silhouette | (each cell followed by " | ").
std::string FrameAlignmentCells(const FrameAlignment& alignment);
/// LibTorch's CPU threads: `threads`, or all cores for 0 (LibTorch's own default can be a single
/// thread when it shares OpenMP with the renderer).
void SetTorchThreads(int threads);

/// The checkpoint of an agent: RUN_DIR/agent.pt for a run directory, else the file itself.
std::filesystem::path AgentCheckpoint(const std::filesystem::path& agent);

/// --device (cpu, cuda, auto) and --bf16 (net/precision.h), for every command running networks.
void AddComputeOptions(CLI::App* cmd, std::string* device, bool* bf16);
/// --fallback confidence|alignment (RegisterConfig::align_fallback) into `value`, which
/// AlignFallback reads (InputError unless one of the two).
void AddFallbackOption(CLI::App* cmd, std::string* value);

/// --deform, --deform-magnitude, --annotation-style, --instruments, --depth-style: the
/// sim-to-real augmentations of pretrain's and train's targets (env/augment.h).
void AddSimToRealOptions(CLI::App* cmd, AugmentConfig& augment);
bool AlignFallback(const std::string& value);
/// The agent of `agent` (AgentCheckpoint) on `device`; when `bf16`, its bfloat16 copy for
/// inference (Bf16InferencePolicy).
Policy LoadAgent(const std::string& agent, const std::string& device, bool bf16);

/// Patient 4's laparoscope (../shared/data/patient4/intrinsics.txt, 1920x1080 frames): the
/// default camera of imported and phantom patients.
Intrinsics DefaultIntrinsics();

/// Parses "WxH".
std::pair<int, int> ParseImageSize(const std::string& text, const std::string& flag);

/// A part of a patient folder to write: a mesh to save into the folder, or an existing file to
/// reference from patient.json.
struct PartToWrite {
  std::string name;
  std::optional<TriMesh> mesh;
  std::filesystem::path file;
};

/// Writes a patient folder atomically: mesh parts as VTK files, patient.json, and the reference
/// pose (found by the view search when not given). Prints what it did.
void WritePatientFolder(const std::filesystem::path& out, const std::string& name,
                        const std::vector<PartToWrite>& parts,
                        const std::optional<PartToWrite>& tumour, const Intrinsics& intrinsics,
                        const std::optional<Mat4>& reference_pose);

/// The patient with its reference pose resolved (view search when patient.json has none).
Patient LoadPatientWithReference(const std::filesystem::path& dir);
}  // namespace cli

}  // namespace lapreg
