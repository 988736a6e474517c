mirrorcal_add_library(geometry
  SOURCES
    src/aiming.cpp
    src/error.cpp
    src/frames.cpp
    src/glass.cpp
    src/manifold.cpp
    src/metrics.cpp
    src/mirror.cpp
    src/termination.cpp
    src/tilt.cpp
  PUBLIC_DEPS Eigen3::Eigen Threads::Threads)
