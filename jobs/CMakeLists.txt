# jobs/ — the `lamina` command line and the batch runner. Every *.c here
# except main.c goes into lamina_jobs, so tests can link the commands.
find_library(JANSSON_LIBRARY jansson REQUIRED)
find_path(JANSSON_INCLUDE_DIR jansson.h REQUIRED)
file(GLOB LAM_JOBS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.c)
list(REMOVE_ITEM LAM_JOBS_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/main.c)
add_library(lamina_jobs STATIC ${LAM_JOBS_SOURCES})
target_compile_definitions(lamina_jobs PUBLIC _POSIX_C_SOURCE=200809L)
target_include_directories(lamina_jobs PUBLIC ${CMAKE_SOURCE_DIR} ${JANSSON_INCLUDE_DIR})
target_link_libraries(lamina_jobs PUBLIC lamina_engine ${JANSSON_LIBRARY} OpenMP::OpenMP_C)
add_executable(lamina main.c)
target_link_libraries(lamina PRIVATE lamina_jobs)
# Job steps whose implementation is not in this tree yet get stand-ins that
# reject them at validation (jobs/job_fallback.c).
foreach(part "LAM_NO_RECIPE:jobs/recipe.c" "LAM_NO_DEFORMSPEC:jobs/deformspec.c"
             "LAM_NO_RETARGET:engine/retarget.c")
  string(REPLACE ":" ";" part "${part}")
  list(GET part 0 def)
  list(GET part 1 file)
  if(NOT EXISTS ${CMAKE_SOURCE_DIR}/${file})
    target_compile_definitions(lamina_jobs PRIVATE ${def})
  endif()
endforeach()
