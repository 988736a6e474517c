# mirrorcal::calib: everything that produces or checks a calibration: split and selection,
# RANSAC initialisation, ICP, the joint NLS (Ceres), the paper's rigid method, problems from
# captures, the calibration file (yaml-cpp), and the calibration pose search with its sensing
# backends (NLopt). The public headers speak Eigen; Ceres, yaml-cpp and NLopt are private.
find_package(Ceres REQUIRED)
find_package(NLopt REQUIRED)
mirrorcal_add_library(calib
  SOURCES
    src/calibrate.cpp
    src/options.cpp
    src/select.cpp
    src/ransac_init.cpp
    src/start_search.cpp
    src/joint_refinement.cpp
    src/dense_refinement.cpp
    src/model_misfit.cpp
    src/nls.cpp
    src/gates.cpp
    src/rigid.cpp
    src/capture_problem.cpp
    src/calibration_file.cpp
    src/sensing_backend.cpp
    src/pose_search.cpp
    src/score.cpp
    src/report.cpp
    src/recalibrate.cpp
    src/reaim.cpp
  PUBLIC_DEPS mirrorcal::solvers mirrorcal::datasets
  PRIVATE_DEPS Ceres::ceres yaml-cpp NLopt::nlopt Threads::Threads)
# The nightly job names the version in the calibrations it installs.
target_compile_definitions(mirrorcal_calib PRIVATE MIRRORCAL_VERSION="${PROJECT_VERSION}")
