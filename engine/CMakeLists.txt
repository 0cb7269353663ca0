# engine/ — every *.c here is part of the engine library.
file(GLOB LAM_ENGINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.c)
target_sources(lamina_engine PRIVATE ${LAM_ENGINE_SOURCES})
