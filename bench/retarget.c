/*
 * bench/retarget.c — compatible re-targeting at batch scale (DESIGN §7):
 * one source stack (a 3-pass implicit decomposition) re-targeted onto N
 * compatible targets (deformed variants of its base: random rigid motions,
 * twists about the longest axis, twists + tapers, each also rigidly moved),
 * in both domains, side by side per target:
 *   source: the stack's one factor serves all targets (kernels + one solve);
 *   target: each target factorized on its own domain (one shared analysis).
 * Per target (medians over the targets, min-max): set_target (target domain
 * build + factorization), kernels (compose, deform / pull-back, divergence),
 * solve, total; targets/s and triangles/s from the median total; and how
 * much the two domains' results differ (max and RMS distance / bbox
 * diagonal) per kind of target.
 *
 * Meshes: a CGAL mesh (default bunny00) and the same mesh subdivided
 * --sub times (default 2: 1.2 M triangles for bunny00); --no-big skips it.
 *
 * usage: bench_retarget [--mesh NAME.off] [--targets N] [--sub K] [--no-big]
 *                       [--c] [--threads T]
 */
#include "engine/lamina.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench.h"
#include "kernels/retarget.h" /* the W J+ kernel, timed against its C twin */

#ifndef LAM_CGAL_DATA
#define LAM_CGAL_DATA "."
#endif

enum { KIND_RIGID, KIND_TWIST, KIND_TAPER, NKIND };
static const char *kind_name[NKIND] = {"rigid", "twist", "twist+taper"};

static double urand(unsigned *s) {
  *s = *s * 1664525u + 1013904223u;
  return (*s >> 8) * (1.0 / 16777216.0);
}

/* Twist by `twist` radians about the longest bbox axis through the box
 * centre (linear along the axis), scale across the axis from 1 to taper,
 * then a random rotation (unit quaternion) and a translation of ~1 diagonal. */
static void make_target(const lam_mesh *b, double *Y, int kind, unsigned *seed) {
  double lo[3], hi[3], diag = lam_mesh_bbox(b, lo, hi), c[3];
  int ax = 0;
  for (int k = 0; k < 3; k++) {
    c[k] = 0.5 * (lo[k] + hi[k]);
    if (hi[k] - lo[k] > hi[ax] - lo[ax]) ax = k;
  }
  int u = (ax + 1) % 3, w = (ax + 2) % 3;
  double twist = kind == KIND_RIGID ? 0 : (0.5 + 0.5 * urand(seed)) * 1.5707963267948966;
  double taper = kind == KIND_TAPER ? 0.5 + 0.4 * urand(seed) : 1.0;
  double q[4], n = 0;
  for (int k = 0; k < 4; k++) {
    q[k] = urand(seed) - 0.5;
    n += q[k] * q[k];
  }
  n = sqrt(n);
  for (int k = 0; k < 4; k++) q[k] /= n;
  double R[9] = {1 - 2 * (q[2] * q[2] + q[3] * q[3]), 2 * (q[1] * q[2] - q[0] * q[3]),
                 2 * (q[1] * q[3] + q[0] * q[2]),     2 * (q[1] * q[2] + q[0] * q[3]),
                 1 - 2 * (q[1] * q[1] + q[3] * q[3]), 2 * (q[2] * q[3] - q[0] * q[1]),
                 2 * (q[1] * q[3] - q[0] * q[2]),     2 * (q[2] * q[3] + q[0] * q[1]),
                 1 - 2 * (q[1] * q[1] + q[2] * q[2])};
  double t[3] = {diag * (urand(seed) - 0.5), diag * (urand(seed) - 0.5),
                 diag * (urand(seed) - 0.5)};
  for (int32_t v = 0; v < b->nv; v++) {
    const double *p = b->V + 3 * (size_t)v;
    double s = (p[ax] - lo[ax]) / (hi[ax] - lo[ax]), a = twist * s, f = 1 + (taper - 1) * s;
    double x[3];
    x[ax] = p[ax];
    x[u] = c[u] + f * (cos(a) * (p[u] - c[u]) - sin(a) * (p[w] - c[w]));
    x[w] = c[w] + f * (sin(a) * (p[u] - c[u]) + cos(a) * (p[w] - c[w]));
    for (int r = 0; r < 3; r++)
      Y[3 * (size_t)v + r] = R[3 * r] * x[0] + R[3 * r + 1] * x[1] + R[3 * r + 2] * x[2] + t[r];
  }
}

