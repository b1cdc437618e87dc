#include "fuzz/readers.h"

#include <cstdint>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "lapreg/env/pose_bank.h"
#include "lapreg/env/real_target.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/model/intrinsics_io.h"
#include "lapreg/model/labelled.h"
#include "lapreg/model/mesh_io.h"
#include "lapreg/model/phantom.h"
#include "lapreg/model/shapes.h"
#include "lapreg/net/checkpoint.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/npy.h"

namespace fs = std::filesystem;

namespace lapreg::fuzz {
namespace {

using Bytes = std::string;

// The camera of the frame reader's fixtures: small, so that a seed decodes in microseconds.
constexpr int kFrameW = 64, kFrameH = 48;
const Intrinsics kFrameCamera = {kFrameW, kFrameH, 60, 60, 31.5, 23.5};

void Write(const fs::path& path, const Bytes& bytes) {
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(bytes.data(), bytes.size());
}

std::vector<Bytes> SplitAtNul(const Bytes& input, size_t parts) {
  std::vector<Bytes> out;
  size_t at = 0;
  for (size_t k = 0; k + 1 < parts; ++k) {
    const size_t nul = input.find('\0', at);
    if (nul == Bytes::npos) break;
    out.push_back(input.substr(at, nul - at));
    at = nul + 1;
  }
  out.push_back(input.substr(std::min(at, input.size())));
  out.resize(parts);
  return out;
}

Bytes Png(const cv::Mat& image) {
  std::vector<uchar> buf;
  cv::imencode(".png", image, buf);
  return Bytes(buf.begin(), buf.end());
}

// A frame in patient 4's colours: the liver an ellipse, the ligament a red line, the ridge a
// blue arc across it, the silhouette white.
void FrameSeed(Bytes* mask, Bytes* contours) {
  cv::Mat m(kFrameH, kFrameW, CV_8UC1, cv::Scalar(0));
  cv::ellipse(m, {32, 24}, {26, 18}, 0, 0, 360, cv::Scalar(255), cv::FILLED);
  cv::Mat c(kFrameH, kFrameW, CV_8UC3, cv::Scalar(0, 0, 0));
  cv::ellipse(c, {32, 24}, {26, 18}, 0, 180, 360, cv::Scalar(255, 255, 255), 2);
  cv::line(c, {34, 8}, {30, 36}, cv::Scalar(0, 0, 255), 2);
  cv::ellipse(c, {32, 24}, {22, 12}, 0, 20, 160, cv::Scalar(255, 0, 0), 2);
  *mask = Png(m);
  *contours = Png(c);
}

TriMesh SmallMesh() { return MakeIcosphere({0, 0, 300}, 50, 1); }

// Text forms of a small mesh, for the readers whose formats lapreg does not write.
Bytes AsciiPly(const TriMesh& m) {
  std::string s = "ply\nformat ascii 1.0\nelement vertex " + std::to_string(m.vertices.size()) +
                  "\nproperty float x\nproperty float y\nproperty float z\nelement face " +
                  std::to_string(m.faces.size()) +
                  "\nproperty list uchar int vertex_indices\nend_header\n";
  for (const auto& v : m.vertices)
    s += std::to_string(v.x()) + " " + std::to_string(v.y()) + " " + std::to_string(v.z()) + "\n";
  for (const auto& f : m.faces)
    s += "3 " + std::to_string(f[0]) + " " + std::to_string(f[1]) + " " + std::to_string(f[2]) +
         "\n";
  return s;
}
Bytes Obj(const TriMesh& m) {
  std::string s;
  for (const auto& v : m.vertices)
    s += "v " + std::to_string(v.x()) + " " + std::to_string(v.y()) + " " + std::to_string(v.z()) +
         "\n";
  for (const auto& f : m.faces)
    s += "f " + std::to_string(f[0] + 1) + " " + std::to_string(f[1] + 1) + " " +
         std::to_string(f[2] + 1) + "\n";
  return s;
}
Bytes AsciiStl(const TriMesh& m) {
  std::string s = "solid seed\n";
  for (const auto& f : m.faces) {
    s += "facet normal 0 0 0\nouter loop\n";
    for (int k = 0; k < 3; ++k) {
      const auto& v = m.vertices[f[k]];
      s += "vertex " + std::to_string(v.x()) + " " + std::to_string(v.y()) + " " +
           std::to_string(v.z()) + "\n";
    }
    s += "endloop\nendfacet\n";
  }
  return s + "endsolid seed\n";
}
Bytes XmlPiece(const TriMesh& m, bool unstructured) {
  std::string pts, conn, offs, types;
  for (const auto& v : m.vertices)
    pts += std::to_string(v.x()) + " " + std::to_string(v.y()) + " " + std::to_string(v.z()) + " ";
  for (size_t i = 0; i < m.faces.size(); ++i) {
    const auto& f = m.faces[i];
    conn += std::to_string(f[0]) + " " + std::to_string(f[1]) + " " + std::to_string(f[2]) + " ";
    offs += std::to_string(3 * (i + 1)) + " ";
    types += "5 ";
  }
  const std::string kind = unstructured ? "UnstructuredGrid" : "PolyData";
  const std::string cells = unstructured ? "Cells" : "Polys";
  std::string s = "<?xml version=\"1.0\"?>\n<VTKFile type=\"" + kind +
                  "\" version=\"0.1\" byte_order=\"LittleEndian\">\n<" + kind + ">\n<Piece " +
                  "NumberOfPoints=\"" + std::to_string(m.vertices.size()) + "\" " +
                  (unstructured ? "NumberOfCells" : "NumberOfPolys") + "=\"" +
                  std::to_string(m.faces.size()) + "\">\n<Points><DataArray type=\"Float32\" " +
                  "NumberOfComponents=\"3\" format=\"ascii\">" + pts + "</DataArray></Points>\n<" +
                  cells + "><DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">" +
                  conn + "</DataArray><DataArray type=\"Int64\" Name=\"offsets\" " +
                  "format=\"ascii\">" + offs + "</DataArray>";
  if (unstructured)
    s += "<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">" + types + "</DataArray>";
  return s + "</" + cells + ">\n</Piece>\n</" + kind + ">\n</VTKFile>\n";
}

Bytes LegacyVtk(const TriMesh& m, const fs::path& work) {
  const fs::path p = work / "seed.vtk";
  WriteVtk(p, m);
  return ReadFileOrFail(p);
}

Bytes Intrinsics3x3() { return "1279.8 0 955.2\n0 1279.8 499.2\n0 0 1\n"; }

Bytes OpenCvCalibration(const char* ext, const fs::path& work) {
  const fs::path p = work / (std::string("seed") + ext);
  {
    cv::FileStorage fs(p.string(), cv::FileStorage::WRITE);
    fs << "image_width" << 1920 << "image_height" << 1080;
    fs << "camera_matrix"
       << (cv::Mat_<double>(3, 3) << 1279.8, 0, 955.2, 0, 1279.8, 499.2, 0, 0, 1);
  }
  return ReadFileOrFail(p);
}

PatientSpec PartsSpec(const fs::path& parts_dir) {
  PatientSpec spec;
  spec.name = "fuzz";
  for (const char* part : {"liver", "ligament", "ridge_right", "ridge_left"})
    spec.parts.emplace_back(part, parts_dir / (std::string(part) + ".vtk"));
  spec.intrinsics = {1920, 1080, 1279.8, 1279.8, 955.2, 499.2};
  return spec;
}

}  // namespace

std::string BinaryStl(const TriMesh& m) {
  std::string s(80, ' ');
  const uint32_t n = uint32_t(m.faces.size());
  s.append(reinterpret_cast<const char*>(&n), 4);
  for (const auto& f : m.faces) {
    float rec[12] = {0, 0, 0};
    for (int k = 0; k < 3; ++k)
      for (int c = 0; c < 3; ++c) rec[3 + 3 * k + c] = m.vertices[f[k]][c];
    s.append(reinterpret_cast<const char*>(rec), sizeof rec);
    s.append(2, '\0');
  }
  return s;
}

Readers::Readers(fs::path work) : work_(std::move(work)), parts_(work_ / "parts") {
  for (const char* d : {"parts", "patient", "models", "frame"}) fs::create_directories(work_ / d);
  const PatientSpec spec = PartsSpec(parts_);
  for (const auto& [part, file] : spec.parts) WriteVtk(file, SmallMesh());
  Write(work_ / "models" / "intrinsics.txt", Intrinsics3x3());
  patient_ = BuildPatient(spec, work_);
  FrameSeed(&mask_png_, &contours_png_);

  auto mesh = [](const char* ext, std::function<std::vector<Bytes>()> seeds) {
    return Entry{std::string("mesh") + ext, [](const fs::path& f) { ReadMesh(f); }, seeds};
  };
  table_["ply"] = mesh(".ply", [] { return std::vector<Bytes>{AsciiPly(SmallMesh())}; });
  table_["vtk"] =
      mesh(".vtk", [this] { return std::vector<Bytes>{LegacyVtk(SmallMesh(), work_)}; });
  table_["vtp"] = mesh(".vtp", [] { return std::vector<Bytes>{XmlPiece(SmallMesh(), false)}; });
  table_["vtu"] = mesh(".vtu", [] { return std::vector<Bytes>{XmlPiece(SmallMesh(), true)}; });
  table_["stl"] = mesh(".stl", [] {
    return std::vector<Bytes>{AsciiStl(SmallMesh()), BinaryStl(SmallMesh())};
  });
  table_["obj"] = mesh(".obj", [] { return std::vector<Bytes>{Obj(SmallMesh())}; });
  // obj NUL edges NUL eseg, then the ridge split that import-labelled makes of them.
  table_["labelled"] = {"liver",
                        [](const fs::path& f) {
                          const auto parts = SplitAtNul(ReadFileOrFail(f), 3);
                          const fs::path dir = f.parent_path();
                          Write(dir / "l.obj", parts[0]);
                          Write(dir / "l.edges", parts[1]);
                          Write(dir / "l.eseg", parts[2]);
                          const LabelledMesh lm =
                              ReadLabelledMesh(dir / "l.obj", dir / "l.edges", dir / "l.eseg");
                          SplitLandmarks(lm, "fuzz");
                        },
                        [] {
                          const Phantom ph = MakePhantom(0);
                          std::string edges, seg;
                          for (size_t i = 0; i < ph.liver.edges.size(); ++i) {
                            edges += std::to_string(ph.liver.edges[i][0]) + " " +
                                     std::to_string(ph.liver.edges[i][1]) + "\n";
                            seg += std::to_string(ph.liver.labels[i]) + "\n";
                          }
                          return std::vector<Bytes>{Obj(ph.liver.mesh) + '\0' + edges + '\0' + seg};
                        }};
  table_["patient"] = {"patient/patient.json",
                       [](const fs::path& f) { LoadPatient(f.parent_path()); },
                       [this] {
                         PatientSpec spec = PartsSpec(parts_);
                         spec.reference_pose = Mat4::Identity();
                         return std::vector<Bytes>{PatientJson(spec, work_ / "patient")};
                       }};
  table_["models"] = {"models/models.json", [](const fs::path& f) { LoadPatient(f.parent_path()); },
                      [] {
                        return std::vector<Bytes>{
                            "{\"surfaces\": {\"liver\": {\"file\": \"../parts/liver.vtk\"}, "
                            "\"Falciform ligament\": {\"file\": \"../parts/ligament.vtk\", "
                            "\"colour\": [255, 0, 0]}, \"portal vein\": {\"file\": \"none.vtk\"}}, "
                            "\"image_size\": [1920, 1080]}"};
                      }};
  table_["intrinsics_txt"] = {"intrinsics.txt",
                              [](const fs::path& f) { ReadIntrinsicsFile(f, 1920, 1080); },
                              [] { return std::vector<Bytes>{Intrinsics3x3()}; }};
  table_["intrinsics_yaml"] = {
      "calibration.yaml", [](const fs::path& f) { ReadIntrinsicsFile(f, {}, {}); },
      [this] { return std::vector<Bytes>{OpenCvCalibration(".yaml", work_)}; }};
  table_["intrinsics_xml"] = {
      "calibration.xml", [](const fs::path& f) { ReadIntrinsicsFile(f, {}, {}); },
      [this] { return std::vector<Bytes>{OpenCvCalibration(".xml", work_)}; }};
  table_["pose"] = {
      "pose.json", [](const fs::path& f) { ReadPoseFile(f); },
      [] {
        Mat4 T = Mat4::Identity();
        T(2, 3) = 250;
        return std::vector<Bytes>{"{\"cam_from_model\": " + PoseToJson(T).dump() + "}"};
      }};
  table_["pose_bank"] = {"poses.bank", [this](const fs::path& f) { ReadPoseBank(f, patient_); },
                         [this] {
                           PoseBank bank;
                           bank.params.candidates = 3;
                           bank.patient_hash = PatientHash(patient_);
                           bank.poses.assign(3, Mat4::Identity());
                           const fs::path p = work_ / "seed.bank";
                           WritePoseBank(p, bank);
                           return std::vector<Bytes>{ReadFileOrFail(p)};
                         }};
  table_["npy"] = {"depth.npy", [](const fs::path& f) { ReadNpy(f); },
                   [] {
                     const std::vector<float> d(12, 0.5f);
                     return std::vector<Bytes>{EncodeNpy({3, 4}, d.data())};
                   }};
  // As `--agent` and `--encoder` read them, then a training run's stored tensors as `--resume`.
  table_["checkpoint"] = {
      "agent.pt",
      [](const fs::path& f) {
        CheckpointReader file(f, "");
        LoadPolicy(file, torch::kCPU);
        file.Tensors();
      },
      [] {
        NetConfig c = NetConfig::Preset("lite");
        c.c1 = 4, c.c2 = 8, c.c3 = 16, c.aux_hidden = 8;
        PoseRegressor regressor(c);
        torch::optim::Adam adam(regressor->parameters());
        Policy policy(c);
        CheckpointMeta meta{"pose_regressor", c, 3, {{"note", "seed"}}};
        const Bytes encoder =
            SerializeCheckpoint(meta, *regressor, &adam, {{"rng", torch::arange(4)}});
        meta.kind = "policy";
        return std::vector<Bytes>{encoder, SerializeCheckpoint(meta, *policy, nullptr)};
      }};
  // First byte: 0 the contours, 1 the liver mask, 2 a PNG depth map, 3 an EXR one; the frame's
  // other files are the fixtures'. The target is then built as register builds it.
  table_["frame"] = {"frame/input",
                     [this](const fs::path& f) {
                       const Bytes input = ReadFileOrFail(f);
                       if (input.empty()) return;
                       const fs::path dir = f.parent_path();
                       static const char* kFiles[] = {"f_contours.png", "f_liver_mask.png",
                                                      "f_depth.png", "f_depth.exr"};
                       for (const char* name : kFiles) fs::remove(dir / name);
                       Write(dir / "f_liver_mask.png", mask_png_);
                       Write(dir / "f_contours.png", contours_png_);
                       Write(dir / kFiles[uint8_t(input[0]) % 4], input.substr(1));
                       const FrameFiles files = FrameFiles::Find(dir, "f");
                       TargetOptions options;
                       options.size = 32;
                       const FrameImages images = FrameImages::Read(files, kFrameCamera, options);
                       BuildRealTarget(images, options);
                     },
                     [this] {
                       cv::Mat depth(kFrameH, kFrameW, CV_32F);
                       cv::RNG rng(1);
                       rng.fill(depth, cv::RNG::UNIFORM, 0.1, 1.0);
                       std::vector<uchar> exr;
                       cv::imencode(".exr", depth, exr);
                       cv::Mat depth8;
                       depth.convertTo(depth8, CV_8U, 255);
                       return std::vector<Bytes>{'\0' + contours_png_, '\1' + mask_png_,
                                                 '\2' + Png(depth8),
                                                 '\3' + Bytes(exr.begin(), exr.end())};
                     }};
}

Readers::~Readers() {
  std::error_code ec;
  fs::remove_all(work_, ec);
}

std::vector<std::string> Readers::Names() const {
  std::vector<std::string> names;
  for (const auto& [name, entry] : table_) names.push_back(name);
  return names;
}

void Readers::Read(const std::string& reader, const std::string& input) const {
  const Entry& e = table_.at(reader);
  Write(work_ / e.file, input);
  e.read(work_ / e.file);
}

std::vector<std::string> Readers::Seeds(const std::string& reader) const {
  return table_.at(reader).seeds();
}

}  // namespace lapreg::fuzz
