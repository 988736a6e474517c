# mirrorcal::pipeline: what consumes a calibrated model: fused clouds now, the occlusion-removal
# pipeline (occlusion detection, tilt planning, BEV detection, metrics) next. OpenCV (core,
# imgproc, imgcodecs) does the image work of the BEV detector; nlohmann-json (header-only)
# reads and writes the COCO files. Both are private: no cv:: or nlohmann type in a public header.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(nlohmann_json 3 REQUIRED)
mirrorcal_add_library(pipeline
  SOURCES
    src/fusion.cpp
    src/bev.cpp
    src/coco.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::datasets
  PRIVATE_DEPS ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
