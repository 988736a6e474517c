# Benchmarks: Google Benchmark next to kernels; whole-pipeline benchmarks are apps that print
# their configuration, the baseline and the ratio measured in the same run.
find_package(benchmark REQUIRED)

function(mirrorcal_add_bench name)
  cmake_parse_arguments(ARG "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} benchmark::benchmark)
  mirrorcal_warnings(${name})
endfunction()

mirrorcal_add_bench(bench_geometry SOURCES bench_geometry.cpp DEPS mirrorcal::geometry)
mirrorcal_add_bench(bench_projective_index SOURCES bench_projective_index.cpp DEPS mirrorcal::solvers)
find_package(benchmark REQUIRED)

add_executable(bench_simulator bench_simulator.cpp)
target_link_libraries(bench_simulator PRIVATE mirrorcal::datasets benchmark::benchmark)
mirrorcal_warnings(bench_simulator)

# Capture loading against a plain fread of the same files (baseline), ratio printed at the end.
mirrorcal_add_bench(bench_capture_io SOURCES bench_capture_io.cpp DEPS mirrorcal::datasets)

# Whole-pipeline calibration benchmark (an app, not Google Benchmark): the acceptance protocol
# of docs/accuracy.md; prints its configuration, the paper's method as baseline and the ratios.
add_executable(bench_calibration bench_calibration.cpp)
target_link_libraries(bench_calibration PRIVATE mirrorcal::pipeline)
mirrorcal_warnings(bench_calibration)

# Initialisation range (issue 4: converge from +-15 deg and +-50 mm, or fail explicitly): an app
# printing each run's outcome (right / failed with its reason / WRONG) on the simulated cell.
add_executable(bench_init_range bench_init_range.cpp)
target_link_libraries(bench_init_range PRIVATE mirrorcal::pipeline)
mirrorcal_warnings(bench_init_range)

# Per-stage error on noise-free captures of varied scenes (a diagnostic app; calib internals).
find_package(Ceres REQUIRED)
add_executable(bench_bias bench_bias.cpp)
target_link_libraries(bench_bias PRIVATE mirrorcal::calib Ceres::ceres)
target_include_directories(bench_bias PRIVATE ${PROJECT_SOURCE_DIR}/calib/src)
mirrorcal_warnings(bench_bias)

# Calibration over varied scenes (scene grid): acceptance targets, honesty of the reported std,
# noise-free bias, and error over the full-data Cramér-Rao bound (an app).
add_executable(bench_scene_grid bench_scene_grid.cpp information_bound.cpp)
target_link_libraries(bench_scene_grid PRIVATE mirrorcal::calib)
mirrorcal_warnings(bench_scene_grid)
# The paper's method reproduced (ours-rigid) against ours-constrained and an independent Open3D
# implementation (bench/peers/open3d_paper_baseline.py, run when python3-open3d is present), on
# the same captures written to disk: docs/accuracy.md, "The paper's method, reproduced".
add_executable(bench_paper_baseline bench_paper_baseline.cpp)
target_link_libraries(bench_paper_baseline PRIVATE mirrorcal::calib)
target_compile_definitions(bench_paper_baseline PRIVATE
  MIRRORCAL_PEER_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/peers/open3d_paper_baseline.py")
mirrorcal_warnings(bench_paper_baseline)

# BEV box detection per sensing strategy on a generated evaluation set (an app): recall, IoU,
# false positives and target coverage; the figures of docs/occlusion.md, "BEV box detection".
add_executable(bev_detection bev_detection.cpp)
target_link_libraries(bev_detection PRIVATE mirrorcal::pipeline)
mirrorcal_warnings(bev_detection)
# Occlusion detection at 1280 x 1024 against one plain pass over the same cloud (issue 11: <= 3x),
# ratio printed.
mirrorcal_add_bench(bench_occlusion SOURCES bench_occlusion.cpp DEPS mirrorcal::pipeline)
# The nightly job's soak run: N simulated nights with random drift and faults (docs/nightly.md).
add_executable(soak_nightly soak_nightly.cpp)
target_link_libraries(soak_nightly PRIVATE mirrorcal::calib)

# Stage 7's tangent planes: the one-pass fit against the separate loops it replaced (same run;
# calib internals).
mirrorcal_add_bench(bench_dense_planes SOURCES bench_dense_planes.cpp DEPS mirrorcal::calib)
target_include_directories(bench_dense_planes PRIVATE ${PROJECT_SOURCE_DIR}/calib/src)

# The selection stages' kernels (the rounds' Ceres problem, RANSAC's normals and
# feature matching) against the paths they replaced, same run (calib internals for cost.hpp).
mirrorcal_add_bench(bench_select SOURCES bench_select.cpp DEPS mirrorcal::calib mirrorcal::solvers Ceres::ceres)
target_include_directories(bench_select PRIVATE ${PROJECT_SOURCE_DIR}/calib/src)
