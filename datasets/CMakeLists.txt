mirrorcal_add_library(datasets
  SOURCES
    # capture format (capture_io)
    src/capture.cpp
    # cell model and simulator
  PUBLIC_DEPS mirrorcal::geometry
  PRIVATE_DEPS yaml-cpp Threads::Threads)
