#include "lapreg/model/mesh_io.h"

#include <vtkCallbackCommand.h>
#include <vtkCellArray.h>
#include <vtkCommand.h>
#include <vtkDataSet.h>
#include <vtkDataSetSurfaceFilter.h>
#include <vtkGenericDataObjectReader.h>
#include <vtkIdList.h>
#include <vtkNew.h>
#include <vtkOBJReader.h>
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
  if (ext == ".obj") {
    vtkNew<vtkOBJReader> r;
    return RunReader(r.Get(), path);
  }
  FailInput(path, "unknown mesh format '" + ext + "' (expected .vtk, .vtp, .vtu, .ply, .stl, .obj)");
}

}  // namespace

TriMesh ReadMesh(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) FailInput(path, "no such file");
  if (!fs::is_regular_file(path, ec)) FailInput(path, "not a regular file");
  if (!std::ifstream(path).good()) FailInput(path, "cannot open file");
  if (fs::file_size(path, ec) == 0) FailInput(path, "empty file");
  vtkObject::GlobalWarningDisplayOff();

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
    if (!(std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2])))
      FailInput(path, "vertex " + std::to_string(i) + " has a NaN or infinite coordinate");
    mesh.vertices[i] = Eigen::Vector3f(float(p[0]), float(p[1]), float(p[2]));
  }
  vtkCellArray* polys = out->GetPolys();
  vtkNew<vtkIdList> ids;
  polys->InitTraversal();
  while (polys->GetNextCell(ids)) {
    if (ids->GetNumberOfIds() != 3) continue;
    mesh.faces.emplace_back(int(ids->GetId(0)), int(ids->GetId(1)), int(ids->GetId(2)));
  }
  DropDegenerateFaces(mesh);
  if (mesh.faces.empty()) FailInput(path, "mesh has no triangles");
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
