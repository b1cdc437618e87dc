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
#include <vtkSMPTools.h>
#include <vtkSTLReader.h>
#include <vtkSmartPointer.h>
#include <vtkTriangleFilter.h>
#include <vtkXMLPolyDataReader.h>
#include <vtkXMLUnstructuredGridReader.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <vector>

#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/isolated.h"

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

// PLY files are checked in full before VTK sees them: its reader trusts the header's counts and
// the lists' lengths, and crashed on a truncated or altered file. The check walks every element
// as the header declares it, so truncation is named as such, lists are bounded, and a face's
// vertex indices must lie within the vertex count.
struct PlyProperty {
  int size = 0, count_size = 0;  // count_size > 0: a list, its count's size in bytes
  bool count_signed = false, item_int = false, signed_item = false;
  std::string name;
};
struct PlyElement {
  std::string name;
  int64_t count = 0;
  std::vector<PlyProperty> properties;
};

int PlyTypeSize(const std::string& t) {
  if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
  if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
  if (t == "int" || t == "uint" || t == "int32" || t == "uint32" || t == "float" || t == "float32")
    return 4;
  if (t == "double" || t == "float64") return 8;
  return 0;
}
bool PlyTypeSigned(const std::string& t) { return t[0] != 'u'; }
bool PlyTypeInt(const std::string& t) {
  return t.find("float") == std::string::npos && t != "double";
}

void CheckPly(const fs::path& path) {
  const std::string data = ReadFileOrFail(path);
  auto bad = [&](const std::string& what) { FailInput(path, "malformed PLY: " + what); };
  const size_t end = data.find("end_header");
  if (data.compare(0, 3, "ply") != 0) bad("does not start with 'ply'");
  if (end == std::string::npos) bad("truncated: no end_header");
  std::istringstream header(data.substr(0, end));
  std::string line, format;
  std::vector<PlyElement> elements;
  int64_t vertices = -1;
  while (std::getline(header, line)) {
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    if (key == "format") {
      ls >> format;
    } else if (key == "element") {
      PlyElement e;
      if (!(ls >> e.name >> e.count) || e.count < 0) bad("bad element line '" + line + "'");
      if (e.name == "vertex") vertices = e.count;
      elements.push_back(e);
    } else if (key == "property") {
      if (elements.empty()) bad("a property before any element");
      PlyProperty p;
      std::string type;
      ls >> type;
      if (type == "list") {
        std::string count_type, item_type;
        ls >> count_type >> item_type;
        p.count_size = PlyTypeSize(count_type);
        p.size = PlyTypeSize(item_type);
        if (!p.count_size || !p.size || !PlyTypeInt(count_type))
          bad("bad list property '" + line + "'");
        p.count_signed = PlyTypeSigned(count_type);
        p.item_int = PlyTypeInt(item_type);
        p.signed_item = PlyTypeSigned(item_type);
      } else {
        p.size = PlyTypeSize(type);
        if (!p.size) bad("unknown property type in '" + line + "'");
      }
      ls >> p.name;
      elements.back().properties.push_back(p);
    }
  }
  const bool ascii = format == "ascii", little = format == "binary_little_endian";
  if (!ascii && !little && format != "binary_big_endian") bad("unknown format '" + format + "'");
  size_t at = data.find('\n', end);
  if (at == std::string::npos) bad("truncated after end_header");
  ++at;
  constexpr int64_t kMaxList = 1 << 16;
  auto check_index = [&](const PlyElement& e, const PlyProperty& p, int64_t v, int64_t i) {
    if (e.name == "face" && p.item_int && vertices >= 0 && (v < 0 || v >= vertices))
      bad("face " + std::to_string(i) + " refers to vertex " + std::to_string(v) + " of " +
          std::to_string(vertices));
  };
  if (ascii) {
    std::istringstream body(data.substr(at));
    for (const PlyElement& e : elements)
      for (int64_t i = 0; i < e.count; ++i)
        for (const PlyProperty& p : e.properties) {
          const int64_t n = p.count_size ? -1 : 1;
          double v = 0;
          if (!(body >> v))
            bad("truncated: " + e.name + " " + std::to_string(i) + " of " +
                std::to_string(e.count));
          if (n == 1) continue;
          if (v < 0 || v > kMaxList || v != std::floor(v)) bad("bad list length in " + e.name);
          for (int64_t k = 0; k < int64_t(v); ++k) {
            double item = 0;
            if (!(body >> item))
              bad("truncated: " + e.name + " " + std::to_string(i) + " of " +
                  std::to_string(e.count));
            // Out of int64's range (1e67, NaN): no vertex's index, and no value to convert.
            check_index(e, p, std::abs(item) < 9e18 ? int64_t(item) : -1, i);
          }
        }
    return;
  }
  // Binary: an integer of `size` bytes at `at`, in the file's byte order.
  auto integer = [&](int size, bool is_signed) {
    uint64_t u = 0;
    for (int b = 0; b < size; ++b) {
      const uint8_t byte = uint8_t(data[at + (little ? b : size - 1 - b)]);
      u |= uint64_t(byte) << (8 * b);
    }
    at += size;
    if (is_signed && size < 8 && (u >> (8 * size - 1)) & 1) u |= ~uint64_t(0) << (8 * size);
    return int64_t(u);
  };
  for (const PlyElement& e : elements)
    for (int64_t i = 0; i < e.count; ++i)
      for (const PlyProperty& p : e.properties) {
        auto need = [&](size_t bytes) {
          if (data.size() - at < bytes)
            bad("truncated: " + e.name + " " + std::to_string(i) + " of " +
                std::to_string(e.count) + " (" + std::to_string(data.size()) + " bytes)");
        };
        if (!p.count_size) {
          need(p.size);
          at += p.size;
          continue;
        }
        need(p.count_size);
        const int64_t n = integer(p.count_size, p.count_signed);
        if (n < 0 || n > kMaxList) bad("bad list length " + std::to_string(n) + " in " + e.name);
        need(size_t(n) * p.size);
        for (int64_t k = 0; k < n; ++k) {
          if (p.item_int)
            check_index(e, p, integer(p.size, p.signed_item), i);
          else
            at += p.size;
        }
      }
}

