# FindOpenCV: OpenCV for find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs).
#
# Debian 12 splits OpenCV by module: libopencv-{core,imgproc,imgcodecs}-dev (what
# scripts/install-deps.sh installs) carry the headers and libraries, but OpenCV's CMake config
# (OpenCVConfig.cmake) is only in the libopencv-dev meta package, which pulls every other module
# (dnn, viz, contrib, ...; 52 more packages). This module uses OpenCV's own config when it is
# there, and otherwise defines the requested modules as imported targets `opencv_<module>`, the
# names the config defines, so `${OpenCV_LIBS}` links the same either way.
find_package(OpenCV CONFIG QUIET COMPONENTS ${OpenCV_FIND_COMPONENTS})
if(OpenCV_FOUND)
  return()
endif()

find_path(OpenCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4)
set(OpenCV_LIBS)
foreach(module IN LISTS OpenCV_FIND_COMPONENTS)
  find_library(OpenCV_${module}_LIBRARY opencv_${module})
  if(OpenCV_${module}_LIBRARY AND OpenCV_INCLUDE_DIR)
    set(OpenCV_${module}_FOUND TRUE)
    if(NOT TARGET opencv_${module})
      add_library(opencv_${module} SHARED IMPORTED)
      set_target_properties(opencv_${module} PROPERTIES
        IMPORTED_LOCATION "${OpenCV_${module}_LIBRARY}"
        INTERFACE_INCLUDE_DIRECTORIES "${OpenCV_INCLUDE_DIR}")
    endif()
    list(APPEND OpenCV_LIBS opencv_${module})
  endif()
endforeach()

include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(OpenCV REQUIRED_VARS OpenCV_INCLUDE_DIR HANDLE_COMPONENTS)
