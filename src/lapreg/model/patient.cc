#include "lapreg/model/patient.h"

#include <nlohmann/json.hpp>

#include "lapreg/geometry/pose_io.h"
#include "lapreg/model/intrinsics_io.h"
#include "lapreg/model/mesh_io.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace lapreg {
namespace {

const char* const kLandmarkNames[] = {"ligament", "ridge_right", "ridge_left"};

fs::path Resolve(const fs::path& dir, const std::string& file) {
  const fs::path p(file);
  return p.is_absolute() ? p : dir / p;
}

json ParseJsonFile(const fs::path& path) {
  json j = json::parse(ReadFileOrFail(path), nullptr, false);
  if (j.is_discarded()) FailInput(path, "not valid JSON");
  if (!j.is_object()) FailInput(path, "expected a JSON object");
  return j;
}

Intrinsics IntrinsicsFromJson(const json& j, const fs::path& dir, const fs::path& file) {
  const std::string what = file.string() + ": intrinsics";
  if (!j.is_object()) FailInput(what, "expected an object");
  auto opt_int = [&](const char* key) -> std::optional<int> {
    if (!j.contains(key)) return std::nullopt;
    if (!j[key].is_number_integer()) FailInput(what, std::string(key) + " must be an integer");
    return j[key].get<int>();
  };
  if (j.contains("file")) {
    if (!j["file"].is_string()) FailInput(what, "\"file\" must be a path");
    return ReadIntrinsicsFile(Resolve(dir, j["file"]), opt_int("width"), opt_int("height"));
  }
  Intrinsics k;
  for (const char* key : {"width", "height", "fx", "fy", "cx", "cy"})
    if (!j.contains(key) || !j[key].is_number()) FailInput(what, std::string("missing ") + key);
  k.width = j["width"].get<int>();
  k.height = j["height"].get<int>();
  k.fx = j["fx"];
  k.fy = j["fy"];
  k.cx = j["cx"];
  k.cy = j["cy"];
  k.Validate(what);
  return k;
}

PatientSpec SpecFromPatientJson(const fs::path& file, const fs::path& dir) {
  const json j = ParseJsonFile(file);
  PatientSpec spec;
  spec.name = j.value("name", dir.filename().string());
  if (!j.contains("parts") || !j["parts"].is_object())
    FailInput(file, "missing object \"parts\" naming the part files");
  for (const auto& [name, value] : j["parts"].items()) {
    if (!value.is_string()) FailInput(file, "part \"" + name + "\" must be a file path");
    if (name == "tumour" || name == "tumor")
      spec.tumour = Resolve(dir, value);
    else
      spec.parts.emplace_back(name, Resolve(dir, value));
  }
  if (j.contains("tumour")) {
    if (!j["tumour"].is_string()) FailInput(file, "\"tumour\" must be a file path");
    spec.tumour = Resolve(dir, j["tumour"]);
  }
  if (!j.contains("intrinsics")) FailInput(file, "missing \"intrinsics\"");
  spec.intrinsics = IntrinsicsFromJson(j["intrinsics"], dir, file);
  if (j.contains("reference_pose")) {
    const json& rp = j["reference_pose"];
    spec.reference_pose = rp.is_string() ? ReadPoseFile(Resolve(dir, rp))
                                         : PoseFromJson(rp, file.string() + ": reference_pose");
  }
  return spec;
}

// scikit-surgery's models.json: surface names are free text; we map the ones we recognise.
std::optional<std::string> CanonicalSurfaceName(std::string name) {
  for (auto& c : name) c = char(std::tolower(static_cast<unsigned char>(c)));
  auto has = [&](const char* s) { return name.find(s) != std::string::npos; };
  if (has("tumour") || has("tumor")) return "tumour";
  if (has("ligament")) return "ligament";
  if (has("ridge") && has("left")) return "ridge_left";
  if (has("ridge") && has("right")) return "ridge_right";
  if (name == "liver") return "liver";
  if (has("bottom") || has("inferior")) return "bottom";
  return std::nullopt;  // vessels and other inner structures are not part of the surface
}

PatientSpec SpecFromModelsJson(const fs::path& file, const fs::path& dir) {
  const json j = ParseJsonFile(file);
  if (!j.contains("surfaces") || !j["surfaces"].is_object())
    FailInput(file, "missing object \"surfaces\"");
  PatientSpec spec;
  spec.name = dir.filename().string();
  for (const auto& [name, value] : j["surfaces"].items()) {
    if (!value.is_object() || !value.contains("file") || !value["file"].is_string())
      FailInput(file, "surface \"" + name + "\" needs a \"file\"");
    const auto canonical = CanonicalSurfaceName(name);
    if (!canonical) continue;
    if (*canonical == "tumour")
      spec.tumour = Resolve(dir, value["file"]);
    else
      spec.parts.emplace_back(*canonical, Resolve(dir, value["file"]));
  }
  for (const char* calib : {"calibration.yaml", "calibration.yml", "calibration.xml"})
    if (fs::exists(dir / calib)) {
      spec.intrinsics = ReadIntrinsicsFile(dir / calib, std::nullopt, std::nullopt);
      return spec;
    }
  if (!fs::exists(dir / "intrinsics.txt"))
    FailInput(file, "no camera: put intrinsics.txt or calibration.yaml beside it");
  int w = 1920, h = 1080;
  if (j.contains("image_size")) {
    const json& s = j["image_size"];
    if (!s.is_array() || s.size() != 2 || !s[0].is_number_integer() || !s[1].is_number_integer())
      FailInput(file, "\"image_size\" must be [width, height]");
    w = s[0];
    h = s[1];
  }
  spec.intrinsics = ReadIntrinsicsFile(dir / "intrinsics.txt", w, h);
  return spec;
}

}  // namespace

