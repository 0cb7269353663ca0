/*
 * bench/smooth.c — the normal filter of the poisson / bilateral smoothers
 * (spatial hash + Gaussian gather, kernels/smooth.cl) and one whole poisson
 * smoothing pass, against mesh size, on noisy icospheres up to level 8
 * (1.31M triangles): ns per triangle stays flat when the search is
 * near-linear (an O(n^2) gather would grow 4x per level).
 *
 * Reported per size, all measured in this run: hash build (host), filter on
 * the C twin (OpenMP) and on OpenCL (a full lam__k_nfilter call), median of
 * --reps runs after one warm-up, alternating devices; the C/CL ratio; the
 * mean neighbours gathered per triangle; and, up to --pass-level, a whole
 * lam_smooth poisson pass (domain, filter, rotation, divergence, CHOLMOD
 * factorization and solve) on the context's default device (OpenCL).
 *
 * usage: bench_smooth [--reps N] [--max-level L] [--pass-level P] [--sigma S]
 */
#include "engine/smooth_priv.h"
#include "kernels/smooth.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench.h"

static double *med_of(double *t, int n, double *out) {
  bench_stats s = bench_summarize(t, n);
  *out = s.med;
  return t;
}

int main(int argc, char **argv) {
  bench_start(argv);
  int reps = 5, max_level = 8, pass_level = 7;
  double sigma = 1.0;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--reps") && i + 1 < argc)
      reps = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--max-level") && i + 1 < argc)
      max_level = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--pass-level") && i + 1 < argc)
      pass_level = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--sigma") && i + 1 < argc)
      sigma = atof(argv[++i]);
    else {
      fprintf(stderr,
              "usage: bench_smooth [--reps N] [--max-level L] [--pass-level P] [--sigma S]\n");
      return 1;
    }
  }
  if (reps < 1 || max_level < 2 || max_level > 9 || !(sigma > 0)) {
    fprintf(stderr, "bench_smooth: bad arguments\n");
    return 1;
  }
  lam_ctx_opts co;
  lam_ctx_opts_default(&co);
  lam_ctx *cl = NULL, *cc = NULL;
  co.device = LAM_DEVICE_CL;
  if (lam_ctx_new(&cl, &co)) return 1;
  co.device = LAM_DEVICE_C;
  if (lam_ctx_new(&cc, &co)) return 1;
  double build_ms = 0;
  if (lam_ctx_cl_init(cl, &build_ms)) {
    fprintf(stderr, "bench_smooth: %s\n", lam_errmsg(cl));
    return 1;
  }
  printf("normal filter, sigma = %g mean edges (support 2 sigma); device %s; threads %d; "
         "program build %.0f ms\n",
         sigma, lam_ctx_cl_device_name(cl), lam_ctx_threads(cc), build_ms);
  printf("%6s %9s %9s %10s %10s %10s %7s %10s %12s\n", "level", "faces", "nbrs/tri", "hash ns/t",
         "C ns/t", "CL ns/t", "C/CL", "pass ns/t", "pass ms");
  for (int level = 3; level <= max_level; level++) {
    lam_mesh *m = NULL;
    if (lam_mesh_sphere(cc, &m, level, 1.0)) return 1;
    double h = lam_mesh_mean_edge(m);
    unsigned seed = 1;
    for (int32_t v = 0; v < m->nv; v++) {
      seed = seed * 1103515245u + 12345u;
      double r = 1 + 0.15 * h * ((double)(seed >> 8) / (1 << 24) - 0.5);
      for (int k = 0; k < 3; k++)
        m->V[3 * v + k] *= r;
    }
    lam_domain *d = NULL;
    if (lam_domain_new(cc, &d, m, NULL) < 0) return 1;
    size_t nf = (size_t)m->nf;
    double *cen = malloc(sizeof(double) * 3 * nf), *sig = malloc(sizeof(double) * nf);
    int32_t *comp = malloc(sizeof(int32_t) * nf);
    double *out = malloc(sizeof(double) * 3 * nf);
    for (size_t f = 0; f < nf; f++) {
      for (int k = 0; k < 3; k++)
        cen[3 * f + k] = (m->V[3 * m->F[3 * f] + k] + m->V[3 * m->F[3 * f + 1] + k] +
                          m->V[3 * m->F[3 * f + 2] + k]) /
                         3;
      comp[f] = 0;
      sig[f] = sigma * h;
    }
    double *th = malloc(sizeof(double) * (size_t)reps), *tc = malloc(sizeof(double) * (size_t)reps),
           *tg = malloc(sizeof(double) * (size_t)reps);
    lam__phash ph;
    for (int r = 0; r < reps; r++) {
      double t0 = bench_now_ms();
      if (lam__phash_build(cc, &ph, m->nf, cen, 2 * sigma * h)) return 1;
      th[r] = bench_now_ms() - t0;
      if (r + 1 < reps) lam__phash_free(&ph);
    }
    lam__nfilter_in in = {.nf = m->nf,
                          .c = cen,
                          .n = lam_domain_normals(d),
                          .area = lam_domain_areas(d),
                          .comp = comp,
                          .sigma = sig,
                          .sigma_n = 0.0,
                          .support = 2.0,
                          .nbuckets = ph.nbuckets,
                          .off = ph.off,
                          .tri = ph.ids,
                          .cell = ph.cell,
                          .lo = {ph.lo[0], ph.lo[1], ph.lo[2]}};
    /* warm-up of both devices, then alternate */
    if (lam__k_nfilter(cc, &in, out) || lam__k_nfilter(cl, &in, out)) {
      fprintf(stderr, "bench_smooth: %s%s\n", lam_errmsg(cc), lam_errmsg(cl));
      return 1;
    }
    for (int r = 0; r < reps; r++) {
      double t0 = bench_now_ms();
      lam__k_nfilter(cc, &in, out);
      tc[r] = bench_now_ms() - t0;
      t0 = bench_now_ms();
      lam__k_nfilter(cl, &in, out);
      tg[r] = bench_now_ms() - t0;
    }
    /* neighbours within the support, counted on a sample */
    double nb = 0;
    size_t step = nf / 1000 + 1, ns = 0;
    for (size_t f = 0; f < nf; f += step, ns++)
      for (int dz = -1; dz <= 1; dz++)
        for (int dy = -1; dy <= 1; dy++)
          for (int dx = -1; dx <= 1; dx++) {
            int32_t ix = (int32_t)floor((cen[3 * f] - ph.lo[0]) / ph.cell) + dx,
                    iy = (int32_t)floor((cen[3 * f + 1] - ph.lo[1]) / ph.cell) + dy,
                    iz = (int32_t)floor((cen[3 * f + 2] - ph.lo[2]) / ph.cell) + dz;
            uint32_t b = lam__cell_hash(ix, iy, iz, ph.nbuckets);
            for (int32_t i = ph.off[b]; i < ph.off[b + 1]; i++) {
              const double *c = cen + 3 * (size_t)ph.ids[i];
              double q = 0;
              for (int k = 0; k < 3; k++)
                q += (c[k] - cen[3 * f + k]) * (c[k] - cen[3 * f + k]);
              int32_t cx = (int32_t)floor((c[0] - ph.lo[0]) / ph.cell),
                      cy = (int32_t)floor((c[1] - ph.lo[1]) / ph.cell),
                      cz = (int32_t)floor((c[2] - ph.lo[2]) / ph.cell);
              if (cx == ix && cy == iy && cz == iz && q < 4 * sig[f] * sig[f]) nb += 1;
            }
          }
    double mh, mc, mg;
    med_of(th, reps, &mh);
    med_of(tc, reps, &mc);
    med_of(tg, reps, &mg);
    double pass_ms = NAN;
    if (level <= pass_level) {
      lam_smooth_opts so;
      lam_smooth_opts_default(&so, LAM_SMOOTH_POISSON);
      so.sigma = sigma;
      double *Y = malloc(sizeof(double) * 3 * (size_t)m->nv);
      double t0 = bench_now_ms();
      if (lam_smooth(cl, m, &so, Y, NULL) < 0) {
        fprintf(stderr, "bench_smooth: %s\n", lam_errmsg(cl));
        return 1;
      }
      pass_ms = bench_now_ms() - t0;
      free(Y);
    }
    printf("%6d %9zu %9.1f %10.1f %10.1f %10.1f %7.2f %10.0f %12.1f\n", level, nf, nb / (double)ns,
           mh * 1e6 / (double)nf, mc * 1e6 / (double)nf, mg * 1e6 / (double)nf, mc / mg,
           pass_ms * 1e6 / (double)nf, pass_ms);
    fflush(stdout);
    lam__phash_free(&ph);
    free(th);
    free(tc);
    free(tg);
    free(cen);
    free(sig);
    free(comp);
    free(out);
    lam_domain_free(d);
    lam_mesh_free(m);
  }
  lam_ctx_free(cl);
  lam_ctx_free(cc);
  return 0;
}