// Binary STL declares its triangle count, so its size is known: 84 + 50 n bytes. ASCII STL
// ends with "endsolid". VTK reads either as far as it can, so truncation is checked here.
void CheckStl(const fs::path& path) {
  const std::string data = ReadFileOrFail(path);
  const bool ascii = data.compare(0, 5, "solid") == 0 && data.find("facet") != std::string::npos;
  if (ascii) {
    if (data.find("endsolid") == std::string::npos)
      FailInput(path, "malformed STL: truncated: no endsolid");
    return;
  }
  if (data.size() < 84) FailInput(path, "malformed STL: truncated: shorter than its header");
  uint32_t n = 0;
  std::memcpy(&n, data.data() + 80, 4);
  if (data.size() != 84 + 50 * uint64_t(n))
    FailInput(path, "malformed STL: " +
                        std::string(data.size() < 84 + 50 * uint64_t(n) ? "truncated: " : "") +
                        "its header declares " + std::to_string(n) + " triangles (" +
                        std::to_string(84 + 50 * uint64_t(n)) + " bytes), the file has " +
                        std::to_string(data.size()));
}

// A VTK XML file (.vtp, .vtu) ends with its root's closing tag, after any appended binary data:
// a file cut anywhere lacks it. VTK's reader names only the XML parser's complaint at a byte
// index, so truncation is named here.
void CheckVtkXml(const fs::path& path) {
  const std::string data = ReadFileOrFail(path);
  const size_t last = data.find_last_not_of(" \t\r\n");
  const std::string tag = "</VTKFile>";
  if (last == std::string::npos || last + 1 < tag.size() ||
      data.compare(last + 1 - tag.size(), tag.size(), tag) != 0)
    FailInput(path, "truncated: the VTK XML file does not end with " + tag);
}

