# tests/jobs — job files and the batch runner (link lamina_jobs).
# test_job runs every step kind: it needs the recipes, deformation specs and
# re-targeting (see jobs/job_fallback.c).
if(EXISTS ${CMAKE_SOURCE_DIR}/jobs/recipe.c AND EXISTS ${CMAKE_SOURCE_DIR}/jobs/deformspec.c
   AND EXISTS ${CMAKE_SOURCE_DIR}/engine/retarget.c)
  lam_test(test_job test_job.c)
  target_link_libraries(test_job PRIVATE lamina_jobs)
endif()
# The runner against a fake job (fake_job.c implements jobs/job.h), so its
# tests need no real job and cannot pick up job.c from lamina_jobs.
find_library(LAM_TEST_JANSSON jansson REQUIRED)
set(LAM_RUNNER_SOURCES run.c pool.c report.c shard.c resume.c)
list(TRANSFORM LAM_RUNNER_SOURCES PREPEND ${CMAKE_SOURCE_DIR}/jobs/)
lam_test(test_runner test_runner.c fake_job.c ${LAM_RUNNER_SOURCES})
target_link_libraries(test_runner PRIVATE ${LAM_TEST_JANSSON})
