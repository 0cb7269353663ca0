# Level kernels: properties of each C twin / CL kernel (polar, ops) and CL vs
# C agreement (agree), in one executable so the OpenCL kernels compile once.
lam_test(test_levels test_levels_main.c test_levels_polar.c test_levels_ops.c
         test_levels_agree.c test_levels_util.c)
