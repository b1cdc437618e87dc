// The small faces sixteen at a time, for the rasteriser's AVX-512 code path
// (rasterizer_lanes.h). CMakeLists.txt compiles this file for x86-64-v4 as a whole, so its one
// function runs only where that path does; flatten inlines everything into it, so that the
// object defines no other function the linker could share with code for other CPUs.
#include "lapreg/render/rasterizer_lanes.h"

#if defined(LAPREG_RASTER_CLONES) && defined(__AVX512F__)
namespace lapreg {

__attribute__((flatten)) void DrawSmallFacesWide(const ImageJob& job, const int32_t* faces, int n,
                                                 const Box& box, const PixelBuffers& buf) {
  FragmentListOf<16> fragments;
  DrawSmallList<lanes::Floats16>(job, faces, n, box, buf, &fragments);
}

}  // namespace lapreg
#endif
