# The file readers as fuzzing reaches them (readers.h): in the test suite, which replays the
# committed corpus, and, with LAPREG_BUILD_FUZZ (scripts/fuzz: clang, build-fuzz/, every object
# compiled with -fsanitize=fuzzer-no-link,address,undefined), the libFuzzer harness.
add_library(lapreg_fuzz_readers STATIC readers.cc)
target_include_directories(lapreg_fuzz_readers PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(lapreg_fuzz_readers PUBLIC lapreg_core PRIVATE lapreg_nets ${OpenCV_LIBS})

if(LAPREG_BUILD_FUZZ)
  add_executable(lapreg_fuzz fuzz_readers.cc)
  target_link_libraries(lapreg_fuzz PRIVATE lapreg_fuzz_readers)
  target_link_options(lapreg_fuzz PRIVATE -fsanitize=fuzzer)
  set_target_properties(lapreg_fuzz PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
endif()

if(LAPREG_BUILD_TESTS)
  find_package(GTest REQUIRED)
  include(GoogleTest)
  add_executable(lapreg_fuzz_tests readers_test.cc)
  target_link_libraries(lapreg_fuzz_tests PRIVATE lapreg_fuzz_readers GTest::gtest
                        GTest::gtest_main)
  target_compile_definitions(lapreg_fuzz_tests PRIVATE LAPREG_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  gtest_discover_tests(lapreg_fuzz_tests DISCOVERY_TIMEOUT 60)
endif()