/* Timing series per target (ms). */
enum {
  S_SET, S_KERN, S_COMPOSE, S_DEFORM, S_DIV, S_SOLVE, S_TOTAL,              /* source */
  T_SET, T_DOMAIN, T_FACTOR, T_KERN, T_DEFORM, T_PULL, T_DIV, T_SOLVE, T_TOTAL, /* target */
  NSERIES
};

static void row(const char *what, double *v, int n) {
  bench_stats s = bench_summarize(v, n);
  printf("    %-26s %10.1f ms  [%.1f-%.1f]\n", what, s.med, s.lo, s.hi);
}

/* The W J+ kernel alone on the base (source) and Y (target): ns/triangle,
 * median of 9, on ctx's device and on the C twin (cctx). */
static int time_pullback(lam_ctx *ctx, lam_ctx *cctx, const lam_mesh *b, const double *Y,
                         double ns[2]) {
  int st = LAM_OK;
  lam_mesh tm = *b;
  tm.V = (double *)Y;
  lam_domain *ds = NULL, *dt = NULL;
  double *W = NULL, *Wd = NULL;
  size_t nf = (size_t)b->nf;
  if ((st = lam_domain_new(ctx, &ds, b, NULL)) < 0 || (st = lam_domain_new(ctx, &dt, &tm, NULL)) < 0)
    goto done;
  W = lam__huge_malloc(nf * 9 * sizeof(double));
  Wd = lam__huge_malloc(nf * 9 * sizeof(double));
  if (!W || !Wd) {
    st = LAM_ENOMEM;
    goto done;
  }
  /* a tangent field of the source: its own Jacobian */
  if ((st = lam_domain_jacobian(ctx, ds, b->V, W)) < 0) goto done;
  lam__pullback_in in = {b->nv, b->V, b->nf, b->F, lam_domain_normals(ds),
                         lam_domain_normals(dt), lam_domain_gradients(dt), W};
  for (int d = 0; d < 2; d++) {
    double t[9];
    for (int r = 0; r < 10; r++) {
      double a = bench_now_ms();
      if ((st = lam__k_pullback(d ? cctx : ctx, &in, Wd)) < 0) goto done;
      if (r) t[r - 1] = (bench_now_ms() - a) * 1e6 / (double)nf; /* first: warm-up */
    }
    ns[d] = bench_summarize(t, 9).med;
  }
done:
  free(W);
  free(Wd);
  lam_domain_free(ds);
  lam_domain_free(dt);
  return st;
}

