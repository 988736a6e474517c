# libFuzzer targets for the loaders of untrusted files (docs/fuzzing.md). Configured only by the
# `fuzz` preset (MIRRORCAL_FUZZ=ON, clang): the parser sources are compiled into the targets
# with coverage instrumentation and the address and undefined-behaviour sanitizers, since the
# GCC-built libraries carry no coverage. Nothing else of the project is built in this preset.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "MIRRORCAL_FUZZ needs clang (libFuzzer): use `cmake --preset fuzz`")
endif()

set(MIRRORCAL_FUZZ_SANITIZERS address,undefined)
set(root ${PROJECT_SOURCE_DIR})

# The loaders and what they call: geometry, the capture format, the cell file and the
# calibration file. calib_stubs.cpp stands in for the two name functions of calibrate.cpp that
# calibration_file.cpp's writers use (the rest of calib is not needed to parse a file).
add_library(mirrorcal_fuzz_parsers STATIC
  ${root}/geometry/src/error.cpp
  ${root}/geometry/src/frames.cpp
  ${root}/geometry/src/glass.cpp
  ${root}/geometry/src/manifold.cpp
  ${root}/geometry/src/mirror.cpp
  ${root}/geometry/src/termination.cpp
  ${root}/geometry/src/tilt.cpp
  ${root}/geometry/src/aiming.cpp
  ${root}/geometry/src/metrics.cpp
  ${root}/datasets/src/file_io.cpp
  ${root}/datasets/src/document.cpp
  ${root}/datasets/src/capture_io.cpp
  ${root}/datasets/src/capture_io/common.cpp
  ${root}/datasets/src/capture_io/manifest.cpp
  ${root}/datasets/src/capture_io/pcd.cpp
  ${root}/datasets/src/capture_io/ply.cpp
  ${root}/datasets/src/capture_io/hash.cpp
  ${root}/datasets/src/capture.cpp
  ${root}/datasets/src/cell.cpp
  ${root}/calib/src/calibration_file.cpp
  calib_stubs.cpp)
target_include_directories(mirrorcal_fuzz_parsers PUBLIC
  ${root}/geometry/include ${root}/datasets/include ${root}/solvers/include
  ${root}/calib/include)
# As in datasets/CMakeLists.txt: nlohmann-json prints the documents (document.cpp), PCL's LZF
# decoder reads binary_compressed PCD (pcd.cpp; the decoder is not instrumented, its inputs are
# checked by our code first).
find_package(nlohmann_json 3 REQUIRED)
find_package(PCL 1.10 REQUIRED COMPONENTS common io)
target_include_directories(mirrorcal_fuzz_parsers SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_link_libraries(mirrorcal_fuzz_parsers PUBLIC Eigen3::Eigen yaml-cpp Threads::Threads
  PRIVATE nlohmann_json::nlohmann_json pcl_io)
target_compile_options(mirrorcal_fuzz_parsers PUBLIC
  -fsanitize=fuzzer-no-link,${MIRRORCAL_FUZZ_SANITIZERS} -fno-sanitize-recover=undefined
  -fno-omit-frame-pointer)
target_compile_definitions(mirrorcal_fuzz_parsers PRIVATE MIRRORCAL_VERSION="${PROJECT_VERSION}")
target_link_options(mirrorcal_fuzz_parsers PUBLIC -fsanitize=${MIRRORCAL_FUZZ_SANITIZERS})
mirrorcal_warnings(mirrorcal_fuzz_parsers)

set(MIRRORCAL_FUZZ_TARGETS pcd ply manifest cell calibration)
foreach(name ${MIRRORCAL_FUZZ_TARGETS})
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE mirrorcal_fuzz_parsers)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  mirrorcal_warnings(fuzz_${name})
endforeach()

