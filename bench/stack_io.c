/*
 * bench/stack_io.c — HDF5 stack files: size dense vs sparse, write and read
 * speed in float64 and float32, and the float32 error after a rebuild.
 *
 *   bench_stack_io [level=8] [reps=5] [compose=1] [MESH...]
 *
 * The stack: a bumpy sphere of `level` (level 8: 655 362 vertices,
 * 1 310 720 triangles) as base and three encoded levels between displaced
 * copies (a global wobble, a bump on the cap z > 0.6 only, a second small
 * wobble), built through the stack API. Each configuration is written and
 * read `reps` times (median, min, max; warm page cache; every write
 * fsyncs). "MB" is the in-memory payload (base, gauge and the levels'
 * arrays, lam_level_info.bytes), so MB/s compare configurations on the same
 * data; the file size is printed beside it. A read includes rebuilding the
 * domain from the stored base (geometry, stiffness, gauge): that part is
 * timed on its own and the "HDF5 MB/s" column leaves it out. Anchor in the
 * same run: a plain fwrite + fsync and an fread of as many bytes.
 * With compose=1 the f32 file's stack is rebuilt (all levels) and compared
 * with the float64 stack's rebuild: max vertex error / bbox diagonal; the
 * same for decomposed stacks (lam_decompose_implicit, 3 passes, t = 1) of
 * each MESH given, default CGAL's fandisk, bunny00 and armadillo when the
 * data set is there (io/FORMAT.md quotes these figures).
 */
#include "engine/stack_priv.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "bench.h"

static double file_mb(const char *path) {
  struct stat sb;
  return stat(path, &sb) == 0 ? sb.st_size / 1e6 : 0;
}

static int fail(lam_ctx *ctx, const char *what) {
  fprintf(stderr, "%s: %s\n", what, lam_errmsg(ctx));
  return 1;
}

/* Displaced copy of V: a global wobble, or (cap) a bump on z > 0.6. */
static double *displaced(const lam_mesh *m, const double *V, int cap, double amp) {
  double *B = malloc(sizeof(double) * 3 * (size_t)m->nv);
  if (!B) return NULL;
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = V + 3 * (size_t)v;
    double f = cap ? (p[2] > 0.6 ? amp * (p[2] - 0.6) * (p[2] - 0.6) : 0)
                   : amp * sin(5 * p[0] + 1) * cos(4 * p[1]);
    for (int c = 0; c < 3; c++) B[3 * (size_t)v + c] = p[c] * (1 + f);
  }
  return B;
}

static double payload_mb(const lam_stack *s) {
  double b = (double)s->base->nv * 24 + (double)s->base->nf * 12 + (double)s->npins * 8;
  for (int j = 0; j < s->nlev; j++) {
    lam_level_info li;
    lam_stack_level_info(s, j, &li);
    b += (double)li.bytes;
  }
  return b / 1e6;
}

/* Plain fwrite + fsync, then fread, of n bytes: the anchor. */
static void anchor(const char *path, size_t n, int reps, bench_stats *w, bench_stats *r) {
  char *buf = malloc(n);
  double tw[64], tr[64];
  if (!buf) return;
  memset(buf, 0x5a, n);
  for (int k = 0; k < reps; k++) {
    double t0 = bench_now_ms();
    FILE *f = fopen(path, "wb");
    if (f) {
      fwrite(buf, 1, n, f);
      fflush(f);
      fsync(fileno(f));
      fclose(f);
    }
    tw[k] = bench_now_ms() - t0;
    t0 = bench_now_ms();
    f = fopen(path, "rb");
    if (f) {
      if (fread(buf, 1, n, f) != n) fprintf(stderr, "short read of %s\n", path);
      fclose(f);
    }
    tr[k] = bench_now_ms() - t0;
  }
  unlink(path);
  free(buf);
  *w = bench_summarize(tw, reps);
  *r = bench_summarize(tr, reps);
}

/* Full rebuilds of s and of its float32 file; max vertex error / diagonal.
 * *e_in: the float64 rebuild against `ref` (the decomposed input). */
static int f32_error(lam_ctx *ctx, lam_stack *s, const char *path, const double *ref,
                     double *e32, double *e_in) {
  lam_stack_write_opts o32 = {1, 4};
  lam_stack *r = NULL;
  const lam_mesh *m = s->base;
  size_t n = 3 * (size_t)m->nv;
  double *X = malloc(n * sizeof *X), *Y = malloc(n * sizeof *Y);
  int rc = !X || !Y || lam_stack_write(ctx, s, path, &o32) || lam_stack_read(ctx, &r, path) < 0 ||
           lam_stack_compose(ctx, s, NULL, X, NULL) < 0 ||
           lam_stack_compose(ctx, r, NULL, Y, NULL) < 0;
  if (!rc) {
    lam_mesh cur = {m->nv, m->nf, (double *)ref, m->F};
    double lo[3], hi[3], diag = lam_mesh_bbox(&cur, lo, hi);
    *e32 = *e_in = 0;
    for (size_t i = 0; i < n; i++) {
      *e32 = fmax(*e32, fabs(Y[i] - X[i]) / diag);
      *e_in = fmax(*e_in, fabs(X[i] - ref[i]) / diag);
    }
  }
  unlink(path);
  free(X);
  free(Y);
  lam_stack_free(r);
  return rc;
}

