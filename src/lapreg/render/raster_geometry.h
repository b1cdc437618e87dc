// Rasterisation geometry written once, used by the CPU rasteriser and the CUDA kernels alike.
// Everything here is inline and header-only; under nvcc the functions are __host__ __device__.
//
// Exactness: an edge function is always evaluated with the edge's two endpoints in a canonical
// order (and negated when the triangle traverses it the other way), so the two triangles sharing
// an edge compute bit-identical, opposite values at every pixel centre. A pixel exactly on the
// edge belongs to the triangle whose oriented edge passes OwnsEdge(); exactly one of the two
// does. Together: no gaps and no double coverage along shared edges.
#pragma once

#include <cstdint>

#ifdef __CUDACC__
#define LAPREG_HD __host__ __device__ __forceinline__
#else
#define LAPREG_HD inline
#endif

namespace lapreg {
namespace raster {

struct CamVert {  // camera frame, mm
  float x, y, z;
};
struct ScreenVert {  // pixel coordinates and inverse depth 1/z (1/mm)
  float x, y, iz;
};
struct Pinhole {  // intrinsics at the render resolution
  float fx, fy, cx, cy;
};

/// Camera-frame point of model point p under the row-major 3x4 matrix m = [R | t].
LAPREG_HD CamVert Transform(const float* m, float px, float py, float pz) {
  return {m[0] * px + m[1] * py + m[2] * pz + m[3], m[4] * px + m[5] * py + m[6] * pz + m[7],
          m[8] * px + m[9] * py + m[10] * pz + m[11]};
}

LAPREG_HD ScreenVert Project(const CamVert& c, const Pinhole& k) {
  const float iz = 1.0f / c.z;
  return {k.fx * c.x * iz + k.cx, k.fy * c.y * iz + k.cy, iz};
}

/// (a < b) in a total order on screen points, used to canonicalise edges.
LAPREG_HD bool Before(const ScreenVert& a, const ScreenVert& b) {
  return a.x < b.x || (a.x == b.x && (a.y < b.y || (a.y == b.y && a.iz < b.iz)));
}

/// Edge function of p against the edge a -> b; positive on the left in a y-down image.
/// Evaluated in canonical order so that Edge(a, b, p) == -Edge(b, a, p) exactly.
LAPREG_HD float Edge(const ScreenVert& a, const ScreenVert& b, float px, float py) {
  if (Before(b, a)) {
    return -((a.x - b.x) * (py - b.y) - (a.y - b.y) * (px - b.x));
  }
  return (b.x - a.x) * (py - a.y) - (b.y - a.y) * (px - a.x);
}

/// Tie rule for pixel centres exactly on the oriented edge a -> b (interior on its positive
/// side): exactly one of an edge and its reverse owns them.
LAPREG_HD bool OwnsEdge(const ScreenVert& a, const ScreenVert& b) {
  const float dx = b.x - a.x, dy = b.y - a.y;
  return dy > 0.0f || (dy == 0.0f && dx < 0.0f);
}

/// A triangle ready to be sampled: vertices ordered so that the interior is on the positive side
/// of every edge, its pixel bounding box, and the edge ownership bits.
struct Triangle {
  ScreenVert v[3];
  int x0, x1, y0, y1;  // inclusive pixel bounds, clamped to the image; empty if x0 > x1
  bool own[3];         // own[i]: edge v[i] -> v[(i + 1) % 3]
};

LAPREG_HD float Floor(float v) { return float(int(v) - (float(int(v)) > v)); }
LAPREG_HD float Ceil(float v) { return float(int(v) + (float(int(v)) < v)); }
LAPREG_HD float Min3(float a, float b, float c) { return a < b ? (a < c ? a : c) : (b < c ? b : c); }
LAPREG_HD float Max3(float a, float b, float c) { return a > b ? (a > c ? a : c) : (b > c ? b : c); }

/// Returns false for triangles that cover no pixel centre of a width x height image (outside,
/// degenerate, or non-finite).
LAPREG_HD bool Setup(const ScreenVert& a, const ScreenVert& b, const ScreenVert& c, int width,
                     int height, Triangle* t) {
  const float minx = Min3(a.x, b.x, c.x), maxx = Max3(a.x, b.x, c.x);
  const float miny = Min3(a.y, b.y, c.y), maxy = Max3(a.y, b.y, c.y);
  // Negated comparisons also reject NaN.
  if (!(maxx >= 0.0f && maxy >= 0.0f && minx <= float(width - 1) && miny <= float(height - 1)))
    return false;
  t->x0 = minx <= 0.0f ? 0 : int(Ceil(minx));
  t->y0 = miny <= 0.0f ? 0 : int(Ceil(miny));
  t->x1 = maxx >= float(width - 1) ? width - 1 : int(Floor(maxx));
  t->y1 = maxy >= float(height - 1) ? height - 1 : int(Floor(maxy));
  if (t->x0 > t->x1 || t->y0 > t->y1) return false;
  const float area = Edge(a, b, c.x, c.y);
  if (!(area > 0.0f || area < 0.0f)) return false;  // degenerate or NaN
  t->v[0] = a;
  if (area > 0.0f) {
    t->v[1] = b;
    t->v[2] = c;
  } else {
    t->v[1] = c;
    t->v[2] = b;
  }
  for (int i = 0; i < 3; ++i) t->own[i] = OwnsEdge(t->v[i], t->v[(i + 1) % 3]);
  return true;
}

/// Coverage of pixel centre (px, py); on coverage *iz is the perspective-correct inverse depth.
LAPREG_HD bool Sample(const Triangle& t, float px, float py, float* iz) {
  const float w0 = Edge(t.v[1], t.v[2], px, py);  // weight of v[0]
  const float w1 = Edge(t.v[2], t.v[0], px, py);
  const float w2 = Edge(t.v[0], t.v[1], px, py);
  if (w0 < 0.0f || w1 < 0.0f || w2 < 0.0f) return false;
  if ((w0 == 0.0f && !t.own[1]) || (w1 == 0.0f && !t.own[2]) || (w2 == 0.0f && !t.own[0]))
    return false;
  const float sum = w0 + w1 + w2;
  if (!(sum > 0.0f)) return false;
  // Inverse depth is affine in screen space, so barycentric interpolation of 1/z is exact.
  *iz = (w0 * t.v[0].iz + w1 * t.v[1].iz + w2 * t.v[2].iz) / sum;
  return true;
}

/// Point where the segment p-q crosses z = znear, computed in a canonical order of its ends so
/// that both triangles sharing the segment get the same point.
LAPREG_HD CamVert NearCrossing(CamVert p, CamVert q, float znear) {
  const bool swap = q.z < p.z || (q.z == p.z && (q.x < p.x || (q.x == p.x && q.y < p.y)));
  if (swap) {
    const CamVert tmp = p;
    p = q;
    q = tmp;
  }
  const float s = (znear - p.z) / (q.z - p.z);
  return {p.x + s * (q.x - p.x), p.y + s * (q.y - p.y), znear};
}

/// Clips triangle (a, b, c) to z >= znear (Sutherland-Hodgman); writes 0, 3 or 4 vertices of a
/// convex polygon, in order, and returns the count.
LAPREG_HD int ClipNear(const CamVert in[3], float znear, CamVert out[4]) {
  int n = 0;
  for (int i = 0; i < 3; ++i) {
    const CamVert& p = in[i];
    const CamVert& q = in[(i + 1) % 3];
    const bool p_in = p.z >= znear, q_in = q.z >= znear;
    if (p_in) out[n++] = p;
    if (p_in != q_in) out[n++] = NearCrossing(p, q, znear);
  }
  return n;
}

/// Sort key of a fragment: nearer biased depth first, then lower face index, so the winner
/// does not depend on the order in which faces are drawn (threads, atomics). Depth is biased
/// towards the camera by the face's priority times the coincidence tolerance: where two parts
/// share a surface, the higher priority owns the pixel.
LAPREG_HD uint64_t FragmentKey(float z, float bias, int face) {
  float biased = z - bias;
  if (biased < 0.0f) biased = 0.0f;  // non-negative floats order like their bit patterns
  union {
    float f;
    uint32_t u;
  } bits;
  bits.f = biased;
  return (uint64_t(bits.u) << 32) | uint32_t(face);
}
inline constexpr uint64_t kEmptyKey = ~uint64_t{0};

}  // namespace raster
}  // namespace lapreg
