# mirrorcal::pipeline: what consumes a calibrated model: fused clouds now, the occlusion-removal
# pipeline (occlusion detection, tilt planning, BEV detection, metrics) next. OpenCV (core,
# imgproc, imgcodecs) does the image work of the BEV detector; it is private: no cv:: type in a
# public header.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
mirrorcal_add_library(pipeline
  SOURCES
    src/fusion.cpp
    src/bev.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::datasets
  PRIVATE_DEPS ${OpenCV_LIBS})
