target_sources(lamina_engine PRIVATE
  ctx.c
  mesh.c
  topology.c
  domain.c
  solver.c
  stack.c
  decompose.c
  region.c)
