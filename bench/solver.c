/*
 * bench/solver.c — the Poisson solver side by side with the alternatives a
 * user would otherwise pick, on CGAL meshes and subdivided meshes.
 *
 * Per mesh: #V, #F, assemble (domain), then for the engine's automatic choice
 * and for each explicit CHOLMOD strategy (simplicial / supernodal x AMD /
 * METIS) and Eigen's SimplicialLLT / SimplicialLDLT (libigl's path):
 * analyze, factor, solve (3 right-hand sides) in ms — median of --reps runs
 * with min-max — nnz(L_ff), nnz(factor), and the solve time over the
 * memory-bandwidth bound nnz(factor) * 12 B / (STREAM triad bandwidth measured
 * in the same run). The solve is lamina's back-substitution (engine/
 * backsolve.c); the "cholmod" column is cholmod_l_solve on the same factor,
 * timed alternately with it. Every figure is a ratio measured side by side in
 * one run.
 *
 * usage: bench_solver [--reps N] [--max-faces N] [--no-eigen] [--only NAME]
 *                     [--threads N] [--big-reps N]
 */
#include "engine/lamina.h"

#include <malloc.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bench.h"

#ifdef LAM_HAVE_EIGEN
int lam_bench_eigen(int64_t n, const int64_t *Ap, const int64_t *Ai, const double *Ax,
                    const double *B, double *X, int which, double t[4]);
#endif

/* STREAM triad a = b + s c over arrays much larger than the caches; best of 5
 * (the sustainable bandwidth), bytes/ms. */
static double stream_triad(void) {
  size_t n = 20u << 20; /* 3 x 160 MB */
  double *a = malloc(n * sizeof *a), *b = malloc(n * sizeof *b), *c = malloc(n * sizeof *c);
  if (!a || !b || !c) { free(a); free(b); free(c); return 0; }
#pragma omp parallel for schedule(static)
  for (size_t i = 0; i < n; i++) { a[i] = 0; b[i] = 1; c[i] = 2; }
  double best = 1e300;
  for (int r = 0; r < 5; r++) {
    double t0 = bench_now_ms();
#pragma omp parallel for schedule(static)
    for (size_t i = 0; i < n; i++) a[i] = b[i] + 3.0 * c[i];
    double t = bench_now_ms() - t0;
    if (t < best) best = t;
  }
  volatile double sink = a[n / 2];
  (void)sink;
  free(a); free(b); free(c);
  return 24.0 * (double)n / best;
}

typedef struct {
  const char *name;
  int engine;              /* 1 = lamina's solver with these opts */
  lam_factor_kind kind;
  lam_ordering ordering;
  int eigen;               /* 0 none, 1 LLT, 2 LDLT */
} config;

static const config configs[] = {
    {"lamina auto", 1, LAM_FACTOR_AUTO, LAM_ORDER_AUTO, 0},
    {"cholmod simplicial amd", 1, LAM_FACTOR_SIMPLICIAL, LAM_ORDER_AMD, 0},
    {"cholmod simplicial metis", 1, LAM_FACTOR_SIMPLICIAL, LAM_ORDER_METIS, 0},
    {"cholmod supernodal amd", 1, LAM_FACTOR_SUPERNODAL, LAM_ORDER_AMD, 0},
    {"cholmod supernodal metis", 1, LAM_FACTOR_SUPERNODAL, LAM_ORDER_METIS, 0},
    {"eigen SimplicialLLT", 0, 0, 0, 1},
    {"eigen SimplicialLDLT", 0, 0, 0, 2},
};
#define NCONF ((int)(sizeof configs / sizeof configs[0]))
_Static_assert(sizeof configs / sizeof configs[0] == 7, "the rounds' strides need a prime count");

