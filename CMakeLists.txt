# fiberfill's compiled core: one nanobind extension, fiberfill._core, built by
# scikit-build-core when the package is built (pip install ., python -m build).
cmake_minimum_required(VERSION 3.18...3.31)
project(fiberfill_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
find_package(Threads REQUIRED)

# NOMINSIZE: the kernels want -O3, not nanobind's default -Os for binding code.
nanobind_add_module(_core NB_STATIC NOMINSIZE
  src/native/module.cpp
  src/native/kernels.cpp
  src/native/sdf_kernels.cpp
  src/native/contact_kernels.cpp
  src/native/material_kernels.cpp
  src/native/flex_kernels.cpp
  src/native/drop_kernels.cpp
  src/native/text.cpp)
target_link_libraries(_core PRIVATE Threads::Threads)
# Bit-identical to the numba kernels they replace: IEEE arithmetic in the written order,
# no fused multiply-add, no fast-math.
if(MSVC)
  target_compile_options(_core PRIVATE /O2 /fp:precise)
else()
  target_compile_options(_core PRIVATE -O3 -ffp-contract=off -fno-fast-math -fno-math-errno
                                       -Wall -Wextra -Wno-unused-parameter)
endif()

install(TARGETS _core LIBRARY DESTINATION fiberfill)
