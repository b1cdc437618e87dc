#include "lapreg/util/allocator.h"

#include <gtest/gtest.h>
#include <malloc.h>

#include <cstdlib>
#include <cstring>

namespace lapreg {
namespace {

TEST(Allocator, BlocksOfAFewMegabytesStayInTheHeap) {
#if defined(__SANITIZE_ADDRESS__)
  GTEST_SKIP() << "AddressSanitizer's allocator replaces glibc's heap (scripts/test --sanitize)";
#endif
  constexpr size_t kBlock = 8 << 20;  // an activation of a network step
  KeepFreedMemoryInHeap();
  const size_t mapped_before = mallinfo2().hblkhd;
  // volatile: the compiler may not elide the allocation.
  char* volatile block = static_cast<char*>(std::malloc(kBlock));
  ASSERT_NE(block, nullptr);
  std::memset(block, 1, kBlock);
  // glibc's default (a 128 KB threshold at start) maps a block this size on its own.
  EXPECT_EQ(mallinfo2().hblkhd, mapped_before);
  std::free(block);
  EXPECT_GE(mallinfo2().fordblks, kBlock);  // kept, free for the next step
}

}  // namespace
}  // namespace lapreg
