// Subcommands that make and describe patients: info, phantom, import-labelled, init-patient.
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>

#include "lapreg/cli/commands.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/model/intrinsics_io.h"
#include "lapreg/model/labelled.h"
#include "lapreg/model/mesh_io.h"
#include "lapreg/model/phantom.h"
#include "lapreg/render/view_search.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace lapreg::cli {

Intrinsics DefaultIntrinsics() {
  Intrinsics k;
  k.width = 1920;
  k.height = 1080;
  k.fx = k.fy = 1279.8129504;
  k.cx = 955.172960;
  k.cy = 499.166189;
  return k;
}

std::pair<int, int> ParseImageSize(const std::string& text, const std::string& flag) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X') ||
      w <= 0 || h <= 0)
    FailInput(flag, "expected WIDTHxHEIGHT with positive integers, got '" + text + "'");
  return {w, h};
}

void WritePatientFolder(const fs::path& out, const std::string& name,
                        const std::vector<PartToWrite>& parts,
                        const std::optional<PartToWrite>& tumour, const Intrinsics& intrinsics,
                        const std::optional<Mat4>& reference_pose) {
  StagedPath staged(out, StagedPath::Kind::kDirectory);
  PatientSpec spec;
  spec.name = name;
  spec.intrinsics = intrinsics;
  auto place = [&](const PartToWrite& p) {
    if (!p.mesh) return fs::absolute(p.file);
    const fs::path file = staged.path() / (p.name + ".vtk");
    WriteVtk(file, *p.mesh);
    return file;
  };
  for (const auto& p : parts) spec.parts.emplace_back(p.name, place(p));
  if (tumour) spec.tumour = place(*tumour);
  spec.reference_pose = reference_pose;
  if (!spec.reference_pose) {
    const Patient patient = BuildPatient(spec, staged.path());
    const ViewSearchSettings search;
    const ViewSearchResult view = FindReferencePose(patient, search);
    std::cout << "reference pose: best of " << view.views << " views, visible pixels at "
              << search.observation.raster.width << " px: "
              << "ligament " << view.pixels[0] << ", right ridge " << view.pixels[1]
              << ", left ridge " << view.pixels[2] << ", silhouette " << view.pixels[3] << "\n";
    spec.reference_pose = view.cam_from_model;
  }
  // Paths are written relative to the final folder: files inside it move with the rename.
  PatientSpec final_spec = spec;
  auto relocate = [&](const fs::path& p) {
    const fs::path rel = p.lexically_relative(staged.path());
    return (!rel.empty() && *rel.begin() != "..") ? out / rel : p;
  };
  for (auto& [n, f] : final_spec.parts) f = relocate(f);
  if (final_spec.tumour) final_spec.tumour = relocate(*final_spec.tumour);
  WriteFileAtomic(staged.path() / "patient.json", PatientJson(final_spec, out));
  staged.Commit();
  std::cout << "wrote " << (out / "patient.json").string() << "\n";
}

Patient LoadPatientWithReference(const fs::path& dir) {
  Patient p = LoadPatient(dir);
  if (!p.reference_pose) p.reference_pose = FindReferencePose(p).cam_from_model;
  return p;
}

