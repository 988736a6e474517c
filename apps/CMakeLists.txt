# The `mirrorcal` command-line app: one binary, one subcommand per job.
find_package(CLI11 REQUIRED)
add_executable(mirrorcal
  main.cpp
  cmd_calibrate.cpp
  cmd_demo.cpp
  cmd_geometry.cpp)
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
# study (pose-selection and mirror-angle studies; figures by tools/plot_study.py)
find_program(MIRRORCAL_PLOT_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT MIRRORCAL_PLOT_PYTHON)
  set(MIRRORCAL_PLOT_PYTHON "")
endif()
target_sources(mirrorcal PRIVATE cmd_study.cpp)
set_source_files_properties(cmd_study.cpp PROPERTIES COMPILE_DEFINITIONS
  "MIRRORCAL_PLOT_SCRIPT=\"${PROJECT_SOURCE_DIR}/tools/plot_study.py\";MIRRORCAL_PYTHON=\"${MIRRORCAL_PLOT_PYTHON}\"")
