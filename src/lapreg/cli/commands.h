// The lapreg command line: one executable, one subcommand per job. RunCli is the whole program
// (main() only calls it), so tests run commands in-process.
#pragma once

#include <CLI/CLI.hpp>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "lapreg/env/batch_env.h"
#include "lapreg/model/patient.h"

namespace lapreg {

/// Parses and runs a command; returns the exit code: 0 success, 2 bad input (one line on
/// stderr naming the file or flag), 1 an internal failure.
int RunCli(int argc, const char* const* argv);
int RunCli(const std::vector<std::string>& args);  // args[0] is the program name

namespace cli {
// Each Add* registers a subcommand whose callback does the work.
void AddPatientCommands(CLI::App& app);  // info, phantom, import-labelled, init-patient
void AddRenderCommands(CLI::App& app);   // render, overlay, demo
void AddEnvCommands(CLI::App& app);      // poses, rollout, target
void AddNetCommands(CLI::App& app);      // pretrain

/// PREFIX.png (six labelled panels) and PREFIX.npy (float32 [6, H, W]), both or neither.
void WriteObservation(const std::string& prefix, const std::vector<float>& obs, int height,
                      int width);

/// Episodes of a fixed policy ("oracle": the greedy expert, terminating when no move improves;
/// "random": uniform moves and modes) on evaluation pairs. Success: final m < 10 mm^2.
struct RolloutSummary {
  std::vector<double> final_m;
  std::vector<int> steps;
  double success_rate = 0, median_final_m = 0, median_steps = 0;
};
RolloutSummary Rollout(const Patient& patient, const PoseBank& bank, const std::string& policy,
                       int episodes, uint64_t seed, EnvConfig config);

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
