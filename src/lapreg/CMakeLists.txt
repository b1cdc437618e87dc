add_library(lapreg_core STATIC
  geometry/camera.cc
  geometry/mean_pose.cc
  geometry/pose_io.cc
  geometry/se3.cc
  model/intrinsics_io.cc
  model/labelled.cc
  model/mesh.cc
  model/mesh_io.cc
  model/patient.cc
  model/phantom.cc
  model/shapes.cc
  eval/plots.cc
  optim/cmaes.cc
  optim/cmaes_registration.cc
  render/alignment.cc
  render/observation.cc
  render/picture.cc
  render/raster_reference.cc
  render/rasterizer.cc
  render/view_search.cc
  env/moves.cc
  env/oracle.cc
  env/pose_bank.cc
  env/real_target.cc
  util/allocator.cc
  util/atomic_output.cc
  util/npy.cc
  util/progress.cc
)
target_include_directories(lapreg_core PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(lapreg_core
  PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json ${OpenCV_LIBS} OpenMP::OpenMP_CXX
         Threads::Threads
  PRIVATE ${VTK_LIBRARIES})
vtk_module_autoinit(TARGETS lapreg_core MODULES ${VTK_LIBRARIES})
target_compile_options(lapreg_core PRIVATE -Wall -Wextra)

if(NOT LAPREG_SIMD_CLONES)
  target_compile_definitions(lapreg_core PRIVATE LAPREG_NO_SIMD_CLONES=1)
endif()
if(LAPREG_HAVE_CUDA)
  target_sources(lapreg_core PRIVATE render/rasterizer_cuda.cu)
  target_compile_definitions(lapreg_core PUBLIC LAPREG_HAVE_CUDA=1)
  target_link_libraries(lapreg_core PUBLIC CUDA::cudart)
  # Float results must round as on the CPU: no fused multiply-add contraction.
  set_source_files_properties(render/rasterizer_cuda.cu PROPERTIES COMPILE_OPTIONS "-fmad=false;--expt-relaxed-constexpr")
endif()

# LibTorch stays out of lapreg_core so that the renderer builds fast and alone.
add_library(lapreg_torch STATIC
  env/augment.cc
  env/batch_env.cc
  net/checkpoint.cc
  net/networks.cc
  net/precision.cc
  net/pretrain.cc
  render/observation_torch.cc
  eval/evaluation.cc
  rl/agent.cc
  rl/train.cc
)
target_link_libraries(lapreg_torch PUBLIC lapreg_core ${TORCH_LIBRARIES})

add_library(lapreg_cli STATIC cli/commands.cc cli/demo_command.cc cli/env_commands.cc cli/eval_commands.cc cli/net_commands.cc
            cli/patient_commands.cc cli/register_commands.cc cli/render_commands.cc)
target_link_libraries(lapreg_cli PUBLIC lapreg_core lapreg_torch)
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
    geometry/se3_test.cc
    model/patient_test.cc
    net/net_test.cc
    optim/optim_test.cc
    render/observation_test.cc
    render/rasterizer_test.cc
    rl/rl_test.cc
    util/allocator_test.cc
    util/progress_test.cc
  )
  target_link_libraries(lapreg_tests PRIVATE lapreg_cli GTest::gtest GTest::gtest_main)
  # Tests find ../shared/data beside the checkout (or $LAPREG_DATA) and skip when it is absent.
  target_compile_definitions(lapreg_tests PRIVATE
    LAPREG_SOURCE_DIR="${PROJECT_SOURCE_DIR}" LAPREG_BINARY_DIR="${PROJECT_BINARY_DIR}")
  include(GoogleTest)
  gtest_discover_tests(lapreg_tests DISCOVERY_TIMEOUT 60)
endif()
