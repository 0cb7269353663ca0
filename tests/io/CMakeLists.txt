# tests/io — test executables are added with lam_test().
