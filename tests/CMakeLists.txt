find_package(GTest REQUIRED)
include(GoogleTest)

# The heavy suites run the simulator end to end at full resolution (calibrations, studies, the
# CLI): minutes in release, far longer under the sanitizers. The asan preset turns them off and
# checks the unit tests; release CI runs everything.
option(MIRRORCAL_TEST_HEAVY "Build and run the end-to-end simulator test suites" ON)

# mirrorcal_add_gtest(<name> [HEAVY] SOURCES ... DEPS ...): one gtest binary, discovered into
# CTest (label `heavy` when HEAVY; not built at all with MIRRORCAL_TEST_HEAVY=OFF).
# Test data paths come from CMake (MIRRORCAL_SOURCE_DIR / MIRRORCAL_TEST_DATA_DIR), never from
# the working directory.
function(mirrorcal_add_gtest name)
  cmake_parse_arguments(ARG "HEAVY" "" "SOURCES;DEPS" ${ARGN})
  if(ARG_HEAVY AND NOT MIRRORCAL_TEST_HEAVY)
    return()
  endif()
  set(labels unit)
  if(ARG_HEAVY)
    set(labels heavy)
  endif()
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    MIRRORCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    MIRRORCAL_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/datasets/testdata"
    MIRRORCAL_TEST_TMP_DIR="${CMAKE_CURRENT_BINARY_DIR}/tmp")
  mirrorcal_warnings(${name})
  gtest_discover_tests(${name} TEST_PREFIX "${name}." DISCOVERY_TIMEOUT 60
    PROPERTIES LABELS ${labels})
endfunction()

mirrorcal_add_gtest(geometry_test
  SOURCES geometry/mirror_test.cpp geometry/tilt_test.cpp geometry/manifold_test.cpp
          geometry/aiming_test.cpp geometry/metrics_test.cpp
          geometry/parallel_test.cpp geometry/log_test.cpp geometry/glass_test.cpp
  DEPS mirrorcal::geometry)

mirrorcal_add_gtest(capture_io_test
  SOURCES datasets/capture_io_test.cpp
  DEPS mirrorcal::datasets)

# Clouds written by PCL (its writers, linked here only) and by Open3D (a python script run with
# Debian's /usr/bin/python3; the test is skipped with a message when `import open3d` fails).
find_package(PCL 1.10 REQUIRED COMPONENTS common io)
find_program(MIRRORCAL_TEST_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT MIRRORCAL_TEST_PYTHON)
  set(MIRRORCAL_TEST_PYTHON python3)
endif()
mirrorcal_add_gtest(cloud_formats_test
  SOURCES datasets/cloud_formats_test.cpp
  DEPS mirrorcal::datasets ${PCL_IO_LIBRARIES} ${PCL_COMMON_LIBRARIES})
