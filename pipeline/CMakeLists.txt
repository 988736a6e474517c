# mirrorcal::pipeline: what consumes a calibrated model: fused clouds, the occlusion-removal
# pipeline (occlusion detection, tilt planning, the BEV picture; BEV detection and metrics next).
# OpenCV (core, imgproc, imgcodecs; Debian packages) stays private: cv:: types never reach a
# public header.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
mirrorcal_add_library(pipeline
  SOURCES
    src/fusion.cpp
    src/occlusion.cpp
    src/tilt_planning.cpp
    src/occlusion_figure.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::datasets
  PRIVATE_DEPS opencv_core opencv_imgproc opencv_imgcodecs)
