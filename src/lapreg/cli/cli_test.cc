#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <random>
#include <set>
#include <thread>

#include "lapreg/cli/commands.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/rl/agent.h"
#include "lapreg/util/npy.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

namespace fs = std::filesystem;
using testing::TempDir;

struct Result {
  int code;
  std::string out, err;
};

Result RunLapreg(std::vector<std::string> args) {
  args.insert(args.begin(), "lapreg");
  ::testing::internal::CaptureStdout();
  ::testing::internal::CaptureStderr();
  const int code = RunCli(args);
  return {code, ::testing::internal::GetCapturedStdout(), ::testing::internal::GetCapturedStderr()};
}

// Bad input: exit 2, exactly one line on stderr that contains `needle`.
void ExpectBadInput(const Result& r, const std::string& needle) {
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

void Write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

bool NothingBesides(const fs::path& dir, const std::set<std::string>& allowed) {
  for (const auto& e : fs::directory_iterator(dir))
    if (!allowed.count(e.path().filename().string())) {
      ADD_FAILURE() << "unexpected output " << e.path();
      return false;
    }
  return true;
}

class Cli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new TempDir;
    ASSERT_EQ(RunCli({"lapreg", "phantom", "--out", (*tmp_ / "phantom").string()}), 0);
  }
  static void TearDownTestSuite() { delete tmp_; }
  static fs::path Phantom() { return *tmp_ / "phantom"; }
  static TempDir* tmp_;
};
TempDir* Cli::tmp_ = nullptr;

