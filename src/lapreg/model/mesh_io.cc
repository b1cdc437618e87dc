#include "lapreg/model/mesh_io.h"

#include <vtkCallbackCommand.h>
#include <vtkCellArray.h>
#include <vtkCommand.h>
#include <vtkDataSet.h>
#include <vtkDataSetSurfaceFilter.h>
#include <vtkGenericDataObjectReader.h>
#include <vtkIdList.h>
#include <vtkNew.h>
#include <vtkObject.h>
#include <vtkPLYReader.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkPolyDataWriter.h>
#include <vtkSTLReader.h>
#include <vtkSmartPointer.h>
#include <vtkTriangleFilter.h>
#include <vtkXMLPolyDataReader.h>
#include <vtkXMLUnstructuredGridReader.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <sstream>

#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"

namespace fs = std::filesystem;

namespace lapreg {
namespace {

// VTK reports problems through its output window; we collect them per reader instead, so that
// the user sees one line naming the file.
struct ErrorCollector {
  std::string message;
  static void OnError(vtkObject*, unsigned long, void* client, void* call_data) {
    auto* self = static_cast<ErrorCollector*>(client);
    if (self->message.empty() && call_data) self->message = static_cast<const char*>(call_data);
  }
};

std::string FirstLine(std::string s) {
  s.erase(std::remove(s.begin(), s.end(), '\r'), s.end());
  // VTK prefixes messages with "ERROR: In file.cxx, line N\nvtkReader (0x...): text".
  const size_t paren = s.find("): ");
  if (paren != std::string::npos) s = s.substr(paren + 3);
  const size_t nl = s.find('\n');
  if (nl != std::string::npos) s = s.substr(0, nl);
  return s;
}

template <typename Reader>
vtkSmartPointer<vtkDataSet> RunReader(Reader* reader, const fs::path& path) {
  ErrorCollector errors;
  vtkNew<vtkCallbackCommand> cb;
  cb->SetCallback(&ErrorCollector::OnError);
  cb->SetClientData(&errors);
  reader->AddObserver(vtkCommand::ErrorEvent, cb);
  reader->SetFileName(path.c_str());
  reader->Update();
  if (!errors.message.empty()) FailInput(path, "unreadable: " + FirstLine(errors.message));
  return vtkDataSet::SafeDownCast(reader->GetOutputDataObject(0));
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

vtkSmartPointer<vtkDataSet> ReadDataSet(const fs::path& path) {
  const std::string ext = Lower(path.extension().string());
  if (ext == ".vtk") {
    vtkNew<vtkGenericDataObjectReader> r;
    // The generic reader handles POLYDATA and UNSTRUCTURED_GRID alike (patient 4's bottom.vtk).
    auto ds = RunReader(r.Get(), path);
    if (!ds) FailInput(path, "not a legacy VTK data set");
    return ds;
  }
  if (ext == ".vtp") {
    vtkNew<vtkXMLPolyDataReader> r;
    return RunReader(r.Get(), path);
  }
  if (ext == ".vtu") {
    vtkNew<vtkXMLUnstructuredGridReader> r;
    return RunReader(r.Get(), path);
  }
  if (ext == ".ply") {
    vtkNew<vtkPLYReader> r;
    return RunReader(r.Get(), path);
  }
  if (ext == ".stl") {
    vtkNew<vtkSTLReader> r;
    return RunReader(r.Get(), path);
  }
  FailInput(path,
            "unknown mesh format '" + ext + "' (expected .vtk, .vtp, .vtu, .ply, .stl, .obj)");
}

// OBJ is read here rather than by vtkOBJReader: when faces carry normals or texture coordinates
// ("f 1//1 2//2 3//3", as in ../shared/data/livers), VTK duplicates a point per face corner,
// which loses the vertex numbering that edge labels refer to. Only v and f records matter.
TriMesh ReadObj(const fs::path& path) {
  std::istringstream in(ReadFileOrFail(path));
  TriMesh mesh;
  std::string line;
  int line_no = 0;
  auto bad = [&](const std::string& what) {
    FailInput(path, "line " + std::to_string(line_no) + ": " + what);
  };
  while (std::getline(in, line)) {
    ++line_no;
    std::istringstream ls(line);
    std::string tag;
    if (!(ls >> tag)) continue;
    if (tag == "v") {
      std::string sx, sy, sz;
      if (!(ls >> sx >> sy >> sz)) bad("a vertex needs three coordinates");
      float c[3];
      const std::string* parts[3] = {&sx, &sy, &sz};
      for (int k = 0; k < 3; ++k) {
        try {
          c[k] = std::stof(*parts[k]);
        } catch (const std::exception&) {
          bad("'" + *parts[k] + "' is not a number");
        }
      }
      mesh.vertices.emplace_back(c[0], c[1], c[2]);
    } else if (tag == "f") {
      std::vector<int> ids;
      std::string corner;
      while (ls >> corner) {
        long idx = 0;
        try {
          idx = std::stol(corner.substr(0, corner.find('/')));
        } catch (const std::exception&) {
          bad("bad face index '" + corner + "'");
        }
        // 1-based; negative indices count back from the latest vertex.
        const long resolved = idx > 0 ? idx - 1 : long(mesh.vertices.size()) + idx;
        if (idx == 0 || resolved < 0) bad("face index " + std::to_string(idx) + " out of range");
        ids.push_back(int(resolved));
      }
      if (ids.size() < 3) bad("a face needs at least three vertices");
      for (size_t k = 1; k + 1 < ids.size(); ++k)
        mesh.faces.emplace_back(ids[0], ids[k], ids[k + 1]);
    }
  }
  for (const auto& f : mesh.faces)
    if (f.maxCoeff() >= int(mesh.vertices.size()))
      FailInput(path, "face index " + std::to_string(f.maxCoeff() + 1) + " beyond the " +
                          std::to_string(mesh.vertices.size()) + " vertices");
  return mesh;
}

void CheckAndClean(TriMesh& mesh, const fs::path& path) {
  if (mesh.vertices.empty()) FailInput(path, "mesh has no points");
  for (size_t i = 0; i < mesh.vertices.size(); ++i)
    if (!mesh.vertices[i].allFinite())
      FailInput(path, "vertex " + std::to_string(i) + " has a NaN or infinite coordinate");
  DropDegenerateFaces(mesh);
  if (mesh.faces.empty()) FailInput(path, "mesh has no triangles");
}

}  // namespace

TriMesh ReadMesh(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) FailInput(path, "no such file");
  if (!fs::is_regular_file(path, ec)) FailInput(path, "not a regular file");
  if (!std::ifstream(path).good()) FailInput(path, "cannot open file");
  if (fs::file_size(path, ec) == 0) FailInput(path, "empty file");
  vtkObject::GlobalWarningDisplayOff();
  if (Lower(path.extension().string()) == ".obj") {
    TriMesh mesh = ReadObj(path);
    CheckAndClean(mesh, path);
    return mesh;
  }

