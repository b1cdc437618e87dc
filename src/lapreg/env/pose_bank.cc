#include "lapreg/env/pose_bank.h"

#include <algorithm>
#include <cstring>
#include <nlohmann/json.hpp>
#include <random>

#include "lapreg/render/observation.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/progress.h"
#include "lapreg/util/seeding.h"

namespace lapreg {
namespace {

constexpr char kMagic[8] = {'L', 'A', 'P', 'R', 'B', 'A', 'N', 'K'};
constexpr uint32_t kVersion = 1;

uint64_t Fnv1a(const void* data, size_t n, uint64_t h) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

}  // namespace

void PoseBankParams::Validate() const {
  if (candidates <= 0) FailInput("--count", "must be positive");
  if (!(rot_deg >= 0 && rot_deg <= 180)) FailInput("--rot-deg", "must lie in 0..180");
  if (!(trans_mm >= 0)) FailInput("--trans-mm", "must be >= 0");
  if (min_structures < 0 || min_structures > 4) FailInput("--min-structures", "must lie in 0..4");
  if (min_pixels < 1) FailInput("--min-pixels", "must be >= 1");
  if (size < 8 || size > 1024) FailInput("--size", "must lie in 8..1024");
}

std::vector<int> PoseBank::Indices(Split split) const {
  std::vector<int> out;
  for (int k = 0; k < int(poses.size()); ++k)
    if (IsEval(k) == (split == Split::kEval)) out.push_back(k);
  return out;
}

uint64_t PatientHash(const Patient& p) {
  uint64_t h = 1469598103934665603ull;
  h = Fnv1a(p.mesh.vertices.data(), p.mesh.vertices.size() * sizeof(p.mesh.vertices[0]), h);
  h = Fnv1a(p.mesh.faces.data(), p.mesh.faces.size() * sizeof(p.mesh.faces[0]), h);
  h = Fnv1a(p.face_component.data(), p.face_component.size(), h);
  const double k[4] = {p.intrinsics.fx, p.intrinsics.fy, p.intrinsics.cx, p.intrinsics.cy};
  h = Fnv1a(k, sizeof k, h);
  if (p.reference_pose) h = Fnv1a(p.reference_pose->data(), sizeof(double) * 16, h);
  return h;
}

Mat4 CandidatePose(const Patient& patient, const PoseBankParams& params, int64_t i) {
  std::mt19937_64 rng(StreamSeed(params.seed, uint64_t(i)));
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double r = params.rot_deg * M_PI / 180.0;
  const Vec3 t(params.trans_mm * u(rng), params.trans_mm * u(rng), params.trans_mm * u(rng));
  const Vec3 omega(r * u(rng), r * u(rng), r * u(rng));
  const Mat4& ref = *patient.reference_pose;
  const Vec3 centre =
      ref.topLeftCorner<3, 3>() * patient.liver_moments.mean + ref.topRightCorner<3, 1>();
  Mat4 about = Mat4::Identity();
  about.topLeftCorner<3, 3>() = So3Exp(omega);
  about.topRightCorner<3, 1>() = centre - about.topLeftCorner<3, 3>() * centre;
  Mat4 shift = Mat4::Identity();
  shift.topRightCorner<3, 1>() = t;
  return shift * about * ref;
}

PoseBank GeneratePoseBank(const Patient& patient, const PoseBankParams& params,
                          const std::function<void(int64_t, int64_t)>& on_progress) {
  params.Validate();
  if (!patient.reference_pose) throw std::logic_error("GeneratePoseBank needs a reference pose");
  const Renderer renderer(patient, ObservationSettings::Square(params.size));
  PoseBank bank;
  bank.params = params;
  bank.patient_hash = PatientHash(patient);
  const int npix = params.size * params.size;
  constexpr int kChunk = 256;
  std::vector<float> obs(size_t(kChunk) * kNumChannels * npix);
  for (int64_t start = 0; start < params.candidates; start += kChunk) {
    const int n = int(std::min<int64_t>(kChunk, params.candidates - start));
    std::vector<Mat4> poses(n);
    for (int j = 0; j < n; ++j) poses[j] = CandidatePose(patient, params, start + j);
    renderer.Observe(poses, obs.data());
    for (int j = 0; j < n; ++j) {
      const float* o = obs.data() + size_t(j) * kNumChannels * npix;
      int visible = 0;
      for (int c : {kChLigament, kChRidgeRight, kChRidgeLeft, kChSilhouette})
        visible += ChannelPixels(o, c, npix) >= params.min_pixels;
      if (visible >= params.min_structures) bank.poses.push_back(poses[j]);
    }
    if (on_progress) on_progress(start + n, int64_t(bank.poses.size()));
  }
  return bank;
}

PoseBank GeneratePoseBankShown(const Patient& patient, const PoseBankParams& params,
                               const std::string& label, const std::string& flag,
                               const std::string& advice) {
  Progress progress(label, params.candidates, "candidates");
  int64_t kept = 0;
  PoseBank bank = GeneratePoseBank(patient, params, [&](int64_t done, int64_t k) {
    kept = k;
    progress.Update(done, "kept " + std::to_string(k));
  });
  progress.Finish("kept " + std::to_string(kept));
  if (bank.poses.size() < 20)
    FailInput(flag, "only " + std::to_string(bank.poses.size()) +
                        " poses passed the visibility filter; " + advice);
  return bank;
}

void WritePoseBank(const std::filesystem::path& path, const PoseBank& bank) {
  const PoseBankParams& p = bank.params;
  nlohmann::json header = {{"candidates", p.candidates},
                           {"rot_deg", p.rot_deg},
                           {"trans_mm", p.trans_mm},
                           {"min_structures", p.min_structures},
                           {"min_pixels", p.min_pixels},
                           {"size", p.size},
                           {"seed", p.seed},
                           {"kept", bank.poses.size()},
                           {"patient_hash", bank.patient_hash}};
  const std::string h = header.dump();
  std::string out(kMagic, 8);
  auto put32 = [&](uint32_t v) { out.append(reinterpret_cast<const char*>(&v), 4); };
  put32(kVersion);
  put32(uint32_t(h.size()));
  out += h;
  for (const Mat4& T : bank.poses)
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) {
        const double v = T(r, c);
        out.append(reinterpret_cast<const char*>(&v), 8);
      }
  WriteFileAtomic(path, out);
}

