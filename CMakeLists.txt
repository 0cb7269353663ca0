cmake_minimum_required(VERSION 3.18)
project(lamina VERSION 0.1.0 LANGUAGES C)

# Options (all prefixed LAM_).
option(LAM_BUILD_TESTS    "Build the cmocka unit tests"                  ON)
option(LAM_BUILD_BENCH    "Build the benchmarks under bench/"            ON)
option(LAM_BENCH_EIGEN    "Build Eigen comparators in bench/ (needs C++ and libeigen3-dev)" ON)
option(LAM_SANITIZE       "Build with -fsanitize=address,undefined"      OFF)
option(LAM_WERROR         "Treat warnings as errors"                     OFF)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
if(LAM_WERROR)
  add_compile_options(-Werror)
endif()
if(LAM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(OpenMP REQUIRED COMPONENTS C)
find_package(OpenCL REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(MATH_LIBRARY m)

# The engine library: engine/ + kernels/ + io/ (one target, the public header is engine/lamina.h).
add_library(lamina_engine STATIC)
target_include_directories(lamina_engine
  PUBLIC  ${CMAKE_CURRENT_SOURCE_DIR}/engine
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR} ${CHOLMOD_INCLUDE_DIR})
target_compile_definitions(lamina_engine PRIVATE _POSIX_C_SOURCE=200809L CL_TARGET_OPENCL_VERSION=120)
target_link_libraries(lamina_engine
  PUBLIC  ${MATH_LIBRARY}
  PRIVATE OpenMP::OpenMP_C OpenCL::OpenCL ${CHOLMOD_LIBRARY} ${SUITESPARSECONFIG_LIBRARY})
target_include_directories(lamina_engine SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS})
target_link_libraries(lamina_engine PRIVATE ${HDF5_C_LIBRARIES})

# Real meshes: CGAL's data set from Debian's libcgal-demo (setup.sh installs
# it), unpacked into the build tree at configure time for tests and benches.
set(LAM_CGAL_TARBALL /usr/share/doc/libcgal-dev/data.tar.gz)
set(LAM_CGAL_DIR ${CMAKE_BINARY_DIR}/cgal-data/data/meshes)
if(EXISTS ${LAM_CGAL_TARBALL} AND NOT EXISTS ${LAM_CGAL_DIR}/fandisk.off)
  file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/cgal-data)
  execute_process(COMMAND tar xzf ${LAM_CGAL_TARBALL} data/meshes
                  WORKING_DIRECTORY ${CMAKE_BINARY_DIR}/cgal-data)
endif()

add_subdirectory(engine)
add_subdirectory(kernels)
add_subdirectory(io)
add_subdirectory(jobs)

if(LAM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LAM_BUILD_BENCH)
  add_subdirectory(bench)
endif()
