// The parts of the CPU rasteriser that its two translation units share. rasterizer.cc compiles
// its code paths (AVX-512, AVX2, plain) as clones of one function by target attribute, eight
// lanes at a time; rasterizer_wide.cc is compiled for x86-64-v4 as a whole and runs the AVX-512
// path's stages on vertices and faces sixteen lanes at a time (large faces two rows a chunk).
// (Sixteen lanes do not pay in the clones: raster_geometry.h's helpers are compiled there for the
// baseline instruction set, and GCC splits their sixteen-lane comparisons into scalar ones.)
//
// Internal to the rasteriser. The structs are plain data, passed between the two files; the
// functions are always inlined and have internal linkage (the unnamed namespace), so that each
// file, and each clone in it, compiles its own copy for its own instruction set and the linker
// never shares one between them.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <utility>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include "lapreg/render/raster_geometry.h"
#include "lapreg/render/rasterizer.h"
#include "lapreg/util/lanes.h"
#include "lapreg/util/vector_memory.h"

// The x86-64 code paths by target attribute, and rasterizer_wide.cc for the AVX-512 one
// (CMakeLists.txt builds it under the same condition).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(LAPREG_NO_SIMD_CLONES)
#define LAPREG_RASTER_CLONES 1
#endif

// raster_geometry.h's setup on vectors of faces: their conversions to and from integers.
namespace lapreg::raster {
template <>
struct Num<lanes::Floats> {
  using Int = lanes::Ints;
  LAPREG_LANES_INLINE static Int ToInt(lanes::Floats v) { return __builtin_convertvector(v, Int); }
  LAPREG_LANES_INLINE static lanes::Floats ToFloat(Int i) {
    return __builtin_convertvector(i, lanes::Floats);
  }
};
template <>
struct Num<lanes::Floats16> {
  using Int = lanes::Ints16;
  LAPREG_LANES_INLINE static Int ToInt(lanes::Floats16 v) {
    return __builtin_convertvector(v, Int);
  }
  LAPREG_LANES_INLINE static lanes::Floats16 ToFloat(Int i) {
    return __builtin_convertvector(i, lanes::Floats16);
  }
};
}  // namespace lapreg::raster