  vtkSmartPointer<vtkDataSet> ds = ReadDataSet(path);
  if (!ds || ds->GetNumberOfPoints() == 0) FailInput(path, "mesh has no points");

  vtkSmartPointer<vtkPolyData> poly = vtkPolyData::SafeDownCast(ds);
  if (!poly) {
    vtkNew<vtkDataSetSurfaceFilter> surface;
    surface->SetInputData(ds);
    surface->Update();
    poly = surface->GetOutput();
  }
  vtkNew<vtkTriangleFilter> tri;
  tri->SetInputData(poly);
  tri->PassLinesOff();
  tri->PassVertsOff();
  tri->Update();
  vtkPolyData* out = tri->GetOutput();

  TriMesh mesh;
  const vtkIdType np = out->GetNumberOfPoints();
  mesh.vertices.resize(np);
  for (vtkIdType i = 0; i < np; ++i) {
    double p[3];
    out->GetPoint(i, p);
    mesh.vertices[i] = Eigen::Vector3d(p[0], p[1], p[2]).cast<float>();
  }
  vtkCellArray* polys = out->GetPolys();
  vtkNew<vtkIdList> ids;
  polys->InitTraversal();
  while (polys->GetNextCell(ids)) {
    if (ids->GetNumberOfIds() != 3) continue;
    mesh.faces.emplace_back(int(ids->GetId(0)), int(ids->GetId(1)), int(ids->GetId(2)));
  }
  CheckAndClean(mesh, path);
  return mesh;
}

void WriteVtk(const fs::path& path, const TriMesh& mesh) {
  vtkNew<vtkPoints> points;
  points->SetDataTypeToFloat();
  points->SetNumberOfPoints(vtkIdType(mesh.vertices.size()));
  for (size_t i = 0; i < mesh.vertices.size(); ++i)
    points->SetPoint(vtkIdType(i), mesh.vertices[i].x(), mesh.vertices[i].y(),
                     mesh.vertices[i].z());
  vtkNew<vtkCellArray> cells;
  for (const auto& f : mesh.faces) {
    const vtkIdType ids[3] = {f[0], f[1], f[2]};
    cells->InsertNextCell(3, ids);
  }
  vtkNew<vtkPolyData> poly;
  poly->SetPoints(points);
  poly->SetPolys(cells);

  StagedPath staged(path, StagedPath::Kind::kFile);
  vtkNew<vtkPolyDataWriter> writer;
  writer->SetInputData(poly);
  writer->SetFileName(staged.path().c_str());
  writer->SetFileTypeToBinary();
  if (writer->Write() != 1) FailInput(path, "cannot write VTK file");
  staged.Commit();
}

}  // namespace lapreg