PoseBank ReadPoseBank(const std::filesystem::path& path, const Patient& patient) {
  const std::string bytes = ReadFileOrFail(path);
  if (bytes.size() < 16 || std::memcmp(bytes.data(), kMagic, 8) != 0)
    FailInput(path, "not a lapreg pose bank");
  uint32_t version, hlen;
  std::memcpy(&version, bytes.data() + 8, 4);
  std::memcpy(&hlen, bytes.data() + 12, 4);
  if (version != kVersion)
    FailInput(path, "pose bank version " + std::to_string(version) + ", this lapreg reads " +
                        std::to_string(kVersion));
  if (16 + size_t(hlen) > bytes.size()) FailInput(path, "truncated pose bank header");
  const auto header = nlohmann::json::parse(bytes.substr(16, hlen), nullptr, false);
  if (header.is_discarded() || !header.is_object()) FailInput(path, "corrupt pose bank header");
  // Typed fields: a float where an integer belongs, or a count beyond what the file holds, is
  // corruption rather than a value to convert or allocate.
  auto field = [&](const char* key, bool integer) -> const nlohmann::json& {
    const auto it = header.find(key);
    if (it == header.end() || !(integer ? it->is_number_integer() : it->is_number()))
      FailInput(path, std::string("corrupt pose bank header: no ") +
                          (integer ? "integer" : "number") + " \"" + key + "\"");
    return *it;
  };
  PoseBank bank;
  PoseBankParams& p = bank.params;
  p.candidates = field("candidates", true).get<int64_t>();
  p.rot_deg = field("rot_deg", false).get<double>();
  p.trans_mm = field("trans_mm", false).get<double>();
  p.min_structures = int(std::clamp<int64_t>(field("min_structures", true).get<int64_t>(), -1, 5));
  p.min_pixels = int(std::clamp<int64_t>(field("min_pixels", true).get<int64_t>(), 0, 1 << 30));
  p.size = int(std::clamp<int64_t>(field("size", true).get<int64_t>(), 0, 1 << 30));
  p.seed = field("seed", true).get<uint64_t>();
  bank.patient_hash = field("patient_hash", true).get<uint64_t>();
  try {
    p.Validate();
  } catch (const InputError& e) {
    FailInput(path, std::string("corrupt pose bank header: ") + e.what());
  }
  const int64_t kept = field("kept", true).get<int64_t>();
  const size_t data = 16 + size_t(hlen);
  constexpr size_t kPoseBytes = 12 * 8;
  if (kept < 0 || (bytes.size() - data) % kPoseBytes != 0 ||
      size_t(kept) != (bytes.size() - data) / kPoseBytes)
    FailInput(path, "truncated pose bank: expected " + std::to_string(kept) + " poses, holds " +
                        std::to_string(double(bytes.size() - data) / kPoseBytes));
  bank.poses.resize(kept);
  for (int64_t k = 0; k < kept; ++k) {
    Mat4 T = Mat4::Identity();
    for (int i = 0; i < 12; ++i)
      std::memcpy(&T(i / 4, i % 4), bytes.data() + data + (k * 12 + i) * 8, 8);
    const Mat3 R = T.topLeftCorner<3, 3>();
    if (!T.allFinite() || (R * R.transpose() - Mat3::Identity()).norm() > 1e-6 ||
        R.determinant() < 0)
      FailInput(path, "corrupt pose bank: pose " + std::to_string(k) + " is not a rigid motion");
    bank.poses[k] = T;
  }
  if (bank.patient_hash != PatientHash(patient))
    FailInput(path, "pose bank was made for another patient (or another version of it)");
  return bank;
}

}  // namespace lapreg
