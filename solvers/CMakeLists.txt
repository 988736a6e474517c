# mirrorcal::solvers: generic estimation pieces (kd-tree, point-cloud utilities, RANSAC, ICP).
# FLANN and PCL stay in .cpp files; the public headers speak Eigen.
# FLANN's kd-tree is used header-only; its serialization headers need lz4.
find_path(FLANN_INCLUDE_DIR flann/flann.hpp REQUIRED)
find_library(LZ4_LIBRARY lz4 REQUIRED)
mirrorcal_add_library(solvers
  SOURCES
    src/kdtree.cpp
    src/cloud.cpp
    src/features.cpp
    src/ransac.cpp
    src/rigid_icp.cpp
    src/reflection_icp.cpp
    src/projective_index.cpp
  PUBLIC_DEPS mirrorcal::geometry
  PRIVATE_DEPS ${LZ4_LIBRARY} Threads::Threads)
target_include_directories(mirrorcal_solvers SYSTEM PRIVATE ${FLANN_INCLUDE_DIR})
# PCL (FPFH only, in src/features.cpp) is linked PRIVATE: no PCL header reaches users.
find_package(PCL 1.10 REQUIRED COMPONENTS common features kdtree search registration)
target_include_directories(mirrorcal_solvers SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(mirrorcal_solvers PRIVATE ${PCL_DEFINITIONS})
target_link_libraries(mirrorcal_solvers PRIVATE ${PCL_LIBRARIES})