static int bench_mesh(lam_ctx *ctx, const char *label, const lam_mesh *m, int reps,
                      int use_eigen, double bw, FILE *csv) {
  lam_domain *d = NULL;
  double t0 = bench_now_ms();
  int st = lam_domain_new(ctx, &d, m, NULL);
  double t_dom = bench_now_ms() - t0;
  if (st < 0) {
    fprintf(stderr, "%s: %s\n", label, lam_errmsg(ctx));
    return st;
  }
  lam_domain_info di;
  lam_domain_get_info(d, &di);
  printf("\n%s: #V %d  #F %d  nnz(L) %lld  assemble %.1f ms (domain total %.1f ms)\n", label,
         di.nv, di.nf, (long long)di.nnz_L, di.assemble_ms, t_dom);
  printf("  %-26s %-22s %-22s %-20s %9s %12s %9s %9s\n", "solver", "analyze ms", "factor ms",
         "solve(3) ms", "cholmod", "nnz(factor)", "solve/bw", "a+f+s");

  /* The reduced system and a right-hand side with a known solution. */
  double best_total = 1e300, engine_total = 0, llt_total = 0;
  double *Bcol = NULL, *Xcol = NULL, *Xtrue = NULL;
  double *b = malloc(sizeof(double) * 3 * (size_t)m->nv);
  double *X = malloc(sizeof(double) * 3 * (size_t)m->nv);
  double *J = malloc(sizeof(double) * 9 * (size_t)m->nf);
  if (!b || !X || !J) { st = LAM_ENOMEM; goto done; }
  if ((st = lam_domain_jacobian(ctx, d, m->V, J)) < 0) goto done;
  if ((st = lam_domain_divergence(ctx, d, J, b)) < 0) goto done;

  { /* warm-up: first factorization of a process pays thread start-up and
       page faults; keep that out of every configuration's figures */
    lam_solver *w = NULL;
    if (lam_solver_new(ctx, &w, d, NULL, 0, NULL) >= 0) lam_solver_free(w);
  }
  /* Repetitions go round over the configurations, each round starting at
   * the next one and stepping by a different stride (NCONF is prime), so
   * that neither a slow moment of the (shared) machine nor the page faults
   * that the first factorization after another solver's freed memory pays
   * (8 ms of fandisk's 16 ms after Eigen's) fall on one configuration only:
   * with a fixed stride each configuration always followed the same one. */
  double TA[NCONF][64], TF[NCONF][64], TS[NCONF][64], TC[NCONF][64], NNZF[NCONF] = {0};
  int NOK[NCONF] = {0};
  for (int r = 0; r < reps && r < 64; r++)
    for (int k = 0; k < NCONF; k++) {
      int c = (k * (1 + r % (NCONF - 1)) + r) % NCONF;
      const config *cf = &configs[c];
      if (cf->eigen && !use_eigen) continue;
      double *ta = TA[c], *tf = TF[c], *ts = TS[c];
      int n_ok = NOK[c];
      if (cf->engine) {
        lam_solver_opts so;
        lam_solver_opts_default(&so);
        so.kind = cf->kind;
        so.ordering = cf->ordering;
        lam_solver *s = NULL;
        if ((st = lam_solver_new(ctx, &s, d, NULL, 0, &so)) < 0) {
          fprintf(stderr, "%s / %s: %s\n", label, cf->name, lam_errmsg(ctx));
          goto done;
        }
        int32_t np;
        const int32_t *pins = lam_solver_pins(s, &np);
        double *pp = malloc(sizeof(double) * 3 * (size_t)(np ? np : 1));
        for (int32_t k = 0; k < np; k++) memcpy(pp + 3 * k, m->V + 3 * (size_t)pins[k], 24);
        /* the first solve after a factorization pays page faults: warm it */
        double res;
        st = lam_solver_solve(ctx, s, b, pp, X, &res);
        /* lamina's back-substitution and cholmod_l_solve on the same
         * factor, alternating, best of 3 each */
        double best_solve = 1e300, best_cm = 1e300;
        for (int k = 0; st >= 0 && k < 6; k++) {
          lam_solver_set_backsolve(s, k & 1 ? LAM_BACKSOLVE_CHOLMOD : LAM_BACKSOLVE_AUTO);
          st = lam_solver_solve(ctx, s, b, pp, X, &res);
          lam_solver_stats ss;
          lam_solver_get_stats(s, &ss);
          double *best = k & 1 ? &best_cm : &best_solve;
          if (ss.solve_ms < *best) *best = ss.solve_ms;
        }
        free(pp);
        lam_solver_stats ss;
        lam_solver_get_stats(s, &ss);
        lam_solver_free(s);
        if (st < 0) { fprintf(stderr, "%s: %s\n", label, lam_errmsg(ctx)); goto done; }
        ta[n_ok] = ss.analyze_ms;
        tf[n_ok] = ss.factor_ms;
        ts[n_ok] = best_solve;
        TC[c][n_ok] = best_cm;
        NNZF[c] = ss.nnz_factor;
        NOK[c]++;
      } else {
#ifdef LAM_HAVE_EIGEN
        lam_solver *s = NULL;
        lam_solver_opts so;
        lam_solver_opts_default(&so);
        if ((st = lam_solver_new(ctx, &s, d, NULL, 0, &so)) < 0) goto done;
        int64_t n;
        const int64_t *Ap, *Ai;
        const double *Ax;
        lam_solver_matrix(s, &n, &Ap, &Ai, &Ax, NULL);
        if (!Bcol) {
          Bcol = malloc(sizeof(double) * 3 * (size_t)n);
          Xcol = malloc(sizeof(double) * 3 * (size_t)n);
          Xtrue = malloc(sizeof(double) * 3 * (size_t)n);
          srand(1);
          for (size_t i = 0; i < 3 * (size_t)n; i++) Xtrue[i] = rand() / (double)RAND_MAX - 0.5;
          /* B = A Xtrue with A symmetric from its upper triangle */
          memset(Bcol, 0, sizeof(double) * 3 * (size_t)n);
          for (int64_t j = 0; j < n; j++)
            for (int64_t p = Ap[j]; p < Ap[j + 1]; p++) {
              int64_t i = Ai[p];
              for (int k = 0; k < 3; k++) {
                Bcol[k * n + i] += Ax[p] * Xtrue[k * n + j];
                if (i != j) Bcol[k * n + j] += Ax[p] * Xtrue[k * n + i];
              }
            }
        }
        double t[4];
        int rc = lam_bench_eigen(n, Ap, Ai, Ax, Bcol, Xcol, cf->eigen - 1, t);
        lam_solver_free(s);
        if (rc) { fprintf(stderr, "%s: Eigen factorization failed\n", label); continue; }
        double err = 0;
        for (size_t i = 0; i < 3 * (size_t)n; i++) err = fmax(err, fabs(Xcol[i] - Xtrue[i]));
        if (err > 1e-6) fprintf(stderr, "%s: Eigen solution error %.2e\n", label, err);
        ta[n_ok] = t[0];
        tf[n_ok] = t[1];
        ts[n_ok] = t[2];
        TC[c][n_ok] = 0;
        NNZF[c] = t[3];
        NOK[c]++;
#endif
      }
    }
  for (int c = 0; c < NCONF; c++) {
    const config *cf = &configs[c];
    int n_ok = NOK[c];
    double nnzf = NNZF[c], *ta = TA[c], *tf = TF[c], *ts = TS[c];
    if (!n_ok) continue;
    bench_stats a = bench_summarize(ta, n_ok), f = bench_summarize(tf, n_ok), s = bench_summarize(ts, n_ok);
    double cm_med = cf->engine ? bench_summarize(TC[c], n_ok).med : 0;
    double total = a.med + f.med + s.med;
    if (total < best_total) best_total = total;
    if (c == 0) engine_total = total;
    if (cf->eigen == 1) llt_total = total;
    double bound_ms = nnzf > 0 && bw > 0 ? nnzf * 12.0 / bw : 0;
    char ab[64], fb[64], sb[64];
    snprintf(ab, sizeof ab, "%8.1f [%.1f-%.1f]", a.med, a.lo, a.hi);
    snprintf(fb, sizeof fb, "%8.1f [%.1f-%.1f]", f.med, f.lo, f.hi);
    snprintf(sb, sizeof sb, "%7.2f [%.2f-%.2f]", s.med, s.lo, s.hi);
    char cb[32] = "-";
    if (cm_med > 0) snprintf(cb, sizeof cb, "%9.2f", cm_med);
    printf("  %-26s %-22s %-22s %-20s %9s %12.0f %9.2f %9.1f\n", cf->name, ab, fb, sb, cb, nnzf,
           bound_ms > 0 ? s.med / bound_ms : 0, total);
    if (csv)
      fprintf(csv, "%s,%d,%d,%s,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%lld,%.0f,%.3f,%.3f\n", label,
              di.nv, di.nf, cf->name, di.assemble_ms, a.med, a.lo, a.hi, f.med, f.lo, f.hi, s.med,
              bound_ms, (long long)di.nnz_L, nnzf, total, cm_med);
  }
  printf("  => lamina auto / fastest alternative: %.2fx", engine_total / best_total);
  if (llt_total > 0) printf("   Eigen SimplicialLLT / lamina: %.2fx", llt_total / engine_total);
  printf("\n");
  if (strstr(label, "fandisk"))
    printf("  paper Table 2 (Fandisk, Pentium 4 2007): factor 123 ms, solve 29 ms\n");
done:
  free(b); free(X); free(J); free(Bcol); free(Xcol); free(Xtrue);
  lam_domain_free(d);
  return st;
}

