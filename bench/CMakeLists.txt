# Benchmarks: one driver per stage; each prints a table of figures.
function(lam_bench name)
  add_executable(${name} ${ARGN})
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR} ${CHOLMOD_INCLUDE_DIR})
  target_compile_definitions(${name} PRIVATE _POSIX_C_SOURCE=200809L)
  target_link_libraries(${name} PRIVATE lamina_engine OpenMP::OpenMP_C)
endfunction()

lam_bench(bench_io io.c)

# Solver strategies side by side, with Eigen's simplicial solvers when
# available (C++ only here, never in the engine).
lam_bench(bench_solver solver.c)
target_compile_definitions(bench_solver PRIVATE LAM_CGAL_DATA="${LAM_CGAL_DIR}")
find_path(EIGEN3_INCLUDE_DIR Eigen/Sparse PATH_SUFFIXES eigen3)
include(CheckLanguage)
check_language(CXX)
if(LAM_BENCH_EIGEN AND EIGEN3_INCLUDE_DIR AND CMAKE_CXX_COMPILER)
  enable_language(CXX)
  target_sources(bench_solver PRIVATE eigen.cpp)
  target_include_directories(bench_solver PRIVATE ${EIGEN3_INCLUDE_DIR})
  target_compile_definitions(bench_solver PRIVATE LAM_HAVE_EIGEN=1)
  set_source_files_properties(eigen.cpp PROPERTIES COMPILE_OPTIONS "-O3;-DNDEBUG")
endif()
lam_bench(bench_kernels kernels.c)

# Level kernels (encode, polar, weight, compose, deform): CL vs C twins.
lam_bench(bench_levels levels.c)
lam_bench(bench_stack_io stack_io.c)
target_compile_definitions(bench_stack_io PRIVATE LAM_CGAL_DATA="${LAM_CGAL_DIR}")
lam_bench(bench_rebuild rebuild.c)
# Job tasks, one child process each: predicted vs measured peak memory.
lam_bench(bench_job_mem job_mem.c)
target_link_libraries(bench_job_mem PRIVATE lamina_jobs)