/* One mesh: decompose, warm up, N targets in both domains. */
static int run(lam_ctx *ctx, lam_ctx *cctx, const lam_mesh *m, const char *label, int ntarg) {
  int st = LAM_OK;
  lam_stack *s = NULL;
  lam_retarget *rs = NULL, *rt = NULL;
  double *Y = malloc(sizeof(double) * 3 * (size_t)m->nv);
  double *Xs = malloc(sizeof(double) * 3 * (size_t)m->nv);
  double *Xt = malloc(sizeof(double) * 3 * (size_t)m->nv);
  double *T = calloc((size_t)ntarg * NSERIES, sizeof(double));
  double *dmax = calloc((size_t)ntarg, sizeof(double)), *drms = calloc((size_t)ntarg, sizeof(double));
  int *kind = calloc((size_t)ntarg, sizeof(int));
  if (!Y || !Xs || !Xt || !T || !dmax || !drms || !kind) {
    fprintf(stderr, "bench_retarget: out of memory\n");
    st = LAM_ENOMEM;
    goto done;
  }
  printf("%s: %d vertices, %d triangles\n", label, m->nv, m->nf);
  double t0 = bench_now_ms();
  if ((st = lam_decompose_implicit(ctx, &s, m, 3, 1.0)) < 0) goto fail;
  printf("  decomposition (3 passes): %.0f ms\n", bench_now_ms() - t0);
  const lam_mesh *b = lam_domain_mesh(lam_stack_domain(s));
  double diag = lam_mesh_bbox(m, (double[3]){0}, (double[3]){0});

  lam_retarget_opts ro;
  lam_retarget_opts_default(&ro);
  if ((st = lam_retarget_new(ctx, &rs, s, &ro)) < 0) goto fail;
  ro.domain = LAM_RETARGET_TARGET;
  if ((st = lam_retarget_new(ctx, &rt, s, &ro)) < 0) goto fail;

  /* warm-up on the base itself: kernels built, the stack's factor and the
   * target domain's analysis made (reported, not counted per target) */
  lam_compose_stats cs;
  lam_retarget_stats rst;
  if ((st = lam_retarget_set_target(ctx, rs, b->V)) < 0) goto fail;
  if ((st = lam_retarget_solve(ctx, rs, NULL, Xs, &cs)) < 0) goto fail;
  double src_factor = cs.factor_ms;
  t0 = bench_now_ms();
  if ((st = lam_retarget_set_target(ctx, rt, b->V)) < 0) goto fail;
  double first_set = bench_now_ms() - t0;
  if ((st = lam_retarget_solve(ctx, rt, NULL, Xt, &cs)) < 0) goto fail;
  lam_retarget_get_stats(rt, &rst);
  printf("  warm-up: source factor %.0f ms (once for all targets); target domain: first "
         "set_target %.0f ms (domain %.0f, analysis + factor %.0f)\n",
         src_factor, first_set, rst.domain_ms, rst.factor_ms);

  unsigned seed = 12345;
  for (int i = 0; i < ntarg; i++) {
    kind[i] = i % NKIND;
    make_target(b, Y, kind[i], &seed);
    double *t = T + NSERIES * (size_t)i;
    /* source */
    double a = bench_now_ms();
    if ((st = lam_retarget_set_target(ctx, rs, Y)) < 0) goto fail;
    t[S_SET] = bench_now_ms() - a;
    if ((st = lam_retarget_solve(ctx, rs, NULL, Xs, &cs)) < 0) goto fail;
    t[S_TOTAL] = bench_now_ms() - a;
    t[S_KERN] = cs.compose_ms + cs.deform_ms + cs.divergence_ms;
    t[S_COMPOSE] = cs.compose_ms;
    t[S_DEFORM] = cs.deform_ms;
    t[S_DIV] = cs.divergence_ms;
    t[S_SOLVE] = cs.solve_ms;
    /* target */
    a = bench_now_ms();
    if ((st = lam_retarget_set_target(ctx, rt, Y)) < 0) goto fail;
    t[T_SET] = bench_now_ms() - a;
    lam_retarget_get_stats(rt, &rst);
    t[T_DOMAIN] = rst.domain_ms;
    t[T_FACTOR] = rst.factor_ms;
    if ((st = lam_retarget_solve(ctx, rt, NULL, Xt, &cs)) < 0) goto fail;
    t[T_TOTAL] = bench_now_ms() - a;
    lam_retarget_get_stats(rt, &rst);
    t[T_KERN] = cs.compose_ms + cs.deform_ms + cs.divergence_ms;
    t[T_DEFORM] = cs.deform_ms - rst.pullback_ms;
    t[T_PULL] = rst.pullback_ms;
    t[T_DIV] = cs.divergence_ms;
    t[T_SOLVE] = cs.solve_ms;
    double mx = 0, ss = 0;
    for (int32_t v = 0; v < m->nv; v++) {
      double d2 = 0;
      for (int k = 0; k < 3; k++) {
        double e = Xs[3 * (size_t)v + k] - Xt[3 * (size_t)v + k];
        d2 += e * e;
      }
      ss += d2;
      if (d2 > mx) mx = d2;
    }
    dmax[i] = sqrt(mx) / diag;
    drms[i] = sqrt(ss / m->nv) / diag;
  }
  lam_retarget_get_stats(rt, &rst);
  lam_retarget_stats rss;
  lam_retarget_get_stats(rs, &rss);

  /* series as columns */
  double *col = malloc(sizeof(double) * (size_t)ntarg);
  if (!col) goto fail;
#define SERIES(j, name)                                          \
  do {                                                           \
    for (int i = 0; i < ntarg; i++) col[i] = T[NSERIES * (size_t)i + (j)]; \
    row(name, col, ntarg);                                       \
  } while (0)
  printf("  domain source, per target (median of %d [min-max]); %lld analysis, %lld "
         "factorization in all:\n", ntarg, (long long)rss.analyses,
         (long long)rss.factorizations);
  SERIES(S_SET, "set_target");
  SERIES(S_KERN, "kernels");
  SERIES(S_COMPOSE, "  compose (kept: 0)");
  SERIES(S_DEFORM, "  deform + pin offsets");
  SERIES(S_DIV, "  divergence");
  SERIES(S_SOLVE, "solve");
  SERIES(S_TOTAL, "total");
  for (int i = 0; i < ntarg; i++) col[i] = T[NSERIES * (size_t)i + S_TOTAL];
  double tot_s = bench_summarize(col, ntarg).med;
  printf("  domain target, per target; %lld analyses, %lld factorizations in all (warm-up "
         "included):\n", (long long)rst.analyses, (long long)rst.factorizations);
  SERIES(T_SET, "set_target");
  SERIES(T_DOMAIN, "  target domain (geometry+L)");
  SERIES(T_FACTOR, "  factorization");
  SERIES(T_KERN, "kernels");
  SERIES(T_DEFORM, "  deform + pin offsets");
  SERIES(T_PULL, "  W J+");
  SERIES(T_DIV, "  divergence");
  SERIES(T_SOLVE, "solve");
  SERIES(T_TOTAL, "total");
  for (int i = 0; i < ntarg; i++) col[i] = T[NSERIES * (size_t)i + T_TOTAL];
  double tot_t = bench_summarize(col, ntarg).med;
  printf("  throughput: source %.2f targets/s, %.2f M triangles/s; target %.2f targets/s, "
         "%.2f M triangles/s; target/source time %.1fx\n",
         1e3 / tot_s, 1e-3 * m->nf / tot_s, 1e3 / tot_t, 1e-3 * m->nf / tot_t, tot_t / tot_s);
  printf("  domains differ (distance / bbox diagonal, over the targets of each kind):\n");
  printf("    %-12s %4s %12s %12s %12s %12s\n", "kind", "n", "max median", "max max",
         "RMS median", "RMS max");
  for (int k = 0; k < NKIND; k++) {
    double a[4096], r[4096];
    int n = 0;
    for (int i = 0; i < ntarg && n < 4096; i++)
      if (kind[i] == k) {
        a[n] = dmax[i];
        r[n++] = drms[i];
      }
    if (!n) continue;
    bench_stats sa = bench_summarize(a, n), sr = bench_summarize(r, n);
    printf("    %-12s %4d %12.3e %12.3e %12.3e %12.3e\n", kind_name[k], n, sa.med, sa.hi, sr.med,
           sr.hi);
  }
  free(col);
  double pb[2];
  /* below ~50k triangles thread wake-ups, not the kernel, are timed */
  if (m->nf < 50000) goto done;
  if ((st = time_pullback(ctx, cctx, b, Y, pb)) < 0) goto fail;
  printf("  W J+ kernel alone: %.1f ns/triangle (%s), C twin %.1f ns/triangle (%d threads)\n",
         pb[0], lam_ctx_device(ctx) == LAM_DEVICE_CL ? "OpenCL" : "C", pb[1],
         lam_ctx_threads(cctx));
  goto done;
fail:
  fprintf(stderr, "bench_retarget: %s\n", lam_errmsg(ctx));
done:
  lam_retarget_free(rs);
  lam_retarget_free(rt);
  lam_stack_free(s);
  free(Y);
  free(Xs);
  free(Xt);
  free(T);
  free(dmax);
  free(drms);
  free(kind);
  return st < 0 ? st : 0;
}

