# mirrorcal::pipeline: what consumes a calibrated model: fused clouds now, the occlusion-removal
# pipeline (occlusion detection, tilt planning, BEV detection, metrics) next.
mirrorcal_add_library(pipeline
  SOURCES
    src/fusion.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::datasets)
