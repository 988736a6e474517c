# mirrorcal::pipeline: what consumes a calibrated model: fused clouds now, the occlusion-removal
# pipeline (occlusion detection, tilt planning, BEV detection, metrics) next.
# nlohmann-json (header-only) reads and writes the COCO files; private, never in a public header.
find_package(nlohmann_json 3 REQUIRED)
mirrorcal_add_library(pipeline
  SOURCES
    src/fusion.cpp
    src/coco.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::datasets
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
