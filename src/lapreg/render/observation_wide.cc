// The observation's pixel passes sixteen lanes at a time (observation_passes.h). CMakeLists.txt
// compiles this file for x86-64-v4 as a whole, with rasterizer_wide.cc, so its functions run
// only where the rasteriser's AVX-512 code path does; flatten inlines everything into them, so
// that the object defines no other function the linker could share with code for other CPUs.
#include "lapreg/render/observation_passes.h"

#if defined(LAPREG_OBSERVATION_WIDE) && defined(__AVX512F__)
namespace lapreg {

__attribute__((flatten)) int CodeChannelsWide(const ChannelPass& pass) {
  return CodeChannels<lanes::Ints16>(pass);
}

__attribute__((flatten)) void SilhouetteAndDepthWide(const SilhouettePass& pass) {
  SilhouetteAndDepth<lanes::Ints16>(pass);
}

}  // namespace lapreg
#endif
