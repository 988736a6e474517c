# The Python package `mirrorcal`: python/mirrorcal/*.py plus the compiled extension
# `mirrorcal._mirrorcal` (pybind11, from Debian's pybind11-dev), built against Debian's
# /usr/bin/python3 (where python3-numpy, -matplotlib and -pytest live; a `python3` earlier on
# PATH may be another interpreter: docs/PITFALLS in docs/python.md). Override with
# -DPython_EXECUTABLE=/path/to/python3.
#
# Build tree: build/<preset>/python/mirrorcal/ holds the package (PYTHONPATH=build/<preset>/python).
# Install: <prefix>/${MIRRORCAL_PYTHON_INSTALL_DIR}/mirrorcal/, by default
# lib/python3.X/dist-packages on Debian (on sys.path for the prefixes /usr and /usr/local) and
# the interpreter's site-packages layout elsewhere; the extension finds the installed
# libmirrorcal_*.so through a relative RPATH.

if(NOT DEFINED Python_EXECUTABLE)
  find_program(MIRRORCAL_DEBIAN_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
  if(MIRRORCAL_DEBIAN_PYTHON)
    set(Python_EXECUTABLE "${MIRRORCAL_DEBIAN_PYTHON}")
  endif()
endif()
find_package(Python 3.7 COMPONENTS Interpreter Development.Module)
set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 2.6 CONFIG)
if(NOT Python_FOUND OR NOT pybind11_FOUND)
  message(WARNING "mirrorcal: Python bindings skipped (need python3-dev and pybind11-dev; "
                  "scripts/install-deps.sh installs them, or -DMIRRORCAL_BUILD_PYTHON=OFF)")
  return()
endif()

pybind11_add_module(mirrorcal_python MODULE NO_EXTRAS
  src/module.cpp src/bind_geometry.cpp src/bind_datasets.cpp src/bind_calib.cpp
  src/bind_studies.cpp)
target_link_libraries(mirrorcal_python PRIVATE mirrorcal::studies mirrorcal::calib
  mirrorcal::datasets mirrorcal::geometry)
target_compile_definitions(mirrorcal_python PRIVATE MIRRORCAL_VERSION="${PROJECT_VERSION}")
mirrorcal_warnings(mirrorcal_python)
set(MIRRORCAL_PYTHON_BUILD_DIR "${CMAKE_CURRENT_BINARY_DIR}")
set_target_properties(mirrorcal_python PROPERTIES
  OUTPUT_NAME _mirrorcal
  LIBRARY_OUTPUT_DIRECTORY "${MIRRORCAL_PYTHON_BUILD_DIR}/mirrorcal")

# The pure-Python part, copied into the build tree at build time (edits show up on rebuild).
set(MIRRORCAL_PY_SOURCES mirrorcal/__init__.py mirrorcal/studies.py)
set(copied)
foreach(f ${MIRRORCAL_PY_SOURCES})
  add_custom_command(OUTPUT "${MIRRORCAL_PYTHON_BUILD_DIR}/${f}"
    COMMAND ${CMAKE_COMMAND} -E copy "${CMAKE_CURRENT_SOURCE_DIR}/${f}"
            "${MIRRORCAL_PYTHON_BUILD_DIR}/${f}"
    DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/${f}")
  list(APPEND copied "${MIRRORCAL_PYTHON_BUILD_DIR}/${f}")
endforeach()
add_custom_target(mirrorcal_python_sources ALL DEPENDS ${copied})
add_dependencies(mirrorcal_python mirrorcal_python_sources)

# Install directory relative to the prefix.
if(NOT MIRRORCAL_PYTHON_INSTALL_DIR)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c
      "import sysconfig, os, sys
v = '%d.%d' % sys.version_info[:2]
if 'deb_system' in sysconfig.get_scheme_names():
    print('lib/python' + v + '/dist-packages')
else:
    p = sysconfig.get_path('platlib', 'posix_prefix', vars={'base': '/P', 'platbase': '/P'})
    print(os.path.relpath(p, '/P'))"
    OUTPUT_VARIABLE _pydir OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _pyres)
  if(NOT _pyres EQUAL 0 OR _pydir STREQUAL "")
    set(_pydir "lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/site-packages")
  endif()
  set(MIRRORCAL_PYTHON_INSTALL_DIR "${_pydir}" CACHE STRING
      "Where the mirrorcal Python package is installed, relative to CMAKE_INSTALL_PREFIX")
endif()
file(RELATIVE_PATH _rpath "/P/${MIRRORCAL_PYTHON_INSTALL_DIR}/mirrorcal" "/P/${CMAKE_INSTALL_LIBDIR}")
set_target_properties(mirrorcal_python PROPERTIES INSTALL_RPATH "$ORIGIN/${_rpath}")
install(TARGETS mirrorcal_python LIBRARY DESTINATION "${MIRRORCAL_PYTHON_INSTALL_DIR}/mirrorcal")
install(FILES ${MIRRORCAL_PY_SOURCES} DESTINATION "${MIRRORCAL_PYTHON_INSTALL_DIR}/mirrorcal")
message(STATUS "mirrorcal: Python bindings for ${Python_EXECUTABLE} (${Python_VERSION}), "
               "installed to <prefix>/${MIRRORCAL_PYTHON_INSTALL_DIR}")

# pytest from CTest (python3-pytest): `make test` / `ctest` run the Python tests, and the
# example draws its figure with a small sweep.
if(MIRRORCAL_BUILD_TESTS)
  set(_pyenv "PYTHONPATH=${MIRRORCAL_PYTHON_BUILD_DIR}"
             "MIRRORCAL_TEST_DATA_DIR=${PROJECT_SOURCE_DIR}/datasets/testdata"
             "PYTHONDONTWRITEBYTECODE=1")
  add_test(NAME python.pytest
    COMMAND "${Python_EXECUTABLE}" -m pytest -q -p no:cacheprovider
            "${CMAKE_CURRENT_SOURCE_DIR}/tests" --basetemp "${CMAKE_CURRENT_BINARY_DIR}/pytest-tmp")
  set_tests_properties(python.pytest PROPERTIES LABELS "unit;python" ENVIRONMENT "${_pyenv}"
    TIMEOUT 600)
  add_test(NAME python.example.error_vs_mirror_angle
    COMMAND "${Python_EXECUTABLE}" "${PROJECT_SOURCE_DIR}/examples/python/error_vs_mirror_angle.py"
            --angles-deg=-3,0,3 --runs 1 --decimation 4 --methods constrained --min-converged 3
            --out "${CMAKE_CURRENT_BINARY_DIR}/error_vs_mirror_angle.png")
  set_tests_properties(python.example.error_vs_mirror_angle PROPERTIES LABELS "heavy;python"
    ENVIRONMENT "${_pyenv}" TIMEOUT 600)
endif()
