// The rasteriser's AVX-512 code path's stages that work on sixteen vertices or faces at a time
// (rasterizer_lanes.h). CMakeLists.txt compiles this file for x86-64-v4 as a whole, so its
// functions run only where that path does; flatten inlines everything into them, so that the
// object defines no other function the linker could share with code for other CPUs.
#include "lapreg/render/rasterizer_lanes.h"

#if defined(LAPREG_RASTER_CLONES) && defined(__AVX512F__)
namespace lapreg {

__attribute__((flatten)) void DrawSmallFacesWide(const ImageJob& job, const int32_t* faces, int n,
                                                 const Box& box, const PixelBuffers& buf) {
  FragmentListOf<16> fragments;
  DrawSmallList<lanes::Floats16>(job, faces, n, box, buf, &fragments);
}

__attribute__((flatten)) void DrawLargeFacesWide(const ImageJob& job, const int32_t* faces, int n,
                                                 const Box& box, const PixelBuffers& buf) {
  DrawLargeList<lanes::Floats16>(job, faces, n, box, buf);
}

__attribute__((flatten)) void TransformVerticesWide(const ImageJob& job) {
  TransformVertices<lanes::Floats16>(job);
}

__attribute__((flatten)) int SelectFacesWide(const ImageJob& job, int* num_away) {
  return SelectFaces<lanes::Floats16>(job, num_away);
}

__attribute__((flatten)) void ClassifyFacesWide(const ImageJob& job, const int32_t* faces, int n,
                                                bool away, const Box& within, int32_t* const* list,
                                                int* count, int num_lists) {
  ClassifyFaces<lanes::Floats16>(job, faces, n, away, within,
                                 ClassLists{faces, list, count, num_lists});
}

}  // namespace lapreg
#endif
