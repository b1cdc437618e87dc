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

// The geometry up to the triangle setup is written once for T = float (CUDA, the references,
// clipped faces) and for T = a vector of floats (the CPU transforms vertices and sets up faces
// eight at a time): branch-free, in selects and bitwise masks, with the same operations in the
// same order either way, so every lane rounds as the scalar code does. Num<T> converts between
// T and its integers; the CPU's vector types specialise it.
template <class T>
struct Num;
template <>
struct Num<float> {
  using Int = int;
  LAPREG_HD static Int ToInt(float v) { return int(v); }
  LAPREG_HD static float ToFloat(Int i) { return float(i); }
};
template <class T>
using Mask = decltype(T{} < T{});  // bool, or a vector of all-ones / zero integers

template <class T>
LAPREG_HD T Splat(float v) {
  return T{} + v;
}

template <class T>
struct CamVertOf {  // camera frame, mm
  T x, y, z;
};
using CamVert = CamVertOf<float>;
template <class T>
struct ScreenVertOf {  // pixel coordinates and inverse depth 1/z (1/mm)
  T x, y, iz;
};
using ScreenVert = ScreenVertOf<float>;
struct Pinhole {  // intrinsics at the render resolution
  float fx, fy, cx, cy;
};

/// Camera-frame point of model point p under the row-major 3x4 matrix m = [R | t].
template <class T>
LAPREG_HD CamVertOf<T> Transform(const float* m, T px, T py, T pz) {
  return {m[0] * px + m[1] * py + m[2] * pz + m[3], m[4] * px + m[5] * py + m[6] * pz + m[7],
          m[8] * px + m[9] * py + m[10] * pz + m[11]};
}

template <class T>
LAPREG_HD ScreenVertOf<T> Project(const CamVertOf<T>& c, const Pinhole& k) {
  const T iz = Splat<T>(1.0f) / c.z;
  return {k.fx * c.x * iz + k.cx, k.fy * c.y * iz + k.cy, iz};
}

template <class T>
LAPREG_HD T Floor(T v) {  // for |v| < 2^31
  const T f = Num<T>::ToFloat(Num<T>::ToInt(v));
  return f > v ? f - Splat<T>(1.0f) : f;
}
template <class T>
LAPREG_HD T Ceil(T v) {
  const T f = Num<T>::ToFloat(Num<T>::ToInt(v));
  return f < v ? f + Splat<T>(1.0f) : f;
}
// Two selects each, which compile to minss / maxss (nested ternaries became branches, and
// whether a vertex is the leftmost is a coin toss). (A NaN may drop out of the result; the area
// test of SetupEdges still rejects such a triangle.)
template <class T>
LAPREG_HD T Min3(T a, T b, T c) {
  const T m = a < b ? a : b;
  return m < c ? m : c;
}
template <class T>
LAPREG_HD T Max3(T a, T b, T c) {
  const T m = a > b ? a : b;
  return m > c ? m : c;
}

/// (a < b) in a total order on screen points, used to canonicalise edges.
template <class T>
LAPREG_HD Mask<T> Before(const ScreenVertOf<T>& a, const ScreenVertOf<T>& b) {
  return (a.x < b.x) | ((a.x == b.x) & ((a.y < b.y) | ((a.y == b.y) & (a.iz < b.iz))));
}

/// Edge function E(p) = A (px - ox) + B (py - oy) of the directed edge p -> q, positive on its
/// left in a y-down image. (ox, oy) is the edge's canonical first end and (A, B) are negated for
/// the reverse direction, so the two triangles sharing an edge evaluate bit-identical, opposite
/// values at every pixel (rounding is symmetric under negation).
template <class T>
struct EdgeFnOf {
  T A, B, ox, oy;
  LAPREG_HD T Row(T py) const { return B * (py - oy); }
  LAPREG_HD T At(T px, T row) const { return A * (px - ox) + row; }
};
using EdgeFn = EdgeFnOf<float>;

