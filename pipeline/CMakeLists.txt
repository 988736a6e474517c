# mirrorcal::pipeline: what consumes a calibrated model: fused clouds, occlusion detection from
# the direct scan, tilt planning through the calibrated mirror, the BEV height image and box
# detector with target coverage, the occlusion job's BEV picture, the COCO metric. OpenCV (core,
# imgproc, imgcodecs) does the image work; it is private: no cv:: type in a public header.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
mirrorcal_add_library(pipeline
  SOURCES
    src/fusion.cpp
    src/bev.cpp
    src/occlusion.cpp
    src/tilt_planning.cpp
    src/occlusion_figure.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::datasets
  PRIVATE_DEPS ${OpenCV_LIBS})
