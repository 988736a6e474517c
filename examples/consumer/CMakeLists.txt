# A minimal outside project that uses an installed mirrorcal through find_package, exactly as a
# user would. CI builds it against `cmake --install` output to prove the package config works:
# it links the calibration library without finding PCL, Ceres, NLopt or yaml-cpp (and without
# the C language that Debian's PCL config needs), since those stay private to mirrorcal's
# shared libraries.
cmake_minimum_required(VERSION 3.25)
project(mirrorcal_consumer LANGUAGES CXX)
find_package(mirrorcal 0.1 REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE mirrorcal::calib)
