# tests/cli — the `lamina` command line as a user runs it.
add_test(NAME test_cli COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_cli.sh $<TARGET_FILE:lamina>)
set_tests_properties(test_cli PROPERTIES
  ENVIRONMENT "POCL_CACHE_DIR=${CMAKE_BINARY_DIR}/pocl-cache/test_cli" TIMEOUT 600)
add_test(NAME test_stack_cli COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_stack_cli.sh $<TARGET_FILE:lamina>)
set_tests_properties(test_stack_cli PROPERTIES
  ENVIRONMENT "POCL_CACHE_DIR=${CMAKE_BINARY_DIR}/pocl-cache/test_stack_cli" TIMEOUT 600)
add_test(NAME test_recipe_cli COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/test_recipe_cli.sh $<TARGET_FILE:lamina>
         ${LAM_CGAL_DIR} ${CMAKE_SOURCE_DIR}/jobs/examples)
set_tests_properties(test_recipe_cli PROPERTIES
  ENVIRONMENT "POCL_CACHE_DIR=${CMAKE_BINARY_DIR}/pocl-cache/test_recipe_cli;LSAN_OPTIONS=suppressions=${CMAKE_SOURCE_DIR}/tests/lsan.supp:print_suppressions=0"
  TIMEOUT 600)
