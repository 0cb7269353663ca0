# tests/engine — test executables are added with lam_test().
lam_test(test_domain test_domain.c)
lam_test(test_topology test_topology.c)
lam_test(test_mesh test_mesh.c)
lam_test(test_solver test_solver.c)
lam_test(test_stack test_stack.c)
lam_test(test_region test_region.c)
lam_test(test_decompose test_decompose.c)
lam_test(test_smooth test_smooth.c)