int main(int argc, char **argv) {
  bench_start(argv);
  int level = argc > 1 ? atoi(argv[1]) : 8;
  int reps = argc > 2 ? atoi(argv[2]) : 5;
  int compose = argc > 3 ? atoi(argv[3]) : 1;
  if (reps < 1) reps = 1;
  if (reps > 64) reps = 64;
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = LAM_DEVICE_C;
  lam_ctx *ctx = NULL;
  if (lam_ctx_new(&ctx, &o)) return 1;
  int rc = 0;
  lam_mesh *m = NULL;
  lam_stack *s = NULL;
  double *A1 = NULL, *A2 = NULL, *A3 = NULL;
  double t0 = bench_now_ms();
  if (lam_mesh_bumpy_sphere(ctx, &m, level, 0.2)) return fail(ctx, "mesh");
  A1 = displaced(m, m->V, 0, 0.04);
  A2 = A1 ? displaced(m, A1, 1, 0.5) : NULL;
  A3 = A2 ? displaced(m, A2, 0, -0.01) : NULL;
  if (!A3) return 1;
  if (lam_stack_new(ctx, &s, m, NULL) < 0 ||
      lam_stack_insert_encoded(ctx, s, 0, "wobble", m->V, A1) < 0 ||
      lam_stack_insert_encoded(ctx, s, 1, "cap", A1, A2) < 0 ||
      lam_stack_insert_encoded(ctx, s, 2, "fine", A2, A3) < 0)
    return fail(ctx, "stack");
  printf("stack: bumpy sphere level %d, %d vertices, %d triangles, %d levels (built in %.0f ms, "
         "%d threads)\n",
         level, m->nv, m->nf, s->nlev, bench_now_ms() - t0, lam_ctx_threads(ctx));

  const char *tmp = getenv("TMPDIR");
  char dir[4096], path[4200], p32[4200], pdec[4200];
  snprintf(dir, sizeof dir, "%s/lamina-bench-stack-XXXXXX", tmp && *tmp ? tmp : "/tmp");
  if (!mkdtemp(dir)) {
    perror("mkdtemp");
    return 1;
  }
  snprintf(path, sizeof path, "%s/stack.h5", dir);
  snprintf(p32, sizeof p32, "%s/stack32.h5", dir);
  snprintf(pdec, sizeof pdec, "%s/decomposed32.h5", dir);

  /* the domain rebuild every read includes */
  double td[64];
  for (int r = 0; r < reps; r++) {
    double d0 = bench_now_ms();
    if (lam__stack_init_domain(ctx, s) < 0) return fail(ctx, "domain");
    td[r] = bench_now_ms() - d0;
  }
  bench_stats dom = bench_summarize(td, reps);
  printf("domain rebuild from the base (part of every read): %.0f ms median\n", dom.med);
  printf("folder %s; %d writes and reads per row, medians (min - max)\n\n", dir, reps);

  static const struct {
    const char *label;
    int sparse, f32, deflate;
  } cfg[] = {
      {"dense f64 deflate 4", 0, 0, 4}, {"dense f32 deflate 4", 0, 1, 4},
      {"dense f64 deflate 1", 0, 0, 1}, {"dense f64 no deflate", 0, 0, 0},
      {"sparse f64 deflate 4", 1, 0, 4}, {"sparse f32 deflate 4", 1, 1, 4},
  };
  printf("%-22s %8s %8s %9s %21s %8s %8s %9s %21s %8s %8s %9s\n", "storage", "MB", "file MB",
         "write ms", "(min - max)", "MB/s", "cpu MB/s", "read ms", "(min - max)", "MB/s",
         "cpu MB/s", "HDF5 MB/s");
  double mb_dense = 0;
  for (size_t k = 0; k < sizeof cfg / sizeof cfg[0] && !rc; k++) {
    for (int j = 0; j < s->nlev; j++)
      if (lam_stack_set_sparse(ctx, s, j, cfg[k].sparse, 1e-12)) return fail(ctx, "sparse");
    lam_stack_write_opts wo = {cfg[k].f32, cfg[k].deflate};
    double mb = payload_mb(s);
    if (k == 0) mb_dense = mb;
    double tw[64], cw[64], tr[64], cr[64];
    for (int r = 0; r < reps && !rc; r++) {
      double w0 = bench_now_ms(), c0 = bench_cpu_ms();
      if (lam_stack_write(ctx, s, path, &wo)) rc = fail(ctx, "write");
      tw[r] = bench_now_ms() - w0;
      cw[r] = bench_cpu_ms() - c0;
    }
    for (int r = 0; r < reps && !rc; r++) {
      lam_stack *in = NULL;
      double r0 = bench_now_ms(), c0 = bench_cpu_ms();
      if (lam_stack_read(ctx, &in, path) < 0) rc = fail(ctx, "read");
      tr[r] = bench_now_ms() - r0;
      cr[r] = bench_cpu_ms() - c0;
      lam_stack_free(in);
    }
    if (rc) break;
    bench_stats w = bench_summarize(tw, reps), c = bench_summarize(cw, reps), r = bench_summarize(tr, reps),
          rc_ = bench_summarize(cr, reps);
    printf("%-22s %8.1f %8.1f %9.0f %9.0f - %9.0f %8.0f %8.0f %9.0f %9.0f - %9.0f %8.0f %8.0f "
           "%9.0f\n",
           cfg[k].label, mb, file_mb(path), w.med, w.lo, w.hi, mb / (w.med * 1e-3),
           mb / (c.med * 1e-3), r.med, r.lo, r.hi, mb / (r.med * 1e-3), mb / (rc_.med * 1e-3),
           mb / ((r.med - dom.med) * 1e-3));
    if (cfg[k].sparse && !cfg[k].f32) {
      printf("%-22s", "  stored per level:");
      for (int j = 0; j < s->nlev; j++)
        printf(" %s %lld of %d;", s->lev[j].name, (long long)s->lev[j].nstored, s->base->nf);
      printf("\n");
    }
    if (k == 1 && compose) rename(path, p32);
  }
  for (int j = 0; j < s->nlev && !rc; j++) lam_stack_set_sparse(ctx, s, j, 0, 0);
  if (!rc) {
    bench_stats aw, ar;
    char raw[4200];
    snprintf(raw, sizeof raw, "%s/raw.bin", dir);
    anchor(raw, (size_t)(mb_dense * 1e6), reps, &aw, &ar);
    printf("%-22s %8.1f %8.1f %9.0f %9.0f - %9.0f %8.0f %8s %9.0f %9.0f - %9.0f %8.0f\n",
           "anchor: fwrite+fsync", mb_dense, mb_dense, aw.med, aw.lo, aw.hi,
           mb_dense / (aw.med * 1e-3), "", ar.med, ar.lo, ar.hi, mb_dense / (ar.med * 1e-3));
  }

  if (!rc && compose) {
    printf("\nfloat32 storage error after a full rebuild (all levels), max vertex error / bbox "
           "diagonal:\n%-28s %8s %8s %12s %14s\n", "stack", "#V", "#F", "f32 vs f64",
           "f64 vs input");
    lam_stack *s32 = NULL;
    size_t n = 3 * (size_t)m->nv;
    double *X = malloc(n * sizeof *X), *Y = malloc(n * sizeof *Y);
    double c0 = bench_now_ms();
    if (!X || !Y || lam_stack_read(ctx, &s32, p32) < 0 ||
        lam_stack_compose(ctx, s, NULL, X, NULL) < 0 ||
        lam_stack_compose(ctx, s32, NULL, Y, NULL) < 0) {
      rc = fail(ctx, "compose");
    } else {
      double lo[3], hi[3], diag = lam_mesh_bbox(m, lo, hi), e32 = 0, e64 = 0;
      for (size_t i = 0; i < n; i++) {
        e32 = fmax(e32, fabs(Y[i] - X[i]));
        e64 = fmax(e64, fabs(X[i] - A3[i]));
      }
      char label[64];
      snprintf(label, sizeof label, "this stack (level %d), 3", level);
      printf("%-28s %8d %8d %12.3g %14.3g   (%.0f ms)\n", label, m->nv, m->nf, e32 / diag,
             e64 / diag, bench_now_ms() - c0);
    }
    free(X);
    free(Y);
    lam_stack_free(s32);
  }
  if (!rc && compose) {
#ifdef LAM_CGAL_DATA
    static const char *cgal[] = {LAM_CGAL_DATA "/fandisk.off", LAM_CGAL_DATA "/bunny00.off",
                                 LAM_CGAL_DATA "/armadillo.off"};
#endif
    int nmesh = argc > 4 ? argc - 4 : 0;
    for (int k = 0; k < (nmesh ? nmesh : 3) && !rc; k++) {
      const char *mp = nmesh ? argv[4 + k] : NULL;
#ifdef LAM_CGAL_DATA
      if (!nmesh) mp = cgal[k];
#endif
      lam_mesh *in = NULL;
      lam_stack *ds = NULL;
      double e32, ein;
      if (!mp || access(mp, R_OK) != 0) continue;
      if (lam_mesh_read(ctx, &in, mp, LAM_FMT_AUTO, NULL) < 0 ||
          lam_decompose_implicit(ctx, &ds, in, 3, 1.0) < 0 ||
          f32_error(ctx, ds, pdec, in->V, &e32, &ein)) {
        fprintf(stderr, "%s: %s\n", mp, lam_errmsg(ctx));
      } else {
        const char *base = strrchr(mp, '/');
        char label[64];
        snprintf(label, sizeof label, "%s, decomposed, 3", base ? base + 1 : mp);
        printf("%-28s %8d %8d %12.3g %14.3g\n", label, in->nv, in->nf, e32, ein);
      }
      lam_stack_free(ds);
      lam_mesh_free(in);
    }
  }

  unlink(path);
  unlink(p32);
  rmdir(dir);
  free(A1);
  free(A2);
  free(A3);
  lam_stack_free(s);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  return rc;
}