namespace {

json InfoJson(const Patient& p) {
  json j;
  j["name"] = p.name;
  j["components"] = json::array();
  for (const auto& c : p.components) {
    if (c.num_faces == 0 && c.file.empty()) continue;
    j["components"].push_back(
        {{"name", c.name},
         {"file", c.file.string()},
         {"vertices", c.num_vertices},
         {"faces", c.num_faces},
         {"dropped_degenerate_faces", c.dropped_degenerate},
         {"bounds_min", {c.bounds_min.x(), c.bounds_min.y(), c.bounds_min.z()}},
         {"bounds_max", {c.bounds_max.x(), c.bounds_max.y(), c.bounds_max.z()}}});
  }
  if (p.tumour)
    j["tumour"] = {{"vertices", p.tumour->vertices.size()}, {"faces", p.tumour->faces.size()}};
  const Intrinsics& k = p.intrinsics;
  j["intrinsics"] = {{"width", k.width}, {"height", k.height}, {"fx", k.fx},
                     {"fy", k.fy},       {"cx", k.cx},         {"cy", k.cy}};
  j["reference_pose"] = PoseToJson(*p.reference_pose);
  return j;
}

void PrintInfo(const Patient& p) {
  std::printf("patient %s (%s)\n", p.name.c_str(), p.dir.string().c_str());
  std::printf("%-12s %9s %9s   %-28s %-28s\n", "component", "vertices", "faces", "bounds min (mm)",
              "bounds max (mm)");
  for (const auto& c : p.components) {
    if (c.num_faces == 0) {
      std::printf("%-12s %9s\n", c.name.c_str(), "absent");
      continue;
    }
    std::printf("%-12s %9d %9d   %8.1f %8.1f %8.1f   %8.1f %8.1f %8.1f\n", c.name.c_str(),
                c.num_vertices, c.num_faces, c.bounds_min.x(), c.bounds_min.y(), c.bounds_min.z(),
                c.bounds_max.x(), c.bounds_max.y(), c.bounds_max.z());
    if (c.dropped_degenerate)
      std::printf("%-12s dropped %d degenerate faces\n", "", c.dropped_degenerate);
  }
  if (p.tumour)
    std::printf("%-12s %9zu %9zu   (evaluation only)\n", "tumour", p.tumour->vertices.size(),
                p.tumour->faces.size());
  const Intrinsics& k = p.intrinsics;
  std::printf("intrinsics   %dx%d  fx %.3f  fy %.3f  cx %.3f  cy %.3f\n", k.width, k.height, k.fx,
              k.fy, k.cx, k.cy);
  std::printf("reference pose (cam_from_model, mm):\n");
  for (int r = 0; r < 4; ++r)
    std::printf("  %10.5f %10.5f %10.5f %10.3f\n", (*p.reference_pose)(r, 0),
                (*p.reference_pose)(r, 1), (*p.reference_pose)(r, 2), (*p.reference_pose)(r, 3));
}

std::optional<Mat4> OptionalPose(const std::string& file) {
  if (file.empty()) return std::nullopt;
  return ReadPoseFile(file);
}

}  // namespace

