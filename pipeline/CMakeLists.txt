# mirrorcal::pipeline: what consumes a calibrated model: fused clouds, occlusion detection from
# the direct scan, tilt planning through the calibrated mirror, the BEV height image and box
# detector with target coverage, the occlusion job's BEV picture, COCO mask mAP and COCO files.
# OpenCV (core, imgproc, imgcodecs) does the image work; nlohmann-json (header-only) reads and
# writes the COCO files. Both are private: no cv:: or nlohmann type in a public header.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(nlohmann_json 3 REQUIRED)
mirrorcal_add_library(pipeline
  SOURCES
    src/fusion.cpp
    src/bev.cpp
    src/occlusion.cpp
    src/tilt_planning.cpp
    src/occlusion_figure.cpp
    src/coco.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::datasets
  PRIVATE_DEPS ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
