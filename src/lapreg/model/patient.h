// A patient model: the liver surface with its landmark parts, merged into one triangle mesh with
// a face -> component table (so one rasterisation yields every structure's mask), the camera
// intrinsics of the laparoscope, and a reference pose.
//
// A patient folder holds patient.json:
//   {
//     "name": "patient4",                               (optional; the folder's name otherwise)
//     "parts": {"liver": "liver.ply",                   (required)
//               "ligament": "ligament.vtk", "ridge_right": "r.vtk", "ridge_left": "l.vtk",
//               "bottom": "bottom.vtk", ...},           (other names: further liver parts)
//     "tumour": "tumour.vtk",                           (optional, evaluation only)
//     "intrinsics": {"width": 1920, "height": 1080, "fx": .., "fy": .., "cx": .., "cy": ..}
//                or {"file": "intrinsics.txt" | "calib.yaml", "width": .., "height": ..},
//     "reference_pose": [[4 rows of 4]] or "pose.json"  (optional: see view_search.h)
//   }
// Relative paths are relative to the folder. A folder with a scikit-surgery models.json
// ({"surfaces": {name: {"file": .., "colour": ..}}}) instead is read too; its camera then comes
// from intrinsics.txt (frames 1920x1080 unless "image_size" is given in models.json) or
// calibration.yaml/.yml/.xml beside it.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "lapreg/geometry/camera.h"
#include "lapreg/geometry/se3.h"
#include "lapreg/model/mesh.h"

namespace lapreg {

/// Component ids in the merged mesh; further liver parts (such as "bottom") follow from 4 on.
enum ComponentId : int {
  kLiver = 0,
  kLigament = 1,
  kRidgeRight = 2,
  kRidgeLeft = 3,
  kFirstExtraPart = 4,
};
inline constexpr int kMaxComponents = 16;

struct Component {
  std::string name;            // "liver", "ligament", "ridge_right", "ridge_left", or a part name
  std::filesystem::path file;  // empty when the patient lacks this landmark
  bool is_landmark = false;
  int first_face = 0, num_faces = 0;
  int first_vertex = 0, num_vertices = 0;
  int dropped_degenerate = 0;
  /// Where two parts coincide (bottom on liver, landmark strips on liver) the higher priority
  /// owns the pixel: landmarks 2, further liver parts 1, liver 0.
  int priority = 0;
  Eigen::Vector3f bounds_min = Eigen::Vector3f::Zero(), bounds_max = Eigen::Vector3f::Zero();
};

struct Patient {
  std::filesystem::path dir;
  std::string name;
  TriMesh mesh;                         // every rendered part, merged
  std::vector<uint8_t> face_component;  // [mesh.faces.size()], a ComponentId
  std::vector<Component> components;    // indexed by ComponentId; at least 4 entries
  std::optional<TriMesh> tumour;        // never rendered into observations
  Intrinsics intrinsics;                // full-resolution frames
  std::optional<Mat4> reference_pose;   // cam_from_model
  PointMoments liver_moments;           // of the liver's vertices, for the pose error m

  std::vector<Eigen::Vector3f> LiverVertices() const;
  /// Number of non-empty components.
  int NumParts() const;
};

/// Loads a patient folder (patient.json or models.json); InputError naming the file at fault.
Patient LoadPatient(const std::filesystem::path& dir);

/// Part files by component name, as patient.json lists them.
struct PatientSpec {
  std::string name;
  std::vector<std::pair<std::string, std::filesystem::path>> parts;  // "liver" required
  std::optional<std::filesystem::path> tumour;
  Intrinsics intrinsics;
  std::optional<Mat4> reference_pose;
};

/// Builds a patient from part files directly (what LoadPatient does after parsing).
Patient BuildPatient(const PatientSpec& spec, const std::filesystem::path& dir);

/// patient.json text for `spec`; paths are written relative to `dir` when they lie below it.
std::string PatientJson(const PatientSpec& spec, const std::filesystem::path& dir);

}  // namespace lapreg
