add_executable(lamina main.c cli_mesh.c cli_stack.c)
target_compile_definitions(lamina PRIVATE _POSIX_C_SOURCE=200809L)
target_include_directories(lamina PRIVATE ${CMAKE_SOURCE_DIR})
target_link_libraries(lamina PRIVATE lamina_engine)
