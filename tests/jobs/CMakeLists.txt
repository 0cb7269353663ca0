# tests/jobs — job files and the batch runner (link lamina_jobs).
# test_job runs every step kind: it needs the recipes, deformation specs and
# re-targeting (see jobs/job_fallback.c).
if(EXISTS ${CMAKE_SOURCE_DIR}/jobs/recipe.c AND EXISTS ${CMAKE_SOURCE_DIR}/jobs/deformspec.c
   AND EXISTS ${CMAKE_SOURCE_DIR}/engine/retarget.c)
  lam_test(test_job test_job.c)
  target_link_libraries(test_job PRIVATE lamina_jobs)
endif()