int main(int argc, char **argv) {
  bench_start(argv);
  const char *name = "bunny00.off";
  int ntarg = 32, sub = 2, big = 1, threads = 0;
  lam_device dev = LAM_DEVICE_CL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--mesh") && i + 1 < argc) name = argv[++i];
    else if (!strcmp(argv[i], "--targets") && i + 1 < argc) ntarg = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--sub") && i + 1 < argc) sub = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--threads") && i + 1 < argc) threads = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--no-big")) big = 0;
    else if (!strcmp(argv[i], "--c")) dev = LAM_DEVICE_C;
    else {
      fprintf(stderr,
              "usage: %s [--mesh NAME.off] [--targets N] [--sub K] [--no-big] [--c] "
              "[--threads T]\n",
              argv[0]);
      return 1;
    }
  }
  if (ntarg < 1 || ntarg > 4096 || sub < 0 || sub > 4) {
    fprintf(stderr, "bench_retarget: --targets in [1, 4096], --sub in [0, 4]\n");
    return 1;
  }
  setvbuf(stdout, NULL, _IOLBF, 0);
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = dev;
  o.threads = threads;
  lam_ctx *ctx = NULL, *cctx = NULL;
  lam_mesh *m = NULL, *big_m = NULL;
  if (lam_ctx_new(&ctx, &o)) return 3;
  o.device = LAM_DEVICE_C;
  if (lam_ctx_new(&cctx, &o)) {
    lam_ctx_free(ctx);
    return 3;
  }
  int st = LAM_OK;
  char path[4096];
  snprintf(path, sizeof path, "%s/%s", LAM_CGAL_DATA, name);
  if (dev == LAM_DEVICE_CL && (st = lam_ctx_cl_init(ctx, NULL)) < 0) goto fail;
  if ((st = lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL)) < 0) goto fail;
  printf("bench_retarget: %d targets per mesh, device %s (%s), threads %d\n", ntarg,
         dev == LAM_DEVICE_CL ? "OpenCL" : "C", lam_ctx_cl_device_name(ctx),
         lam_ctx_threads(ctx));
  if ((st = run(ctx, cctx, m, name, ntarg)) < 0) goto out;
  if (big && sub > 0) {
    big_m = m;
    m = NULL;
    for (int k = 0; k < sub; k++) {
      lam_mesh *n2 = NULL;
      if ((st = lam_mesh_subdivide(ctx, &n2, big_m)) < 0) goto fail;
      lam_mesh_free(big_m);
      big_m = n2;
    }
    char label[256];
    snprintf(label, sizeof label, "%s subdivided %dx", name, sub);
    if ((st = run(ctx, cctx, big_m, label, ntarg)) < 0) goto out;
  }
  goto out;
fail:
  fprintf(stderr, "bench_retarget: %s\n", lam_errmsg(ctx));
out:
  lam_mesh_free(m);
  lam_mesh_free(big_m);
  lam_ctx_free(ctx);
  lam_ctx_free(cctx);
  return st < 0 ? 3 : 0;
}
