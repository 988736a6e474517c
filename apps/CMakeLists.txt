# The `mirrorcal` command-line app: one binary, one subcommand per job.
find_package(CLI11 REQUIRED)
add_executable(mirrorcal
  main.cpp
  cmd_demo.cpp)
target_link_libraries(mirrorcal PRIVATE mirrorcal::geometry CLI11::CLI11)
target_compile_definitions(mirrorcal PRIVATE MIRRORCAL_VERSION="${PROJECT_VERSION}")
mirrorcal_warnings(mirrorcal)
install(TARGETS mirrorcal RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
# pose-search (Algorithm 1 and NLopt)
target_sources(mirrorcal PRIVATE cmd_pose_search.cpp)
target_link_libraries(mirrorcal PRIVATE mirrorcal::pipeline)
# simulate and dataset (simulated captures, the evaluation set)
target_sources(mirrorcal PRIVATE cmd_simulate.cpp cmd_dataset.cpp)
target_link_libraries(mirrorcal PRIVATE mirrorcal::pipeline yaml-cpp)
