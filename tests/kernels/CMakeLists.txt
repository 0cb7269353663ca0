# tests/kernels — the OpenCL runtime and the foundation kernels against their
# C twins. Test executables are added with lam_test().
add_library(lam_kfix STATIC kfix.c)
target_link_libraries(lam_kfix PUBLIC lamina_fixtures)
target_include_directories(lam_kfix PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

lam_test(test_clrt test_clrt.c)
target_link_libraries(test_clrt PRIVATE lam_kfix OpenCL::OpenCL)
lam_test(test_k_geometry test_k_geometry.c)
target_link_libraries(test_k_geometry PRIVATE lam_kfix)
lam_test(test_k_jacobian test_k_jacobian.c)
target_link_libraries(test_k_jacobian PRIVATE lam_kfix)
lam_test(test_k_divergence test_k_divergence.c)
target_link_libraries(test_k_divergence PRIVATE lam_kfix)

# The level kernels' tests (another issue) come in through levels.cmake.
include(${CMAKE_CURRENT_SOURCE_DIR}/levels.cmake OPTIONAL)
lam_test(test_k_smooth test_k_smooth.c)
target_link_libraries(test_k_smooth PRIVATE lam_kfix)
