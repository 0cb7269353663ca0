# Unit tests (cmocka). Layout mirrors the source tree.
find_library(CMOCKA_LIBRARY cmocka REQUIRED)
find_path(CMOCKA_INCLUDE_DIR cmocka.h REQUIRED)

add_library(lamina_fixtures STATIC fixtures.c)
target_include_directories(lamina_fixtures PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR} ${CMOCKA_INCLUDE_DIR})
target_compile_definitions(lamina_fixtures PUBLIC
  _POSIX_C_SOURCE=200809L
  LAM_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
  LAM_CGAL_DATA="${LAM_CGAL_DIR}")
target_link_libraries(lamina_fixtures PUBLIC lamina_engine ${CMOCKA_LIBRARY})

# lam_test(NAME src... [LABELS l...]): one cmocka executable = one ctest.
function(lam_test name)
  cmake_parse_arguments(T "" "" "LABELS" ${ARGN})
  add_executable(${name} ${T_UNPARSED_ARGUMENTS})
  target_include_directories(${name} PRIVATE ${CMAKE_BINARY_DIR} ${CHOLMOD_INCLUDE_DIR})
  target_link_libraries(${name} PRIVATE lamina_fixtures OpenMP::OpenMP_C)
  add_test(NAME ${name} COMMAND ${name})
  # Each test gets its own PoCL cache so parallel ctest runs never share one.
  # use_tls=0: GCC 12's LeakSanitizer misreads the dynamic TLS of the
  # libraries PoCL dlopens and crashes its tracer at exit in some process
  # layouts (seen with a longer POCL_CACHE_DIR path); lamina keeps no heap
  # block reachable from thread-local storage only.
  set_tests_properties(${name} PROPERTIES
    ENVIRONMENT "POCL_CACHE_DIR=${CMAKE_BINARY_DIR}/pocl-cache/${name};CMOCKA_MESSAGE_OUTPUT=stdout;LSAN_OPTIONS=suppressions=${CMAKE_SOURCE_DIR}/tests/lsan.supp:print_suppressions=0:use_tls=0"
    TIMEOUT 600)
  if(T_LABELS)
    set_tests_properties(${name} PROPERTIES LABELS "${T_LABELS}")
  endif()
endfunction()

add_subdirectory(io)
add_subdirectory(engine)
add_subdirectory(kernels)
add_subdirectory(cli)
add_subdirectory(jobs)
add_subdirectory(slurm)
