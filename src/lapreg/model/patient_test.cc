#include "lapreg/model/patient.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "fuzz/readers.h"
#include "lapreg/geometry/pose_io.h"
#include "lapreg/model/intrinsics_io.h"
#include "lapreg/model/labelled.h"
#include "lapreg/model/mesh_io.h"
#include "lapreg/model/phantom.h"
#include "lapreg/model/shapes.h"
#include "lapreg/render/picture.h"
#include "lapreg/util/atomic_output.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

namespace fs = std::filesystem;
using testing::ExpectInputError;
using testing::TempDir;

void Write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

TEST(MeshIo, ReadsEveryPatient4PartIncludingTheUnstructuredGrid) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  const fs::path m = data / "patient4" / "model";
  EXPECT_EQ(ReadMesh(m / "liver.ply").vertices.size(), 2520u);
  EXPECT_EQ(ReadMesh(m / "liver.ply").faces.size(), 4999u);
  const TriMesh bottom = ReadMesh(m / "bottom.vtk");  // UNSTRUCTURED_GRID, DataFile 5.1
  EXPECT_GT(bottom.faces.size(), 1000u);
  for (const char* f : {"left_ridge.vtk", "right_ridge.vtk", "ligament.vtk"})
    EXPECT_GT(ReadMesh(m / f).faces.size(), 100u) << f;
}

TEST(MeshIo, RoundTripsThroughVtkAndReadsOtherFormats) {
  TempDir tmp;
  const Phantom ph = MakePhantom(0);
  WriteVtk(tmp / "liver.vtk", ph.liver.mesh);
  const TriMesh back = ReadMesh(tmp / "liver.vtk");
  ASSERT_EQ(back.vertices.size(), ph.liver.mesh.vertices.size());
  ASSERT_EQ(back.faces.size(), ph.liver.mesh.faces.size());
  EXPECT_EQ(back.faces[17], ph.liver.mesh.faces[17]);
  EXPECT_TRUE(back.vertices[5].isApprox(ph.liver.mesh.vertices[5]));
  // ASCII STL and OBJ, written by hand: a quad (triangulated) and a triangle.
  Write(tmp / "t.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n");
  EXPECT_EQ(ReadMesh(tmp / "t.obj").faces.size(), 2u);
  Write(tmp / "t.stl",
        "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
        "endloop\nendfacet\nendsolid t\n");
  EXPECT_EQ(ReadMesh(tmp / "t.stl").faces.size(), 1u);
}

TEST(MeshIo, ReadsLegacyVtk4AndXmlPolyData) {
  TempDir tmp;
  Write(tmp / "old.vtk",
        "# vtk DataFile Version 4.2\nquad\nASCII\nDATASET POLYDATA\nPOINTS 4 float\n"
        "0 0 0 1 0 0 1 1 0 0 1 0\nPOLYGONS 1 5\n4 0 1 2 3\n");
  const TriMesh old = ReadMesh(tmp / "old.vtk");
  EXPECT_EQ(old.vertices.size(), 4u);
  EXPECT_EQ(old.faces.size(), 2u);  // the quad, triangulated
  Write(tmp / "t.vtp", R"(<?xml version="1.0"?>
<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">
  <PolyData>
    <Piece NumberOfPoints="3" NumberOfVerts="0" NumberOfLines="0" NumberOfStrips="0" NumberOfPolys="1">
      <Points>
        <DataArray type="Float32" NumberOfComponents="3" format="ascii">0 0 0 2 0 0 0 2 0</DataArray>
      </Points>
      <Polys>
        <DataArray type="Int32" Name="connectivity" format="ascii">0 1 2</DataArray>
        <DataArray type="Int32" Name="offsets" format="ascii">3</DataArray>
      </Polys>
    </Piece>
  </PolyData>
</VTKFile>
)");
  const TriMesh xml = ReadMesh(tmp / "t.vtp");
  ASSERT_EQ(xml.faces.size(), 1u);
  EXPECT_FLOAT_EQ(xml.vertices[1].x(), 2.0f);
  // Cut anywhere, before or inside the closing tag: named as truncation, as .vtu would be.
  const std::string vtp = ReadFileOrFail(tmp / "t.vtp");
  for (size_t n : {size_t(30), vtp.find("<Polys>"), vtp.find("</PolyData>"), vtp.size() - 3}) {
    Write(tmp / "cut.vtp", vtp.substr(0, n));
    ExpectInputError([&] { ReadMesh(tmp / "cut.vtp"); }, "cut.vtp: truncated");
  }
  Write(tmp / "cut.vtu", vtp.substr(0, vtp.find("</Piece>")));
  ExpectInputError([&] { ReadMesh(tmp / "cut.vtu"); }, "cut.vtu: truncated");
}

