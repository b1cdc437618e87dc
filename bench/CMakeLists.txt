add_executable(render_bench render_bench.cc)
target_link_libraries(render_bench PRIVATE lapreg_cli benchmark::benchmark)
target_compile_definitions(render_bench PRIVATE LAPREG_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
