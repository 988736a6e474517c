# mirrorcal::pipeline: jobs that combine the data layer and the estimators (problem building
# from captures, simulated calibration runs, calibration files, fused clouds).
mirrorcal_add_library(pipeline
  SOURCES
    src/calibration_file.cpp
    src/capture_problem.cpp
    src/eval_set.cpp
    src/fusion.cpp
  PUBLIC_DEPS mirrorcal::calib mirrorcal::datasets
  PRIVATE_DEPS yaml-cpp)

# Calibration pose search (Algorithm 1 and NLopt). NLopt stays PRIVATE: no NLopt header in
# the public API.
find_package(NLopt REQUIRED)
target_sources(mirrorcal_pipeline PRIVATE src/sensing_backend.cpp src/pose_search.cpp)
target_link_libraries(mirrorcal_pipeline PRIVATE NLopt::nlopt)

# Pose-selection and mirror-angle studies (study.hpp, docs/studies.md).
find_package(Threads REQUIRED)
target_sources(mirrorcal_pipeline PRIVATE src/study.cpp)
target_link_libraries(mirrorcal_pipeline PRIVATE Threads::Threads)