TEST(MeshIo, DropsAndCountsDegenerateFaces) {
  TempDir tmp;
  Write(tmp / "d.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 1 1 3\n");
  const TriMesh m = ReadMesh(tmp / "d.obj");
  EXPECT_EQ(m.faces.size(), 1u);
  EXPECT_GE(m.dropped_degenerate, 1);  // the collinear face; VTK may drop the repeated one itself
}

TEST(MeshIo, BadFilesGiveOneClearError) {
  TempDir tmp;
  ExpectInputError([&] { ReadMesh(tmp / "missing.ply"); }, "missing.ply: no such file");
  Write(tmp / "x.abc", "hello");
  ExpectInputError([&] { ReadMesh(tmp / "x.abc"); }, "unknown mesh format");
  Write(tmp / "empty.obj", "");
  ExpectInputError([&] { ReadMesh(tmp / "empty.obj"); }, "empty.obj: empty file");
  Write(tmp / "nopoly.obj", "v 0 0 0\nv 1 0 0\n");
  ExpectInputError([&] { ReadMesh(tmp / "nopoly.obj"); }, "nopoly.obj");
  Write(tmp / "nan.obj", "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  ExpectInputError([&] { ReadMesh(tmp / "nan.obj"); }, "NaN or infinite");
  Write(tmp / "junk.vtk", "this is not a vtk file at all\n");
  ExpectInputError([&] { ReadMesh(tmp / "junk.vtk"); }, "junk.vtk");
  Write(tmp / "junk.ply", "ply\nformat nonsense\n");
  ExpectInputError([&] { ReadMesh(tmp / "junk.ply"); }, "junk.ply");
}

// A tetrahedron as binary little-endian PLY (4 vertices, 4 faces), as VCGLIB writes patient 4's.
std::string TetrahedronPly(bool ascii) {
  const float v[4][3] = {{0, 0, 0}, {10, 0, 0}, {0, 10, 0}, {0, 0, 10}};
  const int f[4][3] = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  std::string s = std::string("ply\nformat ") + (ascii ? "ascii" : "binary_little_endian") +
                  " 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                  "property float z\nelement face 4\nproperty list uchar int vertex_indices\n"
                  "end_header\n";
  for (const auto& p : v)
    if (ascii)
      s += std::to_string(p[0]) + " " + std::to_string(p[1]) + " " + std::to_string(p[2]) + "\n";
    else
      s.append(reinterpret_cast<const char*>(p), sizeof p);
  for (const auto& t : f) {
    if (ascii) {
      s += "3 " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) +
           "\n";
    } else {
      s += char(3);
      s.append(reinterpret_cast<const char*>(t), sizeof t);  // little-endian int32 on x86-64
    }
  }
  return s;
}

