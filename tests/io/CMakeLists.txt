# tests/io — mesh file readers and writers, atomic writes, robustness.
lam_test(test_io_read test_read.c)
lam_test(test_io_roundtrip test_roundtrip.c)
lam_test(test_io_textscan test_textscan.c)
lam_test(test_io_malformed test_malformed.c)
lam_test(test_io_atomic test_atomic.c)
lam_test(test_io_fuzz test_fuzz.c)
# HDF5 stack files, VTKHDF output, id lists (the test edits files with the HDF5 API itself).
lam_test(test_stack_h5 test_stack_h5.c)
target_include_directories(test_stack_h5 SYSTEM PRIVATE ${HDF5_C_INCLUDE_DIRS})
target_link_libraries(test_stack_h5 PRIVATE ${HDF5_C_LIBRARIES})

# libFuzzer target (Clang only): cmake -DCMAKE_C_COMPILER=clang -DLAM_FUZZ=ON
option(LAM_FUZZ "Build the libFuzzer target fuzz_mesh (needs Clang)" OFF)
if(LAM_FUZZ AND CMAKE_C_COMPILER_ID MATCHES "Clang")
  # the readers are compiled in here so they get the coverage instrumentation
  set(io ${CMAKE_SOURCE_DIR}/io)
  add_executable(fuzz_mesh fuzz_mesh.c ${io}/mesh_io.c ${io}/textscan.c ${io}/atomic.c
                 ${io}/off.c ${io}/obj.c ${io}/ply.c ${io}/stl.c)
  target_compile_definitions(fuzz_mesh PRIVATE _POSIX_C_SOURCE=200809L)
  target_compile_options(fuzz_mesh PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(fuzz_mesh PRIVATE -fsanitize=fuzzer,address,undefined)
  target_include_directories(fuzz_mesh PRIVATE ${CMAKE_SOURCE_DIR})
  target_link_libraries(fuzz_mesh PRIVATE lamina_engine OpenMP::OpenMP_C)
endif()
