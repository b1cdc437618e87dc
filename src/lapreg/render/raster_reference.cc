#include "lapreg/render/raster_reference.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "lapreg/render/raster_geometry.h"

namespace lapreg {

Fragments RasterizeReference(const RasterMesh& mesh, const Intrinsics& k, const Mat4& pose,
                             const RasterSettings& s) {
  Fragments out = Fragments::Background(1, s.height, s.width);
  std::vector<Vec3> cam(mesh.num_vertices());
  for (int i = 0; i < mesh.num_vertices(); ++i) {
    const Vec3 p(mesh.vertices[3 * i], mesh.vertices[3 * i + 1], mesh.vertices[3 * i + 2]);
    cam[i] = pose.topLeftCorner<3, 3>() * p + pose.topRightCorner<3, 1>();
  }
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x) {
      const Vec3 dir((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0);  // z = t along this ray
      // The nearest by BiasedInverseDepth's order: the largest biased 1/t.
      double best = 0, best_t = 0;
      int best_face = -1;
      for (int f = 0; f < mesh.num_faces(); ++f) {
        const Vec3& a = cam[mesh.faces[3 * f]];
        const Vec3 e1 = cam[mesh.faces[3 * f + 1]] - a, e2 = cam[mesh.faces[3 * f + 2]] - a;
        const Vec3 p = dir.cross(e2);
        const double det = e1.dot(p);
        if (std::abs(det) < 1e-15) continue;
        const Vec3 tv = -a;
        const double u = tv.dot(p) / det;
        if (u < 0 || u > 1) continue;
        const Vec3 q = tv.cross(e1);
        const double v = dir.dot(q) / det;
        if (v < 0 || u + v > 1) continue;
        const double t = e2.dot(q) / det;
        if (t < s.znear || t > s.zfar) continue;
        const double bias = s.coincident_tolerance_mm * mesh.face_priority[f];
        const double key = (1 + bias / t) / t;
        if (key > best) best = key, best_t = t, best_face = f;
      }
      if (best_face >= 0) {
        out.pix_to_face[size_t(y) * s.width + x] = best_face;
        out.zbuf[size_t(y) * s.width + x] = float(best_t);
      }
    }
  return out;
}

Fragments RasterizeDefinition(const RasterMesh& mesh, const Intrinsics& k, const Mat4& pose,
                              const RasterSettings& s) {
  using raster::CamVert;
  const size_t npix = size_t(s.height) * s.width;
  std::vector<uint64_t> keys(npix, raster::kEmptyKey);
  std::vector<float> depth(npix, -1.0f);
  float m[12];
  ToPoseRows(pose, m);
  const raster::Pinhole pin = ToPinhole(k);
  const raster::DepthWindow window = s.Window();
  auto camera = [&](const int32_t* face, CamVert c[3]) {
    for (int i = 0; i < 3; ++i) {
      const float* v = &mesh.vertices[3 * face[i]];
      c[i] = raster::Transform(m, v[0], v[1], v[2]);
    }
  };
  // Calls fragment(pixel, iz) for every fragment of face c (raster::FragmentAt).
  auto draw = [&](const CamVert c[3], auto fragment) {
    raster::Triangle tris[2];
    const int n = raster::FaceTriangles(c, s.znear, pin, s.width, s.height, tris);
    for (int i = 0; i < n; ++i) {
      const raster::Triangle& t = tris[i];
      for (int y = t.y0; y <= t.y1; ++y)
        for (int x = t.x0; x <= t.x1; ++x) {
          float iz;
          if (raster::FragmentAt(t, float(x), float(y), window, &iz))
            fragment(size_t(y) * s.width + x, iz);
        }
    }
  };
  auto draw_face = [&](int f, const CamVert c[3], const std::vector<char>* only) {
    const float bias = s.coincident_tolerance_mm * float(mesh.face_priority[f]);
    draw(c, [&](size_t p, float iz) {
      const uint64_t key = raster::FragmentKey(raster::BiasedInverseDepth(iz, bias), f);
      if ((!only || (*only)[p]) && key < keys[p]) keys[p] = key, depth[p] = 1.0f / iz;
    });
  };
  // The faces that are not culled, then the culled ones where a cap is at least as near.
  const raster::AwayTest away = AwayTestFor(mesh, m, s);
  std::vector<int> culled;
  for (int f = 0; f < mesh.num_faces(); ++f) {
    CamVert c[3];
    camera(&mesh.faces[3 * f], c);
    if (s.backface_culling &&
        (mesh.TurnedAway(f, away) || raster::Culled(c, mesh.face_cull[f], s.znear, pin)))
      culled.push_back(f);
    else
      draw_face(f, c, nullptr);
  }
  if (s.backface_culling && mesh.num_caps() > 0) {
    // The caps' least biased depth, as the bits of FragmentKey's upper half.
    std::vector<uint32_t> cap(npix, ~uint32_t{0});
    for (int i = 0; i < mesh.num_caps(); ++i) {
      CamVert c[3];
      camera(&mesh.cap_faces[3 * i], c);
      if (raster::Culled(c, mesh.cap_cull[i], s.znear, pin)) continue;
      const float bias = s.coincident_tolerance_mm * float(mesh.cap_priority[i]);
      draw(c, [&](size_t p, float iz) {
        const uint64_t key = raster::FragmentKey(raster::BiasedInverseDepth(iz, bias), 0);
        cap[p] = std::min(cap[p], uint32_t(key >> 32));
      });
    }
    std::vector<char> hole(npix);
    for (size_t p = 0; p < npix; ++p) hole[p] = cap[p] != ~uint32_t{0} && cap[p] <= keys[p] >> 32;
    for (int f : culled) {
      CamVert c[3];
      camera(&mesh.faces[3 * f], c);
      draw_face(f, c, &hole);
    }
  }
  Fragments out = Fragments::Background(1, s.height, s.width);
  for (size_t p = 0; p < npix; ++p)
    out.pix_to_face[p] = keys[p] == raster::kEmptyKey ? -1 : int32_t(keys[p] & 0xffffffffu);
  out.zbuf = std::move(depth);
  return out;
}

}  // namespace lapreg