TEST(MeshIo, TruncatedOrAlteredPlyFilesAreRefusedNotCrashed) {
  TempDir tmp;
  for (bool ascii : {false, true}) {
    const std::string full = TetrahedronPly(ascii);
    Write(tmp / "t.ply", full);
    EXPECT_EQ(ReadMesh(tmp / "t.ply").faces.size(), 4u) << ascii;
    // Every cut after the header: refused as truncation, never read past the end.
    const size_t body = full.find("end_header") + 11;
    for (size_t n = 0; n < full.size(); ++n) {
      if (ascii && n == full.size() - 1) continue;  // only the last newline cut: still whole
      Write(tmp / "cut.ply", full.substr(0, n));
      ExpectInputError([&] { ReadMesh(tmp / "cut.ply"); }, n >= body ? "truncated" : "cut.ply");
    }
    // A face index beyond the vertices.
    std::string bad = full;
    if (ascii)
      bad.replace(bad.rfind("3 1 2 3"), 7, "3 1 2 9");
    else
      bad[bad.size() - 4] = 9;
    Write(tmp / "index.ply", bad);
    ExpectInputError([&] { ReadMesh(tmp / "index.ply"); }, "refers to vertex 9 of 4");
  }
  // A list length larger than the file.
  std::string big = TetrahedronPly(false);
  big[big.find("end_header") + 11 + 48] = char(200);
  Write(tmp / "list.ply", big);
  ExpectInputError([&] { ReadMesh(tmp / "list.ply"); }, "truncated");
}

// VTK's legacy and STL readers stop silently where a file ends: lapreg checks that the geometry
// is all there first, and names the truncation.
TEST(MeshIo, TruncatedVtkAndStlFilesAreRefusedAsTruncated) {
  TempDir tmp;
  const TriMesh sphere = MakeIcosphere({0, 0, 0}, 10, 1);
  WriteVtk(tmp / "s.vtk", sphere);  // binary, DataFile 5.1 as VTK 9 writes it
  const std::string vtk = ReadFileOrFail(tmp / "s.vtk");
  const size_t geometry_end = vtk.find("CELL_DATA") != std::string::npos
                                  ? vtk.find("CELL_DATA")
                                  : vtk.size() - 1;  // the connectivity's last byte
  for (size_t n = vtk.find("POINTS") + 20; n < geometry_end; n += 37) {
    Write(tmp / "cut.vtk", vtk.substr(0, n));
    ExpectInputError([&] { ReadMesh(tmp / "cut.vtk"); }, "cut.vtk: truncated");
  }
  const std::string stl = fuzz::BinaryStl(sphere);
  Write(tmp / "s.stl", stl);
  EXPECT_EQ(ReadMesh(tmp / "s.stl").faces.size(), sphere.faces.size());
  for (size_t n : {size_t(50), size_t(84), size_t(100), stl.size() - 1}) {
    Write(tmp / "cut.stl", stl.substr(0, n));
    ExpectInputError([&] { ReadMesh(tmp / "cut.stl"); }, "cut.stl: malformed STL: truncated");
  }
  Write(tmp / "a.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n");
  ExpectInputError([&] { ReadMesh(tmp / "a.stl"); }, "a.stl: malformed STL: truncated");
}

TEST(MeshIo, CutCopiesOfPatient4sVtkPartsAreRefusedAsTruncated) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  TempDir tmp;
  for (const char* part : {"ligament.vtk", "bottom.vtk", "right_ridge.vtk"}) {
    const std::string vtk = ReadFileOrFail(data / "patient4" / "model" / part);
    // Cuts within the points and cells (ASCII, DataFile 5.1); after them only attributes go.
    const size_t attributes = std::min(vtk.find("POINT_DATA"), vtk.find("CELL_DATA"));
    for (int k = 1; k < 10; ++k) {
      Write(tmp / "cut.vtk", vtk.substr(0, attributes * k / 10));
      ExpectInputError([&] { ReadMesh(tmp / "cut.vtk"); }, "cut.vtk: truncated");
    }
  }
}

