# tests/cli — test executables are added with lam_test().