int main(int argc, char **argv) {
  bench_start(argv);
  /* Freed memory stays in the heap (no trimming, no mmap per block): with
   * glibc's defaults the configuration that ran after Eigen's paid fresh
   * page faults for Eigen's freed blocks (fandisk factor 16 ms instead of
   * 8), whichever it was. The same for every configuration. */
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  int reps = 5, big_reps = 5, use_eigen = 1, threads = 0;
  long max_faces = 5000000;
  const char *only = NULL, *csv_path = NULL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--reps") && i + 1 < argc) reps = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--big-reps") && i + 1 < argc) big_reps = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--max-faces") && i + 1 < argc) max_faces = atol(argv[++i]);
    else if (!strcmp(argv[i], "--no-eigen")) use_eigen = 0;
    else if (!strcmp(argv[i], "--only") && i + 1 < argc) only = argv[++i];
    else if (!strcmp(argv[i], "--threads") && i + 1 < argc) threads = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--csv") && i + 1 < argc) csv_path = argv[++i];
    else {
      fprintf(stderr, "usage: %s [--reps N] [--big-reps N] [--max-faces N] [--no-eigen] "
                      "[--only NAME] [--threads N] [--csv FILE]\n", argv[0]);
      return 1;
    }
  }
  if (reps < 1) reps = 1;
  setvbuf(stdout, NULL, _IOLBF, 0); /* tables appear as they are measured */

  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = LAM_DEVICE_C; /* the solver is what is measured */
  o.threads = threads;
  lam_ctx *ctx;
  if (lam_ctx_new(&ctx, &o)) return 3;
  double bw = stream_triad();
  printf("STREAM triad: %.2f GB/s   threads: %d\n", bw * 1e-6, lam_ctx_threads(ctx));