TEST(MeshIo, DamagedCopiesOfPatient4sLiverAreRefusedOrRead) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  TempDir tmp;
  const std::string liver = ReadFileOrFail(data / "patient4" / "model" / "liver.ply");
  for (size_t n : {size_t(100), size_t(1000), size_t(20000)}) {
    Write(tmp / "cut.ply", liver.substr(0, n));
    ExpectInputError([&] { ReadMesh(tmp / "cut.ply"); }, "truncated");
  }
  // Twenty bytes changed at random, eight seeds: each copy is read or refused, never a crash.
  for (uint32_t seed = 1; seed <= 8; ++seed) {
    std::mt19937 rng(seed);
    std::string damaged = liver;
    std::uniform_int_distribution<size_t> at(0, liver.size() - 1);
    for (int k = 0; k < 20; ++k) damaged[at(rng)] = char(rng() & 0xff);
    Write(tmp / "damaged.ply", damaged);
    try {
      EXPECT_GT(ReadMesh(tmp / "damaged.ply").faces.size(), 0u) << seed;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("damaged.ply"), std::string::npos) << e.what();
    }
  }
}

// The decoders run in forked children (util/isolated.h). After the parent's thread pools have
// run (OpenCV's parallel loops, as registration runs them), a child must neither wait on their
// workers, which it does not have, nor fail: each read below would otherwise hang until its time
// limit.
TEST(MeshIo, DecodersInChildrenWorkAfterTheParentsThreadPoolsRan) {
  TempDir tmp;
  cv::Mat big(1080, 1920, CV_8UC4, cv::Scalar(10, 200, 30, 255)), blurred;
  cv::GaussianBlur(big, blurred, {31, 31}, 8);  // a parallel loop, with its workers
  cv::circle(big, {960, 540}, 300, cv::Scalar(255, 255, 255, 255), cv::FILLED);
  ASSERT_TRUE(cv::imwrite((tmp / "frame.png").string(), big));
  WriteVtk(tmp / "m.vtk", MakePhantom(0).liver.mesh);
  for (int k = 0; k < 3; ++k) {
    const cv::Mat grey = ReadImageFile(tmp / "frame.png", cv::IMREAD_GRAYSCALE);
    ASSERT_EQ(grey.type(), CV_8UC1);
    EXPECT_EQ(grey.at<uint8_t>(540, 960), 255);
    EXPECT_EQ(ReadMesh(tmp / "m.vtk").faces.size(), MakePhantom(0).liver.mesh.faces.size());
    cv::GaussianBlur(big, blurred, {31, 31}, 8);
  }
}

TEST(Intrinsics, ReadsMatrixTextAndOpenCvCalibration) {
  TempDir tmp;
  Write(tmp / "k.txt", "1000 0 640\n0 1010 360\n0 0 1\n");
  Intrinsics k = ReadIntrinsicsFile(tmp / "k.txt", 1280, 720);
  EXPECT_EQ(k.width, 1280);
  EXPECT_DOUBLE_EQ(k.fy, 1010);
  EXPECT_DOUBLE_EQ(k.cy, 360);
  ExpectInputError([&] { ReadIntrinsicsFile(tmp / "k.txt", std::nullopt, std::nullopt); },
                   "no image size");
  Write(
      tmp / "c.yaml",
      "%YAML:1.0\n---\nimage_width: 1920\nimage_height: 1080\ncamera_matrix: !!opencv-matrix\n"
      "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1279.8, 0., 955.2, 0., 1279.8, 499.2, 0., 0., "
      "1. ]\n");
  k = ReadIntrinsicsFile(tmp / "c.yaml", std::nullopt, std::nullopt);
  EXPECT_EQ(k.width, 1920);
  EXPECT_EQ(k.height, 1080);
  EXPECT_DOUBLE_EQ(k.cx, 955.2);
  Write(tmp / "neg.txt", "-5 0 640\n0 1010 360\n0 0 1\n");
  ExpectInputError([&] { ReadIntrinsicsFile(tmp / "neg.txt", 1280, 720); }, "must be positive");
  Write(tmp / "short.txt", "1 2 3\n");
  ExpectInputError([&] { ReadIntrinsicsFile(tmp / "short.txt", 1280, 720); }, "expected 9");
}

