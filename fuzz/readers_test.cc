#include "fuzz/readers.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>
#include <sstream>

#include "lapreg/util/errors.h"

namespace lapreg::fuzz {
namespace {

namespace fs = std::filesystem;

const Readers& Shared() {
  static const Readers readers(fs::temp_directory_path() /
                               ("lapreg-test-fuzz-" + std::to_string(::getpid())));
  return readers;
}

TEST(FuzzReaders, EverySeedIsAcceptedByItsReader) {
  ASSERT_GE(Shared().Names().size(), 16u);
  for (const std::string& r : Shared().Names()) {
    const auto seeds = Shared().Seeds(r);
    EXPECT_FALSE(seeds.empty()) << r;
    for (size_t k = 0; k < seeds.size(); ++k) {
      try {
        Shared().Read(r, seeds[k]);
      } catch (const InputError& e) {
        ADD_FAILURE() << r << " seed " << k << ": " << e.what();
      }
    }
  }
}

// fuzz/corpus/READER/ holds every input that once crashed or hung a reader or failed its
// sanitizers (scripts/fuzz): each must now be read or refused with an InputError, in the ordinary
// build too (a hang within IsolationLimits' seconds).
TEST(FuzzReaders, TheRegressionCorpusIsReadOrRefused) {
  const fs::path corpus = fs::path(LAPREG_SOURCE_DIR) / "fuzz" / "corpus";
  int replayed = 0;
  for (const auto& dir : fs::directory_iterator(corpus)) {
    const std::string r = dir.path().filename().string();
    ASSERT_TRUE(Shared().Has(r)) << "fuzz/corpus/" << r << " names no reader";
    for (const auto& file : fs::directory_iterator(dir.path())) {
      std::ifstream in(file.path(), std::ios::binary);
      std::stringstream bytes;
      bytes << in.rdbuf();
      try {
        Shared().Read(r, bytes.str());
      } catch (const InputError&) {
      } catch (const std::exception& e) {
        ADD_FAILURE() << file.path() << ": not an InputError: " << e.what();
      }
      ++replayed;
    }
  }
  EXPECT_GT(replayed, 0);
}

}  // namespace
}  // namespace lapreg::fuzz