template <class T>
LAPREG_HD EdgeFnOf<T> MakeEdge(const ScreenVertOf<T>& p, const ScreenVertOf<T>& q) {
  const Mask<T> swap = Before(q, p);
  const T ax = swap ? q.x : p.x, ay = swap ? q.y : p.y;
  const T bx = swap ? p.x : q.x, by = swap ? p.y : q.y;
  const T sign = swap ? Splat<T>(-1.0f) : Splat<T>(1.0f);
  return {sign * (ay - by), sign * (bx - ax), ax, ay};
}

/// Twice the signed area of screen triangle (a, b, c): positive when it runs counter-clockwise
/// in a y-down image. Its sign is the orientation in which the triangle's pixels are drawn, and
/// also tells whether it faces the camera. It does not depend on the vertices' 1/z: they order
/// the edge's ends only where those coincide, and then the area is zero either way.
template <class T>
LAPREG_HD T ScreenArea(const ScreenVertOf<T>& a, const ScreenVertOf<T>& b,
                       const ScreenVertOf<T>& c) {
  const EdgeFnOf<T> ab = MakeEdge(a, b);
  return ab.At(c.x, ab.Row(c.y));
}

/// Culling by `cull` (RasterMesh::face_cull) of a face in front of znear with screen area
/// `area`: +1 culls faces turned away from the camera, -1 (inward winding) those turned towards
/// it; an edge-on face is never culled.
template <class T>
LAPREG_HD Mask<T> CullsArea(T area, Mask<T> outward, Mask<T> inward) {
  const T zero = Splat<T>(0.0f);
  return (outward & (area > zero)) | (inward & (area < zero));
}

/// Tie rule for pixel centres exactly on the oriented edge a -> b (interior on its positive
/// side): exactly one of an edge and its reverse owns them.
template <class T>
LAPREG_HD Mask<T> OwnsEdge(const ScreenVertOf<T>& a, const ScreenVertOf<T>& b) {
  const T dx = b.x - a.x, dy = b.y - a.y, zero = Splat<T>(0.0f);
  return (dy > zero) | ((dy == zero) & (dx < zero));
}

/// A triangle ready to be sampled: edge functions oriented so that the interior is on the
/// positive side of all three, the ownership bits, its inverse-depth plane, and its pixel
/// bounding box.
template <class T>
struct TriangleOf {
  ScreenVertOf<T> v[3];  // oriented so that the interior is on the left of v0 -> v1 -> v2
  EdgeFnOf<T> e[3];      // e[i]: edge v[i] -> v[(i + 1) % 3]
  Mask<T> own[3];
  T P, Q;                               // inverse depth 1/z = v0.iz + P (px - v0.x) + Q (py - v0.y)
  typename Num<T>::Int x0, x1, y0, y1;  // inclusive pixel bounds, clamped to the image
};
using Triangle = TriangleOf<float>;

/// The first and last pixel centres, as whole floats, of [lo, hi] clamped to [0, last]; for an
/// interval that overlaps [0, last], first > last when it holds none. Clamped before the
/// conversions, which so stay in range (a NaN goes to a bound): for such an interval, the same
/// bounds as clamping after.
template <class T>
LAPREG_HD void CentreSpan(T lo, T hi, T last, T* first, T* final) {
  const T zero = Splat<T>(0.0f);
  auto clamp = [&](T v) {
    v = zero < v ? v : zero;
    return v < last ? v : last;
  };
  *first = Ceil(clamp(lo));
  *final = Floor(clamp(hi));
}

