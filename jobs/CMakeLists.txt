# jobs/ — the `lamina` command line and the batch runner (every *.c here).
find_library(JANSSON_LIBRARY jansson REQUIRED)
find_path(JANSSON_INCLUDE_DIR jansson.h REQUIRED)
file(GLOB LAM_JOBS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.c)
add_executable(lamina ${LAM_JOBS_SOURCES})
target_compile_definitions(lamina PRIVATE _POSIX_C_SOURCE=200809L)
target_include_directories(lamina PRIVATE ${CMAKE_SOURCE_DIR} ${JANSSON_INCLUDE_DIR})
target_link_libraries(lamina PRIVATE lamina_engine ${JANSSON_LIBRARY} OpenMP::OpenMP_C)