TEST(Intrinsics, MalformedOpenCvCalibrationIsRefusedWithItsName) {
  TempDir tmp;
  const std::string matrix =
      "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1279.8, 0., "
      "955.2, 0., 1279.8, 499.2, 0., 0., 1. ]\n";
  const std::pair<std::string, std::string> cases[] = {
      // OpenCV's parser throws on these: the throw becomes the file's one line.
      {"%YAML:1.0\n---\ncamera_matrix: [1, 2\n", "not a valid OpenCV calibration file"},
      {"%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
       "   data: [ 1, 2, 3 ]\n",
       "not a valid OpenCV calibration file"},
      {"%YAML:1.0\n---\nimage_width: wide\nimage_height: 1080\n" + matrix,
       "image_width must be an integer"},
      {"%YAML:1.0\n---\nimage_size: [1920]\n" + matrix, "image_size must be [width, height]"},
      {"%YAML:1.0\n---\nimage_width: 1920\nimage_height: 1080\ncamera_matrix: "
       "!!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [ 1, 0, 0, 1 ]\n",
       "camera matrix must be 3x3"},
  };
  for (const auto& [text, problem] : cases) {
    SCOPED_TRACE(problem);
    Write(tmp / "c.yaml", text);
    ExpectInputError([&] { ReadIntrinsicsFile(tmp / "c.yaml", std::nullopt, std::nullopt); },
                     "c.yaml: " + problem);
  }
}

TEST(ReadFileOrFail, RefusesFifosAndDevicesInsteadOfBlocking) {
  TempDir tmp;
  ASSERT_EQ(::mkfifo((tmp / "pipe.json").c_str(), 0600), 0);
  ExpectInputError([&] { ReadPoseFile(tmp / "pipe.json"); }, "pipe.json: not a regular file");
  ExpectInputError([&] { ReadIntrinsicsFile("/dev/zero", 1920, 1080); },
                   "/dev/zero: not a regular file");
}

TEST(PoseIo, RoundTripsAndRejectsMalformedFiles) {
  TempDir tmp;
  const Mat4 T = Se3Exp((Vec6() << 1, 2, 300, 0.1, 0.2, -0.3).finished());
  WritePoseFile(tmp / "p.json", T);
  EXPECT_LT((ReadPoseFile(tmp / "p.json") - T).norm(), 1e-12);
  Write(tmp / "bad.json", "{\"cam_from_model\": [[1,0,0],[0,1,0],[0,0,1]]}");
  ExpectInputError([&] { ReadPoseFile(tmp / "bad.json"); }, "4 rows of 4");
  Write(tmp / "scaled.json", "{\"cam_from_model\": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}");
  ExpectInputError([&] { ReadPoseFile(tmp / "scaled.json"); }, "not a rotation");
  Write(tmp / "text.json", "not json");
  ExpectInputError([&] { ReadPoseFile(tmp / "text.json"); }, "not valid JSON");
  Write(tmp / "nokey.json", "{\"pose\": 1}");
  ExpectInputError([&] { ReadPoseFile(tmp / "nokey.json"); }, "cam_from_model");
}

TEST(Patient, Patient4LoadsWithItsFiveParts) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  const fs::path m = data / "patient4" / "model";
  PatientSpec spec;
  spec.name = "patient4";
  spec.parts = {{"liver", m / "liver.ply"},
                {"ligament", m / "ligament.vtk"},
                {"ridge_right", m / "right_ridge.vtk"},
                {"ridge_left", m / "left_ridge.vtk"},
                {"bottom", m / "bottom.vtk"}};
  spec.intrinsics = ReadIntrinsicsFile(data / "patient4" / "intrinsics.txt", 1920, 1080);
  TempDir tmp;
  Write(tmp / "patient.json", PatientJson(spec, tmp.path()));
  const Patient p = LoadPatient(tmp.path());
  EXPECT_EQ(p.NumParts(), 5);
  ASSERT_EQ(p.components.size(), 5u);
  EXPECT_EQ(p.components[kLiver].num_vertices, 2520);
  EXPECT_EQ(p.components[kLiver].num_faces, 4999);
  EXPECT_EQ(p.components[kFirstExtraPart].name, "bottom");
  EXPECT_EQ(p.face_component.size(), p.mesh.faces.size());
  EXPECT_EQ(p.face_component.back(), kFirstExtraPart);
  EXPECT_NEAR(p.intrinsics.fx, 1279.8129504, 1e-9);
  EXPECT_FALSE(p.reference_pose.has_value());  // none in this patient.json
}