#ifndef LAM_HAVE_EIGEN
  use_eigen = 0;
  printf("(built without Eigen: comparators skipped)\n");
#endif
  FILE *csv = csv_path ? fopen(csv_path, "w") : NULL;
  if (csv)
    fprintf(csv, "mesh,nv,nf,solver,assemble_ms,analyze_ms,analyze_min,analyze_max,factor_ms,"
                 "factor_min,factor_max,solve_ms,solve_bound_ms,nnz_L,nnz_factor,total_ms,"
                 "cholmod_solve_ms\n");

  static const char *const cgal[] = {"fandisk.off", "bunny00.off", "armadillo.off",
                                     "refined_elephant.off"};
  char path[4096];
  lam_mesh *bunny = NULL;
  for (size_t k = 0; k < sizeof cgal / sizeof cgal[0]; k++) {
    snprintf(path, sizeof path, "%s/%s", LAM_CGAL_DATA, cgal[k]);
    lam_mesh *m = NULL;
    if (lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL) < 0) {
      fprintf(stderr, "skipping %s: %s\n", path, lam_errmsg(ctx));
      continue;
    }
    if (!only || strstr(cgal[k], only)) bench_mesh(ctx, cgal[k], m, reps, use_eigen, bw, csv);
    if (k == 1) bunny = m;
    else lam_mesh_free(m);
  }
  /* Subdivided bunny: ~290 k, ~1.2 M, ~4.6 M triangles. */
  lam_mesh *cur = bunny;
  for (int l = 1; cur && l <= 3; l++) {
    lam_mesh *s = NULL;
    if (lam_mesh_subdivide(ctx, &s, cur) < 0) break;
    if (cur != bunny) lam_mesh_free(cur);
    cur = s;
    if (cur->nf > max_faces) break;
    char label[64];
    snprintf(label, sizeof label, "bunny00 x%d subdivided", l);
    if (!only || strstr(label, only))
      bench_mesh(ctx, label, cur, cur->nf > 1000000 ? big_reps : reps, use_eigen, bw, csv);
  }
  if (cur != bunny) lam_mesh_free(cur);
  lam_mesh_free(bunny);
  if (csv) fclose(csv);
  lam_ctx_free(ctx);
  return 0;
}
