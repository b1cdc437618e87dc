// libFuzzer harness of the file readers (readers.h), one binary, built by scripts/fuzz:
//   lapreg_fuzz --reader=NAME [libFuzzer flags] CORPUS...   fuzzes one reader
//   lapreg_fuzz --reader=NAME --seeds=DIR                   writes its seeds and exits
// (libFuzzer ignores flags that begin with "--"). A refusal (InputError) is the reader's answer
// to a bad file; any other exception, a crash, a sanitizer report, a hang (-timeout) or an
// allocation beyond -malloc_limit_mb is a finding.
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>

#include "fuzz/readers.h"
#include "lapreg/util/errors.h"

namespace fs = std::filesystem;

namespace {

std::unique_ptr<lapreg::fuzz::Readers> readers;
std::string reader;

std::string FlagValue(int argc, char** argv, const std::string& flag) {
  for (int i = 1; i < argc; ++i)
    if (std::string(argv[i]).rfind(flag + "=", 0) == 0) return argv[i] + flag.size() + 1;
  return "";
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) {
  setenv("OPENCV_IO_ENABLE_OPENEXR", "1", 0);
  reader = FlagValue(*argc, *argv, "--reader");
  // The inputs go to memory where there is a tmpfs: millions of small files.
  const fs::path shm = "/dev/shm";
  readers = std::make_unique<lapreg::fuzz::Readers>(
      (fs::is_directory(shm) ? shm : fs::temp_directory_path()) /
      ("lapreg-fuzz-" + reader + "-" + std::to_string(::getpid())));
  std::atexit([] { readers.reset(); });
  if (!readers->Has(reader)) {
    std::cerr << "lapreg_fuzz: --reader=NAME, one of:";
    for (const auto& n : readers->Names()) std::cerr << " " << n;
    std::cerr << "\n";
    std::exit(2);
  }
  const std::string seeds = FlagValue(*argc, *argv, "--seeds");
  if (!seeds.empty()) {
    fs::create_directories(seeds);
    int k = 0;
    for (const std::string& s : readers->Seeds(reader)) {
      readers->Read(reader, s);  // a seed its reader refuses would seed nothing but refusals
      std::ofstream(fs::path(seeds) / ("lapreg-" + std::to_string(k++)), std::ios::binary) << s;
    }
    std::exit(0);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    readers->Read(reader, std::string(reinterpret_cast<const char*>(data), size));
  } catch (const lapreg::InputError&) {
    // The reader refused the input with its one line: what it should do.
  }
  return 0;
}
