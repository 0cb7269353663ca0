target_sources(lamina_engine PRIVATE
  mesh_io.c)
