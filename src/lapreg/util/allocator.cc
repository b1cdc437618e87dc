#include "lapreg/util/allocator.h"

#include <malloc.h>

namespace lapreg {

void KeepFreedMemoryInHeap() {
#ifdef M_MMAP_THRESHOLD
  // 32 MB is glibc's ceiling for the mmap threshold on 64-bit systems; larger blocks are mapped.
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
#endif
}

}  // namespace lapreg
