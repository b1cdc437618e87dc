cmake_minimum_required(VERSION 3.18)
project(lapreg LANGUAGES CXX VERSION 0.1.0)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(LAPREG_BUILD_TESTS "Build the unit tests" ON)
option(LAPREG_BUILD_BENCH "Build the Google Benchmark executables" ON)
# ON (scripts/fuzz, with clang): the readers' libFuzzer harness, build-fuzz/lapreg_fuzz.
option(LAPREG_BUILD_FUZZ "Build the libFuzzer harness of the file readers" OFF)
# ON: LibTorch's headers compiled once a build (src/lapreg/CMakeLists.txt says where).
option(LAPREG_PCH "Precompile LibTorch's headers" ON)
# OFF: the CPU rasteriser without its AVX2 clone (for compilers without target_clones, and to
# test the plain x86-64 path on a CPU that has AVX2).
option(LAPREG_SIMD_CLONES "Compile the rasteriser's image code and the observation's pixel loops for AVX-512 and AVX2 too, chosen at run time" ON)
# AUTO: build the CUDA kernels when a CUDA compiler is found; OFF: never.
set(LAPREG_CUDA AUTO CACHE STRING "Build CUDA kernels: AUTO, ON or OFF")

# ON: only the rasteriser and the networks with their tests (lapreg_device_tests), for a GPU
# machine that has CUDA and LibTorch but not VTK or OpenCV (scripts/device-check).
option(LAPREG_DEVICE_KIT "Build only the rasteriser and the networks, with their tests" OFF)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
if(NOT LAPREG_DEVICE_KIT)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs ximgproc videoio)
  find_package(VTK REQUIRED COMPONENTS CommonCore CommonDataModel FiltersCore FiltersGeneral
               FiltersGeometry IOLegacy IOXML IOPLY IOGeometry)
  find_package(CLI11 QUIET CONFIG)
endif()
find_package(nlohmann_json REQUIRED)
find_package(Torch REQUIRED)
find_package(OpenMP REQUIRED)
find_package(Threads REQUIRED)

set(LAPREG_HAVE_CUDA OFF)
if(NOT LAPREG_CUDA STREQUAL "OFF")
  include(CheckLanguage)
  check_language(CUDA)
  if(CMAKE_CUDA_COMPILER)
    if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES)
      set(CMAKE_CUDA_ARCHITECTURES 80 90)
    endif()
    enable_language(CUDA)
    find_package(CUDAToolkit REQUIRED)
    set(LAPREG_HAVE_CUDA ON)
  elseif(LAPREG_CUDA STREQUAL "ON")
    message(FATAL_ERROR "LAPREG_CUDA=ON but no CUDA compiler was found")
  endif()
endif()
message(STATUS "lapreg: CUDA kernels ${LAPREG_HAVE_CUDA}")

# oneDNN's own API for the bfloat16 inference copy's fused convolutions (net/onednn_trunk.h):
# only the 2.x that Debian's LibTorch 1.13 links itself. LibTorch 2.x links oneDNN 3, whose C
# functions bear the same names, so one process cannot hold both.
option(LAPREG_ONEDNN "Fuse the bfloat16 inference copy's convolutions through oneDNN" ON)
set(LAPREG_HAVE_ONEDNN OFF)
if(LAPREG_ONEDNN AND Torch_VERSION VERSION_LESS 2)
  # Found directly: Debian's dnnl-config.cmake requires OpenCL (for its GPU runtime), which the
  # CPU API does not use.
  find_path(LAPREG_DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.hpp)
  find_library(LAPREG_DNNL_LIBRARY dnnl)
  if(LAPREG_DNNL_INCLUDE_DIR AND LAPREG_DNNL_LIBRARY)
    file(STRINGS ${LAPREG_DNNL_INCLUDE_DIR}/oneapi/dnnl/dnnl_version.h dnnl_major
         REGEX "#define DNNL_VERSION_MAJOR ")
    if(dnnl_major MATCHES "MAJOR 2$")
      set(LAPREG_HAVE_ONEDNN ON)
    endif()
  endif()
endif()
message(STATUS "lapreg: oneDNN convolutions ${LAPREG_HAVE_ONEDNN}")

enable_testing()
add_subdirectory(src/lapreg)
if(LAPREG_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
if(NOT LAPREG_DEVICE_KIT)
  add_subdirectory(fuzz)
endif()
