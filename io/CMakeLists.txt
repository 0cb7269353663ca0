# io/ — mesh file formats, HDF5 stacks, VTKHDF, atomic file writing: every *.c here.
file(GLOB LAM_IO_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.c)
target_sources(lamina_engine PRIVATE ${LAM_IO_SOURCES})