TEST(Patient, ReadsScikitSurgeryModelsJson) {
  TempDir tmp;
  const Phantom ph = MakePhantom(0);
  const LandmarkParts lm = SplitLandmarks(ph.liver, "phantom");
  WriteVtk(tmp / "liver.vtk", ph.liver.mesh);
  WriteVtk(tmp / "lig.vtk", lm.ligament);
  WriteVtk(tmp / "tumour.vtk", ph.tumour);
  Write(tmp / "models.json",
        R"({"surfaces": {"liver": {"file": "liver.vtk", "colour": [255, 0, 0]},
                         "Falciform ligament": {"file": "lig.vtk", "colour": [0, 255, 0]},
                         "Tumour": {"file": "tumour.vtk", "colour": [0, 0, 255]},
                         "portal vein": {"file": "missing_but_ignored.vtk"}}})");
  Write(tmp / "intrinsics.txt", "1279.8 0 955.2\n0 1279.8 499.2\n0 0 1\n");
  const Patient p = LoadPatient(tmp.path());
  EXPECT_EQ(p.components[kLiver].num_faces, int(ph.liver.mesh.faces.size()));
  EXPECT_EQ(p.components[kLigament].num_faces, int(lm.ligament.faces.size()));
  EXPECT_EQ(p.components[kRidgeRight].num_faces, 0);
  ASSERT_TRUE(p.tumour.has_value());
  EXPECT_EQ(p.intrinsics.width, 1920);
}

TEST(Patient, MalformedPatientJsonNamesTheProblem) {
  TempDir tmp;
  ExpectInputError([&] { LoadPatient(tmp.path()); }, "no patient.json");
  Write(tmp / "patient.json", R"({"parts": {"ligament": "x.vtk"}, "intrinsics": {}})");
  ExpectInputError([&] { LoadPatient(tmp.path()); }, "missing width");
  Write(tmp / "patient.json",
        R"({"parts": {"liver": "nope.ply"}, "intrinsics": {"width": 10, "height": 10, "fx": 5,
            "fy": 5, "cx": 5, "cy": 5}})");
  ExpectInputError([&] { LoadPatient(tmp.path()); }, "nope.ply: no such file");
  Write(tmp / "patient.json",
        R"({"parts": {"liver": "nope.ply"}, "intrinsics": {"width": 10, "height": 10, "fx": 0,
            "fy": 5, "cx": 5, "cy": 5}})");
  ExpectInputError([&] { LoadPatient(tmp.path()); }, "focal lengths");
  WriteVtk(tmp / "lig.vtk", MakePhantom(0).tumour);
  Write(tmp / "patient.json",
        R"({"parts": {"ligament": "lig.vtk"}, "intrinsics": {"width": 10, "height": 10, "fx": 5,
            "fy": 5, "cx": 5, "cy": 5}})");
  ExpectInputError([&] { LoadPatient(tmp.path()); }, "no \"liver\" part");
}