std::vector<Eigen::Vector3f> Patient::LiverVertices() const {
  const Component& c = components[kLiver];
  return {mesh.vertices.begin() + c.first_vertex,
          mesh.vertices.begin() + c.first_vertex + c.num_vertices};
}

int Patient::NumParts() const {
  int n = 0;
  for (const auto& c : components) n += c.num_faces > 0;
  return n;
}

Patient BuildPatient(const PatientSpec& spec, const fs::path& dir) {
  Patient p;
  p.dir = dir;
  p.name = spec.name;
  p.intrinsics = spec.intrinsics;
  p.reference_pose = spec.reference_pose;
  p.components.resize(kFirstExtraPart);
  p.components[kLiver].name = "liver";
  for (int i = 0; i < 3; ++i) {
    p.components[kLigament + i].name = kLandmarkNames[i];
    p.components[kLigament + i].is_landmark = true;
    p.components[kLigament + i].priority = 2;
  }
  std::vector<std::pair<int, TriMesh>> loaded;
  bool have_liver = false;
  for (const auto& [name, file] : spec.parts) {
    int id = -1;
    for (int i = 0; i < int(p.components.size()); ++i)
      if (p.components[i].name == name) id = i;
    if (id >= 0 && !p.components[id].file.empty())
      FailInput(dir / "patient.json", "part \"" + name + "\" is given twice");
    if (id < 0) {
      if (int(p.components.size()) >= kMaxComponents)
        FailInput(dir / "patient.json",
                  "too many parts (at most " + std::to_string(kMaxComponents) + ")");
      id = int(p.components.size());
      Component c;
      c.name = name;
      c.priority = 1;
      p.components.push_back(c);
    }
    p.components[id].file = file;
    have_liver |= id == kLiver;
    loaded.emplace_back(id, ReadMesh(file));
  }
  if (!have_liver) FailInput(dir / "patient.json", "no \"liver\" part");
  std::sort(loaded.begin(), loaded.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  for (auto& [id, mesh] : loaded) {
    Component& c = p.components[id];
    c.first_face = int(p.mesh.faces.size());
    c.first_vertex = int(p.mesh.vertices.size());
    c.num_faces = int(mesh.faces.size());
    c.num_vertices = int(mesh.vertices.size());
    c.dropped_degenerate = mesh.dropped_degenerate;
    c.bounds_min = mesh.BoundsMin();
    c.bounds_max = mesh.BoundsMax();
    p.mesh.Append(mesh);
    p.face_component.insert(p.face_component.end(), mesh.faces.size(), uint8_t(id));
  }
  if (spec.tumour) p.tumour = ReadMesh(*spec.tumour);
  p.liver_moments = PointMoments::Of(p.LiverVertices());
  return p;
}

Patient LoadPatient(const fs::path& dir_or_file) {
  std::error_code ec;
  fs::path dir = dir_or_file, file;
  if (fs::is_regular_file(dir_or_file, ec)) {
    file = dir_or_file;
    dir = dir_or_file.has_parent_path() ? dir_or_file.parent_path() : ".";
  } else if (!fs::is_directory(dir_or_file, ec)) {
    FailInput(dir_or_file, "no such patient folder");
  } else if (fs::exists(dir / "patient.json")) {
    file = dir / "patient.json";
  } else if (fs::exists(dir / "models.json")) {
    file = dir / "models.json";
  } else {
    FailInput(dir_or_file, "no patient.json (or models.json) in the folder");
  }
  const PatientSpec spec = file.filename() == "models.json" ? SpecFromModelsJson(file, dir)
                                                            : SpecFromPatientJson(file, dir);
  return BuildPatient(spec, dir);
}

std::string PatientJson(const PatientSpec& spec, const fs::path& dir) {
  const fs::path base = fs::absolute(dir).lexically_normal();
  auto rel = [&](const fs::path& p) {
    const fs::path abs = fs::absolute(p).lexically_normal();
    const fs::path r = abs.lexically_relative(base);
    return (r.empty() || r.is_absolute()) ? abs.string() : r.string();
  };
  json j;
  j["name"] = spec.name;
  json parts = json::object();
  for (const auto& [name, file] : spec.parts) parts[name] = rel(file);
  j["parts"] = parts;
  if (spec.tumour) j["tumour"] = rel(*spec.tumour);
  const Intrinsics& k = spec.intrinsics;
  j["intrinsics"] = {{"width", k.width}, {"height", k.height}, {"fx", k.fx},
                     {"fy", k.fy},       {"cx", k.cx},         {"cy", k.cy}};
  if (spec.reference_pose) j["reference_pose"] = PoseToJson(*spec.reference_pose);
  return j.dump(2) + "\n";
}

}  // namespace lapreg
