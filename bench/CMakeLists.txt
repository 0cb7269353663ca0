# Benchmarks: one driver per stage; each prints a table of figures.
function(lam_bench name)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR} ${CHOLMOD_INCLUDE_DIR})
  target_compile_definitions(${name} PRIVATE _POSIX_C_SOURCE=200809L)
  target_link_libraries(${name} PRIVATE lamina_engine OpenMP::OpenMP_C)
endfunction()

lam_bench(bench_io io.c)