// A legacy VTK file's geometry is checked to be all there before VTK reads it: its reader stops
// silently where a file ends, leaving declared points unset (garbage, NaN) or cells missing. The
// walk follows the sections that hold the geometry (POINTS; CELLS, POLYGONS, TRIANGLE_STRIPS,
// LINES, VERTICES in the 4.x layout or with 5.1's OFFSETS and CONNECTIVITY; CELL_TYPES; 5.1's
// METADATA blocks) and stops at the first attribute section, which lapreg does not read.
void CheckLegacyVtk(const fs::path& path) {
  const std::string data = ReadFileOrFail(path);
  size_t at = 0;
  auto bad = [&](const std::string& what) {
    // A header line cut by the end of the file is truncation too.
    FailInput(path, (at >= data.size() ? "truncated: " : "malformed VTK file: ") + what);
  };
  auto line = [&]() {  // the next non-empty line, without its end
    while (at < data.size()) {
      const size_t nl = std::min(data.find('\n', at), data.size());
      std::string l = data.substr(at, nl - at);
      at = nl + 1;
      if (!l.empty() && l.back() == '\r') l.pop_back();
      if (l.find_first_not_of(" \t") != std::string::npos) return l;
    }
    return std::string();
  };
  if (line().rfind("# vtk DataFile", 0) != 0) bad("does not start with '# vtk DataFile'");
  line();  // the title
  const std::string format = line();
  const bool binary = format.rfind("BINARY", 0) == 0;
  if (!binary && format.rfind("ASCII", 0) != 0)
    bad("expected ASCII or BINARY, found '" + format + "'");
  std::istringstream dataset(line());
  std::string word, type;
  dataset >> word >> type;
  if (word != "DATASET") bad("no DATASET line");
  if (type != "POLYDATA" && type != "UNSTRUCTURED_GRID") return;  // other data sets: VTK's
  auto type_size = [&](const std::string& t) -> int {
    if (t == "float" || t == "int" || t == "unsigned_int" || t == "vtktypeint32") return 4;
    if (t == "double" || t == "long" || t == "unsigned_long" || t == "vtktypeint64") return 8;
    if (t == "short" || t == "unsigned_short") return 2;
    if (t == "char" || t == "unsigned_char" || t == "bit") return 1;
    FailInput(path, "malformed VTK file: unknown data type '" + t + "'");
  };
  // `count` values of `t` after the current line: skipped, or the file is truncated.
  auto values = [&](int64_t count, const std::string& t, const std::string& section) {
    if (count < 0) bad(section + ": negative count");
    if (count > int64_t(data.size()))  // each value takes a byte at least
      FailInput(path, "truncated: " + section + " declares " + std::to_string(count) +
                          " values, more than the file's " + std::to_string(data.size()) +
                          " bytes hold");
    if (binary) {
      const uint64_t bytes = uint64_t(count) * type_size(t);
      if (at + bytes > data.size())
        FailInput(path, "truncated: " + section + " needs " + std::to_string(bytes) +
                            " bytes, the file holds " + std::to_string(data.size() - at));
      at += bytes;
      return;
    }
    type_size(t);
    for (int64_t k = 0; k < count; ++k) {
      at = data.find_first_not_of(" \t\r\n", at);
      if (at == std::string::npos)
        FailInput(path, "truncated: " + section + " ends after " + std::to_string(k) + " of " +
                            std::to_string(count) + " values");
      at = std::min(data.find_first_of(" \t\r\n", at), data.size());
    }
  };
  for (std::string l = line(); !l.empty(); l = line()) {
    std::istringstream ls(l);
    std::string key, t;
    int64_t n = -1, m = -1;
    ls >> key;
    if (key == "POINTS") {
      ls >> n >> t;
      if (!ls) bad("expected 'POINTS n type'");
      values(3 * n, t, "POINTS");
    } else if (key == "CELLS" || key == "POLYGONS" || key == "TRIANGLE_STRIPS" || key == "LINES" ||
               key == "VERTICES") {
      ls >> n >> m;
      if (!ls) bad("expected '" + key + " n size'");
      const size_t before = at;
      std::istringstream next(line());
      std::string offsets;
      next >> offsets >> t;
      if (offsets == "OFFSETS") {  // 5.1: n offsets, then m connectivity entries
        values(n, t, key + " OFFSETS");
        std::istringstream conn(line());
        std::string c;
        conn >> c >> t;
        if (c != "CONNECTIVITY") bad(key + ": expected CONNECTIVITY after OFFSETS");
        values(m, t, key + " CONNECTIVITY");
      } else {
        at = before;
        values(m, "int", key);
      }
    } else if (key == "CELL_TYPES") {
      ls >> n;
      if (!ls) bad("expected 'CELL_TYPES n'");
      values(n, "int", key);
    } else if (key == "METADATA") {
      while (at < data.size()) {  // to its blank line
        const size_t nl = std::min(data.find('\n', at), data.size());
        const bool blank = data.find_first_not_of(" \t\r", at) >= nl;
        at = nl + 1;
        if (blank) break;
      }
    } else {
      return;  // POINT_DATA, CELL_DATA, FIELD: attributes, unread
    }
  }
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
        if (idx == 0 || resolved < 0 || resolved >= std::numeric_limits<int>::max())
          bad("face index " + std::to_string(idx) + " out of range");
        ids.push_back(int(resolved));
      }
      if (ids.size() < 3) bad("a face needs at least three vertices");
      for (size_t k = 1; k + 1 < ids.size(); ++k)
        mesh.faces.emplace_back(ids[0], ids[k], ids[k + 1]);
    }
  }
  return mesh;  // face indices are checked against the vertices by CheckAndClean
}

