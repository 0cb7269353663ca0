# Kernels: every *.cl here is embedded into the library at build time
# (common.cl first); editing a .cl file rebuilds the embedded source.
# common.cl first, then every other kernel file in name order.
file(GLOB LAM_CL_OTHERS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cl)
list(REMOVE_ITEM LAM_CL_OTHERS ${CMAKE_CURRENT_SOURCE_DIR}/common.cl)
list(SORT LAM_CL_OTHERS)
set(LAM_CL_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/common.cl ${LAM_CL_OTHERS})
set(LAM_CL_EMBED ${CMAKE_BINARY_DIR}/kernels/cl_sources.h)
# The list goes to embed.cmake '|'-separated: a ';' would split the shell
# command into separate arguments.
string(REPLACE ";" "|" LAM_CL_SOURCES_ARG "${LAM_CL_SOURCES}")
add_custom_command(
  OUTPUT ${LAM_CL_EMBED}
  COMMAND ${CMAKE_COMMAND} -DOUT=${LAM_CL_EMBED} "-DSOURCES=${LAM_CL_SOURCES_ARG}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  DEPENDS ${LAM_CL_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  COMMENT "Embedding OpenCL kernels"
  VERBATIM)
add_custom_target(lamina_cl_embed DEPENDS ${LAM_CL_EMBED})
add_dependencies(lamina_engine lamina_cl_embed)
# Host side of the kernels: dispatchers and their plain-C twins (every *.c).
file(GLOB LAM_KERNEL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.c)
target_sources(lamina_engine PRIVATE ${LAM_KERNEL_SOURCES})