namespace lapreg {

// The widest vectors, in lanes: the slack that per-face scratch needs beyond its last face.
constexpr int kMaxLanes = 16;

// Per-image pixel buffers of the scratch, H*W plus one tile: the last tile of the last row
// reaches past the image.
struct PixelBuffers {
  float* best;  // raster::BiasedInverseDepth of the winning fragment; 0 = none yet
  float* iz;    // its inverse depth
  int32_t* face;
  int width;
};

// Inclusive pixel bounds; empty (x1 < x0) until something is added.
struct Box {
  int x0 = std::numeric_limits<int>::max(), x1 = -1, y0 = std::numeric_limits<int>::max(), y1 = -1;
  void Add(int ax0, int ax1, int ay0, int ay1) {
    x0 = std::min(x0, ax0), x1 = std::max(x1, ax1), y0 = std::min(y0, ay0), y1 = std::max(y1, ay1);
  }
  bool empty() const { return x1 < x0; }
};

// Small faces, a face a lane: at 128 px most faces' boxes hold at most a handful of pixel
// centres, so drawing them row by row (DrawTriangle below) tests eight pixels for
// every one or two a row covers, and its loops' exits are a coin toss. Here lane l walks the
// pixel centres of its own box, one a step, for as many steps as the largest box of the group
// holds; each test is raster::Sample's, in the same operations and order. The lanes'
// fragments are packed into a list, then resolved one by one against the buffers by
// FragmentKey's order.
constexpr int kWindowArea = 16;  // boxes of up to this many pixel centres take this path

// The fragments of a group of kWidth small faces.
template <int kWidth>
struct FragmentListOf {
  static constexpr int kCapacity = kWidth * kWindowArea + kWidth;  // one vector of slack
  int32_t pixel[kCapacity];
  uint32_t biased[kCapacity];  // the bits of the floats
  uint32_t iz[kCapacity];
  int32_t face[kCapacity];
};
using FragmentList = FragmentListOf<lanes::kLanes>;

// What the face loop does with a face; also the index of the list it goes to. Culled faces
// have lists only where the mesh has caps: they may be seen through its holes.
enum FaceClass : uint8_t {
  kSmall = 0,
  kLarge = 1,
  kClip = 2,
  kCulledSmall = 3,
  kCulledLarge = 4,
  kSkip = 5
};
constexpr int kNumLists = 5;

// One image: its inputs, scratch and outputs.
struct ImageJob {
  const RasterMesh* mesh;
  const float* m;  // [12] row-major [R | t], cam_from_model
  raster::Pinhole camera;
  raster::AwayTest away_test;
  raster::DepthWindow window;  // the settings' Window(), made once per image
  const RasterSettings* settings;
  float* vertices;  // [V, 6] scratch: camera x, y, z and screen x, y, 1/z
  PixelBuffers buffers;
  int32_t* candidates;      // [F + kMaxLanes] scratch, see SelectFaces
  int32_t* away;            // [F + kMaxLanes] scratch
  uint8_t* face_class;      // [F] scratch, see ClassifyFaces
  int32_t* face_list;       // [kNumLists * (F + kMaxLanes)] scratch
  FragmentList* fragments;  // scratch of DrawSmallFaces
  // Only where the mesh has caps (DrawThroughHoles):
  PixelBuffers holes;    // the culled faces' fragments
  uint8_t* hole;         // [H, W] plus one tile, scratch, all zero between images
  int32_t* pix_to_face;  // [H, W] output, or null
  float* zbuf;           // [H, W] output, or null
};

// DrawSmallList below, sixteen faces at a time (rasterizer_wide.cc). Only for CPUs with
// AVX-512 (x86-64-v4); defined only where LAPREG_RASTER_CLONES is.
void DrawSmallFacesWide(const ImageJob& job, const int32_t* faces, int n, const Box& box,
                        const PixelBuffers& buf);
// TransformVertices below, sixteen vertices at a time; the same conditions.
void TransformVerticesWide(const ImageJob& job);
// SelectFaces below, sixteen faces at a time; the same conditions.
int SelectFacesWide(const ImageJob& job, int* num_away);
// DrawLargeList below, sixteen faces set up at a time and two rows a chunk; the same conditions.
void DrawLargeFacesWide(const ImageJob& job, const int32_t* faces, int n, const Box& box,
                        const PixelBuffers& buf);
// ClassifyFaces below into ClassLists, sixteen faces at a time; the same conditions.
void ClassifyFacesWide(const ImageJob& job, const int32_t* faces, int n, bool away,
                       const Box& within, int32_t* const* list, int* count, int num_lists);

namespace {

using namespace lanes;

template <class V, class At, size_t... kLane>
LAPREG_LANES_INLINE V GatherLanes(At at, std::index_sequence<kLane...>) {
  return V{at(int(kLane))...};
}
// The vector of at(0), at(1), ..., built in registers: through a stack array, the vector load
// would wait for the stores before it (a store cannot forward to a wider load).
template <class V = Floats, class At>
LAPREG_LANES_INLINE V Gather(At at) {
  return GatherLanes<V>(at, std::make_index_sequence<sizeof(V) / sizeof(float)>());
}
// 0, 1, 2, ... in the lanes of I.
template <class I>
LAPREG_LANES_INLINE I LaneIndices() {
  return Gather<I>([](int l) { return l; });
}

// Attributes 2-5 (camera z, screen x, y, 1/z) of vertices, a vertex a lane.
template <class F>
struct VertexLanesOf {
  F z, x, y, iz;
};
using VertexLanes = VertexLanesOf<Floats>;

// Those of the eight vertices at v[0..7] (rows of TransformVertices' buffer): eight loads of a
// row each and a transpose in shuffles, where gathering the attributes one by one took four
// times the instructions.
LAPREG_LANES_INLINE VertexLanes LoadVertexLanes(const float* const v[kLanes]) {
  Floats a[4];  // vertex l's attributes in lanes 0-3, vertex l + 4's in lanes 4-7
  for (int l = 0; l < 4; ++l)
    a[l] = Shuffle(LoadVector<Floats>(v[l]), LoadVector<Floats>(v[l + 4]),
                   Ints{2, 3, 4, 5, 10, 11, 12, 13});
  const Ints lo = {0, 8, 1, 9, 4, 12, 5, 13}, hi = {2, 10, 3, 11, 6, 14, 7, 15};
  const Floats t0 = Shuffle(a[0], a[1], lo), t1 = Shuffle(a[0], a[1], hi);
  const Floats t2 = Shuffle(a[2], a[3], lo), t3 = Shuffle(a[2], a[3], hi);
  const Ints even = {0, 1, 8, 9, 4, 5, 12, 13}, odd = {2, 3, 10, 11, 6, 7, 14, 15};
  return {Shuffle(t0, t2, even), Shuffle(t0, t2, odd), Shuffle(t1, t3, even), Shuffle(t1, t3, odd)};
}

// Lane l's face, as many lanes as F has: faces[l] for l < lanes (lanes >= 1), the lanes
// beyond repeating the last (faces has kMaxLanes of slack). Sixteen lanes clamp them in one
// vector, stored in `store`: a lane at a time, the clamps had cost the sixteen-lane stages
// 2-5 % of the Fragments' time. Eight lanes clamp a lane at a time (the vector measured no
// faster there).
template <class F>
LAPREG_LANES_INLINE auto FaceOf(const int32_t* faces, int lanes,
                                int32_t store[sizeof(F) / sizeof(float)]) {
  using I = raster::Mask<F>;
  if constexpr (sizeof(F) == 64) {
    StoreVector(store, LaneIndices<I>() < lanes ? LoadVector<I>(faces) : I{} + faces[lanes - 1]);
    return [store](int l) { return store[l]; };
  } else {
    return [faces, lanes](int l) { return faces[std::min(l, lanes - 1)]; };
  }
}

// The vertices of the faces of F's lanes (face(l): lane l's), vertex k's in v[k]; sixteen
// lanes as two halves of eight.
template <class F, class Face>
LAPREG_LANES_INLINE void LoadFaceVertices(const ImageJob& job, Face face, VertexLanesOf<F> v[3]) {
  const int32_t* fi = job.mesh->faces.data();
  constexpr int kHalves = sizeof(F) / sizeof(Floats);
  for (int k = 0; k < 3; ++k) {
    VertexLanes half[kHalves];
    for (int h = 0; h < kHalves; ++h) {
      const float* rows[kLanes];
      for (int l = 0; l < kLanes; ++l)
        rows[l] = job.vertices + 6 * fi[3 * face(h * kLanes + l) + k];
      half[h] = LoadVertexLanes(rows);
    }
    if constexpr (kHalves == 1) {
      v[k] = half[0];
    } else {
      v[k] = {Joined(half[0].z, half[1].z), Joined(half[0].x, half[1].x),
              Joined(half[0].y, half[1].y), Joined(half[0].iz, half[1].iz)};
    }
  }
}

// A float's bits in and out of memory (memcpy: no aliasing of float and integer pointers).
LAPREG_LANES_INLINE uint32_t BitsAt(const float* p) {
  uint32_t u;
  std::memcpy(&u, p, sizeof u);
  return u;
}
LAPREG_LANES_INLINE void SetBitsAt(float* p, uint32_t u) { std::memcpy(p, &u, sizeof u); }
LAPREG_LANES_INLINE float FromBits(uint32_t u) {
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

// A fragment (the bits of its biased inverse depth and of its inverse depth, its face) into
// pixel p of `buf` where it precedes the pixel's by raster::FragmentKey, and without a branch:
// whether a fragment wins is a coin toss (of patient 4's small faces' fragments, 75 % win,
// and a branch on it cost 1.5 times as much).
LAPREG_LANES_INLINE void KeepFirst(const PixelBuffers& buf, int32_t p, uint32_t biased,
                                   uint32_t face, uint32_t iz) {
  const uint32_t old = BitsAt(buf.best + p), old_face = uint32_t(buf.face[p]);
  const uint64_t key = raster::FragmentKey(FromBits(biased), int(face));
  const uint64_t old_key = raster::FragmentKey(FromBits(old), int(old_face));
#if defined(__AVX512F__)
  // Stores under a mask register: neither the old inverse depth nor the selects are needed.
  const __mmask8 win = key < old_key;
  _mm_mask_storeu_epi32(buf.best + p, win, _mm_cvtsi32_si128(int(biased)));
  _mm_mask_storeu_epi32(buf.face + p, win, _mm_cvtsi32_si128(int(face)));
  _mm_mask_storeu_epi32(buf.iz + p, win, _mm_cvtsi32_si128(int(iz)));
#else
  const uint32_t win = -uint32_t(key < old_key);  // all ones or zero
  SetBitsAt(buf.best + p, (biased & win) | (old & ~win));
  buf.face[p] = int32_t((face & win) | (old_face & ~win));
  SetBitsAt(buf.iz + p, (iz & win) | (BitsAt(buf.iz + p) & ~win));
#endif
}

// The lanes of `keep` (all ones or zero) moved to the front of a vector, in order, and how
// many they are: PackOrder's shuffle on eight lanes, AVX-512's compression on sixteen.
template <class I>
struct LanePacker;
template <>
struct LanePacker<Ints> {
  int count;
  Ints order;
  LAPREG_LANES_INLINE explicit LanePacker(Ints keep) : order(PackOrder(keep, &count)) {}
  template <class V>
  LAPREG_LANES_INLINE V operator()(V v) const {
    return Shuffle(v, order);
  }
};
#if defined(__AVX512F__) && defined(__AVX512DQ__)
template <>
struct LanePacker<Ints16> {
  int count;
  __mmask16 mask;
  LAPREG_LANES_INLINE explicit LanePacker(Ints16 keep) : mask(__mmask16(LaneBits(keep))) {
    count = __builtin_popcount(mask);
  }
  template <class V>
  LAPREG_LANES_INLINE V operator()(V v) const {
    return V(_mm512_maskz_compress_epi32(mask, __m512i(v)));
  }
};
#endif

// Lanes `todo` of t, whose boxes the classification has bounded to kWindowArea pixel centres
// (checked again here: a larger box would overrun the fragment list).
template <class F, class I = raster::Mask<F>>
LAPREG_LANES_INLINE void DrawSmallFaces(const raster::TriangleOf<F>& t, I todo, F bias, I face,
                                        raster::DepthWindow window, const PixelBuffers& buf,
                                        FragmentListOf<sizeof(F) / sizeof(float)>* frags) {
  const I one = I{} + 1;
  // The other lanes' bounds are meaningless; zero, they cannot overflow below.
  const I x0i = todo & t.x0, x1i = todo & t.x1, y0i = todo & t.y0, y1i = todo & t.y1;
  const I w = x1i - x0i + one, area = w * (y1i - y0i + one);
  todo &= area <= kWindowArea;
  // The largest box of the lanes to draw.
  const int steps = AcrossLanes(todo & area, [](auto a, auto b) { return a > b ? a : b; });
  const F zero = {};
  const F x0 = __builtin_convertvector(x0i, F);
  const F y0 = __builtin_convertvector(y0i, F);
  const F wf = __builtin_convertvector(w, F);
  const I row_skip = buf.width - w;
  F above[3];  // raster::CoverThreshold of each lane's edges
  for (int k = 0; k < 3; ++k) above[k] = raster::CoverThreshold<F>(t.own[k]);
  F dx = zero, dy = zero;
  I pixel = y0i * buf.width + x0i;
  int n = 0;
  for (int step = 0; step < steps; ++step) {
    const F px = x0 + dx, py = y0 + dy;
    F e[3];
    for (int k = 0; k < 3; ++k) e[k] = t.e[k].At(px, t.e[k].Row(py));  // raster::EdgeFn::At
    const I cover = raster::EdgeCoversAbove(e[0], above[0]) &
                    raster::EdgeCoversAbove(e[1], above[1]) &
                    raster::EdgeCoversAbove(e[2], above[2]);  // raster::Covers
    const F iz =
        t.v[0].iz + (t.P * (px - t.v[0].x) + t.Q * (py - t.v[0].y));  // raster::InverseDepth
    const F biased = raster::BiasedInverseDepth(iz, bias);
    const I keep = todo & (step < area) & cover & raster::InWindow(iz, window);
    // Pack the kept lanes to the front and append them.
    const LanePacker<I> pack(keep);
    StoreVector(frags->pixel + n, pack(pixel));
    StoreVector(frags->biased + n, pack(biased));
    StoreVector(frags->iz + n, pack(iz));
    StoreVector(frags->face + n, pack(face));
    n += pack.count;
    // The next pixel centre of each box, row by row.
    dx += 1.0f;
    const I wrap = dx == wf;
    dx = wrap ? zero : dx;
    dy = wrap ? dy + 1.0f : dy;
    pixel += one + (wrap & row_skip);
  }
  const PixelBuffers out = buf;  // a copy, so that the stores below cannot be taken to change it
  for (int i = 0; i < n; ++i)
    KeepFirst(out, frags->pixel[i], frags->biased[i], uint32_t(frags->face[i]), frags->iz[i]);
}

LAPREG_LANES_INLINE float FaceBias(const ImageJob& job, int f) {
  return job.settings->coincident_tolerance_mm * float(job.mesh->face_priority[f]);
}

// faces[0..lanes) set up together, a face a lane of F (raster_geometry.h's functions on
// vectors, the scalar code's results in every lane); false in the lanes past the end and in
// those whose box misses `box`.
template <class F>
LAPREG_LANES_INLINE raster::Mask<F> SetUpFaces(const ImageJob& job, const int32_t* faces, int lanes,
                                               const Box& box, raster::TriangleOf<F>* t) {
  using I = raster::Mask<F>;
  const RasterSettings& s = *job.settings;
  int32_t store[sizeof(F) / sizeof(float)];
  VertexLanesOf<F> a[3];
  LoadFaceVertices<F>(job, FaceOf<F>(faces, lanes, store), a);
  raster::ScreenVertOf<F> v[3];
  for (int k = 0; k < 3; ++k) v[k] = {a[k].x, a[k].y, a[k].iz};
  const I ok = raster::SetupEdges(v[0], v[1], v[2], s.width, s.height, t) & raster::SetupDepth(t) &
               (LaneIndices<I>() < lanes);
  return ok & (t->x0 <= box.x1) & (t->x1 >= box.x0) & (t->y0 <= box.y1) & (t->y1 >= box.y0);
}

// The eight pixels of a row at p, and (sixteen lanes) the eight at p + second in the upper
// half: the same row again where second is 0. Stored upper half first, so that where both are
// the same row, the lower half's pixels are the ones kept.
template <class V, class T>
LAPREG_LANES_INLINE V LoadRows(const T* p, size_t second) {
  if constexpr (sizeof(V) == sizeof(Floats)) {
    return LoadVector<V>(p);
  } else {
    using Half = decltype(LowHalf(V{}));
    return Joined(LoadVector<Half>(p), LoadVector<Half>(p + second));
  }
}
template <class V, class T>
LAPREG_LANES_INLINE void StoreRows(T* p, size_t second, V v) {
  if constexpr (sizeof(V) == sizeof(Floats)) {
    StoreVector(p, v);
  } else {
    StoreVector(p + second, HighHalf(v));
    StoreVector(p, LowHalf(v));
  }
}

// Large faces, clipped ones and caps: every pixel centre of the bounding box gets the exact test
// of raster_geometry.h, eight consecutive pixels of a row at a time (in F's lanes: one row, or
// two rows in sixteen), with the same operations in the same order as the scalar functions: the
// result is bit-identical to raster::Sample, and shared edges keep their no-gap, no-overlap
// guarantee. Branch-free within a row: whether a pixel near an edge is covered is a coin toss
// for the branch predictor. Each chunk's fragments go to keep(pixel, second, in, biased, iz):
// the chunk's first pixel (in images `width` wide) and the offset of its second row's (as
// LoadRows), the lanes that hold a fragment, their biased and their plain inverse depths
// (KeepNearest, MarkHoles). The window by value: through a reference, the compiler took keep's
// stores to change it, and read it again at every chunk.
template <class F, class Keep>
LAPREG_LANES_INLINE void DrawTriangle(const raster::Triangle& t, raster::DepthWindow window,
                                      float bias, int width, const Keep& keep) {
  using I = raster::Mask<F>;
  constexpr int kRows = sizeof(F) / sizeof(Floats);  // rows a chunk
  // In an image narrower than a chunk, a row's chunk would reach into its second row's pixels.
  if constexpr (kRows > 1)
    if (width < kLanes) return DrawTriangle<Floats>(t, window, bias, width, keep);
  const I lane_row = LaneIndices<I>() / kLanes;
  const F lane = __builtin_convertvector(LaneIndices<I>() % kLanes, F);  // its column
  F above[3];  // raster::CoverThreshold of each edge
  for (int k = 0; k < 3; ++k) above[k] = F{} + raster::CoverThreshold<float>(t.own[k]);
  const float x_last = float(t.x1);
  // The terms of the edge functions and of the inverse depth that depend on the column alone,
  // for a chunk of eight columns from xs: the products of raster::EdgeFn::At and
  // raster::InverseDepth, to which each row adds its own term.
  struct Columns {
    F e[3], iz;
    I inside;  // columns up to x1
  };
  auto columns = [&](int xs) {
    const F px = float(xs) + lane;
    Columns c;
    for (int k = 0; k < 3; ++k) c.e[k] = t.e[k].A * (px - t.e[k].ox);
    c.iz = t.P * (px - t.v[0].x);
    c.inside = px <= x_last;
    return c;
  };
  // One chunk of the rows, with their terms of the edge functions and the inverse depth.
  auto chunk = [&](const Columns& c, const F row[3], F q_row, I rows_in, size_t pixel,
                   size_t second) {
    const F w0 = c.e[0] + row[0], w1 = c.e[1] + row[1], w2 = c.e[2] + row[2];
    const I cover = c.inside & rows_in & raster::EdgeCoversAbove(w0, above[0]) &
                    raster::EdgeCoversAbove(w1, above[1]) & raster::EdgeCoversAbove(w2, above[2]);
    const F iz = t.v[0].iz + (c.iz + q_row);  // raster::InverseDepth
    // raster::FragmentAt's test: as the window's least inverse depth is positive, it also makes
    // raster::Sample's test of a positive one (a NaN fails it too).
    keep(pixel, second, cover & raster::InWindow(iz, window), raster::BiasedInverseDepth(iz, bias),
         iz);
  };
  const int num_chunks = (t.x1 - t.x0) / kLanes + 1;
  // The edges on vectors, for the rows' terms of the chunk's lanes (the same products).
  raster::EdgeFnOf<F> edge[3];
  for (int k = 0; k < 3; ++k)
    edge[k] = {F{} + t.e[k].A, F{} + t.e[k].B, F{} + t.e[k].ox, F{} + t.e[k].oy};
  const F row_of_lane = __builtin_convertvector(lane_row, F);
  // column(j): the column terms of chunk j.
  auto rows = [&](const auto& column) {
    for (int y = t.y0; y <= t.y1; y += kRows) {
      const F py = float(y) + row_of_lane;
      const F row[3] = {edge[0].Row(py), edge[1].Row(py), edge[2].Row(py)};
      const F q_row = t.Q * (py - t.v[0].y);
      // Past the last row, the chunk's second row is its first again, with no fragments.
      const I rows_in = y + lane_row <= t.y1;
      const size_t second = y + kRows - 1 <= t.y1 ? size_t(width) : 0;
      const size_t base = size_t(y) * width + t.x0;
      for (int j = 0; j < num_chunks; ++j)
        chunk(column(j), row, q_row, rows_in, base + j * kLanes, second);
    }
  };
  // The column terms once for all rows, where they fit in a small table (faces up to 128 px
  // wide); else chunk by chunk.
  constexpr int kMaxChunks = 16;
  if (num_chunks <= kMaxChunks) {
    Columns table[kMaxChunks];
    for (int j = 0; j < num_chunks; ++j) table[j] = columns(t.x0 + j * kLanes);
    rows([&](int j) -> const Columns& { return table[j]; });
  } else {
    rows([&](int j) { return columns(t.x0 + j * kLanes); });
  }
}

// DrawTriangle's fragments of `face` into `buf`: the winner of a pixel is the fragment of
// largest biased inverse depth, then of lowest face (raster::FragmentKey's order), whatever the
// order in which faces are drawn.
struct KeepNearest {
  // Copies, so that the stores below cannot be taken to change them.
  float* best;
  float* inverse_depth;
  int32_t* faces;
  int32_t face;
  KeepNearest(const PixelBuffers& buf, int32_t face)
      : best(buf.best), inverse_depth(buf.iz), faces(buf.face), face(face) {}
  template <class I, class F>
  LAPREG_LANES_INLINE void operator()(size_t pixel, size_t second, I in, F biased, F iz) const {
    const F old = LoadRows<F>(best + pixel, second);
    const I old_face = LoadRows<I>(faces + pixel, second);
    const I win = in & ((biased > old) | ((biased == old) & (face < old_face)));
    StoreRows(best + pixel, second, win ? biased : old);
    StoreRows(inverse_depth + pixel, second, win ? iz : LoadRows<F>(inverse_depth + pixel, second));
    StoreRows(faces + pixel, second, win ? I{} + face : old_face);
  }
};

// fn(group, lanes, t, ok) for each group of faces[0..n), as many as F has lanes: the group's
// first face and its number of faces, and their SetUpFaces.
template <class F, class Fn>
LAPREG_LANES_INLINE void ForEachGroup(const ImageJob& job, const int32_t* faces, int n,
                                      const Box& box, const Fn& fn) {
  constexpr int kWidth = sizeof(F) / sizeof(float);
  for (int i0 = 0; i0 < n; i0 += kWidth) {
    const int lanes = std::min(kWidth, n - i0);
    raster::TriangleOf<F> t;
    const raster::Mask<F> ok = SetUpFaces(job, faces + i0, lanes, box, &t);
    fn(faces + i0, lanes, t, ok);
  }
}

// The large faces faces[0..n) whose boxes meet `box`, into `buf`: set up as many at a time as F
// has lanes, then drawn one by one, F's rows a chunk.
template <class F>
LAPREG_LANES_INLINE void DrawLargeList(const ImageJob& job, const int32_t* faces, int n,
                                       const Box& box, const PixelBuffers& buf) {
  ForEachGroup<F>(
      job, faces, n, box,
      [&](const int32_t* group, int lanes, const raster::TriangleOf<F>& tf, raster::Mask<F> ok) {
        for (int l = 0; l < lanes; ++l) {
          if (!ok[l]) continue;
          raster::Triangle t;
          for (int k = 0; k < 3; ++k) {
            t.v[k] = {tf.v[k].x[l], tf.v[k].y[l], tf.v[k].iz[l]};
            t.e[k] = {tf.e[k].A[l], tf.e[k].B[l], tf.e[k].ox[l], tf.e[k].oy[l]};
            t.own[k] = tf.own[k][l] != 0;
          }
          t.P = tf.P[l], t.Q = tf.Q[l];
          t.x0 = tf.x0[l], t.x1 = tf.x1[l], t.y0 = tf.y0[l], t.y1 = tf.y1[l];
          DrawTriangle<F>(t, job.window, FaceBias(job, group[l]), buf.width,
                          KeepNearest(buf, group[l]));
        }
      });
}

// The small faces faces[0..n) whose boxes meet `box`, into `buf`, as many at a time as F has
// lanes.
template <class F>
LAPREG_LANES_INLINE void DrawSmallList(const ImageJob& job, const int32_t* faces, int n,
                                       const Box& box, const PixelBuffers& buf,
                                       FragmentListOf<sizeof(F) / sizeof(float)>* frags) {
  ForEachGroup<F>(
      job, faces, n, box,
      [&](const int32_t* group, int lanes, const raster::TriangleOf<F>& t, raster::Mask<F> ok) {
        auto face = [&](int l) { return group[std::min(l, lanes - 1)]; };
        DrawSmallFaces(t, ok, Gather<F>([&](int l) { return FaceBias(job, face(l)); }),
                       Gather<raster::Mask<F>>(face), job.window, buf, frags);
      });
}

// Per vertex once, as many at a time as F has lanes: camera coordinates and projection. In
// sixteen lanes, the model's rows and TransformVertices' rows are moved between memory and the
// vectors by whole vectors and permutations; in eight, a float at a time (through
// permutations it made no difference there).
template <class F>
LAPREG_LANES_INLINE void TransformVertices(const ImageJob& job) {
  constexpr int kWidth = sizeof(F) / sizeof(float);
  const int nv = job.mesh->num_vertices();
  const float* mv = job.mesh->vertices.data();
  int i0 = 0;
  if constexpr (kWidth == 16) {
    using I = Ints16;
    typedef int64_t Pairs __attribute__((vector_size(64)));  // eight pairs of floats
    // Model x, y, z of sixteen vertices from their 48 floats in a, b, c: coordinate j of lane l
    // is float 3 l + j, taken from a and b, then from c for the lanes beyond b.
    auto coordinate = [](F a, F b, F c, int j) {
      const I l = LaneIndices<I>(), from = 3 * l + j;
      const F ab = Shuffle(a, b, from & 31);
      return Shuffle(ab, c, from < 32 ? l : (from - 32) + 16);
    };
    // Lanes 0-7 (half 0) or 8-15 (half 1) of p and q, as pairs (p_l, q_l).
    auto pairs = [](F p, F q, int half) {
      const I l = LaneIndices<I>();
      return Pairs(Shuffle(p, q, (l >> 1) + 8 * half + ((l & 1) << 4)));
    };
    for (; i0 + kWidth <= nv; i0 += kWidth) {
      const float* in = mv + 3 * i0;
      const F a = LoadVector<F>(in), b = LoadVector<F>(in + 16), c = LoadVector<F>(in + 32);
      const raster::CamVertOf<F> cam = raster::Transform(
          job.m, coordinate(a, b, c, 0), coordinate(a, b, c, 1), coordinate(a, b, c, 2));
      const raster::ScreenVertOf<F> p = raster::Project(cam, job.camera);
      float* out = job.vertices + 6 * i0;
      for (int half = 0; half < 2; ++half) {
        // Vertex v's row is the pairs (x, y), (z, sx), (sy, iz): pair 3 v + k of the output.
        const Pairs xy = pairs(cam.x, cam.y, half), zx = pairs(cam.z, p.x, half),
                    yi = pairs(p.y, p.iz, half);
        for (int q = 0; q < 3; ++q) {
          // Output pair 8 q + m is vertex (8 q + m) / 3's pair (8 q + m) % 3.
          const Pairs m = {0, 1, 2, 3, 4, 5, 6, 7};
          const Pairs pair = 8 * q + m, v = pair / 3, k = pair % 3;
          const Pairs first = Shuffle(xy, zx, v + ((k == 1) & 8));
          StoreVector(out + 48 * half + 16 * q, Shuffle(first, yi, k == 2 ? v + 8 : m));
        }
      }
    }
  }
  for (; i0 < nv; i0 += kWidth) {
    auto model = [&](int j) {  // model x, y or z by lane
      return Gather<F>([&](int l) { return mv[3 * std::min(i0 + l, nv - 1) + j]; });
    };
    const raster::CamVertOf<F> c = raster::Transform(job.m, model(0), model(1), model(2));
    const raster::ScreenVertOf<F> p = raster::Project(c, job.camera);
    for (int l = 0; l < kWidth && i0 + l < nv; ++l) {
      float* o = job.vertices + 6 * (i0 + l);
      o[0] = c.x[l], o[1] = c.y[l], o[2] = c.z[l], o[3] = p.x[l], o[4] = p.y[l], o[5] = p.iz[l];
    }
  }
}

// The faces not turned away by the image's AwayTest into job.candidates, in order, the others
// into job.away; returns the number of candidates. As many faces a step as F has lanes, from
// the planes alone: most back faces are rejected here before their vertices are read.
template <class F>
LAPREG_LANES_INLINE int SelectFaces(const ImageJob& job, int* num_away) {
  using I = raster::Mask<F>;
  constexpr int kWidth = sizeof(F) / sizeof(float);
  const RasterMesh& mesh = *job.mesh;
  const int nf = mesh.num_faces(), stride = mesh.plane_stride();
  const float* plane = mesh.face_planes.data();
  const I lane = LaneIndices<I>();
  int num_candidates = 0;
  *num_away = 0;
  for (int f0 = 0; f0 < nf; f0 += kWidth) {
    const I face = f0 + lane, in = face < nf;
    I away = {};
    if (stride >= nf)  // else the mesh has no planes (AwayTestFor disables the test)
      away = raster::TurnedAway(LoadVector<F>(plane + f0), LoadVector<F>(plane + stride + f0),
                                LoadVector<F>(plane + 2 * stride + f0),
                                LoadVector<F>(plane + 3 * stride + f0), job.away_test);
    const LanePacker<I> candidate(in & ~away), turned(in & away);
    StoreVector(job.candidates + num_candidates, candidate(face));
    num_candidates += candidate.count;
    StoreVector(job.away + *num_away, turned(face));
    *num_away += turned.count;
  }
  return num_candidates;
}

// The classes of ClassifyFaces' faces[i0..n) in the lanes of cls, as bytes into face_class
// (for rasterizer.cc's sorting pass)...
struct ClassBytes {
  uint8_t* face_class;
  template <class I>
  LAPREG_LANES_INLINE void operator()(int i0, int n, I cls) const {
    for (int l = 0; l < int(sizeof(I) / sizeof(int32_t)) && i0 + l < n; ++l)
      face_class[i0 + l] = uint8_t(cls[l]);
  }
};
// ... or the faces appended by class straight to the first num_lists lists (each with
// kMaxLanes of slack), packed: in sixteen lanes, AVX-512's compression makes that cheaper than
// the sorting pass.
struct ClassLists {
  const int32_t* faces;  // with kMaxLanes of slack
  int32_t* const* list;
  int* count;
  int num_lists;
  template <class I>
  LAPREG_LANES_INLINE void operator()(int i0, int n, I cls) const {
    const I valid = LaneIndices<I>() < n - i0;
    const I face = LoadVector<I>(faces + i0);
    for (int k = 0; k < num_lists; ++k) {
      const LanePacker<I> pack(valid & (cls == k));
      StoreVector(list[k] + count[k], pack(face));
      count[k] += pack.count;
    }
  }
};

// What to do with each of `faces` (n of them), into out (ClassBytes, ClassLists), as many at a
// time as F has lanes and without a branch: which faces are in view, culled or empty is a coin toss
// for the branch predictor, and deciding it face by face cost as much as drawing the faces that
// survive (about half). kSmall, kLarge: in front of znear, not culled, and its box holds a pixel
// centre (the first tests of raster::SetupEdges, which the drawn faces still pass through), with at
// most kWindowArea pixel centres in the box or more; kCulledSmall, kCulledLarge: the same but
// culled, where the mesh has caps; kClip: it crosses znear; kSkip: none of these, or a box
// that misses `within`. `away`: the faces are turned away (SelectFaces), so culled.
template <class F, class Out>
LAPREG_LANES_INLINE void ClassifyFaces(const ImageJob& job, const int32_t* faces, int n, bool away,
                                       const Box& within, const Out& out) {
  using I = raster::Mask<F>;
  constexpr int kWidth = sizeof(F) / sizeof(float);
  const RasterMesh& mesh = *job.mesh;
  const RasterSettings& s = *job.settings;
  const int8_t* cull = mesh.face_cull.data();
  const F zero = {}, zn = zero + s.znear;
  const F x_last = zero + float(s.width - 1), y_last = zero + float(s.height - 1);
  const I has_caps = I{} - int32_t(mesh.num_caps() > 0);
  const F within_x0 = zero + float(within.x0), within_x1 = zero + float(within.x1);
  const F within_y0 = zero + float(within.y0), within_y1 = zero + float(within.y1);
  for (int i0 = 0; i0 < n; i0 += kWidth) {
    int32_t store[kWidth];
    const auto face = FaceOf<F>(faces + i0, n - i0, store);
    VertexLanesOf<F> v[3];
    LoadFaceVertices<F>(job, face, v);
    int any_cull = 0;
    for (int l = 0; l < kWidth; ++l) any_cull |= cull[face(l)];
    I culled = I{} - int32_t(away);
    if (!away && s.backface_culling && any_cull) {
      const I cl = Gather<I>([&](int l) { return int32_t(cull[face(l)]); });
      raster::ScreenVertOf<F> sv[3];  // 1/z does not matter (raster::ScreenArea)
      for (int k = 0; k < 3; ++k) sv[k] = {v[k].x, v[k].y, zero};
      culled = raster::CullsArea(raster::ScreenArea(sv[0], sv[1], sv[2]), cl > 0, cl < 0);
    }
    const I fa = v[0].z >= zn, fb = v[1].z >= zn, fc = v[2].z >= zn;
    const F minx = raster::Min3(v[0].x, v[1].x, v[2].x);
    const F maxx = raster::Max3(v[0].x, v[1].x, v[2].x);
    const F miny = raster::Min3(v[0].y, v[1].y, v[2].y);
    const F maxy = raster::Max3(v[0].y, v[1].y, v[2].y);
    // As SetupEdges: the box must overlap the image (a NaN fails) and hold a pixel centre.
    const I in_view = (maxx >= zero) & (maxy >= zero) & (minx <= x_last) & (miny <= y_last);
    F x0, x1, y0, y1;
    raster::CentreSpan(minx, maxx, x_last, &x0, &x1);
    raster::CentreSpan(miny, maxy, y_last, &y0, &y1);
    const I centre = (x0 <= x1) & (y0 <= y1) & (x0 <= within_x1) & (x1 >= within_x0) &
                     (y0 <= within_y1) & (y1 >= within_y0);
    const I front = fa & fb & fc;
    const I large = (x1 - x0 + 1.0f) * (y1 - y0 + 1.0f) > float(kWindowArea);
    const I seen = front & in_view & centre;
    const I draw = seen & ~culled, later = seen & culled & has_caps;
    const I clip = ~front & (fa | fb | fc);
    const I cls = (draw & (large & int32_t(kLarge))) |
                  (later & (int32_t(kCulledSmall) + (large & int32_t(kLarge)))) |
                  (clip & int32_t(kClip)) | (~draw & ~later & ~clip & int32_t(kSkip));
    out(i0, n, cls);
  }
}

}  // namespace
}  // namespace lapreg
