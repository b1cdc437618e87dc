#include <csignal>

#include "lapreg/cli/commands.h"
#include "lapreg/util/allocator.h"

int main(int argc, char** argv) {
  lapreg::KeepFreedMemoryInHeap();
  // Past a file-size limit a write then fails, and is reported as the output's error with the
  // temporary removed, instead of the signal killing lapreg mid-write.
  std::signal(SIGXFSZ, SIG_IGN);
  return lapreg::RunCli(argc, argv);
}
