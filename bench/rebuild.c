/*
 * bench/rebuild.c — rebuilding a surface from a stack with the factor held:
 * compose (polar+weight+product), deform, divergence and one 3-column solve,
 * against the cost of that back-substitution alone (the target: a
 * rebuild costs less than 2x one solve).
 *
 * The stack is a 3-pass implicit decomposition of a bumpy sphere (default
 * level 8 = 1.31 M triangles; --level 5 for a quick run). The first compose
 * makes the factor; the following --reps composes reuse it and their median
 * (min-max) is reported per stage, once on the undeformed base and once on a
 * uniformly scaled base (deforming factors on). Device: OpenCL unless --c.
 *
 * usage: bench_rebuild [--level L] [--reps N] [--c] [--threads T]
 */
#include "engine/lamina.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench.h"

static void report(const char *what, double *v, int n) {
  qsort(v, (size_t)n, sizeof *v, bench_cmp_double);
  printf("  %-12s %9.1f ms  [%.1f-%.1f]\n", what, v[n / 2], v[0], v[n - 1]);
}

int main(int argc, char **argv) {
  bench_start(argv);
  int level = 8, reps = 5, threads = 0;
  lam_device dev = LAM_DEVICE_CL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--level") && i + 1 < argc) level = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--reps") && i + 1 < argc) reps = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--threads") && i + 1 < argc) threads = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--c")) dev = LAM_DEVICE_C;
    else {
      fprintf(stderr, "usage: %s [--level L] [--reps N] [--c] [--threads T]\n", argv[0]);
      return 1;
    }
  }
  if (reps < 1 || reps > 64) reps = 5;
  setvbuf(stdout, NULL, _IOLBF, 0);
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = dev;
  o.threads = threads;
  lam_ctx *ctx = NULL;
  lam_mesh *m = NULL;
  lam_stack *s = NULL;
  double *X = NULL, *P2 = NULL;
  int st = lam_ctx_new(&ctx, &o);
  if (st) return 3;
  if (dev == LAM_DEVICE_CL && (st = lam_ctx_cl_init(ctx, NULL)) < 0) goto fail;
  if ((st = lam_mesh_bumpy_sphere(ctx, &m, level, 0.15)) < 0) goto fail;
  printf("bumpy sphere level %d: %d vertices, %d faces, device %s, threads %d\n", level, m->nv,
         m->nf, dev == LAM_DEVICE_CL ? "OpenCL" : "C", lam_ctx_threads(ctx));
  if ((st = lam_decompose_implicit(ctx, &s, m, 3, 1.0)) < 0) goto fail;
  X = malloc(sizeof(double) * 3 * (size_t)m->nv);
  P2 = malloc(sizeof(double) * 3 * (size_t)m->nv);
  if (!X || !P2) goto fail;
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(s));
  for (size_t i = 0; i < 3 * (size_t)m->nv; i++) P2[i] = 1.5 * base->V[i];

  for (int deformed = 0; deformed < 2; deformed++) {
    lam_compose_opts co = {NULL, deformed ? P2 : NULL, LAM_DEFORM_AREA, NULL};
    lam_compose_stats cs;
    if ((st = lam_stack_compose(ctx, s, &co, X, &cs)) < 0) goto fail; /* makes the factor */
    double comp[64], def[64], div[64], sol[64], tot[64], ratio[64];
    for (int r = 0; r < reps; r++) {
      if ((st = lam_stack_compose(ctx, s, &co, X, &cs)) < 0) goto fail;
      comp[r] = cs.compose_ms;
      def[r] = cs.deform_ms;
      div[r] = cs.divergence_ms;
      sol[r] = cs.solve_ms;
      tot[r] = cs.compose_ms + cs.deform_ms + cs.divergence_ms + cs.solve_ms;
      ratio[r] = cs.solve_ms > 0 ? tot[r] / cs.solve_ms : 0;
    }
    printf("%s base, 3 levels, factor held (median of %d):\n", deformed ? "scaled 1.5x" : "undeformed",
           reps);
    report("compose", comp, reps);
    report("deform", def, reps);
    report("divergence", div, reps);
    report("solve", sol, reps);
    report("total", tot, reps);
    qsort(ratio, (size_t)reps, sizeof *ratio, bench_cmp_double);
    printf("  rebuild / solve: %.2fx (target < 2x)\n", ratio[reps / 2]);
  }
  free(X);
  free(P2);
  lam_stack_free(s);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  return 0;
fail:
  fprintf(stderr, "bench_rebuild: %s\n", st < 0 ? lam_errmsg(ctx) : "out of memory");
  free(X);
  free(P2);
  lam_stack_free(s);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  return 3;
}