void AddPatientCommands(CLI::App& app) {
  {
    auto* cmd = app.add_subcommand("info", "Describe a patient: parts, camera, reference pose");
    auto dir = std::make_shared<std::string>();
    auto as_json = std::make_shared<bool>(false);
    cmd->add_option("--patient", *dir, "Patient folder")->required();
    cmd->add_flag("--json", *as_json, "Print JSON");
    cmd->callback([=] {
      const Patient p = LoadPatientWithReference(*dir);
      if (*as_json)
        std::cout << InfoJson(p).dump(2) << "\n";
      else
        PrintInfo(p);
    });
  }
  {
    auto* cmd = app.add_subcommand("phantom", "Write the built-in liver phantom as a patient");
    auto out = std::make_shared<std::string>();
    auto seed = std::make_shared<uint64_t>(0);
    cmd->add_option("--out", *out, "Output patient folder")->required();
    cmd->add_option("--seed", *seed, "Shape variation (0 = the reference phantom)");
    cmd->callback([=] {
      const Phantom ph = MakePhantom(*seed);
      const LandmarkParts lm = SplitLandmarks(ph.liver, "phantom");
      WritePatientFolder(*out, "phantom-" + std::to_string(*seed),
                         {{"liver", ph.liver.mesh, {}},
                          {"ligament", lm.ligament, {}},
                          {"ridge_right", lm.ridge_right, {}},
                          {"ridge_left", lm.ridge_left, {}},
                          {"bottom", ph.bottom, {}}},
                         PartToWrite{"tumour", ph.tumour, {}}, DefaultIntrinsics(), std::nullopt);
    });
  }
  {
    auto* cmd = app.add_subcommand(
        "import-labelled", "Import a liver mesh with edge labels (../shared/data/livers format)");
    auto obj = std::make_shared<std::string>(), edges = std::make_shared<std::string>(),
         seg = std::make_shared<std::string>(), out = std::make_shared<std::string>(),
         intr = std::make_shared<std::string>(), size = std::make_shared<std::string>(),
         name = std::make_shared<std::string>();
    cmd->add_option("--obj", *obj, "Liver mesh (.obj or any mesh format)")->required();
    cmd->add_option("--edges", *edges, "Edge list, one 'i j' a line")->required();
    cmd->add_option("--seg", *seg, "Edge labels: 1 background, 2 ligament, 3 ridge")->required();
    cmd->add_option("--out", *out, "Output patient folder")->required();
    cmd->add_option("--intrinsics", *intr, "Camera file (default: patient 4's laparoscope)");
    cmd->add_option("--image-size", *size, "WIDTHxHEIGHT of the frames, for a bare 3x3 matrix");
    cmd->add_option("--name", *name, "Patient name (default: the mesh file's name)");
    cmd->callback([=] {
      const LabelledMesh lm = ReadLabelledMesh(*obj, *edges, *seg);
      const LandmarkParts parts = SplitLandmarks(lm, *seg);
      Intrinsics k = DefaultIntrinsics();
      if (!intr->empty()) {
        std::optional<int> w, h;
        if (!size->empty()) std::tie(w, h) = ParseImageSize(*size, "--image-size");
        k = ReadIntrinsicsFile(*intr, w, h);
      }
      WritePatientFolder(*out, name->empty() ? fs::path(*obj).stem().string() : *name,
                         {{"liver", lm.mesh, {}},
                          {"ligament", parts.ligament, {}},
                          {"ridge_right", parts.ridge_right, {}},
                          {"ridge_left", parts.ridge_left, {}}},
                         std::nullopt, k, std::nullopt);
    });
  }
  {
    auto* cmd = app.add_subcommand("init-patient", "Write a patient.json for existing part files");
    struct Args {
      std::string liver, ligament, ridge_right, ridge_left, tumour, intrinsics, size, out, name,
          pose;
      std::vector<std::string> extra;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("--liver", a->liver, "Liver surface")->required();
    cmd->add_option("--ligament", a->ligament, "Falciform ligament surface");
    cmd->add_option("--ridge-right", a->ridge_right, "Right anterior ridge surface");
    cmd->add_option("--ridge-left", a->ridge_left, "Left anterior ridge surface");
    cmd->add_option("--part", a->extra, "Further liver part NAME=FILE (e.g. bottom=bottom.vtk)");
    cmd->add_option("--tumour", a->tumour, "Tumour surface (evaluation only)");
    cmd->add_option("--intrinsics", a->intrinsics, "3x3 matrix text file or OpenCV calibration")
        ->required();
    cmd->add_option("--image-size", a->size, "WIDTHxHEIGHT of the frames (for a bare matrix)");
    cmd->add_option("--reference-pose", a->pose, "Pose file; found by view search when absent");
    cmd->add_option("--name", a->name, "Patient name (default: the output folder's name)");
    cmd->add_option("--out", a->out, "Output patient folder")->required();
    cmd->callback([=] {
      std::optional<int> w, h;
      if (!a->size.empty()) std::tie(w, h) = ParseImageSize(a->size, "--image-size");
      const Intrinsics k = ReadIntrinsicsFile(a->intrinsics, w, h);
      std::vector<PartToWrite> parts = {{"liver", std::nullopt, a->liver}};
      for (const auto& [n, f] :
           {std::pair{"ligament", a->ligament}, std::pair{"ridge_right", a->ridge_right},
            std::pair{"ridge_left", a->ridge_left}})
        if (!f.empty()) parts.push_back({n, std::nullopt, f});
      for (const auto& e : a->extra) {
        const size_t eq = e.find('=');
        if (eq == std::string::npos || eq == 0 || eq + 1 == e.size())
          FailInput("--part", "expected NAME=FILE, got '" + e + "'");
        parts.push_back({e.substr(0, eq), std::nullopt, e.substr(eq + 1)});
      }
      std::optional<PartToWrite> tumour;
      if (!a->tumour.empty()) tumour = PartToWrite{"tumour", std::nullopt, a->tumour};
      fs::path out_abs = fs::absolute(a->out).lexically_normal();
      if (out_abs.filename().empty()) out_abs = out_abs.parent_path();  // "dir/"
      const std::string name = a->name.empty() ? out_abs.filename().string() : a->name;
      WritePatientFolder(a->out, name, parts, tumour, k, OptionalPose(a->pose));
    });
  }
}

}  // namespace lapreg::cli
