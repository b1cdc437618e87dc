// Reading and writing surface files through VTK: legacy .vtk (DataFile 4.x and 5.1, POLYDATA or
// any other data set, whose surface is taken), VTK XML .vtp/.vtu, PLY, STL and OBJ (read by lapreg
// itself, to keep its vertex numbering).
#pragma once

#include <filesystem>

#include "lapreg/model/mesh.h"

namespace lapreg {

/// Reads a surface; polygons are triangulated, lines and vertices ignored, degenerate faces
/// dropped and counted. InputError naming the file when it is missing, unreadable, of an unknown
/// format, empty, or has non-finite coordinates.
TriMesh ReadMesh(const std::filesystem::path& path);

/// Writes a legacy VTK POLYDATA file (binary), atomically.
void WriteVtk(const std::filesystem::path& path, const TriMesh& mesh);

}  // namespace lapreg
