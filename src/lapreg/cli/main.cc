#include "lapreg/cli/commands.h"
#include "lapreg/util/allocator.h"

int main(int argc, char** argv) {
  lapreg::KeepFreedMemoryInHeap();
  return lapreg::RunCli(argc, argv);
}
