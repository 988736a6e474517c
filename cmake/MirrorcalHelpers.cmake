# Helpers shared by every mirrorcal target.

# Warnings (as errors when MIRRORCAL_WERROR) on our own targets only, PRIVATE so that
# consumers and third-party headers are never affected.
function(mirrorcal_warnings target)
  # -Wshadow=local is GCC's spelling (clang, used by the fuzz preset, has no such option).
  set(shadow "")
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    set(shadow -Wshadow=local)
  endif()
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic ${shadow}
    -Wno-unused-parameter)
  if(MIRRORCAL_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  # GCC 12 reports -Wmaybe-uninitialized false positives inside libstdc++ (std::regex,
  # std::function) when the sanitizers change inlining; keep the sanitizer build's -Werror for
  # everything else.
  if(CMAKE_CXX_FLAGS MATCHES "-fsanitize" AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    target_compile_options(${target} PRIVATE -Wno-maybe-uninitialized)
  endif()
endfunction()

# mirrorcal_add_library(<folder-name> SOURCES ... PUBLIC_DEPS ... PRIVATE_DEPS ...)
# Creates the shared library mirrorcal_<name> with alias mirrorcal::<name>, headers under
# <folder>/include/mirrorcal/<name>/, and installs/exports it. Shared, so that PRIVATE_DEPS
# (PCL, FLANN, Ceres, NLopt, yaml-cpp) stay inside the library: a consumer of the installed
# package needs only what the public headers use (Eigen).
function(mirrorcal_add_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(mirrorcal_${name} SHARED ${ARG_SOURCES})
  add_library(mirrorcal::${name} ALIAS mirrorcal_${name})
  set_target_properties(mirrorcal_${name} PROPERTIES EXPORT_NAME ${name}
    OUTPUT_NAME mirrorcal_${name})
  target_include_directories(mirrorcal_${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  target_link_libraries(mirrorcal_${name} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  target_compile_features(mirrorcal_${name} PUBLIC cxx_std_17)
  mirrorcal_warnings(mirrorcal_${name})
  install(TARGETS mirrorcal_${name} EXPORT mirrorcalTargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
    RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
endfunction()
