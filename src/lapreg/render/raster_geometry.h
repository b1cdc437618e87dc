// Rasterisation geometry written once, used by the CPU rasteriser and the CUDA kernels alike.
// Everything here is inline and header-only; under nvcc the functions are __host__ __device__.
//
// Exactness: an edge function is always evaluated from the edge's canonical first end with its
// coefficients negated when a triangle traverses it the other way (EdgeFn), so the two triangles
// sharing an edge compute bit-identical, opposite values at every pixel centre. A pixel exactly on
// the edge belongs to the triangle whose oriented edge passes OwnsEdge(); exactly one of the two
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
  // Bitwise, not short-circuit: the outcome is data-dependent and a branch would mispredict.
  return (a.x < b.x) | ((a.x == b.x) & ((a.y < b.y) | ((a.y == b.y) & (a.iz < b.iz))));
}

/// Edge function E(p) = A (px - ox) + B (py - oy) of the directed edge p -> q, positive on its
/// left in a y-down image. (ox, oy) is the edge's canonical first end and (A, B) are negated for
/// the reverse direction, so the two triangles sharing an edge evaluate bit-identical, opposite
/// values at every pixel (rounding is symmetric under negation).
struct EdgeFn {
  float A, B, ox, oy;
  LAPREG_HD float Row(float py) const { return B * (py - oy); }
  LAPREG_HD float At(float px, float row) const { return A * (px - ox) + row; }
};

LAPREG_HD EdgeFn MakeEdge(const ScreenVert& p, const ScreenVert& q) {
  const bool swap = Before(q, p);
  const float ax = swap ? q.x : p.x, ay = swap ? q.y : p.y;
  const float bx = swap ? p.x : q.x, by = swap ? p.y : q.y;
  const float sign = swap ? -1.0f : 1.0f;
  return {sign * (ay - by), sign * (bx - ax), ax, ay};
}

/// Tie rule for pixel centres exactly on the oriented edge a -> b (interior on its positive
/// side): exactly one of an edge and its reverse owns them.
LAPREG_HD bool OwnsEdge(const ScreenVert& a, const ScreenVert& b) {
  const float dx = b.x - a.x, dy = b.y - a.y;
  return (dy > 0.0f) | ((dy == 0.0f) & (dx < 0.0f));
}

/// A triangle ready to be sampled: edge functions oriented so that the interior is on the
/// positive side of all three, the ownership bits, its inverse-depth plane, and its pixel
/// bounding box.
struct Triangle {
  ScreenVert v[3];  // oriented so that the interior is on the left of v0 -> v1 -> v2
  EdgeFn e[3];      // e[i]: edge v[i] -> v[(i + 1) % 3]
  bool own[3];
  float P, Q;          // inverse depth 1/z = v0.iz + P (px - v0.x) + Q (py - v0.y)
  int x0, x1, y0, y1;  // inclusive pixel bounds, clamped to the image; empty if x0 > x1
};

LAPREG_HD float Floor(float v) { return float(int(v) - (float(int(v)) > v)); }
LAPREG_HD float Ceil(float v) { return float(int(v) + (float(int(v)) < v)); }
LAPREG_HD float Min3(float a, float b, float c) {
  return a < b ? (a < c ? a : c) : (b < c ? b : c);
}
LAPREG_HD float Max3(float a, float b, float c) {
  return a > b ? (a > c ? a : c) : (b > c ? b : c);
}

/// Edges, ownership and bounds; returns false for triangles that cover no pixel centre of a
/// width x height image (outside, degenerate, or non-finite). No division: most triangles of a
/// small render cover no pixel, and those need no depth plane.
LAPREG_HD bool SetupEdges(const ScreenVert& a, const ScreenVert& b, const ScreenVert& c, int width,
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
  const EdgeFn ab = MakeEdge(a, b);
  const float area = ab.At(c.x, ab.Row(c.y));
  if (!(area > 0.0f || area < 0.0f)) return false;  // degenerate or NaN
  const bool ccw = area > 0.0f;
  t->v[0] = a;
  t->v[1] = {ccw ? b.x : c.x, ccw ? b.y : c.y, ccw ? b.iz : c.iz};
  t->v[2] = {ccw ? c.x : b.x, ccw ? c.y : b.y, ccw ? c.iz : b.iz};
  for (int i = 0; i < 3; ++i) {
    t->e[i] = MakeEdge(t->v[i], t->v[(i + 1) % 3]);
    t->own[i] = OwnsEdge(t->v[i], t->v[(i + 1) % 3]);
  }
  return true;
}

/// The plane through (x, y, 1/z) of the vertices; 1/z is affine in screen space, so this is
/// perspective-correct. Returns false for a degenerate plane.
LAPREG_HD bool SetupDepth(Triangle* t) {
  const ScreenVert* v = t->v;
  const float dx1 = v[1].x - v[0].x, dy1 = v[1].y - v[0].y, dz1 = v[1].iz - v[0].iz;
  const float dx2 = v[2].x - v[0].x, dy2 = v[2].y - v[0].y, dz2 = v[2].iz - v[0].iz;
  const float det = dx1 * dy2 - dx2 * dy1;
  if (!(det > 0.0f || det < 0.0f)) return false;
  t->P = (dz1 * dy2 - dz2 * dy1) / det;
  t->Q = (dx1 * dz2 - dx2 * dz1) / det;
  return true;
}

LAPREG_HD bool Setup(const ScreenVert& a, const ScreenVert& b, const ScreenVert& c, int width,
                     int height, Triangle* t) {
  return SetupEdges(a, b, c, width, height, t) && SetupDepth(t);
}

/// Coverage from the three edge values at a pixel: inside, or on an edge the triangle owns.
LAPREG_HD bool Covers(const Triangle& t, float w0, float w1, float w2) {
  // Bitwise throughout: coverage of a pixel-sized triangle is a coin toss for the branch
  // predictor.
  return ((w0 > 0.0f) | ((w0 == 0.0f) & t.own[0])) & ((w1 > 0.0f) | ((w1 == 0.0f) & t.own[1])) &
         ((w2 > 0.0f) | ((w2 == 0.0f) & t.own[2]));
}

LAPREG_HD float InverseDepth(const Triangle& t, float px, float py) {
  return t.v[0].iz + (t.P * (px - t.v[0].x) + t.Q * (py - t.v[0].y));
}

/// Coverage of pixel centre (px, py); on coverage *iz is the perspective-correct inverse depth.
LAPREG_HD bool Sample(const Triangle& t, float px, float py, float* iz) {
  if (!Covers(t, t.e[0].At(px, t.e[0].Row(py)), t.e[1].At(px, t.e[1].Row(py)),
              t.e[2].At(px, t.e[2].Row(py))))
    return false;
  *iz = InverseDepth(t, px, py);
  return *iz > 0.0f;
}

/// Camera-frame normal test: true when the triangle (a, b, c), wound counter-clockwise seen
/// from outside its surface, shows its back to a camera at the origin.
LAPREG_HD bool FacesAway(const CamVert& a, const CamVert& b, const CamVert& c) {
  const float ux = b.x - a.x, uy = b.y - a.y, uz = b.z - a.z;
  const float vx = c.x - a.x, vy = c.y - a.y, vz = c.z - a.z;
  const float nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
  return nx * a.x + ny * a.y + nz * a.z > 0.0f;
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