TEST(Phantom, IsDeterministicLiverSizedAndHasAllParts) {
  const Phantom a = MakePhantom(0), b = MakePhantom(0), c = MakePhantom(3);
  EXPECT_EQ(a.liver.mesh.vertices, b.liver.mesh.vertices);
  EXPECT_EQ(a.liver.labels, b.liver.labels);
  EXPECT_NE(a.liver.mesh.vertices, c.liver.mesh.vertices);
  const Eigen::Vector3f size = a.liver.mesh.BoundsMax() - a.liver.mesh.BoundsMin();
  EXPECT_NEAR(size.x(), 200, 10);
  EXPECT_NEAR(size.y(), 150, 10);
  EXPECT_NEAR(size.z(), 100, 10);
  // Closed: every edge has exactly two faces.
  std::map<std::pair<int, int>, int> edge_faces;
  for (const auto& f : a.liver.mesh.faces)
    for (int k = 0; k < 3; ++k) ++edge_faces[std::minmax(f[k], f[(k + 1) % 3])];
  for (const auto& [e, n] : edge_faces) ASSERT_EQ(n, 2);
  const LandmarkParts lm = SplitLandmarks(a.liver, "phantom");
  EXPECT_GT(lm.ligament.faces.size(), 20u);
  EXPECT_GT(lm.ridge_right.faces.size(), 10u);
  EXPECT_GT(lm.ridge_left.faces.size(), 10u);
  // The right ridge lies on the larger lobe's side: +x, with the ligament at about x = -25 mm.
  EXPECT_GT(lm.ridge_right.Centroid().x(), lm.ridge_left.Centroid().x());
  EXPECT_GT(a.bottom.faces.size(), 100u);
  // The tumour lies inside the liver's bounding box, clear of its walls.
  EXPECT_TRUE((a.tumour.BoundsMin().array() > a.liver.mesh.BoundsMin().array()).all());
  EXPECT_TRUE((a.tumour.BoundsMax().array() < a.liver.mesh.BoundsMax().array()).all());
}

TEST(Labelled, AllLiversImportWithFourNonEmptyParts) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  const fs::path livers = data / "livers";
  int count = 0;
  for (const auto& entry : fs::directory_iterator(livers / "obj")) {
    const std::string name = entry.path().stem().string();
    SCOPED_TRACE(name);
    const LabelledMesh lm = ReadLabelledMesh(entry.path(), livers / "edges" / (name + ".edges"),
                                             livers / "seg" / (name + ".eseg"));
    const LandmarkParts parts = SplitLandmarks(lm, name);
    EXPECT_GT(lm.mesh.faces.size(), 1000u);
    EXPECT_FALSE(parts.ligament.faces.empty());
    EXPECT_FALSE(parts.ridge_right.faces.empty());
    EXPECT_FALSE(parts.ridge_left.faces.empty());
    ++count;
  }
  EXPECT_EQ(count, 190);
}

TEST(Labelled, BadLabelFilesNameTheFile) {
  TempDir tmp;
  Write(tmp / "t.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n");
  Write(tmp / "t.edges", "0 1\n1 2\n2 0\n1 3\n3 2\n");
  Write(tmp / "short.eseg", "1\n2\n3\n");
  ExpectInputError([&] { ReadLabelledMesh(tmp / "t.obj", tmp / "t.edges", tmp / "short.eseg"); },
                   "3 labels for 5 edges");
  Write(tmp / "nolig.eseg", "1\n3\n3\n1\n1\n");
  ExpectInputError([&] { ReadLabelledMesh(tmp / "t.obj", tmp / "t.edges", tmp / "nolig.eseg"); },
                   "no edge labelled 2 (ligament)");
  Write(tmp / "bad.eseg", "1\n7\n3\n1\n1\n");
  ExpectInputError([&] { ReadLabelledMesh(tmp / "t.obj", tmp / "t.edges", tmp / "bad.eseg"); },
                   "label 7");
  Write(tmp / "far.edges", "0 1\n1 2\n2 0\n1 9\n3 2\n");
  Write(tmp / "ok.eseg", "2\n3\n1\n1\n1\n");
  ExpectInputError([&] { ReadLabelledMesh(tmp / "t.obj", tmp / "far.edges", tmp / "ok.eseg"); },
                   "out of range");
  Write(tmp / "notedge.edges", "0 1\n1 2\n0 3\n1 3\n3 2\n");
  Write(tmp / "ridge3.eseg", "2\n1\n3\n1\n1\n");
  ExpectInputError(
      [&] { ReadLabelledMesh(tmp / "t.obj", tmp / "notedge.edges", tmp / "ridge3.eseg"); },
      "is not an edge");
}

}  // namespace
}  // namespace lapreg
