/*
 * neighbors.c — neighbourhoods for the smoothers: vertex adjacency from the
 * edge list, and a spatial hash of points (triangle centroids) whose cells
 * have the side of the search radius, so a radius query visits the 27 cells
 * around a point: O(#F) to build, O(#F x neighbours) to query, never
 * O(#F^2) (Teschner et al. 2003, "Optimized spatial hashing").
 */
#include "smooth_priv.h"

#include <math.h>

#include "kernels/smooth.h"

int lam__vertex_adjacency(lam_ctx *ctx, const lam_topology *t, int32_t **off_out,
                          int32_t **adj_out) {
  int32_t nv = t->nv;
  int32_t *off = lam__calloc(ctx, (size_t)nv + 1, sizeof *off, "vertex adjacency offsets");
  int32_t *adj = lam__alloc(ctx, 2 * (size_t)t->ne + 1, sizeof *adj, "vertex adjacency");
  int32_t *cur = lam__alloc(ctx, (size_t)nv + 1, sizeof *cur, "adjacency cursors");
  if (!off || !adj || !cur) {
    free(off);
    free(adj);
    free(cur);
    return LAM_ENOMEM;
  }
  for (int32_t e = 0; e < t->ne; e++) {
    off[t->E[2 * (size_t)e] + 1]++;
    off[t->E[2 * (size_t)e + 1] + 1]++;
  }
  for (int32_t v = 0; v < nv; v++)
    off[v + 1] += off[v];
  memcpy(cur, off, sizeof *cur * (size_t)nv);
  /* edges are sorted (a < b, increasing): each list comes out increasing */
  for (int32_t e = 0; e < t->ne; e++) {
    int32_t a = t->E[2 * (size_t)e], b = t->E[2 * (size_t)e + 1];
    adj[cur[a]++] = b;
  }
  for (int32_t e = 0; e < t->ne; e++) {
    int32_t a = t->E[2 * (size_t)e], b = t->E[2 * (size_t)e + 1];
    adj[cur[b]++] = a;
  }
  /* the second pass appended smaller ids after larger ones: sort each list
   * (short: insertion sort) */
  for (int32_t v = 0; v < nv; v++)
    for (int32_t i = off[v] + 1; i < off[v + 1]; i++) {
      int32_t x = adj[i], j = i;
      while (j > off[v] && adj[j - 1] > x) {
        adj[j] = adj[j - 1];
        j--;
      }
      adj[j] = x;
    }
  free(cur);
  *off_out = off;
  *adj_out = adj;
  return LAM_OK;
}

void lam__phash_free(lam__phash *h) {
  free(h->off);
  free(h->ids);
  h->off = h->ids = NULL;
}

int lam__phash_build(lam_ctx *ctx, lam__phash *h, int32_t n, const double *P, double cell) {
  memset(h, 0, sizeof *h);
  if (!(cell > 0) || !isfinite(cell))
    return LAM_ERROR(ctx, LAM_EINVAL, "spatial hash cell %g must be finite and > 0", cell);
  uint32_t nb = 1;
  while (nb < (uint32_t)n && nb < (1u << 30))
    nb <<= 1;
  h->nbuckets = nb;
  h->cell = cell;
  for (int k = 0; k < 3; k++)
    h->lo[k] = INFINITY;
  for (int32_t i = 0; i < n; i++)
    for (int k = 0; k < 3; k++)
      h->lo[k] = fmin(h->lo[k], P[3 * (size_t)i + k]);
  if (n == 0) h->lo[0] = h->lo[1] = h->lo[2] = 0;
  /* cell coordinates must fit int32 (the kernels' int) */
  double hi = 0;
  for (int32_t i = 0; i < n; i++)
    for (int k = 0; k < 3; k++)
      hi = fmax(hi, (P[3 * (size_t)i + k] - h->lo[k]) / cell);
  if (hi > 1e9)
    return LAM_ERROR(ctx, LAM_EINVAL,
                     "spatial hash: the points span %.3g cells of side %g (at most 1e9)", hi, cell);
  h->off = lam__calloc(ctx, (size_t)nb + 1, sizeof *h->off, "spatial hash buckets");
  h->ids = lam__alloc(ctx, (size_t)n + 1, sizeof *h->ids, "spatial hash entries");
  uint32_t *key = lam__alloc(ctx, (size_t)n + 1, sizeof *key, "spatial hash keys");
  if (!h->off || !h->ids || !key) {
    free(key);
    lam__phash_free(h);
    return LAM_ENOMEM;
  }
  for (int32_t i = 0; i < n; i++) {
    const double *p = P + 3 * (size_t)i;
    key[i] = lam__cell_hash((int32_t)floor((p[0] - h->lo[0]) / cell),
                            (int32_t)floor((p[1] - h->lo[1]) / cell),
                            (int32_t)floor((p[2] - h->lo[2]) / cell), nb);
    h->off[key[i] + 1]++;
  }
  for (uint32_t b = 0; b < nb; b++)
    h->off[b + 1] += h->off[b];
  /* counting sort; ids within a bucket stay increasing (stable) */
  for (int32_t i = 0; i < n; i++)
    h->ids[h->off[key[i]]++] = i;
  for (uint32_t b = nb; b > 0; b--)
    h->off[b] = h->off[b - 1];
  h->off[0] = 0;
  free(key);
  return LAM_OK;
}
