# tests/cli — the `lamina` command line as a user runs it: shell scripts
# that get the lamina binary (and extra arguments) on their command line.
# Each has its own PoCL cache, and PoCL/LLVM's leaks on a cold cache are
# suppressed under ASan as for the cmocka tests.
function(lam_cli_test name)
  add_test(NAME ${name} COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/${name}.sh $<TARGET_FILE:lamina> ${ARGN})
  set_tests_properties(${name} PROPERTIES
    ENVIRONMENT "POCL_CACHE_DIR=${CMAKE_BINARY_DIR}/pocl-cache/${name};LSAN_OPTIONS=suppressions=${CMAKE_SOURCE_DIR}/tests/lsan.supp:print_suppressions=0:use_tls=0"
    TIMEOUT 600)
endfunction()

lam_cli_test(test_cli)
lam_cli_test(test_stack_cli)
lam_cli_test(test_deform_cli)
lam_cli_test(test_recipe_cli ${LAM_CGAL_DIR} ${CMAKE_SOURCE_DIR}/jobs/examples)
lam_cli_test(test_run_cli)