/// Edges, ownership and bounds; false (where it is false) for triangles that cover no pixel
/// centre of a width x height image (outside, degenerate, or non-finite), whose other fields
/// are then meaningless. No division: most triangles of a small render cover no pixel, and
/// those need no depth plane.
template <class T>
LAPREG_HD Mask<T> SetupEdges(const ScreenVertOf<T>& a, const ScreenVertOf<T>& b,
                             const ScreenVertOf<T>& c, int width, int height, TriangleOf<T>* t) {
  const T zero = Splat<T>(0.0f);
  const T x_last = Splat<T>(float(width - 1)), y_last = Splat<T>(float(height - 1));
  const T minx = Min3(a.x, b.x, c.x), maxx = Max3(a.x, b.x, c.x);
  const T miny = Min3(a.y, b.y, c.y), maxy = Max3(a.y, b.y, c.y);
  // A NaN that reaches the box fails these comparisons; the area test catches the others.
  Mask<T> ok = (maxx >= zero) & (maxy >= zero) & (minx <= x_last) & (miny <= y_last);
  T x0, x1, y0, y1;
  CentreSpan(minx, maxx, x_last, &x0, &x1);
  CentreSpan(miny, maxy, y_last, &y0, &y1);
  t->x0 = Num<T>::ToInt(x0), t->x1 = Num<T>::ToInt(x1);
  t->y0 = Num<T>::ToInt(y0), t->y1 = Num<T>::ToInt(y1);
  ok = ok & (t->x0 <= t->x1) & (t->y0 <= t->y1);
  const T area = ScreenArea(a, b, c);
  ok = ok & ((area > zero) | (area < zero));  // not degenerate, not NaN
  const Mask<T> ccw = area > zero;
  t->v[0] = a;
  t->v[1] = {ccw ? b.x : c.x, ccw ? b.y : c.y, ccw ? b.iz : c.iz};
  t->v[2] = {ccw ? c.x : b.x, ccw ? c.y : b.y, ccw ? c.iz : b.iz};
  for (int i = 0; i < 3; ++i) {
    t->e[i] = MakeEdge(t->v[i], t->v[(i + 1) % 3]);
    t->own[i] = OwnsEdge(t->v[i], t->v[(i + 1) % 3]);
  }
  return ok;
}

/// The plane through (x, y, 1/z) of the vertices; 1/z is affine in screen space, so this is
/// perspective-correct. False (where it is false) for a degenerate plane.
template <class T>
LAPREG_HD Mask<T> SetupDepth(TriangleOf<T>* t) {
  const ScreenVertOf<T>* v = t->v;
  const T dx1 = v[1].x - v[0].x, dy1 = v[1].y - v[0].y, dz1 = v[1].iz - v[0].iz;
  const T dx2 = v[2].x - v[0].x, dy2 = v[2].y - v[0].y, dz2 = v[2].iz - v[0].iz;
  const T det = dx1 * dy2 - dx2 * dy1;
  t->P = (dz1 * dy2 - dz2 * dy1) / det;
  t->Q = (dx1 * dz2 - dx2 * dz1) / det;
  const T zero = Splat<T>(0.0f);
  return (det > zero) | (det < zero);
}

LAPREG_HD bool Setup(const ScreenVert& a, const ScreenVert& b, const ScreenVert& c, int width,
                     int height, Triangle* t) {
  return SetupEdges(a, b, c, width, height, t) && SetupDepth(t);
}

/// Whether a pixel centre of edge value w lies on the edge's interior side: beyond it, or on it
/// when the triangle owns the edge. A NaN is on neither side. One comparison with a threshold
/// per edge (CoverThreshold: w > -denorm_min is w >= 0, w > 0 is itself), where the two
/// comparisons and a select of w >= 0 or w > 0 took three instructions; on vectors, with an
/// edge's threshold per lane made once per triangle. It needs denormals as IEEE has them (the
/// CPU rasteriser clears a caller's denormals-are-zero mode while it runs).
template <class T, class M>
LAPREG_HD T CoverThreshold(M own) {
  return own ? Splat<T>(-0x1p-149f) : Splat<T>(0.0f);
}
template <class T>
LAPREG_HD Mask<T> EdgeCoversAbove(T w, T threshold) {
  return w > threshold;
}
template <class T, class M>
LAPREG_HD M EdgeCovers(T w, M own) {
  return EdgeCoversAbove(w, CoverThreshold<T>(own));
}

