# tests/kernels — test executables are added with lam_test().
include(${CMAKE_CURRENT_SOURCE_DIR}/levels.cmake OPTIONAL)
