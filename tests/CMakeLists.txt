find_package(GTest REQUIRED)
include(GoogleTest)

# mirrorcal_add_gtest(<name> SOURCES ... DEPS ...): one gtest binary, discovered into CTest.
# Test data paths come from CMake (MIRRORCAL_SOURCE_DIR / MIRRORCAL_TEST_DATA_DIR), never from
# the working directory.
function(mirrorcal_add_gtest name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    MIRRORCAL_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    MIRRORCAL_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/datasets/testdata"
    MIRRORCAL_TEST_TMP_DIR="${CMAKE_CURRENT_BINARY_DIR}/tmp")
  mirrorcal_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

mirrorcal_add_gtest(geometry_test
  SOURCES geometry/mirror_test.cpp geometry/tilt_test.cpp geometry/manifold_test.cpp
          geometry/aiming_test.cpp geometry/metrics_test.cpp
  DEPS mirrorcal::geometry)
