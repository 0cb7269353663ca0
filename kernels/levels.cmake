# Level kernels (issue "Detail levels"): dispatchers and C twins; the OpenCL
# source kernels/levels.cl is embedded with the other *.cl files.
target_sources(lamina_engine PRIVATE ${CMAKE_CURRENT_LIST_DIR}/levels.c ${CMAKE_CURRENT_LIST_DIR}/ref_levels.c)
