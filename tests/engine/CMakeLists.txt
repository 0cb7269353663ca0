# tests/engine — test executables are added with lam_test().
