# The Python package dedode_cpp (docs/PYTHON.md): the compiled core `_core` (pybind11, numpy
# in / out) next to the package's Python files in <build>/python/dedode_cpp, importable with
# PYTHONPATH=<build>/python; setup.py at the top level packs that folder for `pip install .`.
pybind11_add_module(dedode_python MODULE module.cc arrays.cc)
target_link_libraries(dedode_python PRIVATE dedode_core)
target_include_directories(dedode_python PRIVATE ${CMAKE_BINARY_DIR}/generated)
set(DEDODE_PYTHON_PACKAGE_DIR ${CMAKE_BINARY_DIR}/python/dedode_cpp)
# $ORIGIN first: an installed wheel carries libdedode_core next to _core; in the build tree
# CMake's own entry finds it in the build folder.
set_target_properties(dedode_python PROPERTIES OUTPUT_NAME _core LIBRARY_OUTPUT_DIRECTORY ${DEDODE_PYTHON_PACKAGE_DIR}
                                               BUILD_RPATH "\$ORIGIN")
file(GLOB _dedode_py_files CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/python/dedode_cpp/*.py)
set(_dedode_py_copies)
foreach(_f ${_dedode_py_files})
  get_filename_component(_n ${_f} NAME)
  add_custom_command(OUTPUT ${DEDODE_PYTHON_PACKAGE_DIR}/${_n} COMMAND ${CMAKE_COMMAND} -E copy ${_f}
                             ${DEDODE_PYTHON_PACKAGE_DIR}/${_n} DEPENDS ${_f} VERBATIM)
  list(APPEND _dedode_py_copies ${DEDODE_PYTHON_PACKAGE_DIR}/${_n})
endforeach()
add_custom_target(dedode_python_files ALL DEPENDS ${_dedode_py_copies})
add_dependencies(dedode_python dedode_python_files)

if(DEDODE_BUILD_TESTS)
  # The pytest suite (python/tests): against the build tree's package and CLI. pytest's exit
  # code 5 ("no tests ran") fails the test like any other non-zero code.
  add_test(NAME python.pytest
           COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider -rs ${PROJECT_SOURCE_DIR}/python/tests)
  set_tests_properties(python.pytest PROPERTIES TIMEOUT 900 LABELS "python;shared"
    ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;DEDODE_CLI=$<TARGET_FILE:dedode_cli>;DEDODE_SHARED_DIR=${DEDODE_SHARED_DIR};DEDODE_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endif()
