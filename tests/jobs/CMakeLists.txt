# tests/jobs — job files and the batch runner (link lamina_jobs).
lam_test(test_deformspec test_deformspec.c)
target_link_libraries(test_deformspec PRIVATE lamina_jobs)
lam_test(test_job test_job.c)
target_link_libraries(test_job PRIVATE lamina_jobs)
