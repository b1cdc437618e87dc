// Helpers for lapreg's tests only (they may use every module).
#pragma once

#include <unistd.h>

#ifndef LAPREG_SOURCE_DIR
#error "define LAPREG_SOURCE_DIR (the checkout) to find ../shared/data"
#endif

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <random>
#include <string>

#include "lapreg/cli/commands.h"
#include "lapreg/cli/patient4.h"
#include "lapreg/env/pose_bank.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/net/networks.h"
#include "lapreg/rl/train.h"
#include "lapreg/util/errors.h"

namespace lapreg::testing {

/// ../shared/data beside the checkout, or $LAPREG_DATA; nullopt when absent (tests then skip).
inline std::optional<std::filesystem::path> SharedData() {
  if (const char* env = std::getenv("LAPREG_DATA"))
    if (std::filesystem::is_directory(env)) return std::filesystem::path(env);
  const std::filesystem::path p =
      std::filesystem::path(LAPREG_SOURCE_DIR) / ".." / "shared" / "data";
  if (std::filesystem::is_directory(p)) return p.lexically_normal();
  return std::nullopt;
}

#define LAPREG_REQUIRE_SHARED_DATA(var)                                                     \
  const auto var##_opt = ::lapreg::testing::SharedData();                                   \
  if (!var##_opt) GTEST_SKIP() << "../shared/data is absent (set LAPREG_DATA to run this)"; \
  const std::filesystem::path var = *var##_opt

/// Expects f to throw an InputError whose message contains `needle`.
inline void ExpectInputError(const std::function<void()>& f, const std::string& needle) {
  try {
    f();
    ADD_FAILURE() << "no InputError; expected one mentioning '" << needle << "'";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

/// A fresh folder removed at scope exit.
class TempDir {
 public:
  TempDir() {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() /
            ("lapreg-test-" + std::to_string(::getpid()) + "-" + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

/// The built-in phantom as `lapreg phantom` writes it, with a pose bank of 3000 candidates
/// (seed 5) from `lapreg poses`: made once per test binary, through the CLI as a user would.
struct PhantomWithBank {
  TempDir tmp;
  Patient patient;
  PoseBank bank;
};

inline const PhantomWithBank& SharedPhantom() {
  // Destroyed at exit, so that its folder does not outlive the test binary.
  static const std::unique_ptr<PhantomWithBank> shared = [] {
    auto p = std::make_unique<PhantomWithBank>();
    const std::filesystem::path dir = p->tmp / "phantom", bank = p->tmp / "bank";
    if (RunCli({"lapreg", "phantom", "--out", dir.string()}) != 0 ||
        RunCli({"lapreg", "poses", "--patient", dir.string(), "--count", "3000", "--seed", "5",
                "--out", bank.string()}) != 0)
      throw std::runtime_error("could not make the test phantom");
    p->patient = LoadPatient(dir);
    p->bank = ReadPoseBank(bank, p->patient);
    return p;
  }();
  return *shared;
}

/// Whether two modules hold as many parameters, each equal to the other's element for element.
inline bool SameParameters(const torch::nn::Module& a, const torch::nn::Module& b) {
  const auto pa = a.parameters(), pb = b.parameters();
  if (pa.size() != pb.size()) return false;
  for (size_t i = 0; i < pa.size(); ++i)
    if (!torch::equal(pa[i], pb[i])) return false;
  return true;
}

/// An untrained lite pose regressor saved as pre-training would save it (an agent for tests of
/// the machinery).
inline std::filesystem::path UntrainedEncoder(const TempDir& tmp) {
  torch::manual_seed(3);
  PoseRegressor regressor(NetConfig::Preset("lite"));
  CheckpointMeta meta;
  meta.kind = "pose_regressor";
  meta.config = regressor->config;
  SaveCheckpoint(tmp / "encoder.pt", meta, *regressor, nullptr);
  return tmp / "encoder.pt";
}

/// Three updates of 64 steps (8 environments, the first one imitation), episodes of 16 steps,
/// 6 held-out pairs at the end: a training run of seconds on the phantom.
inline TrainConfig TinyTraining() {
  TrainConfig c;
  c.num_envs = 8;
  c.rollout = 64;
  c.minibatch = 32;
  c.epochs = 2;
  c.imitation_epochs = 1;
  c.max_steps = 16;
  c.steps = 192;
  c.imitation_steps = 64;
  c.advance_window = 4;
  c.eval_pairs = 6;
  c.seed = 11;
  c.device = "cpu";
  return c;
}

/// Patient 4 of ../shared/data (`data`) as `lapreg init-patient` makes it, at `out`.
inline void InitPatient4(const std::filesystem::path& data, const std::filesystem::path& out) {
  if (RunCli(cli::InitPatient4Args(data, out)) != 0)
    throw std::runtime_error("could not make patient 4's folder");
}

}  // namespace lapreg::testing
