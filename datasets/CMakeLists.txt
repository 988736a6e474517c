# mirrorcal::datasets: the atomic file writer (file_io), the cell model, the simulated cell
# (digital twin), the capture format on disk and the evaluation-set generator.
find_package(nlohmann_json 3 REQUIRED)
mirrorcal_add_library(datasets
  SOURCES
    # the project's one atomic file writer and JSON string escaper
    src/file_io.cpp
    # the one serialiser of result documents (JSON via nlohmann-json, YAML via yaml-cpp)
    src/document.cpp
    # capture format (capture_io.hpp): the capture as a whole, and its files
    src/capture_io.cpp
    src/capture_io/common.cpp
    src/capture_io/manifest.cpp
    src/capture_io/pcd.cpp
    src/capture_io/ply.cpp
    src/capture_io/hash.cpp
    src/capture.cpp
    # cell model and simulator
    src/cell.cpp
    src/simulator.cpp
    src/simulated_calibration.cpp
    src/scene_grid.cpp
    # evaluation set (scenes, BEV ground truth, PGM)
    src/eval_set.cpp
  PUBLIC_DEPS mirrorcal::geometry
  PRIVATE_DEPS yaml-cpp nlohmann_json::nlohmann_json Threads::Threads)
# PCL's LZF decoder (pcl::lzfDecompress, pcl/io/lzf.h) decodes `DATA binary_compressed` PCD in
# src/capture_io/pcd.cpp; mirrorcal's own code validates the header and the sizes around it.
# PRIVATE: no PCL header reaches the public headers.
find_package(PCL 1.10 REQUIRED COMPONENTS common io)
target_include_directories(mirrorcal_datasets SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_link_libraries(mirrorcal_datasets PRIVATE pcl_io)
