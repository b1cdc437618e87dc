#include "lapreg/cli/commands.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <iostream>
#include <thread>

#include "lapreg/net/pretrain.h"
#include "lapreg/util/errors.h"

namespace lapreg {

void cli::SetTorchThreads(int threads) {
  at::set_num_threads(threads > 0 ? threads
                                  : std::max(1, int(std::thread::hardware_concurrency())));
}

std::filesystem::path cli::AgentCheckpoint(const std::filesystem::path& agent) {
  return std::filesystem::is_directory(agent) ? agent / "agent.pt" : agent;
}

void cli::AddComputeOptions(CLI::App* cmd, std::string* device, bool* bf16) {
  cmd->add_option("--device", *device, "cpu, cuda or auto")->capture_default_str();
  cmd->add_flag("--bf16", *bf16,
                "Compute in bfloat16: faster on CPUs with AVX512-BF16 or AMX (BENCHMARKS.md), "
                "slower on others");
}

void cli::AddFallbackOption(CLI::App* cmd, std::string* value) {
  cmd->add_option("--fallback", *value,
                  "When no start passes the threshold: confidence (the paper: the most confident "
                  "state) or alignment (the visited state whose render best matches the target)")
      ->capture_default_str();
}

void cli::AddSimToRealOptions(CLI::App* cmd, AugmentConfig& a) {
  cmd->add_option("--deform", a.deformed_models,
                  "Sim-to-real: deformed copies of the patient that targets are rendered from "
                  "(0 = none)")
      ->capture_default_str();
  cmd->add_option("--deform-magnitude", a.deformation.magnitude,
                  "Their largest displacement, share of the liver's largest side")
      ->capture_default_str();
  cmd->add_option("--annotation-style", a.p_annotation,
                  "Sim-to-real: probability that a target's lines are redrawn as annotation "
                  "strokes (ridges merged, then split as a real frame's)")
      ->capture_default_str();
  cmd->add_option("--instruments", a.p_instruments,
                  "Sim-to-real: probability of instruments hiding every channel of a target")
      ->capture_default_str();
  cmd->add_option("--depth-style", a.p_depth_style,
                  "Sim-to-real: probability that a target's depth is restyled as a monocular "
                  "estimate (scale, shift, gamma, blur, noise; sometimes dropped)")
      ->capture_default_str();
}

bool cli::AlignFallback(const std::string& value) {
  if (value != "confidence" && value != "alignment")
    FailInput("--fallback", "expected confidence or alignment, got '" + value + "'");
  return value == "alignment";
}

Policy cli::LoadAgent(const std::string& agent, const std::string& device, bool bf16) {
  // An encoder given as --agent gets new heads (LoadPolicy): drawn from one fixed seed, so that
  // every run of a command registers alike with it.
  torch::manual_seed(0);
  Policy policy = LoadPolicy(AgentCheckpoint(agent), ResolveDevice(device, "--device"));
  return bf16 ? Bf16InferencePolicy(policy) : policy;
}

int RunCli(int argc, const char* const* argv) {
  CLI::App app{"lapreg: register a preoperative liver model to laparoscopic frames"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "lapreg 0.1.0");
  cli::AddPatientCommands(app);
  cli::AddRenderCommands(app);
  cli::AddEnvCommands(app);
  cli::AddNetCommands(app);
  cli::AddRegisterCommands(app);
  cli::AddEvalCommands(app);
  cli::AddTrackCommand(app);
  cli::AddDemoCommand(app);
  try {
    if (argc > 1 && argv[1][0] != '-') {
      bool known = false;
      for (const CLI::App* sub : app.get_subcommands({})) known |= sub->get_name() == argv[1];
      if (!known) FailInput(argv[1], "unknown command (see lapreg --help)");
    }
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // Includes bad values thrown from callbacks as CLI::ValidationError.
    std::cerr << "lapreg: " << e.what() << "\n";
    return 2;
  } catch (const InputError& e) {
    std::cerr << "lapreg: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "lapreg: internal error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

int RunCli(const std::vector<std::string>& args) {
  std::vector<const char*> argv;
  for (const auto& a : args) argv.push_back(a.c_str());
  return RunCli(int(argv.size()), argv.data());
}

}  // namespace lapreg
