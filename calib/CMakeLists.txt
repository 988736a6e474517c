# mirrorcal::calib: mirror displacement calibration. Ceres is public only through cost.hpp
# (for Jacobian tests); everything else speaks Eigen.
find_package(Ceres REQUIRED)
mirrorcal_add_library(calib
  SOURCES
    src/calibrate.cpp
    src/nls.cpp
    src/ransac_init.cpp
    src/rigid.cpp
    src/select.cpp
  PUBLIC_DEPS mirrorcal::solvers Ceres::ceres)
