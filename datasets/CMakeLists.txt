mirrorcal_add_library(datasets
  SOURCES
    # capture format (capture_io)
    src/capture_io.cpp
    src/capture.cpp
    # cell model and simulator
    src/cell.cpp
    src/simulator.cpp
  PUBLIC_DEPS mirrorcal::geometry
  PRIVATE_DEPS yaml-cpp Threads::Threads)
