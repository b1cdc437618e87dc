#include "lapreg/model/deformation.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "lapreg/util/testing.h"

namespace lapreg {
namespace {

using V = Eigen::Vector3d;

// The brute-force definition: distance from p to the nearest point of triangle abc (Ericson,
// Real-Time Collision Detection, 5.1.5: the Voronoi regions of its vertices, edges and face).
double PointTriangleDistance(const V& p, const V& a, const V& b, const V& c) {
  const V ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return (p - a).norm();
  const V bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return (p - b).norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (p - (a + ab * (d1 / (d1 - d3)))).norm();
  const V cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return (p - c).norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (p - (a + ac * (d2 / (d2 - d6)))).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return (p - (b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))))).norm();
  const double denom = 1 / (va + vb + vc);
  return (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm();
}

double DistanceToLiver(const Patient& p, const Eigen::Vector3f& x) {
  const Component& c = p.components[kLiver];
  double best = INFINITY;
  for (int f = c.first_face; f < c.first_face + c.num_faces; ++f) {
    const Eigen::Vector3i& t = p.mesh.faces[f];
    best =
        std::min(best, PointTriangleDistance(x.cast<double>(), p.mesh.vertices[t[0]].cast<double>(),
                                             p.mesh.vertices[t[1]].cast<double>(),
                                             p.mesh.vertices[t[2]].cast<double>()));
  }
  return best;
}

double LiverSide(const Patient& p) {
  const Component& c = p.components[kLiver];
  return double((c.bounds_max - c.bounds_min).maxCoeff());
}

TEST(Deformation, TheSameSeedGivesTheSameCopyAndAnotherSeedAnother) {
  const Patient& p = testing::SharedPhantom().patient;
  const DeformationConfig cfg;
  const DeformedPatient a = DeformPatient(p, cfg, 7), b = DeformPatient(p, cfg, 7),
                        c = DeformPatient(p, cfg, 8);
  ASSERT_EQ(a.patient.mesh.vertices.size(), p.mesh.vertices.size());
  EXPECT_EQ(a.patient.mesh.faces, p.mesh.faces);
  EXPECT_EQ(a.patient.mesh.vertices, b.patient.mesh.vertices);
  EXPECT_NE(a.patient.mesh.vertices, c.patient.mesh.vertices);
  // The pose error keeps measuring on the original liver.
  EXPECT_EQ(a.patient.liver_moments.mean, p.liver_moments.mean);
  EXPECT_TRUE(DeformPatient(p, DeformationConfig{0.0}, 7).patient.mesh.vertices == p.mesh.vertices);
}

TEST(Deformation, DisplacesUpToItsMagnitudeWithNoRigidPartAndNoFold) {
  const Patient& p = testing::SharedPhantom().patient;
  const double side = LiverSide(p);
  for (double magnitude : {0.06, 0.12}) {
    DeformationConfig cfg;
    cfg.magnitude = magnitude;
    for (uint64_t seed = 0; seed < 6; ++seed) {
      SCOPED_TRACE("magnitude " + std::to_string(magnitude) + " seed " + std::to_string(seed));
      const DeformedPatient d = DeformPatient(p, cfg, seed);
      // The field's largest displacement lies in [m/2, m] x side before the rigid fit is undone;
      // what is left after it is a real deformation, not a few tenths of a millimetre.
      EXPECT_LE(d.max_displacement_mm, 1.1 * magnitude * side);
      EXPECT_GE(d.max_displacement_mm, 0.1 * magnitude * side);
      // No rigid motion left: the best rigid fit of the copy onto the original is the identity.
      const Component& lc = p.components[kLiver];
      Eigen::Matrix3Xd src(3, lc.num_vertices), dst(3, lc.num_vertices);
      for (int i = 0; i < lc.num_vertices; ++i) {
        src.col(i) = d.patient.mesh.vertices[lc.first_vertex + i].cast<double>();
        dst.col(i) = p.mesh.vertices[lc.first_vertex + i].cast<double>();
      }
      const Mat4 fit = Eigen::umeyama(src, dst, false);
      const Mat3 rotation = fit.topLeftCorner<3, 3>();
      const Vec3 translation = fit.topRightCorner<3, 1>();
      EXPECT_LT((rotation - Mat3::Identity()).norm(), 1e-4);
      EXPECT_LT(translation.norm(), 1e-2);  // mm
      // One-to-one: every face keeps its orientation.
      int flipped = 0;
      for (const Eigen::Vector3i& f : p.mesh.faces) {
        auto normal = [&](const TriMesh& m) {
          const V a = m.vertices[f[0]].cast<double>(), b = m.vertices[f[1]].cast<double>(),
                  c = m.vertices[f[2]].cast<double>();
          return V((b - a).cross(c - a));
        };
        flipped += normal(p.mesh).dot(normal(d.patient.mesh)) <= 0;
      }
      EXPECT_EQ(flipped, 0);
    }
  }
}

// Landmark vertices lie on (or within a fraction of a millimetre of) the liver's surface; the
// field moves them with the surface. What a smooth field can add is its curvature across one
// triangle: (edge length)^2 |u''| / 8, under 0.1 mm for livers meshed at a few mm.
void ExpectLandmarksOnTheSurface(const Patient& p, double magnitude) {
  DeformationConfig cfg;
  cfg.magnitude = magnitude;
  for (uint64_t seed : {1, 2, 3}) {
    const DeformedPatient d = DeformPatient(p, cfg, seed);
    double worst = 0;
    int checked = 0;
    for (int id : {kLigament, kRidgeRight, kRidgeLeft}) {
      const Component& c = p.components[id];
      for (int i = c.first_vertex; i < c.first_vertex + c.num_vertices; i += 3, ++checked)
        worst = std::max(worst, DistanceToLiver(d.patient, d.patient.mesh.vertices[i]) -
                                    DistanceToLiver(p, p.mesh.vertices[i]));
    }
    EXPECT_GT(checked, 30);
    EXPECT_LT(worst, 0.25) << "seed " << seed << ": a landmark vertex left the surface by " << worst
                           << " mm (largest displacement " << d.max_displacement_mm << " mm)";
  }
}

TEST(Deformation, LandmarksStayOnTheDeformedSurface) {
  ExpectLandmarksOnTheSurface(testing::SharedPhantom().patient, 0.12);
}

TEST(Deformation, Patient4sLandmarksStayOnTheDeformedSurface) {
  LAPREG_REQUIRE_SHARED_DATA(data);
  testing::TempDir tmp;
  testing::InitPatient4(data, tmp / "p4");
  ExpectLandmarksOnTheSurface(LoadPatient(tmp / "p4"), 0.12);
}

TEST(Deformation, BadSettingsNameTheirFlag) {
  DeformationConfig c;
  c.magnitude = -0.1;
  testing::ExpectInputError([&] { c.Validate(); }, "--deform-magnitude");
  c = {};
  c.bumps = 0;
  testing::ExpectInputError([&] { c.Validate(); }, "--deform-bumps");
}

}  // namespace
}  // namespace lapreg