/// Coverage from the three edge values at a pixel: inside, or on an edge the triangle owns.
LAPREG_HD bool Covers(const Triangle& t, float w0, float w1, float w2) {
  return EdgeCovers(w0, t.own[0]) & EdgeCovers(w1, t.own[1]) & EdgeCovers(w2, t.own[2]);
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

/// The inverse depths that make fragments, [1/zfar, 1/z_lo] (RasterSettings::Window): tested
/// on 1/z itself, so that no fragment needs a division (one per pixel tested had cost a tenth
/// of the CPU rasteriser's time); only the winners' depths are divided out.
struct DepthWindow {
  float iz_min, iz_max;
};
template <class T>
LAPREG_HD Mask<T> InWindow(T iz, const DepthWindow& w) {
  return (iz >= Splat<T>(w.iz_min)) & (iz <= Splat<T>(w.iz_max));
}

/// A fragment of t at pixel centre (px, py): covered, and its inverse depth *iz in the window.
LAPREG_HD bool FragmentAt(const Triangle& t, float px, float py, const DepthWindow& w, float* iz) {
  return Sample(t, px, py, iz) && InWindow(*iz, w);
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

/// Whether face (c[0], c[1], c[2]), in the camera frame, is culled: wholly in front of znear
/// (a face through it is never culled) and turned the way `cull` (RasterMesh::face_cull)
/// culls, by the sign of its screen area under camera k.
LAPREG_HD bool Culled(const CamVert c[3], int8_t cull, float znear, const Pinhole& k) {
  const bool front = c[0].z >= znear && c[1].z >= znear && c[2].z >= znear;
  if (!front || cull == 0) return false;
  return CullsArea(ScreenArea(Project(c[0], k), Project(c[1], k), Project(c[2], k)), cull > 0,
                   cull < 0);
}

/// A test of culling in the model frame, for a whole image at once, before any vertex is
/// projected (RasterMesh::face_planes): eye is the camera centre in the model frame; a face of
/// plane n.x = d (unit normal n towards the side its face_cull culls it from) is turned away
/// when n.eye - d < -margin. The caller makes margin at least kAwayCosine times the distance
/// from the eye to any vertex, so such a face's view cosine is below -kAwayCosine: it is turned
/// away beyond doubt, and Culled says so too but where float rounding flips the sign of a
/// tiny screen area (then the face is still culled: see RasterMesh). +inf disables the test
/// (never away), as do a face's zero plane and a NaN.
struct AwayTest {
  float eye[3];
  float margin;
};
inline constexpr float kAwayCosine = 0.01f;

template <class T>
LAPREG_HD Mask<T> TurnedAway(T nx, T ny, T nz, T d, const AwayTest& a) {
  return nx * a.eye[0] + ny * a.eye[1] + nz * a.eye[2] - d < Splat<T>(-a.margin);
}

/// Face (c[0], c[1], c[2]), in the camera frame, as the one or two triangles of its part beyond
/// znear (two where clipping leaves a quad), set up for a width x height image; returns how many
/// cover a pixel centre. None when the face is wholly behind znear.
LAPREG_HD int FaceTriangles(const CamVert c[3], float znear, const Pinhole& k, int width,
                            int height, Triangle tris[2]) {
  CamVert poly[4];
  const int np = ClipNear(c, znear, poly);  // the face itself when it is in front
  ScreenVert sp[4];
  for (int i = 0; i < np; ++i) sp[i] = Project(poly[i], k);
  int n = 0;
  for (int i = 1; i + 1 < np; ++i) n += Setup(sp[0], sp[i], sp[i + 1], width, height, &tris[n]);
  return n;
}

/// The depth order of fragments: the larger biased inverse depth 1/z (1 + bias/z) is nearer.
/// The bias (mm, >= 0; the face's priority times the coincidence tolerance) moves a face
/// towards the camera by bias mm to first order (1/(z - bias) = 1/z (1 + bias/z + ...)): where
/// two parts share a surface, the higher priority owns the pixel. Zero bias leaves 1/z as it is.
template <class T, class B>
LAPREG_HD T BiasedInverseDepth(T iz, B bias) {
  return iz * (1.0f + bias * iz);
}

/// Sort key of a fragment of biased inverse depth `biased` (> 0): nearer first, then lower face
/// index, so the winner does not depend on the order in which faces are drawn (threads,
/// atomics). Positive floats order like their bit patterns; the complement puts the larger
/// (nearer) first.
LAPREG_HD uint64_t FragmentKey(float biased, int face) {
  union {
    float f;
    uint32_t u;
  } bits;
  bits.f = biased;
  return (uint64_t(~bits.u) << 32) | uint32_t(face);
}
inline constexpr uint64_t kEmptyKey = ~uint64_t{0};

}  // namespace raster
}  // namespace lapreg
