/*
 * smooth_priv.h — neighbourhoods shared by the smoothers (engine/smooth.c,
 * engine/neighbors.c), engine/decompose.c and engine/region.c
 * (library-internal).
 */
#ifndef LAM_SMOOTH_PRIV_H
#define LAM_SMOOTH_PRIV_H

#include "internal.h"

/* Vertex adjacency in CSR from a topology's edge list: the neighbours of v
 * are adj[off[v] .. off[v+1]), increasing. The caller frees both. */
int lam__vertex_adjacency(lam_ctx *ctx, const lam_topology *t, int32_t **off, int32_t **adj);

/* Spatial hash of n points P (n by 3) in cubic cells of side cell (> 0):
 * nbuckets = a power of two >= n, point i in bucket lam__cell_hash(floor((P_i
 * - lo) / cell)) (kernels/smooth.h), bucket b = ids[off[b] .. off[b+1]) in
 * increasing order. Near-linear: one counting sort. */
typedef struct lam__phash {
  uint32_t nbuckets;
  int32_t *off, *ids;
  double cell, lo[3];
} lam__phash;

int lam__phash_build(lam_ctx *ctx, lam__phash *h, int32_t n, const double *P, double cell);
void lam__phash_free(lam__phash *h);

/* Smooths positions Y (#V by 3, in place; connectivity of m, whose own
 * positions are not read) with smoother o. inside (#F, nullable = all)
 * marks the triangles of the region. moved (#V, nullable) as lam_smooth. */
int lam__smooth(lam_ctx *ctx, const lam_mesh *m, const lam_smooth_opts *o, const uint8_t *inside,
                double *Y, uint8_t *moved);

#endif