// Through VTK: the data set's surface, triangulated. Runs in the isolated child (ReadMesh).
TriMesh ReadWithVtk(const fs::path& path) {
  // A forked child holds none of the parent's worker threads: a thread pool the parent started
  // (TBB, through OpenCV) must not be waited on here.
  vtkSMPTools::SetBackend("Sequential");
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
    // VTK does not check a legacy file's cells against its points: -1 marks one out of range
    // for CheckAndClean.
    auto id = [&](int k) {
      const vtkIdType v = ids->GetId(k);
      return v >= 0 && v < np ? int(v) : -1;
    };
    mesh.faces.emplace_back(id(0), id(1), id(2));
  }
  return mesh;
}

// The mesh as bytes, across the child's pipe: vertex and face counts, then their arrays.
std::string PackMesh(const TriMesh& mesh) {
  const uint64_t counts[2] = {mesh.vertices.size(), mesh.faces.size()};
  std::string out(reinterpret_cast<const char*>(counts), sizeof counts);
  for (const auto& v : mesh.vertices) out.append(reinterpret_cast<const char*>(v.data()), 12);
  for (const auto& f : mesh.faces) out.append(reinterpret_cast<const char*>(f.data()), 12);
  return out;
}

TriMesh UnpackMesh(const std::string& bytes, const fs::path& path) {
  uint64_t counts[2] = {0, 0};
  if (bytes.size() >= sizeof counts) std::memcpy(counts, bytes.data(), sizeof counts);
  if (bytes.size() < sizeof counts || (bytes.size() - sizeof counts) % 12 != 0 ||
      counts[0] + counts[1] != (bytes.size() - sizeof counts) / 12)
    FailInput(path, "malformed: its reader returned an inconsistent mesh");
  TriMesh mesh;
  mesh.vertices.resize(counts[0]);
  mesh.faces.resize(counts[1]);
  const char* p = bytes.data() + sizeof counts;
  for (auto& v : mesh.vertices) std::memcpy(v.data(), p, 12), p += 12;
  for (auto& f : mesh.faces) std::memcpy(f.data(), p, 12), p += 12;
  return mesh;
}

void CheckAndClean(TriMesh& mesh, const fs::path& path) {
  if (mesh.vertices.empty()) FailInput(path, "mesh has no points");
  for (size_t i = 0; i < mesh.vertices.size(); ++i)
    if (!mesh.vertices[i].allFinite())
      FailInput(path, "vertex " + std::to_string(i) + " has a NaN or infinite coordinate");
  const int nv = int(std::min<size_t>(mesh.vertices.size(), std::numeric_limits<int>::max()));
  for (size_t i = 0; i < mesh.faces.size(); ++i)
    if (mesh.faces[i].minCoeff() < 0 || mesh.faces[i].maxCoeff() >= nv)
      FailInput(path, "face " + std::to_string(i) + " refers to a vertex beyond the " +
                          std::to_string(mesh.vertices.size()) + " vertices");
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

  const std::string ext = Lower(path.extension().string());
  if (ext == ".ply") CheckPly(path);
  if (ext == ".stl") CheckStl(path);
  if (ext == ".vtk") CheckLegacyVtk(path);
  if (ext == ".vtp" || ext == ".vtu") CheckVtkXml(path);
  // VTK's readers trust the file (scripts/fuzz crashed every one of them): in a child process,
  // one for the process (a patient's parts are several files).
  static IsolatedDecoder vtk([](const std::string& file) { return PackMesh(ReadWithVtk(file)); });
  TriMesh mesh = UnpackMesh(vtk.Run(path, path.string()), path);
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
