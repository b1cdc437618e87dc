# Utilities on the standard library alone: atomic outputs, NumPy files, the progress meter, the
# allocator setting.
add_library(lapreg_util STATIC
  util/allocator.cc
  util/atomic_output.cc
  util/isolated.cc
  util/npy.cc
  util/progress.cc
)
target_include_directories(lapreg_util PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_compile_options(lapreg_util PRIVATE -Wall -Wextra)

# The rasteriser and the geometry it needs: Eigen, OpenMP and CUDA only, so that it also builds
# where VTK and OpenCV are missing (LAPREG_DEVICE_KIT).
add_library(lapreg_render STATIC
  geometry/camera.cc
  geometry/se3.cc
  model/mesh.cc
  model/shapes.cc
  render/raster_reference.cc
  render/rasterizer.cc
  render/surface_caps.cc
)
target_include_directories(lapreg_render PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(lapreg_render PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX Threads::Threads)
target_compile_options(lapreg_render PRIVATE -Wall -Wextra)
# The CPU rasteriser must round as its definition does: no fused multiply-adds where the source
# has a product and a sum (its AVX-512 path, and -march=native builds, would otherwise fuse).
# It also passes vectors between always-inlined functions of each SIMD code path; GCC's note that
# such arguments changed ABI in GCC 4.6 does not apply (and a pragma does not silence it).
set_source_files_properties(render/rasterizer.cc PROPERTIES COMPILE_OPTIONS
                            "-ffp-contract=off;-Wno-psabi")
set_source_files_properties(render/raster_reference.cc PROPERTIES COMPILE_OPTIONS
                            "-ffp-contract=off")
if(NOT LAPREG_SIMD_CLONES)
  target_compile_definitions(lapreg_render PRIVATE LAPREG_NO_SIMD_CLONES=1)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  # The AVX-512 code path's stages on vertices and faces, sixteen lanes wide (rasterizer_lanes.h),
  # and the observation's pixel passes likewise (observation_passes.h): the files compiled for
  # x86-64-v4, under the condition of rasterizer_lanes.h's LAPREG_RASTER_CLONES. Their objects
  # must define no function but their entries, the ...Wide ones (test
  # WideObjectsDefineOnlyTheirEntries): an inline function emitted there could be the copy the
  # linker keeps for every caller.
  add_library(lapreg_render_wide OBJECT render/rasterizer_wide.cc render/observation_wide.cc)
  target_include_directories(lapreg_render_wide PRIVATE ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(lapreg_render_wide PRIVATE Eigen3::Eigen)
  target_compile_options(lapreg_render_wide PRIVATE -Wall -Wextra -march=x86-64-v4
                         -ffp-contract=off -Wno-psabi)
  target_sources(lapreg_render PRIVATE $<TARGET_OBJECTS:lapreg_render_wide>)
  set(LAPREG_WIDE_OBJECT $<TARGET_OBJECTS:lapreg_render_wide>)
endif()
if(LAPREG_HAVE_CUDA)
  target_sources(lapreg_render PRIVATE render/rasterizer_cuda.cu)
  target_compile_definitions(lapreg_render PUBLIC LAPREG_HAVE_CUDA=1)
  target_link_libraries(lapreg_render PUBLIC CUDA::cudart)
  # Float results must round as on the CPU: no fused multiply-add contraction.
  set_source_files_properties(render/rasterizer_cuda.cu PROPERTIES COMPILE_OPTIONS "-fmad=false;--expt-relaxed-constexpr")
endif()

# The networks and their checkpoints, LibTorch, nlohmann-json and lapreg_util only, for the same
# reason (and so that the fuzzing harness reads checkpoints without the rest of LibTorch's code).
add_library(lapreg_nets STATIC net/checkpoint.cc net/networks.cc net/onednn_trunk.cc
            net/precision.cc)
target_include_directories(lapreg_nets PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(lapreg_nets PUBLIC lapreg_util nlohmann_json::nlohmann_json
                      ${TORCH_LIBRARIES})
if(LAPREG_HAVE_ONEDNN)
  target_compile_definitions(lapreg_nets PRIVATE LAPREG_HAVE_ONEDNN=1)
  target_include_directories(lapreg_nets PRIVATE ${LAPREG_DNNL_INCLUDE_DIR})
  target_link_libraries(lapreg_nets PRIVATE ${LAPREG_DNNL_LIBRARY})
endif()
target_compile_options(lapreg_nets PRIVATE -Wall -Wextra)
if(LAPREG_PCH)  # LibTorch's headers compiled once (below, at lapreg_torch, why)
  target_precompile_headers(lapreg_nets PRIVATE <torch/torch.h>)
endif()

if(LAPREG_DEVICE_KIT)
  if(LAPREG_BUILD_TESTS)
    find_package(GTest QUIET)
    if(NOT GTest_FOUND)
      # scripts/device-check carries GoogleTest's sources where it is not installed.
      set(LAPREG_GTEST_SOURCE "" CACHE PATH "GoogleTest's source tree, when it is not installed")
      if(NOT LAPREG_GTEST_SOURCE)
        message(FATAL_ERROR "GoogleTest not found: install it or set LAPREG_GTEST_SOURCE")
      endif()
      set(INSTALL_GTEST OFF CACHE BOOL "" FORCE)
      add_subdirectory(${LAPREG_GTEST_SOURCE} ${CMAKE_BINARY_DIR}/googletest EXCLUDE_FROM_ALL)
      if(NOT TARGET GTest::gtest)  # googletest 1.11 and later define them
        add_library(GTest::gtest ALIAS gtest)
        add_library(GTest::gtest_main ALIAS gtest_main)
      endif()
    endif()
    add_executable(lapreg_device_tests render/rasterizer_test.cc net/networks_device_test.cc)
    target_link_libraries(lapreg_device_tests PRIVATE lapreg_render lapreg_nets GTest::gtest
                                                      GTest::gtest_main)
    include(GoogleTest)
    gtest_discover_tests(lapreg_device_tests DISCOVERY_TIMEOUT 60)
  endif()
  return()
endif()

add_library(lapreg_core STATIC
  geometry/mean_pose.cc
  geometry/pose_io.cc
  model/intrinsics_io.cc
  model/labelled.cc
  model/deformation.cc
  model/mesh_io.cc
  model/patient.cc
  model/phantom.cc
  eval/plots.cc
  optim/cmaes.cc
  optim/cmaes_registration.cc
  optim/contour_refine.cc
  optim/frame_search.cc
  render/alignment.cc
  render/annotation_style.cc
  render/dilation.cc
  render/observation.cc
  render/picture.cc
  render/view_search.cc
  env/moves.cc
  env/oracle.cc
  env/pose_bank.cc
  env/real_target.cc
  env/synthetic_frame.cc
)
target_link_libraries(lapreg_core
  PUBLIC lapreg_render lapreg_util nlohmann_json::nlohmann_json ${OpenCV_LIBS}
  PRIVATE ${VTK_LIBRARIES})
vtk_module_autoinit(TARGETS lapreg_core MODULES ${VTK_LIBRARIES})
target_compile_options(lapreg_core PRIVATE -Wall -Wextra)
# The observation's pixel loops have clones per instruction set too, rounding alike (and pass
# vectors between always-inlined functions, as the rasteriser does).
set_source_files_properties(render/observation.cc PROPERTIES COMPILE_OPTIONS
                            "-ffp-contract=off;-Wno-psabi")
if(NOT LAPREG_SIMD_CLONES)
  target_compile_definitions(lapreg_core PRIVATE LAPREG_NO_SIMD_CLONES=1)
endif()

# LibTorch stays out of lapreg_core so that it builds fast.
add_library(lapreg_torch STATIC
  env/augment.cc
  env/batch_env.cc
  net/pretrain.cc
  render/observation_torch.cc
  eval/evaluation.cc
  eval/tracking.cc
  rl/agent.cc
  rl/fit_agent.cc
  rl/train.cc
)
target_link_libraries(lapreg_torch PUBLIC lapreg_core lapreg_nets)
# LibTorch's headers cost about 38 s of GCC in every translation unit that includes them (Zen 1):
# compiled once a build instead, as a precompiled header that the targets of the whole program
# share (they have the same flags; lapreg_nets, built without OpenMP, has its own). A target that
# reuses it still includes what it uses itself: scripts/check-libtorch2 compiles files without it.
if(LAPREG_PCH)
  target_precompile_headers(lapreg_torch PRIVATE <torch/torch.h>)
endif()

add_library(lapreg_cli STATIC cli/commands.cc cli/demo_command.cc cli/env_commands.cc
            cli/eval_commands.cc cli/frame_validation.cc cli/net_commands.cc
            cli/patient_commands.cc cli/register_commands.cc cli/render_commands.cc
            cli/track_command.cc)
target_link_libraries(lapreg_cli PUBLIC lapreg_core lapreg_torch)
if(LAPREG_PCH)
  target_precompile_headers(lapreg_cli REUSE_FROM lapreg_torch)
endif()
if(TARGET CLI11::CLI11)
  target_link_libraries(lapreg_cli PUBLIC CLI11::CLI11)
endif()
add_executable(lapreg cli/main.cc)
target_link_libraries(lapreg PRIVATE lapreg_cli)
# The executable is build/lapreg.
set_target_properties(lapreg PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})

if(LAPREG_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_executable(lapreg_tests
    cli/cli_test.cc
    env/env_test.cc
    eval/eval_test.cc
    eval/tracking_test.cc
    geometry/se3_test.cc
    model/deformation_test.cc
    model/patient_test.cc
    net/net_test.cc
    net/networks_device_test.cc
    optim/contour_refine_test.cc
    optim/optim_test.cc
    render/alignment_test.cc
    render/annotation_style_test.cc
    render/dilation_test.cc
    render/observation_test.cc
    render/rasterizer_test.cc
    render/surface_caps_test.cc
    rl/fit_agent_test.cc
    rl/rl_test.cc
    util/allocator_test.cc
    util/isolated_test.cc
    util/npy_test.cc
    util/progress_test.cc
  )
  target_link_libraries(lapreg_tests PRIVATE lapreg_cli lapreg_fuzz_readers GTest::gtest
                                             GTest::gtest_main)
  if(LAPREG_PCH)
    target_precompile_headers(lapreg_tests REUSE_FROM lapreg_torch)
    # Loading the 570-MB header costs 12 s, more than these four without LibTorch take whole.
    set_source_files_properties(render/dilation_test.cc render/rasterizer_test.cc
                                util/allocator_test.cc util/progress_test.cc
                                PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  endif()
  # Tests find ../shared/data beside the checkout (or $LAPREG_DATA) and skip when it is absent.
  target_compile_definitions(lapreg_tests PRIVATE
    LAPREG_SOURCE_DIR="${PROJECT_SOURCE_DIR}" LAPREG_BINARY_DIR="${PROJECT_BINARY_DIR}")
  include(GoogleTest)
  gtest_discover_tests(lapreg_tests DISCOVERY_TIMEOUT 60)
  if(LAPREG_WIDE_OBJECT)
    # DW.ref.__gxx_personality_v0, which instrumented builds (scripts/test --sanitize) add, is
    # a weak pointer to the C++ runtime's unwinding routine, not a function of ours.
    add_test(NAME WideObjectsDefineOnlyTheirEntries
             COMMAND sh -c "s=$(\"$0\" -gCA --defined-only \"$@\") && echo \"$s\" && ! echo \"$s\" | grep -v -e ' T lapreg::[A-Za-z]*Wide(' -e ' V DW.ref.__gxx_personality_v0$'"
                     ${CMAKE_NM} ${LAPREG_WIDE_OBJECT}
             COMMAND_EXPAND_LISTS)
  endif()
endif()
