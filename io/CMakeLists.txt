# io/ — mesh file formats (OFF, OBJ, PLY, STL), atomic file writing.
target_sources(lamina_engine PRIVATE
  mesh_io.c
  textscan.c
  atomic.c
  off.c
  obj.c
  ply.c
  stl.c
  stack_h5.c
  vtkhdf.c
  idlist.c)
