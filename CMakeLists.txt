cmake_minimum_required(VERSION 3.25)
# C is required: Debian's PCL pulls VTK, whose exported targets need MPI::MPI_C.
project(mirrorcal VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# A default build type only when none was given (never forced).
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(MIRRORCAL_BUILD_TESTS "Build the unit tests" ON)
option(MIRRORCAL_BUILD_APPS "Build the mirrorcal command-line app" ON)
option(MIRRORCAL_BUILD_BENCH "Build the benchmarks" ON)
option(MIRRORCAL_BUILD_PYTHON "Build the Python bindings (pybind11, python/)" ON)
option(MIRRORCAL_WERROR "Treat warnings as errors on mirrorcal's own targets" ON)

include(GNUInstallDirs)
# Installed binaries find the installed shared libraries relative to themselves.
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
include(cmake/MirrorcalHelpers.cmake)
# Find modules for dependencies whose Debian packages lack a CMake config (FindOpenCV.cmake).
list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(Threads REQUIRED)

add_subdirectory(geometry)
add_subdirectory(datasets)
add_subdirectory(solvers)
add_subdirectory(calib)
add_subdirectory(pipeline)
add_subdirectory(studies)

if(MIRRORCAL_BUILD_APPS)
  add_subdirectory(apps)
endif()
add_subdirectory(tools)
if(MIRRORCAL_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MIRRORCAL_BUILD_BENCH)
  add_subdirectory(bench)
endif()
# After tests/: its CTest tests (pytest) need enable_testing(). A sanitizer build cannot be
# loaded into an uninstrumented interpreter, so the asan preset turns it off.
if(MIRRORCAL_BUILD_PYTHON)
  add_subdirectory(python)
endif()

# ---- package export: find_package(mirrorcal) after cmake --install ----
include(CMakePackageConfigHelpers)
install(EXPORT mirrorcalTargets
  NAMESPACE mirrorcal::
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mirrorcal)
configure_package_config_file(cmake/mirrorcalConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/mirrorcalConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mirrorcal)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/mirrorcalConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES
  ${CMAKE_CURRENT_BINARY_DIR}/mirrorcalConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/mirrorcalConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/mirrorcal)

# ---- documentation and data for users of the installed package ----
# <prefix>/share/doc/mirrorcal: the README, licence, changelog, citation and docs/ (with figures);
# <prefix>/share/mirrorcal: the example cell files (besides plot_study.py from apps/).
install(FILES README.md LICENSE CHANGELOG.md CITATION.cff
  DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY docs/ DESTINATION ${CMAKE_INSTALL_DOCDIR})
install(DIRECTORY datasets/cells DESTINATION ${CMAKE_INSTALL_DATADIR}/mirrorcal
  FILES_MATCHING PATTERN "*.yaml")
