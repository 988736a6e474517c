# FindOpenCV: the OpenCV modules mirrorcal uses (core, imgproc, imgcodecs), from Debian's
# libopencv-{core,imgproc,imgcodecs}-dev. Debian ships OpenCV's own CMake config
# (OpenCVConfig.cmake) only in the meta-package libopencv-dev, which pulls every other module;
# this module uses that config when it is present and otherwise finds the headers and the
# requested libraries itself. Either way it defines the imported targets opencv_<component>
# (the config's names), OpenCV_LIBS, OpenCV_INCLUDE_DIRS and OpenCV_FOUND.
find_package(OpenCV CONFIG QUIET COMPONENTS ${OpenCV_FIND_COMPONENTS})
if(OpenCV_FOUND)
  return()
endif()

find_path(OpenCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4)
set(_opencv_required_vars OpenCV_INCLUDE_DIR)
set(OpenCV_LIBS)
foreach(_comp IN LISTS OpenCV_FIND_COMPONENTS)
  find_library(OpenCV_${_comp}_LIBRARY NAMES opencv_${_comp})
  list(APPEND _opencv_required_vars OpenCV_${_comp}_LIBRARY)
  if(OpenCV_${_comp}_LIBRARY AND OpenCV_INCLUDE_DIR)
    set(OpenCV_${_comp}_FOUND TRUE)
    if(NOT TARGET opencv_${_comp})
      add_library(opencv_${_comp} UNKNOWN IMPORTED)
      set_target_properties(opencv_${_comp} PROPERTIES
        IMPORTED_LOCATION "${OpenCV_${_comp}_LIBRARY}"
        INTERFACE_INCLUDE_DIRECTORIES "${OpenCV_INCLUDE_DIR}")
    endif()
    list(APPEND OpenCV_LIBS opencv_${_comp})
  endif()
endforeach()

include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(OpenCV REQUIRED_VARS ${_opencv_required_vars} HANDLE_COMPONENTS)
set(OpenCV_INCLUDE_DIRS ${OpenCV_INCLUDE_DIR})
mark_as_advanced(OpenCV_INCLUDE_DIR)
unset(_opencv_required_vars)