target_include_directories(cloud_formats_test SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(cloud_formats_test PRIVATE
  MIRRORCAL_TEST_PYTHON="${MIRRORCAL_TEST_PYTHON}")

mirrorcal_add_gtest(datasets_test
  SOURCES datasets/cell_test.cpp datasets/simulator_test.cpp datasets/realism_test.cpp
          datasets/file_io_test.cpp datasets/scene_grid_test.cpp datasets/real_cell_test.cpp
  DEPS mirrorcal::datasets)

# The one serialiser (datasets/document.hpp); parses its output with yaml-cpp.
mirrorcal_add_gtest(document_test
  SOURCES datasets/document_test.cpp
  DEPS mirrorcal::datasets yaml-cpp)

# Issue 12's hostile inputs and the fuzzers' corpus (docs/fuzzing.md).
mirrorcal_add_gtest(hostile_input_test
  SOURCES datasets/hostile_input_test.cpp
  DEPS mirrorcal::datasets mirrorcal::calib mirrorcal::solvers)

mirrorcal_add_gtest(solvers_test
  SOURCES solvers/features_test.cpp solvers/ransac_test.cpp solvers/cloud_test.cpp
    solvers/projective_index_test.cpp
  DEPS mirrorcal::solvers)

mirrorcal_add_gtest(eval_set_test
  SOURCES datasets/eval_set_test.cpp
  DEPS mirrorcal::datasets)

# The calibration engine; cost_test reaches the internal Ceres cost functors (calib/src).
find_package(Ceres REQUIRED)
mirrorcal_add_gtest(calib_test
  SOURCES calib/calibrate_test.cpp calib/cost_test.cpp calib/stages_test.cpp
          calib/capture_problem_test.cpp calib/model_check_test.cpp calib/dense_planes_test.cpp
          calib/dense_weights_test.cpp
  DEPS mirrorcal::calib mirrorcal::datasets Ceres::ceres)
target_include_directories(calib_test PRIVATE ${PROJECT_SOURCE_DIR}/calib/src)

# The reported standard deviations against the spread over noise seeds (Monte Carlo, heavy).
mirrorcal_add_gtest(calib_honesty_test HEAVY
  SOURCES calib/honesty_test.cpp
  DEPS mirrorcal::calib)

# The calibration report's numbers: uncertainty against a Monte Carlo, the file's optional blocks.
mirrorcal_add_gtest(calib_report_test
  SOURCES calib/report_test.cpp
  DEPS mirrorcal::calib)

mirrorcal_add_gtest(calib_file_test
  SOURCES calib/calibration_file_test.cpp
  DEPS mirrorcal::calib yaml-cpp)

# Calibration from full-resolution simulated captures (heavy).
mirrorcal_add_gtest(calib_sim_test HEAVY
  SOURCES calib/calibration_sim_test.cpp
  DEPS mirrorcal::calib)

# The re-aim of the tilts from a coarse mirror (a +15 deg / +5 deg corner at full resolution).
mirrorcal_add_gtest(calib_reaim_test HEAVY
  SOURCES calib/reaim_test.cpp
  DEPS mirrorcal::calib)

# The nightly job: state directory, comparisons and options (unit) and whole simulated nights
# with the fault suite (heavy: ~3-5 s per night at decimation 4).
mirrorcal_add_gtest(recalibrate_state_test
  SOURCES calib/recalibrate_state_test.cpp
  DEPS mirrorcal::calib)
mirrorcal_add_gtest(recalibrate_test HEAVY
  SOURCES calib/recalibrate_test.cpp
  DEPS mirrorcal::calib)

mirrorcal_add_gtest(pose_search_test
  SOURCES calib/pose_search_test.cpp
  DEPS mirrorcal::calib)

# coco_test parses the written COCO files with nlohmann-json to check their layout.
find_package(nlohmann_json 3 REQUIRED)
mirrorcal_add_gtest(pipeline_test
  SOURCES pipeline/fusion_test.cpp pipeline/coco_test.cpp
  DEPS mirrorcal::pipeline nlohmann_json::nlohmann_json)

# BEV height images, the box detector and target coverage on synthetic images.
mirrorcal_add_gtest(bev_test
  SOURCES pipeline/bev_test.cpp
  DEPS mirrorcal::pipeline)
# ... and on simulated evaluation-set frames (heavy: renders the cell).
mirrorcal_add_gtest(bev_eval_test HEAVY
  SOURCES pipeline/bev_eval_test.cpp
  DEPS mirrorcal::pipeline)

# Occlusion detection (truth labels, closed forms, edge cases) and tilt planning (geometry).
mirrorcal_add_gtest(occlusion_test
  SOURCES pipeline/occlusion_test.cpp pipeline/tilt_planning_test.cpp
  DEPS mirrorcal::pipeline)

# Study files and options, without running a study.
mirrorcal_add_gtest(study_io_test
  SOURCES studies/study_io_test.cpp studies/table1_options_test.cpp
  DEPS mirrorcal::studies)

# Table I's planned reflection tilts on a few eval frames (2 scenes x 4 frames, decimation 4):
# ray through the true mirror, occluded box seen in the re-rendered scan, near the oracle.
mirrorcal_add_gtest(table1_tilts_test
  SOURCES studies/table1_tilts_test.cpp
  DEPS mirrorcal::studies)

# Table I end to end on a tiny eval set (2 scenes x 2 frames, decimation 4; ~1 min): ordering,
# coverage range, files read back, shards merge byte-identically (heavy).
mirrorcal_add_gtest(table1_test HEAVY
  SOURCES studies/table1_test.cpp
  DEPS mirrorcal::studies)

# LICENSE, CHANGELOG.md and CITATION.cff agree with the project version.
add_test(NAME package.metadata
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DVERSION=${PROJECT_VERSION}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/package/metadata_check.cmake)
set_tests_properties(package.metadata PROPERTIES LABELS unit)

# mirrorcal-import-rosbag (tools/) on bags the test writes itself, with pytest under Debian's
# /usr/bin/python3: cloud layouts, time matching and the refusal rule (unit); simulate -> bag ->
# import -> calibrate against the truth (heavy, below). Exit 77 = skipped, with a message, when
# python3-rosbag, python3-sensor-msgs, python3-yaml or python3-pytest is missing.
find_program(MIRRORCAL_TEST_ROS_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(MIRRORCAL_TEST_ROS_PYTHON)
  set(MIRRORCAL_IMPORT_ROSBAG_TEST ${CMAKE_CURRENT_SOURCE_DIR}/tools/import_rosbag_test.py)
  set(MIRRORCAL_IMPORT_ROSBAG_ENV
    MIRRORCAL_IMPORTER=${PROJECT_BINARY_DIR}/${CMAKE_INSTALL_BINDIR}/mirrorcal-import-rosbag
    MIRRORCAL_TEST_TMP=${CMAKE_CURRENT_BINARY_DIR}/tmp)
  add_test(NAME tools.import_rosbag
    COMMAND ${CMAKE_COMMAND} -E env ${MIRRORCAL_IMPORT_ROSBAG_ENV}
            ${MIRRORCAL_TEST_ROS_PYTHON} ${MIRRORCAL_IMPORT_ROSBAG_TEST} -k "not calibrates")
  set_tests_properties(tools.import_rosbag PROPERTIES LABELS unit SKIP_RETURN_CODE 77)
else()
  message(STATUS "tools.import_rosbag: no /usr/bin/python3, the ROS bag importer is not tested")
endif()

# The command-line tool (needs the apps) and the studies: argument parsing through the
# mirrorcal_cli library, end to end (simulate -> calibrate, a failure keeps the output file), and
# study sharding/merging, seeds, figures (plot_study.py).
# Hostile command lines (issue 12): all refused before any work, so a unit test.
if(TARGET mirrorcal)
  add_test(NAME cli.hostile
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/apps/cli/hostile_cli_test.sh $<TARGET_FILE:mirrorcal>
            ${CMAKE_CURRENT_BINARY_DIR}/tmp ${PROJECT_SOURCE_DIR})
  set_tests_properties(cli.hostile PROPERTIES LABELS unit)
endif()
# `cell init`, `plan-tilts`, `geometry --cell` through the binary (fast: no rendering).
if(TARGET mirrorcal)
  add_test(NAME cli.cell
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/apps/cli/cell_cli_test.sh $<TARGET_FILE:mirrorcal>
            ${CMAKE_CURRENT_BINARY_DIR}/tmp ${PROJECT_SOURCE_DIR})
  set_tests_properties(cli.cell PROPERTIES LABELS unit)
endif()
# Every writing command refuses an output that names an input (exit 2, input byte-identical).
if(TARGET mirrorcal)
  add_test(NAME cli.out_is_input
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/apps/cli/out_is_input_cli_test.sh $<TARGET_FILE:mirrorcal>
            ${CMAKE_CURRENT_BINARY_DIR}/tmp)
  set_tests_properties(cli.out_is_input PROPERTIES LABELS unit)
endif()
if(NOT TARGET mirrorcal_cli OR NOT MIRRORCAL_TEST_HEAVY)
  return()
endif()
mirrorcal_add_gtest(apps_test HEAVY
  SOURCES apps/simulate_args_test.cpp apps/plot_script_test.cpp apps/pose_search_json_test.cpp
          apps/occlusion_job_test.cpp
          apps/table1_args_test.cpp
  DEPS mirrorcal_cli yaml-cpp)
# `mirrorcal report` end to end (simulate, calibrate, three reports; figures via matplotlib and
# the page via headless Chromium when present).
mirrorcal_add_gtest(report_cli_test HEAVY
  SOURCES apps/report_cli_test.cpp
  DEPS mirrorcal_cli nlohmann_json::nlohmann_json)
# `mirrorcal apply` / `transform` on a simulated capture (decimation 2).
mirrorcal_add_gtest(apply_test HEAVY
  SOURCES apps/apply_test.cpp
  DEPS mirrorcal_cli yaml-cpp)
# A simulated capture rewritten by Open3D (binary_compressed, unorganised, NaN left in)
# calibrates to the same mirror (skipped, exit 77, without python3-open3d).
add_test(NAME cli.open3d_capture
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/apps/cli/open3d_capture_cli_test.sh
          $<TARGET_FILE:mirrorcal> ${CMAKE_CURRENT_BINARY_DIR}/tmp ${PROJECT_SOURCE_DIR}
          ${MIRRORCAL_TEST_PYTHON})
set_tests_properties(cli.open3d_capture PROPERTIES LABELS heavy SKIP_RETURN_CODE 77)
add_test(NAME cli.calibrate
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/apps/cli/calibrate_cli_test.sh $<TARGET_FILE:mirrorcal>
          ${CMAKE_CURRENT_BINARY_DIR}/tmp)
set_tests_properties(cli.calibrate PROPERTIES LABELS heavy)
add_test(NAME cli.occlusion
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/apps/cli/occlusion_cli_test.sh $<TARGET_FILE:mirrorcal>
          ${CMAKE_CURRENT_BINARY_DIR}/tmp ${PROJECT_SOURCE_DIR})
set_tests_properties(cli.occlusion PROPERTIES LABELS heavy)
add_test(NAME cli.recalibrate
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/apps/cli/recalibrate_cli_test.sh $<TARGET_FILE:mirrorcal>
          ${CMAKE_CURRENT_BINARY_DIR}/tmp ${PROJECT_SOURCE_DIR})
set_tests_properties(cli.recalibrate PROPERTIES LABELS heavy)

if(MIRRORCAL_TEST_ROS_PYTHON)
  add_test(NAME tools.import_rosbag_calibrate
    COMMAND ${CMAKE_COMMAND} -E env ${MIRRORCAL_IMPORT_ROSBAG_ENV}
            MIRRORCAL_BIN=$<TARGET_FILE:mirrorcal>
            ${MIRRORCAL_TEST_ROS_PYTHON} ${MIRRORCAL_IMPORT_ROSBAG_TEST} -k calibrates -s)
  set_tests_properties(tools.import_rosbag_calibrate PROPERTIES LABELS heavy SKIP_RETURN_CODE 77)
endif()

find_program(MIRRORCAL_TEST_PLOT_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT MIRRORCAL_TEST_PLOT_PYTHON)
  set(MIRRORCAL_TEST_PLOT_PYTHON "")
endif()
mirrorcal_add_gtest(study_test HEAVY
  SOURCES studies/study_test.cpp
  DEPS mirrorcal_cli)
target_compile_definitions(study_test PRIVATE
  MIRRORCAL_TEST_PYTHON="${MIRRORCAL_TEST_PLOT_PYTHON}")