TEST_F(Cli, InfoJsonListsComponentsIntrinsicsAndPose) {
  const Result r = RunLapreg({"info", "--patient", Phantom().string(), "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["components"].size(), 5u);
  EXPECT_EQ(j["components"][0]["name"], "liver");
  EXPECT_EQ(j["components"][0]["vertices"], 2562);
  EXPECT_EQ(j["components"][0]["faces"], 5120);
  EXPECT_EQ(j["intrinsics"]["width"], 1920);
  EXPECT_EQ(j["reference_pose"].size(), 4u);
  EXPECT_GT(j["reference_pose"][2][3].get<double>(), 100.0);  // liver in front of the camera
  EXPECT_EQ(RunLapreg({"info", "--patient", Phantom().string()}).code, 0);
}

TEST_F(Cli, RenderWritesPictureAndNpyOfSixChannels) {
  TempDir out;
  const Result r = RunLapreg({"render", "--patient", Phantom().string(), "--reference", "--size",
                              "64", "--out", (out / "ref").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  const NpyArray a = ReadNpy(out / "ref.npy");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{6, 64, 64}));
  double mask = 0;
  for (int i = 0; i < 64 * 64; ++i) mask += a.data[5 * 64 * 64 + i];
  EXPECT_GT(mask, 200);
  EXPECT_TRUE(fs::exists(out / "ref.png"));
  EXPECT_TRUE(NothingBesides(out.path(), {"ref.npy", "ref.png"}));
}

TEST_F(Cli, PhantomIsDeterministic) {
  TempDir out;
  ASSERT_EQ(RunLapreg({"phantom", "--out", (out / "a").string(), "--seed", "4"}).code, 0);
  ASSERT_EQ(RunLapreg({"phantom", "--out", (out / "b").string(), "--seed", "4"}).code, 0);
  auto read = [](const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  EXPECT_EQ(read(out / "a" / "liver.vtk"), read(out / "b" / "liver.vtk"));
  EXPECT_EQ(nlohmann::json::parse(read(out / "a" / "patient.json"))["reference_pose"],
            nlohmann::json::parse(read(out / "b" / "patient.json"))["reference_pose"]);
}

TEST_F(Cli, OverlayDrawsOverAFrameOfTheCamerasSize) {
  TempDir out;
  WritePoseFile(out / "pose.json", LoadPatient(Phantom()).reference_pose.value());
  cv::Mat frame(1080, 1920, CV_8UC3, cv::Scalar(30, 30, 30));
  cv::imwrite((out / "frame.png").string(), frame);
  const Result r =
      RunLapreg({"overlay", "--patient", Phantom().string(), "--pose", (out / "pose.json").string(),
                 "--image", (out / "frame.png").string(), "--out", (out / "o.png").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  // --reference draws at the same pose as the reference pose file.
  ASSERT_EQ(RunLapreg({"overlay", "--patient", Phantom().string(), "--reference", "--image",
                       (out / "frame.png").string(), "--out", (out / "r.png").string()})
                .code,
            0);
  const cv::Mat o = cv::imread((out / "o.png").string());
  EXPECT_EQ(cv::countNonZero(cv::Mat(o != cv::imread((out / "r.png").string())).reshape(1)), 0);
  ASSERT_EQ(o.size(), frame.size());
  EXPECT_GT(cv::countNonZero(cv::Mat(o != frame).reshape(1)), 10000);  // something was drawn
  cv::Mat small(100, 100, CV_8UC3, cv::Scalar(0));
  cv::imwrite((out / "small.png").string(), small);
  ExpectBadInput(
      RunLapreg({"overlay", "--patient", Phantom().string(), "--pose", (out / "pose.json").string(),
                 "--image", (out / "small.png").string(), "--out", (out / "o2.png").string()}),
      "small.png: frame is 100x100");
  EXPECT_FALSE(fs::exists(out / "o2.png"));
}

TEST_F(Cli, ImportLabelledAndInitPatientOnSharedData) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  TempDir out;
  const fs::path L = data / "livers";
  Result r = RunLapreg({"import-labelled", "--obj", (L / "obj" / "LiTS-23.obj").string(), "--edges",
                        (L / "edges" / "LiTS-23.edges").string(), "--seg",
                        (L / "seg" / "LiTS-23.eseg").string(), "--out", (out / "lits23").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  Patient p = LoadPatient(out / "lits23");
  EXPECT_EQ(p.NumParts(), 4);
  EXPECT_TRUE(p.reference_pose.has_value());
  const fs::path P = data / "patient4";
  r = RunLapreg({"init-patient", "--liver", (P / "model/liver.ply").string(), "--ligament",
                 (P / "model/ligament.vtk").string(), "--ridge-right",
                 (P / "model/right_ridge.vtk").string(), "--ridge-left",
                 (P / "model/left_ridge.vtk").string(), "--part",
                 "bottom=" + (P / "model/bottom.vtk").string(), "--intrinsics",
                 (P / "intrinsics.txt").string(), "--image-size", "1920x1080", "--out",
                 (out / "p4").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  p = LoadPatient(out / "p4");
  EXPECT_EQ(p.NumParts(), 5);
  EXPECT_EQ(p.name, "p4");
  EXPECT_TRUE(NothingBesides(out / "p4", {"patient.json"}));  // parts are referenced, not copied
}

TEST_F(Cli, BadInputExitsTwoWithOneLineAndLeavesNoOutput) {
  TempDir t;
  const std::string out = (t / "out").string();
  Write(t / "empty.obj", "");
  Write(t / "nan.obj", "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  Write(t / "t.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n");
  Write(t / "t.edges", "0 1\n1 2\n2 0\n1 3\n3 2\n");
  Write(t / "short.eseg", "1\n2\n");
  Write(t / "nolig.eseg", "3\n3\n1\n1\n1\n");
  Write(t / "k.txt", "1000 0 640\n0 1000 360\n0 0 1\n");
  Write(t / "bad_k.txt", "0 0 640\n0 1000 360\n0 0 1\n");
  Write(t / "pose.json", "{\"cam_from_model\": [[1, 0, 0]]}");
  const std::string liver = (Phantom() / "liver.vtk").string();

  ExpectBadInput(
      RunLapreg({"import-labelled", "--obj", (t / "missing.obj").string(), "--edges",
                 (t / "t.edges").string(), "--seg", (t / "short.eseg").string(), "--out", out}),
      "missing.obj: no such file");
  ExpectBadInput(
      RunLapreg({"import-labelled", "--obj", (t / "empty.obj").string(), "--edges",
                 (t / "t.edges").string(), "--seg", (t / "short.eseg").string(), "--out", out}),
      "empty.obj: empty file");
  ExpectBadInput(
      RunLapreg({"import-labelled", "--obj", (t / "nan.obj").string(), "--edges",
                 (t / "t.edges").string(), "--seg", (t / "short.eseg").string(), "--out", out}),
      "NaN");
  ExpectBadInput(
      RunLapreg({"import-labelled", "--obj", (t / "t.obj").string(), "--edges",
                 (t / "t.edges").string(), "--seg", (t / "short.eseg").string(), "--out", out}),
      "short.eseg: 2 labels for 5 edges");
  ExpectBadInput(
      RunLapreg({"import-labelled", "--obj", (t / "t.obj").string(), "--edges",
                 (t / "t.edges").string(), "--seg", (t / "nolig.eseg").string(), "--out", out}),
      "nolig.eseg: no edge labelled 2");
  ExpectBadInput(RunLapreg({"init-patient", "--liver", (t / "x.unknown").string(), "--intrinsics",
                            (t / "k.txt").string(), "--image-size", "1280x720", "--out", out}),
                 "x.unknown");
  Write(t / "x.unknown", "data");
  ExpectBadInput(RunLapreg({"init-patient", "--liver", (t / "x.unknown").string(), "--intrinsics",
                            (t / "k.txt").string(), "--image-size", "1280x720", "--out", out}),
                 "unknown mesh format");
  ExpectBadInput(RunLapreg({"init-patient", "--liver", liver, "--intrinsics",
                            (t / "bad_k.txt").string(), "--image-size", "1280x720", "--out", out}),
                 "bad_k.txt: focal lengths");
  ExpectBadInput(RunLapreg({"init-patient", "--liver", liver, "--intrinsics",
                            (t / "k.txt").string(), "--image-size", "1280by720", "--out", out}),
                 "--image-size");
  ExpectBadInput(RunLapreg({"init-patient", "--liver", liver, "--intrinsics",
                            (t / "k.txt").string(), "--image-size", "1280x720", "--reference-pose",
                            (t / "pose.json").string(), "--out", out}),
                 "pose.json: pose must be 4 rows of 4");
  ExpectBadInput(RunLapreg({"render", "--patient", Phantom().string(), "--pose",
                            (t / "pose.json").string(), "--out", (t / "r").string()}),
                 "pose.json");
  ExpectBadInput(RunLapreg({"render", "--patient", (t / "nowhere").string(), "--reference", "--out",
                            (t / "r").string()}),
                 "nowhere: no such patient folder");
  ExpectBadInput(RunLapreg({"render", "--patient", Phantom().string(), "--reference", "--size", "0",
                            "--out", (t / "r").string()}),
                 "--size");
  ExpectBadInput(RunLapreg({"phantom", "--out", out, "--seed", "many"}), "--seed");
  ExpectBadInput(
      RunLapreg({"poses", "--patient", Phantom().string(), "--count", "0", "--out", out}),
      "--count");
  ExpectBadInput(RunLapreg({"rollout", "--patient", Phantom().string(), "--poses",
                            (t / "pose.json").string()}),
                 "pose.json: not a lapreg pose bank");
  ExpectBadInput(RunLapreg({"target", "--patient", Phantom().string(), "--frame-dir",
                            t.path().string(), "--frame", "07", "--out", out}),
                 "07_liver_mask.png: no such file");
  ExpectBadInput(RunLapreg({"target", "--patient", Phantom().string(), "--frame-dir",
                            (t / "nowhere").string(), "--frame", "07", "--out", out}),
                 "nowhere: no such frame folder");
  ASSERT_EQ(RunLapreg({"poses", "--patient", Phantom().string(), "--count", "300", "--out",
                       (t / "bank").string()})
                .code,
            0);
  ExpectBadInput(RunLapreg({"pretrain", "--patient", Phantom().string(), "--poses",
                            (t / "bank").string(), "--preset", "huge", "--out", out}),
                 "--preset");
  ExpectBadInput(RunLapreg({"pretrain", "--patient", Phantom().string(), "--poses",
                            (t / "bank").string(), "--resume", "--out", out}),
                 "--resume");
  ExpectBadInput(RunLapreg({"pretrain", "--patient", Phantom().string(), "--poses",
                            (t / "bank").string(), "--device", "tpu", "--out", out}),
                 "--device");
  ExpectBadInput(RunLapreg({"pretrain", "--patient", Phantom().string(), "--poses",
                            (t / "bank").string(), "--near-share", "1.5", "--out", out}),
                 "--near-share");
  ExpectBadInput(RunLapreg({"info"}), "--patient");
  ExpectBadInput(RunLapreg({"no-such-command"}), "no-such-command");
  EXPECT_TRUE(NothingBesides(
      t.path(), {"empty.obj", "nan.obj", "t.obj", "t.edges", "short.eseg", "nolig.eseg", "k.txt",
                 "bad_k.txt", "pose.json", "x.unknown", "bank"}));
}

// lapreg as its own process, as a user runs it: killed with SIGKILL `kill_after_ms` after its
// start, or after `clock_from` appears when given (negative: left to finish), its files limited
// to `file_limit` bytes (0: no limit).
struct Process {
  int code = -1;  // exit code, or -1 when killed
  std::string err;
};
Process RunLapregProcess(const std::vector<std::string>& args, int kill_after_ms, size_t file_limit,
                         const fs::path& err_file, const fs::path& clock_from = {}) {
  const std::string binary = std::string(LAPREG_BINARY_DIR) + "/lapreg";
  const pid_t pid = ::fork();
  if (pid == 0) {
    if (file_limit > 0) {
      const struct rlimit lim = {file_limit, file_limit};
      ::setrlimit(RLIMIT_FSIZE, &lim);
    }
    ::freopen("/dev/null", "w", stdout);
    ::freopen(err_file.c_str(), "w", stderr);
    std::vector<char*> argv = {const_cast<char*>(binary.c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(binary.c_str(), argv.data());
    ::_exit(127);
  }
  int status = 0;
  std::optional<std::chrono::steady_clock::time_point> start;
  while (::waitpid(pid, &status, WNOHANG) == 0) {
    if (!start && (clock_from.empty() || fs::exists(clock_from)))
      start = std::chrono::steady_clock::now();
    if (kill_after_ms >= 0 && start &&
        std::chrono::steady_clock::now() - *start >= std::chrono::milliseconds(kill_after_ms)) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  Process p;
  p.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream in(err_file);
  p.err.assign(std::istreambuf_iterator<char>(in), {});
  return p;
}

std::string Bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

double Seconds(const std::function<void()>& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// SIGKILL at random points (seeded) leaves no output, the next run clears the killed one's
// temporaries, and what it writes is what an uninterrupted run writes; past a file-size limit,
// one line and nothing left behind.
TEST(CrashSafety, KilledPosesLeaveNothingAndTheRerunWritesTheSameBank) {
  const testing::PhantomWithBank& d = testing::SharedPhantom();
  TempDir tmp;
  const fs::path out = tmp / "b.bank";
  const std::vector<std::string> args = {"poses",   "--patient", (d.tmp / "phantom").string(),
                                         "--count", "3000",      "--seed",
                                         "5",       "--out",     out.string()};
  Process full;
  const double seconds = Seconds([&] { full = RunLapregProcess(args, -1, 0, tmp / "err"); });
  ASSERT_EQ(full.code, 0) << full.err;
  const std::string reference = Bytes(out);
  ASSERT_EQ(reference, Bytes(d.tmp / "bank"));  // the fixture's bank, made in-process
  fs::remove(out);
  std::mt19937 rng(1);
  int killed = 0;
  for (int k = 0; k < 3; ++k) {
    const int ms = int(std::uniform_real_distribution<double>(0.05, 0.7)(rng) * seconds * 1000);
    const Process p = RunLapregProcess(args, ms, 0, tmp / "err");
    killed += p.code == -1;
    // Killed before its rename: no bank; after it, or not killed: the whole bank.
    EXPECT_TRUE(p.code == -1 || p.code == 0) << p.err;
    if (fs::exists(out)) {
      EXPECT_EQ(Bytes(out), reference) << "after a kill at " << ms << " ms";
      fs::remove(out);
    } else {
      EXPECT_EQ(p.code, -1);
    }
  }
  EXPECT_GE(killed, 1) << "every run finished before its kill";
  ASSERT_EQ(RunLapregProcess(args, -1, 0, tmp / "err").code, 0);
  EXPECT_EQ(Bytes(out), reference);
  EXPECT_TRUE(NothingBesides(tmp.path(), {"b.bank", "err"}));

  fs::remove(out);
  const Process full_disk = RunLapregProcess(args, -1, 4096, tmp / "err");
  EXPECT_EQ(full_disk.code, 2);
  // Its progress lines, then one error line.
  const std::string last =
      full_disk.err.substr(full_disk.err.rfind('\n', full_disk.err.size() - 2) + 1);
  EXPECT_EQ(last, "lapreg: " + out.string() + ": cannot write file\n") << full_disk.err;
  EXPECT_TRUE(NothingBesides(tmp.path(), {"err"}));
}

// A run of `args(whole)` to its end; then `args(killed)` killed by SIGKILL at a seeded random
// point within `share` of the whole run's time after `checkpoint` first appears, and resumed
// (--resume) to its end, for the caller to compare `killed` with `whole`.
void RunKilledAndResumed(const std::function<std::vector<std::string>(const fs::path&)>& args,
                         const fs::path& whole, const fs::path& killed, const fs::path& checkpoint,
                         double share, uint32_t seed, const fs::path& err) {
  Process full;
  const double seconds = Seconds([&] { full = RunLapregProcess(args(whole), -1, 0, err); });
  ASSERT_EQ(full.code, 0) << full.err;
  std::mt19937 rng(seed);
  const int ms = int(std::uniform_real_distribution<double>(0, share)(rng) * seconds * 1000);
  EXPECT_EQ(RunLapregProcess(args(killed), ms, 0, err, checkpoint).code, -1)
      << "finished within " << ms << " ms of its first checkpoint";
  ASSERT_TRUE(fs::exists(checkpoint)) << "no checkpoint before the kill at " << ms << " ms";
  std::vector<std::string> a = args(killed);
  a.push_back("--resume");
  const Process resumed = RunLapregProcess(a, -1, 0, err);
  ASSERT_EQ(resumed.code, 0) << resumed.err;
}

TEST(CrashSafety, AKilledPretrainingResumesToTheUninterruptedWeights) {
  const testing::PhantomWithBank& d = testing::SharedPhantom();
  TempDir tmp;
  Write(tmp / "net.json",
        R"({"preset": "lite", "input_size": 64, "c1": 4, "c2": 8, "c3": 16, "aux_hidden": 8})");
  auto args = [&](const fs::path& out) {
    return std::vector<std::string>{"pretrain",
                                    "--patient",
                                    (d.tmp / "phantom").string(),
                                    "--poses",
                                    (d.tmp / "bank").string(),
                                    "--net-config",
                                    (tmp / "net.json").string(),
                                    "--steps",
                                    "300",
                                    "--batch",
                                    "2",
                                    "--seed",
                                    "3",
                                    "--threads",
                                    "1",
                                    "--out",
                                    out.string()};
  };
  // Killed after its first checkpoint (step 100 of 300), well before its end (a fifth of its
  // whole time at most, of the two thirds left).
  const fs::path out = tmp / "b.pt";
  RunKilledAndResumed(args, tmp / "a.pt", out, out, 0.2, 2, tmp / "err");
  if (HasFatalFailure()) return;
  const CheckpointMeta meta = ReadCheckpointMeta(out, "pose_regressor");
  EXPECT_EQ(meta.step, 300);
  PoseRegressor x(meta.config), y(meta.config);
  CheckpointReader(tmp / "a.pt", "").Load(*x, nullptr);
  CheckpointReader(out, "").Load(*y, nullptr);
  EXPECT_TRUE(testing::SameParameters(*x, *y));
  EXPECT_TRUE(NothingBesides(tmp.path(), {"net.json", "a.pt", "b.pt", "err"}));
}

std::set<std::string> FileNames(const fs::path& dir) {
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.insert(e.path().filename());
  return names;
}

std::vector<nlohmann::json> JsonLines(const fs::path& path) {
  std::vector<nlohmann::json> lines;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
  return lines;
}

TEST(CrashSafety, AKilledTrainingResumesToTheUninterruptedAgent) {
  const testing::PhantomWithBank& d = testing::SharedPhantom();
  TempDir tmp;
  const fs::path encoder = testing::UntrainedEncoder(tmp);
  // Three updates of a tiny run, a checkpoint after each.
  auto args = [&](const fs::path& out) {
    return std::vector<std::string>{"train",
                                    "--patient",
                                    (d.tmp / "phantom").string(),
                                    "--poses",
                                    (d.tmp / "bank").string(),
                                    "--encoder",
                                    encoder.string(),
                                    "--envs",
                                    "8",
                                    "--rollout",
                                    "32",
                                    "--minibatch",
                                    "16",
                                    "--epochs",
                                    "2",
                                    "--imitation-epochs",
                                    "1",
                                    "--max-steps",
                                    "16",
                                    "--steps",
                                    "96",
                                    "--imitation-steps",
                                    "32",
                                    "--advance-window",
                                    "4",
                                    "--eval-pairs",
                                    "0",
                                    "--checkpoint-every",
                                    "1",
                                    "--seed",
                                    "11",
                                    "--threads",
                                    "1",
                                    "--out",
                                    out.string()};
  };
  // Killed after its first checkpoint (update 1 of 3), before its end.
  const fs::path out = tmp / "b";
  RunKilledAndResumed(args, tmp / "a", out, out / "agent.pt", 0.3, 3, tmp / "err");
  if (HasFatalFailure()) return;
  Policy x = LoadPolicy(tmp / "a" / "agent.pt", torch::kCPU);
  Policy y = LoadPolicy(out / "agent.pt", torch::kCPU);
  EXPECT_TRUE(testing::SameParameters(*x, *y));
  const auto la = JsonLines(tmp / "a" / "metrics.jsonl"), lb = JsonLines(out / "metrics.jsonl");
  ASSERT_EQ(la.size(), 3u);
  ASSERT_EQ(la.size(), lb.size());
  for (size_t k = 0; k < la.size(); ++k)
    for (const char* key : {"losses/value", "losses/policy", "charts/episodic_return"})
      EXPECT_EQ(la[k][key], lb[k][key]) << k << " " << key;
  EXPECT_EQ(FileNames(tmp / "a"), FileNames(out));  // no temporaries left by the killed run
}

// An evaluation writes its report whole or not at all: killed anywhere, no report; the rerun
// clears the killed runs' temporaries and its figures are the uninterrupted run's.
TEST(CrashSafety, AKilledEvaluationLeavesNoReport) {
  const testing::PhantomWithBank& d = testing::SharedPhantom();
  TempDir tmp;
  const fs::path encoder = testing::UntrainedEncoder(tmp);
  const fs::path out = tmp / "report";
  const std::vector<std::string> args = {"eval",
                                         "--patient",
                                         (d.tmp / "phantom").string(),
                                         "--poses",
                                         (d.tmp / "bank").string(),
                                         "--agent",
                                         encoder.string(),
                                         "--methods",
                                         "rl,cmaes",
                                         "--pairs",
                                         "6",
                                         "--max-steps",
                                         "8",
                                         "--cmaes-size",
                                         "64",
                                         "--cmaes-renders",
                                         "200",
                                         "--seed",
                                         "4",
                                         "--out",
                                         out.string()};
  Process full;
  const double seconds = Seconds([&] { full = RunLapregProcess(args, -1, 0, tmp / "err"); });
  ASSERT_EQ(full.code, 0) << full.err;
  auto medians = [&] {
    std::vector<double> m;
    const nlohmann::json report = nlohmann::json::parse(Bytes(out / "report.json"));
    for (const auto& r : report["methods"]) m.push_back(r["m_median"].get<double>());
    return m;
  };
  const std::vector<double> reference = medians();
  ASSERT_EQ(reference.size(), 2u);
  const std::set<std::string> files = FileNames(out);
  fs::remove_all(out);
  std::mt19937 rng(4);
  int killed = 0;
  for (int k = 0; k < 3; ++k) {
    const int ms = int(std::uniform_real_distribution<double>(0.05, 0.9)(rng) * seconds * 1000);
    const Process p = RunLapregProcess(args, ms, 0, tmp / "err");
    killed += p.code == -1;
    EXPECT_TRUE(p.code == -1 || p.code == 0) << p.err;
    if (p.code == -1) EXPECT_FALSE(fs::exists(out)) << "a report after a kill at " << ms << " ms";
    fs::remove_all(out);
  }
  EXPECT_GE(killed, 1) << "every run finished before its kill";
  ASSERT_EQ(RunLapregProcess(args, -1, 0, tmp / "err").code, 0);
  EXPECT_EQ(medians(), reference);
  EXPECT_EQ(FileNames(out), files);
  // The rerun cleared the killed runs' temporaries.
  EXPECT_TRUE(NothingBesides(tmp.path(), {"report", "err", encoder.filename().string()}));
}

// What models/ ships: a run's policy without Adam's state and the environments' tensors, which
// --agent does not need; the same weights, the run's config.json and eval.json beside them.
TEST(ExportAgent, KeepsTheWeightsAndDropsTheTrainingState) {
  TempDir tmp;
  const fs::path run = tmp / "run";
  fs::create_directories(run);
  torch::manual_seed(5);
  Policy policy(NetConfig::Preset("lite"));
  torch::optim::Adam adam(policy->parameters(), torch::optim::AdamOptions(1e-3));
  torch::Tensor sum = torch::zeros({});
  for (const auto& p : policy->parameters()) sum = sum + p.square().sum();
  sum.backward();
  adam.step();  // Adam's moments exist from its first step on
  CheckpointMeta meta;
  meta.kind = "policy";
  meta.config = policy->config;
  meta.step = 7;
  meta.extra = {{"update", 3}};
  SaveCheckpoint(run / "agent.pt", meta, *policy, &adam, {{"env_pose", torch::rand({64, 4, 4})}});
  Write(run / "config.json", "{\"seed\": 1}\n");
  Write(run / "eval.json", "{\"success_rate\": 0.5}\n");

  const Result r =
      RunLapreg({"export-agent", "--agent", run.string(), "--out", (tmp / "model").string()});
  ASSERT_EQ(r.code, 0) << r.err;
  const fs::path model = tmp / "model" / "agent.pt";
  EXPECT_TRUE(testing::SameParameters(*LoadPolicy(run / "agent.pt", torch::kCPU),
                                      *LoadPolicy(model, torch::kCPU)));
  // Adam holds two moments a weight: the weights alone are about a third of the run's file.
  EXPECT_LT(fs::file_size(model), 0.4 * fs::file_size(run / "agent.pt"));
  CheckpointReader exported(model, "policy");
  EXPECT_EQ(exported.meta().step, 7);
  EXPECT_EQ(exported.meta().extra["update"], 3);
  EXPECT_TRUE(exported.Tensors().empty());
  EXPECT_EQ(Bytes(tmp / "model" / "config.json"), Bytes(run / "config.json"));
  EXPECT_EQ(Bytes(tmp / "model" / "eval.json"), Bytes(run / "eval.json"));

  // An encoder is not an agent, and a missing run is named; neither leaves a folder.
  const fs::path encoder = testing::UntrainedEncoder(tmp);
  ExpectBadInput(
      RunLapreg({"export-agent", "--agent", encoder.string(), "--out", (tmp / "x").string()}),
      encoder.string());
  ExpectBadInput(RunLapreg({"export-agent", "--agent", (tmp / "none").string(), "--out",
                            (tmp / "x").string()}),
                 "none");
  EXPECT_FALSE(fs::exists(tmp / "x"));
  EXPECT_TRUE(NothingBesides(tmp.path(), {"run", "model", "encoder.pt"}));
}

}  // namespace
}  // namespace lapreg
