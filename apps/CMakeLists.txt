# The `mirrorcal` command-line tool: a thin main() over the mirrorcal_cli library, which holds
# one Register*/Run* pair per subcommand. Tests link mirrorcal_cli to call the parsers and jobs
# directly. mirrorcal_cli is internal: neither installed nor exported.
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
add_library(mirrorcal_cli STATIC
  cli_common.cpp
  cmd_apply.cpp
  cmd_calibrate.cpp
  cmd_cell.cpp
  cmd_dataset.cpp
  cmd_demo.cpp
  cmd_geometry.cpp
  cmd_occlusion.cpp
  cmd_pose_search.cpp
  cmd_recalibrate.cpp
  cmd_report.cpp
  cmd_simulate.cpp
  cmd_study.cpp
  cmd_transform.cpp)
target_include_directories(mirrorcal_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(mirrorcal_cli
  PUBLIC mirrorcal::studies mirrorcal::pipeline mirrorcal::calib mirrorcal::datasets CLI11::CLI11
  PRIVATE yaml-cpp nlohmann_json::nlohmann_json)
# The study figures: tools/plot_study.py is copied to <build>/share/mirrorcal and installed to
# <prefix>/share/mirrorcal; the binary finds it relative to its own location (../share/mirrorcal).
find_program(MIRRORCAL_PLOT_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT MIRRORCAL_PLOT_PYTHON)
  set(MIRRORCAL_PLOT_PYTHON "")
endif()
target_compile_definitions(mirrorcal_cli PRIVATE
  MIRRORCAL_VERSION="${PROJECT_VERSION}"
  MIRRORCAL_PYTHON="${MIRRORCAL_PLOT_PYTHON}"
  MIRRORCAL_DATADIR_REL="${CMAKE_INSTALL_DATADIR}/mirrorcal")
configure_file(${PROJECT_SOURCE_DIR}/tools/plot_study.py
  ${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_DATADIR}/mirrorcal/plot_study.py COPYONLY)
configure_file(${PROJECT_SOURCE_DIR}/tools/plot_report.py
  ${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_DATADIR}/mirrorcal/plot_report.py COPYONLY)
install(PROGRAMS ${PROJECT_SOURCE_DIR}/tools/plot_study.py ${PROJECT_SOURCE_DIR}/tools/plot_report.py
  DESTINATION ${CMAKE_INSTALL_DATADIR}/mirrorcal)
mirrorcal_warnings(mirrorcal_cli)

add_executable(mirrorcal main.cpp)
target_link_libraries(mirrorcal PRIVATE mirrorcal_cli)
target_compile_definitions(mirrorcal PRIVATE MIRRORCAL_VERSION="${PROJECT_VERSION}")
mirrorcal_warnings(mirrorcal)
install(TARGETS mirrorcal RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
