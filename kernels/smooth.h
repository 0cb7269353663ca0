/*
 * smooth.h — per-triangle kernels of the smoothers (internal; DESIGN.md §6,
 * the two-step "poisson" smoother after Yu et al. 2004): the filtered face
 * normal (a Gaussian gather over a spatial hash of the centroids) and the
 * minimal rotation of each triangle's gradient onto its filtered normal.
 *
 * Each lam__k_* runs its OpenCL kernel (kernels/smooth.cl) or, on a
 * LAM_DEVICE_C context, its C twin lam__ref_* (kernels/ref_smooth.c,
 * OpenMP), same order of operations without contraction; they differ only
 * through exp() (PoCL's against libm's, a few ulp), tests compare to 1e-12.
 */
#ifndef LAM_SMOOTH_K_H
#define LAM_SMOOTH_K_H

#include "engine/internal.h"

/* The hash of cell (ix, iy, iz) into nbuckets (a power of two) buckets;
 * kernels/smooth.cl has the same function. */
static inline uint32_t lam__cell_hash(int32_t ix, int32_t iy, int32_t iz, uint32_t nbuckets) {
  uint32_t h = ((uint32_t)ix * 73856093u) ^ ((uint32_t)iy * 19349663u) ^ ((uint32_t)iz * 83492791u);
  return h & (nbuckets - 1u);
}

/* Spatial hash of points (the centroids) in cubic cells of side `cell`
 * from corner lo: triangle f is in bucket lam__cell_hash(floor((c_f - lo) /
 * cell)); bucket b holds tri[off[b] .. off[b+1]) in increasing order. */
typedef struct lam__nfilter_in {
  int32_t nf;
  const double *c;     /* #F by 3 centroids */
  const double *n;     /* #F by 3 unit normals (0 on dropped triangles) */
  const double *area;  /* #F */
  const int32_t *comp; /* #F component; -1: not filtered (n' = n) */
  const double *sigma; /* #F spatial sigma of the triangle */
  double sigma_n;      /* normal-space sigma; 0 = off */
  double support;      /* gather radius / sigma (<= cell / sigma) */
  uint32_t nbuckets;   /* power of two */
  const int32_t *off;  /* nbuckets + 1 */
  const int32_t *tri;  /* #F */
  double cell, lo[3];
} lam__nfilter_in;

/* n'_T = normalize(sum_S A_S exp(-|c_S - c_T|^2 / 2 sigma_T^2)
 *        [exp(-|n_S - n_T|^2 / 2 sigma_n^2)] n_S) over the triangles S of T's
 * component with |c_S - c_T| < support * sigma_T (the 27 cells around T's,
 * each bucket once). A zero sum keeps n_T. out: #F by 3. */
int lam__k_nfilter(lam_ctx *ctx, const lam__nfilter_in *in, double *out);
void lam__ref_nfilter(const lam__nfilter_in *in, double *out, int threads);

/* W_T = R_T (I - n n^T) with R_T the minimal rotation taking n_T onto m_T
 * (Rodrigues: c I + [k]x + k k^T / (1 + c), k = n x m, c = n.m; a half turn
 * about an axis orthogonal to n when 1 + c < 1e-12; the error of R is about
 * 1e-16 / (1 + c), so 1e-12 at 179 deg). Dropped triangles
 * (n = 0) get W = 0. n, m: #F by 3; W: #F by 9. */
int lam__k_rotate(lam_ctx *ctx, int32_t nf, const double *n, const double *m, double *W);
void lam__ref_rotate(int32_t nf, const double *n, const double *m, double *W, int threads);

#endif
