/*
 * bench/compare.c — the paper's comparison experiments (Fig. 10, 11, 12):
 * local transforms (lam_stack_compose on a deformed base, deform modes
 * area / none / linear) against the displacement baseline (full and
 * normal-only, engine/baseline.c), measured with the metrics of
 * engine/metrics.c on CGAL meshes.
 *
 * Per experiment: decompose the mesh D into base B + one level (one smoother
 * step), deform B into P' (a warp, or a handle deformation whose handle and
 * fixed regions move by known similarities), rebuild with every method, and
 * measure
 *   (1) d_*     distance to the exactly transformed detail over the rigidly
 *               moved regions (handle and fixed, eroded by one ring), raw and
 *               after the best rigid motion of each region on its own, /
 *               bbox diagonal (handle set-ups only);
 *   (2) fit_*   |J_T(X) - W_T|_F / |W_T|_F, W = the detail's target field on
 *               P' in mode area (lam_detail_field; for the area rows it is the
 *               Poisson fit residual itself), area-weighted mean and max;
 *   (3) ndev_*  normal deviation (degrees) of X's triangles from the field's
 *               triangles W_T e (e = B's edges), area-weighted mean and max;
 *   (4) inv     triangles with n_X . n_P' < 0;
 *   (5) selfx   self-intersecting triangle pairs (BVH);
 *   ms          rebuild time, median of --reps (the factor is made before).
 * Reference rows: "input" (D against B at rest) and "deformed base" (P').
 * Then (without --only) the cost of metric (5): BVH against brute force.
 *
 * --smoother NAME replaces every experiment's decomposition step by that
 * smoother with its defaults (poisson, bilateral, taubin, implicit; the
 * default is implicit with the experiment's time step), --iterations N sets
 * its passes.
 *
 * usage: bench_compare [--csv FILE] [--only NAME] [--reps N] [--c]
 *                      [--threads T] [--data DIR] [--smoother NAME]
 *                      [--iterations N] [--big]
 */
#include "engine/lamina.h"
#include "io/atomic.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench.h"

#ifndef LAM_CGAL_DATA
#define LAM_CGAL_DATA "."
#endif

static const double PI = 3.14159265358979323846;

typedef enum { DEF_WARP, DEF_HANDLE } def_kind;

typedef struct experiment {
  const char *name;
  const char *mesh;
  const char *what;       /* one line for the table's header */
  lam_smooth_opts smooth; /* the decomposition step (filled in main) */
  lam_smoother smoother;
  double t; /* implicit time step (mean-edge^2 units) */
  def_kind def;
  lam_warp warp; /* DEF_WARP */
  /* DEF_HANDLE: slabs along `axis` (fractions of the extent); the handle
   * moves by a rotation of `angle` about world axis `rax` through `pivot`
   * (fraction along `axis`, on the box centre line, moved by `pivot_side`
   * times the extent along world axis (rax+2)%3) and a scale `hscale`
   * about its centroid; then everything by a scale `gscale` about the fixed
   * slab's centroid */
  int axis;
  double fixed_frac, handle_frac;
  int rax;
  double angle, pivot, pivot_side, hscale, gscale;
} experiment;

typedef struct row {
  char exp[32], method[24];
  int has_dist, has_fit;
  lam_metric_dist dist;
  lam_metric_fit fit;
  lam_metric_normals ndev;
  int32_t inv;
  int64_t selfx;
  double ms;
} row;

typedef struct rows {
  row *r;
  int n, cap;
} rows;

static row *row_add(rows *t, const char *exp, const char *method) {
  if (t->n == t->cap) {
    int cap = t->cap ? 2 * t->cap : 32;
    row *r = realloc(t->r, sizeof *r * (size_t)cap);
    if (!r) return NULL;
    t->r = r;
    t->cap = cap;
  }
  row *r = &t->r[t->n++];
  memset(r, 0, sizeof *r);
  snprintf(r->exp, sizeof r->exp, "%s", exp);
  snprintf(r->method, sizeof r->method, "%s", method);
  r->selfx = -1;
  r->inv = -1;
  r->ndev.n = -1;
  r->ms = -1;
  return r;
}

/* M (3x4) = x -> s R(axis, angle) (x - c) + c */
static void similarity(double M[12], int rax, double angle, double s, const double c[3]) {
  double R[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  int u = (rax + 1) % 3, w = (rax + 2) % 3;
  R[3 * u + u] = cos(angle);
  R[3 * u + w] = -sin(angle);
  R[3 * w + u] = sin(angle);
  R[3 * w + w] = cos(angle);
  for (int r = 0; r < 3; r++) {
    double t = c[r];
    for (int k = 0; k < 3; k++) {
      M[4 * r + k] = s * R[3 * r + k];
      t -= s * R[3 * r + k] * c[k];
    }
    M[4 * r + 3] = t;
  }
}

/* C = A B (3x4 affine maps) */
static void affine_mul(double C[12], const double A[12], const double B[12]) {
  for (int r = 0; r < 3; r++) {
    for (int k = 0; k < 4; k++) {
      double v = k == 3 ? A[4 * r + 3] : 0;
      for (int j = 0; j < 3; j++)
        v += A[4 * r + j] * B[4 * j + k];
      C[4 * r + k] = v;
    }
  }
}

static void centroid(const lam_mesh *m, const uint8_t *sel, double c[3]) {
  double n = 0;
  c[0] = c[1] = c[2] = 0;
  for (int32_t v = 0; v < m->nv; v++)
    if (sel[v]) {
      for (int k = 0; k < 3; k++)
        c[k] += m->V[3 * (size_t)v + k];
      n++;
    }
  for (int k = 0; k < 3; k++)
    c[k] /= n > 0 ? n : 1;
}

/* The handle set-up: P' (#V by 3), the measured vertices (meas: 1 handle,
 * 2 fixed, both slabs eroded by one ring) and there the transformed detail
 * in Yref. */
static int handle_deform(lam_ctx *ctx, const experiment *e, const lam_mesh *B, const lam_mesh *D,
                         double *P, double *Yref, uint8_t *meas) {
  int st = LAM_OK;
  int32_t nv = B->nv;
  uint8_t *hnd = calloc((size_t)nv, 1), *fix = calloc((size_t)nv, 1);
  lam_handle_deformer *h = NULL;
  if (!hnd || !fix) {
    st = LAM_ENOMEM;
    goto done;
  }
  double lo[3], hi[3];
  lam_mesh_bbox(B, lo, hi);
  int a = e->axis;
  double L = hi[a] - lo[a];
  for (int32_t v = 0; v < nv; v++) {
    double t = (B->V[3 * (size_t)v + a] - lo[a]) / L;
    fix[v] = t <= e->fixed_frac;
    hnd[v] = t >= 1 - e->handle_frac;
  }
  double ch[3], cf[3], pv[3];
  centroid(B, hnd, ch);
  centroid(B, fix, cf);
  for (int k = 0; k < 3; k++)
    pv[k] = 0.5 * (lo[k] + hi[k]);
  pv[a] = lo[a] + e->pivot * L;
  pv[(e->rax + 2) % 3] += e->pivot_side * L;
  /* final maps: handle Mh_abs = S_h R_pivot, fixed G; the deformer gets G^-1 Mh_abs */
  double Rp[12], Sh[12], Mh[12], G[12], Gi[12], Mrel[12];
  similarity(Rp, e->rax, e->angle, 1, pv);
  similarity(Sh, e->rax, 0, e->hscale, ch);
  affine_mul(Mh, Sh, Rp);
  similarity(G, e->rax, 0, e->gscale, cf);
  similarity(Gi, e->rax, 0, 1 / e->gscale, cf);
  affine_mul(Mrel, Gi, Mh);
  if ((st = lam_handle_deformer_new(ctx, &h, B, hnd, fix, LAM_HANDLE_BIHARMONIC)) < 0) goto done;
  if ((st = lam_handle_deformer_apply(ctx, h, Mrel, P)) < 0) goto done;
  lam_affine_apply(G, nv, P, P);
  lam_affine_apply(Mh, nv, D->V, Yref); /* handle part of the reference */
  double *Yf = malloc(sizeof(double) * 3 * (size_t)nv);
  if (!Yf) {
    st = LAM_ENOMEM;
    goto done;
  }
  lam_affine_apply(G, nv, D->V, Yf);
  for (int32_t v = 0; v < nv; v++)
    if (fix[v]) memcpy(Yref + 3 * (size_t)v, Yf + 3 * (size_t)v, 3 * sizeof(double));
  free(Yf);
  /* erode by one ring: a vertex counts when every vertex of every triangle
   * at it is in the same region */
  for (int32_t v = 0; v < nv; v++)
    meas[v] = hnd[v] ? 1 : fix[v] ? 2 : 0;
  for (int32_t f = 0; f < B->nf; f++) {
    const int32_t *t = B->F + 3 * (size_t)f;
    int r0 = hnd[t[0]] ? 1 : fix[t[0]] ? 2 : 0;
    int same = 1;
    for (int k = 1; k < 3; k++)
      same &= (hnd[t[k]] ? 1 : fix[t[k]] ? 2 : 0) == r0;
    if (!same)
      for (int k = 0; k < 3; k++)
        meas[t[k]] = 0;
  }
done:
  lam_handle_deformer_free(h);
  free(hnd);
  free(fix);
  return st;
}

typedef struct ctxt {
  lam_ctx *ctx;
  const experiment *e;
  const lam_mesh *D, *B;
  const lam_domain *dom;
  const double *P, *W, *Yref, *Ysoup;
  const uint8_t *meas;
  uint8_t *sel; /* #V scratch */
  int32_t *Fsoup;
  double *Xsoup;
} ctxt;

/* metrics (1)-(5) of a result X into r */
static int measure(ctxt *c, const double *X, row *r) {
  lam_ctx *ctx = c->ctx;
  const lam_mesh *B = c->B;
  int st;
  if (c->meas) {
    /* each region aligned on its own (they moved by different maps); rms and
     * max over both */
    lam_metric_dist q[2];
    for (int k = 0; k < 2; k++) {
      for (int32_t v = 0; v < B->nv; v++)
        c->sel[v] = c->meas[v] == k + 1;
      if ((st = lam_metric_distance(ctx, B->nv, X, c->Yref, c->sel, &q[k])) < 0) return st;
    }
    lam_metric_dist *d = &r->dist;
    d->n = q[0].n + q[1].n;
    d->rms = sqrt((q[0].n * q[0].rms * q[0].rms + q[1].n * q[1].rms * q[1].rms) / d->n);
    d->rms_rigid =
        sqrt((q[0].n * q[0].rms_rigid * q[0].rms_rigid + q[1].n * q[1].rms_rigid * q[1].rms_rigid) /
             d->n);
    d->max = fmax(q[0].max, q[1].max);
    d->max_rigid = fmax(q[0].max_rigid, q[1].max_rigid);
    r->has_dist = 1;
  }
  if ((st = lam_metric_fit_residual(ctx, c->dom, c->W, X, NULL, &r->fit, NULL)) < 0) return st;
  r->has_fit = 1;
  for (size_t i = 0; i < 3 * (size_t)B->nf; i++)
    memcpy(c->Xsoup + 3 * i, X + 3 * (size_t)B->F[i], 3 * sizeof(double));
  if ((st = lam_metric_normal_deviation(ctx, 3 * B->nf, c->Xsoup, c->Ysoup, B->nf, c->Fsoup, NULL,
                                        &r->ndev)) < 0)
    return st;
  r->inv = lam_metric_inverted(ctx, B->nv, X, c->P, B->nf, B->F, NULL);
  r->selfx = lam_metric_self_intersections(ctx, B->nv, X, B->nf, B->F);
  return r->selfx < 0 ? (int)r->selfx : LAM_OK;
}

static int run(lam_ctx *ctx, const experiment *e, const char *dir, int reps, rows *out) {
  char path[4096];
  snprintf(path, sizeof path, "%s/%s", dir, e->mesh);
  lam_mesh *D = NULL;
  lam_stack *s = NULL;
  lam_displacement *dp = NULL;
  double *P = NULL, *W = NULL, *Yref = NULL, *Ysoup = NULL, *X = NULL, *Xsoup = NULL;
  uint8_t *meas = NULL, *sel = NULL;
  int32_t *Fsoup = NULL;
  int st = lam_mesh_read(ctx, &D, path, LAM_FMT_AUTO, NULL);
  if (st < 0) return st;
  int32_t nv = D->nv, nf = D->nf;
  double t0 = bench_now_ms();
  lam_decompose_step step = {.smooth = e->smooth, .base = NULL, .name = "detail"};
  if ((st = lam_decompose(ctx, &s, D, &step, 1)) < 0) goto done;
  double decomp_ms = bench_now_ms() - t0;
  const lam_domain *dom = lam_stack_domain(s);
  const lam_mesh *B = lam_domain_mesh(dom);
  double lo[3], hi[3], diag = lam_mesh_bbox(D, lo, hi), h2 = 0, hmax = 0;
  for (int32_t v = 0; v < nv; v++) {
    double q = 0;
    for (int k = 0; k < 3; k++)
      q += (D->V[3 * (size_t)v + k] - B->V[3 * (size_t)v + k]) *
           (D->V[3 * (size_t)v + k] - B->V[3 * (size_t)v + k]);
    h2 += q;
    hmax = fmax(hmax, sqrt(q));
  }
  printf("\n%s: %s (%d V, %d F); base = %s step, detail |D-B| rms %.2e max %.2e of the "
         "diagonal (%.0f ms)\n  %s\n",
         e->name, e->mesh, (int)nv, (int)nf, lam_smoother_name(e->smoother), sqrt(h2 / nv) / diag,
         hmax / diag, decomp_ms, e->what);

  P = malloc(sizeof(double) * 3 * (size_t)nv);
  Yref = malloc(sizeof(double) * 3 * (size_t)nv);
  X = malloc(sizeof(double) * 3 * (size_t)nv);
  W = malloc(sizeof(double) * 9 * (size_t)nf);
  Ysoup = malloc(sizeof(double) * 9 * (size_t)nf);
  Xsoup = malloc(sizeof(double) * 9 * (size_t)nf);
  Fsoup = malloc(sizeof(int32_t) * 3 * (size_t)nf);
  if (e->def == DEF_HANDLE) {
    meas = calloc((size_t)nv, 1);
    sel = calloc((size_t)nv, 1);
  }
  if (!P || !Yref || !X || !W || !Ysoup || !Xsoup || !Fsoup ||
      (e->def == DEF_HANDLE && (!meas || !sel))) {
    st = LAM_ENOMEM;
    goto done;
  }
  if (e->def == DEF_WARP)
    st = lam_warp_apply(ctx, &e->warp, nv, B->V, P);
  else
    st = handle_deform(ctx, e, B, D, P, Yref, meas);
  if (st < 0) goto done;
  if ((st = lam_detail_field(ctx, dom, D->V, P, LAM_DEFORM_AREA, W, NULL)) < 0) goto done;
  /* the field's triangles: (0, W e1, W e2) with e the base's edges */
  for (int32_t f = 0; f < nf; f++) {
    const int32_t *t = B->F + 3 * (size_t)f;
    const double *w = W + 9 * (size_t)f;
    double *y = Ysoup + 9 * (size_t)f;
    memset(y, 0, 3 * sizeof(double));
    for (int c = 1; c < 3; c++) {
      double ed[3];
      for (int k = 0; k < 3; k++)
        ed[k] = B->V[3 * (size_t)t[c] + k] - B->V[3 * (size_t)t[0] + k];
      for (int r = 0; r < 3; r++)
        y[3 * c + r] = w[3 * r] * ed[0] + w[3 * r + 1] * ed[1] + w[3 * r + 2] * ed[2];
    }
    for (int c = 0; c < 3; c++)
      Fsoup[3 * (size_t)f + c] = 3 * f + c;
  }
  ctxt c = {ctx, e, D, B, dom, P, W, Yref, Ysoup, meas, sel, Fsoup, Xsoup};

  row *r = row_add(out, e->name, "input");
  if (!r) goto nomem;
  r->inv = lam_metric_inverted(ctx, nv, D->V, B->V, nf, B->F, NULL);
  r->selfx = lam_metric_self_intersections(ctx, nv, D->V, nf, D->F);
  if (!(r = row_add(out, e->name, "deformed base"))) goto nomem;
  r->inv = lam_metric_inverted(ctx, nv, P, B->V, nf, B->F, NULL);
  r->selfx = lam_metric_self_intersections(ctx, nv, P, nf, B->F);

  static const char *const lt_names[] = {"LT area", "LT none", "LT linear"};
  double *tm = malloc(sizeof(double) * (size_t)reps);
  if (!tm) goto nomem;
  for (int mode = 0; mode < 3; mode++) {
    lam_compose_opts o = {.base = P, .deform = (lam_deform_mode)mode};
    lam_compose_stats cs;
    /* the first compose of the stack makes the factor: not timed */
    if (mode == 0 && (st = lam_stack_compose(ctx, s, &o, X, &cs)) < 0) break;
    for (int k = 0; k < reps; k++) {
      double a = bench_now_ms();
      if ((st = lam_stack_compose(ctx, s, &o, X, &cs)) < 0) break;
      tm[k] = bench_now_ms() - a;
    }
    if (st < 0 || !(r = row_add(out, e->name, lt_names[mode]))) break;
    r->ms = bench_summarize(tm, reps).med;
    if ((st = measure(&c, X, r)) < 0) break;
  }
  for (int kind = 0; st >= 0 && kind < 2; kind++) {
    lam_displacement_free(dp);
    dp = NULL;
    if ((st = lam_displacement_encode(ctx, &dp, B, D->V, (lam_disp_kind)kind, NULL)) < 0) break;
    for (int k = 0; k < reps; k++) {
      double a = bench_now_ms();
      if ((st = lam_displacement_apply(ctx, dp, P, X, NULL)) < 0) break;
      tm[k] = bench_now_ms() - a;
    }
    if (st < 0 || !(r = row_add(out, e->name, kind ? "disp normal" : "disp full"))) break;
    r->ms = bench_summarize(tm, reps).med;
    st = measure(&c, X, r);
  }
  free(tm);
  goto done;
nomem:
  st = LAM_ENOMEM;
done:
  lam_displacement_free(dp);
  lam_stack_free(s);
  lam_mesh_free(D);
  free(P);
  free(W);
  free(Yref);
  free(Ysoup);
  free(X);
  free(Xsoup);
  free(Fsoup);
  free(meas);
  free(sel);
  return st;
}

/* Metric (5)'s cost: the BVH count against brute force on fandisk, and the
 * BVH on the bunny subdivided once (~300 k triangles; twice, ~1.2 M, with
 * --big): near-linear growth. */
static int bvh_scaling(lam_ctx *ctx, const char *dir, int big) {
  char path[4096];
  lam_mesh *m = NULL, *cur = NULL;
  printf("\nself-intersections (metric 5): BVH (%d threads) vs brute force (1), wall ms, BVH "
         "median of 3\n",
         lam_ctx_threads(ctx));
  printf("%-24s %9s %10s %10s %8s\n", "mesh", "faces", "bvh_ms", "brute_ms", "pairs");
  static const char *const names[] = {"fandisk.off", "bunny00.off"};
  for (int i = 0; i < 2; i++) {
    snprintf(path, sizeof path, "%s/%s", dir, names[i]);
    int st = lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL);
    if (st < 0) return st;
    for (int lvl = 0; lvl <= (i ? 1 + big : 0); lvl++) {
      if (lvl) {
        lam_mesh *n = NULL;
        if ((st = lam_mesh_subdivide(ctx, &n, cur)) < 0) break;
        if (cur != m) lam_mesh_free(cur);
        cur = n;
      } else {
        cur = m;
      }
      double tb[3], tf = -1;
      int64_t k = 0, kb = 0;
      for (int r = 0; r < 3; r++) {
        double a = bench_now_ms();
        k = lam_metric_self_intersections(ctx, cur->nv, cur->V, cur->nf, cur->F);
        tb[r] = bench_now_ms() - a;
      }
      if (i == 0) { /* brute force once: O(n^2) */
        double a = bench_now_ms();
        kb = lam_metric_self_intersections_brute(ctx, cur->nv, cur->V, cur->nf, cur->F);
        tf = bench_now_ms() - a;
        if (kb != k)
          fprintf(stderr, "BVH count %lld != brute force %lld\n", (long long)k, (long long)kb);
      }
      char label[64], bf[32];
      snprintf(label, sizeof label, "%s%s", names[i],
               lvl ? (lvl == 1 ? " x1 subdiv" : " x2 subdiv") : "");
      if (tf >= 0)
        snprintf(bf, sizeof bf, "%.1f", tf);
      else
        snprintf(bf, sizeof bf, "-");
      printf("%-24s %9d %10.1f %10s %8lld\n", label, (int)cur->nf, bench_summarize(tb, 3).med, bf,
             (long long)k);
    }
    if (cur != m) lam_mesh_free(cur);
    lam_mesh_free(m);
    m = cur = NULL;
    if (st < 0) return st;
  }
  return LAM_OK;
}

static void fmt_e(char *b, size_t n, int ok, double v) {
  if (ok)
    snprintf(b, n, "%.2e", v);
  else
    snprintf(b, n, "-");
}

static void print_table(const rows *t) {
  printf("\n%-18s %-13s %9s %9s %9s %9s %9s %9s %8s %8s %7s %7s %8s\n", "experiment", "method",
         "d_rms", "d_max", "d_rms_rig", "d_max_rig", "fit_mean", "fit_max", "ndev_avg", "ndev_max",
         "inv", "selfx", "ms");
  for (int i = 0; i < t->n; i++) {
    const row *r = &t->r[i];
    char c[8][32];
    fmt_e(c[0], 32, r->has_dist, r->dist.rms);
    fmt_e(c[1], 32, r->has_dist, r->dist.max);
    fmt_e(c[2], 32, r->has_dist, r->dist.rms_rigid);
    fmt_e(c[3], 32, r->has_dist, r->dist.max_rigid);
    fmt_e(c[4], 32, r->has_fit, r->fit.mean);
    fmt_e(c[5], 32, r->has_fit, r->fit.max);
    if (r->ndev.n >= 0) {
      snprintf(c[6], 32, "%.3f", r->ndev.mean_deg);
      snprintf(c[7], 32, "%.2f", r->ndev.max_deg);
    } else {
      snprintf(c[6], 32, "-");
      snprintf(c[7], 32, "-");
    }
    char ms[32];
    if (r->ms >= 0)
      snprintf(ms, sizeof ms, "%.1f", r->ms);
    else
      snprintf(ms, sizeof ms, "-");
    printf("%-18s %-13s %9s %9s %9s %9s %9s %9s %8s %8s %7d %7lld %8s\n", r->exp, r->method, c[0],
           c[1], c[2], c[3], c[4], c[5], c[6], c[7], (int)r->inv, (long long)r->selfx, ms);
  }
}

static int write_csv(lam_ctx *ctx, const rows *t, const char *path) {
  lam__atomic a;
  int st = lam__atomic_open(ctx, &a, path, 1);
  if (st) return st;
  fprintf(a.fp, "experiment,method,d_rms,d_max,d_rms_rigid,d_max_rigid,d_n,fit_mean,fit_max,"
                "ndev_mean_deg,ndev_max_deg,inverted,self_intersections,rebuild_ms\n");
  for (int i = 0; i < t->n; i++) {
    const row *r = &t->r[i];
    fprintf(a.fp, "%s,%s,", r->exp, r->method);
    if (r->has_dist)
      fprintf(a.fp, "%.9g,%.9g,%.9g,%.9g,%d,", r->dist.rms, r->dist.max, r->dist.rms_rigid,
              r->dist.max_rigid, (int)r->dist.n);
    else
      fprintf(a.fp, ",,,,,");
    if (r->has_fit)
      fprintf(a.fp, "%.9g,%.9g,", r->fit.mean, r->fit.max);
    else
      fprintf(a.fp, ",,");
    if (r->ndev.n >= 0)
      fprintf(a.fp, "%.9g,%.9g,", r->ndev.mean_deg, r->ndev.max_deg);
    else
      fprintf(a.fp, ",,");
    fprintf(a.fp, "%d,%lld,", (int)r->inv, (long long)r->selfx);
    if (r->ms >= 0)
      fprintf(a.fp, "%.3f\n", r->ms);
    else
      fprintf(a.fp, "\n");
  }
  if (ferror(a.fp)) {
    lam__atomic_abort(&a);
    fprintf(stderr, "%s: write error\n", path);
    return LAM_EIO;
  }
  return lam__atomic_commit(ctx, &a);
}

int main(int argc, char **argv) {
  bench_start(argv);
  const char *csv = NULL, *only = NULL, *dir = LAM_CGAL_DATA;
  int reps = 5, threads = 0, iters = 0, smoother = -1, big = 0;
  lam_device dev = LAM_DEVICE_CL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--csv") && i + 1 < argc)
      csv = argv[++i];
    else if (!strcmp(argv[i], "--only") && i + 1 < argc)
      only = argv[++i];
    else if (!strcmp(argv[i], "--data") && i + 1 < argc)
      dir = argv[++i];
    else if (!strcmp(argv[i], "--reps") && i + 1 < argc)
      reps = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--threads") && i + 1 < argc)
      threads = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--iterations") && i + 1 < argc)
      iters = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--smoother") && i + 1 < argc) {
      const char *n = argv[++i];
      for (int k = LAM_SMOOTH_IMPLICIT; k <= LAM_SMOOTH_BILATERAL; k++)
        if (!strcmp(n, lam_smoother_name((lam_smoother)k))) smoother = k;
      if (smoother < 0) {
        fprintf(stderr, "--smoother %s: not one of implicit, poisson, taubin, bilateral\n", n);
        return 1;
      }
    } else if (!strcmp(argv[i], "--c"))
      dev = LAM_DEVICE_C;
    else if (!strcmp(argv[i], "--big"))
      big = 1;
    else {
      fprintf(stderr,
              "usage: %s [--csv FILE] [--only NAME] [--reps N] [--c] [--threads T] "
              "[--data DIR] [--smoother NAME] [--iterations N] [--big]\n",
              argv[0]);
      return 1;
    }
  }
  if (reps < 1 || reps > 64) {
    fprintf(stderr, "--reps must be in 1..64\n");
    return 1;
  }
  setvbuf(stdout, NULL, _IOLBF, 0);

  experiment ex[] = {
      {.name = "fig10-bend-handle",
       .mesh = "fandisk.off",
       .smoother = LAM_SMOOTH_IMPLICIT,
       .t = 20,
       .def = DEF_HANDLE,
       .axis = 2,
       .fixed_frac = 0.2,
       .handle_frac = 0.2,
       .rax = 1,
       .angle = 50 * PI / 180,
       .pivot = 0.2,
       .pivot_side = 0.69,
       .hscale = 1,
       .gscale = 1,
       .what = "bend: z < 20% fixed, z > 80% rotated 50 deg about a y-parallel axis at the "
               "fixed slab's edge, 0.69 L to the side (an arc), bi-harmonic"},
      {.name = "fig10-bend-warp",
       .mesh = "fandisk.off",
       .smoother = LAM_SMOOTH_IMPLICIT,
       .t = 20,
       .def = DEF_WARP,
       .warp = {LAM_WARP_BEND, 2, 1.2, 0},
       .what = "bend warp: axis z bent into an arc of 1.2 rad towards x"},
      {.name = "fig11-handle",
       .mesh = "bunny00.off",
       .smoother = LAM_SMOOTH_IMPLICIT,
       .t = 100,
       .def = DEF_HANDLE,
       .axis = 1,
       .fixed_frac = 0.3,
       .handle_frac = 0.3,
       .rax = 0,
       .angle = 35 * PI / 180,
       .pivot = 0.55,
       .hscale = 1,
       .gscale = 1,
       .what = "large details (implicit t = 100); y < 30% fixed, y > 70% rotated 35 deg about "
               "x through 55% height, bi-harmonic"},
      {.name = "fig12-taper",
       .mesh = "armadillo.off",
       .smoother = LAM_SMOOTH_IMPLICIT,
       .t = 50,
       .def = DEF_WARP,
       .warp = {LAM_WARP_TAPER, 1, 0.5, 1.6},
       .what = "taper warp along y: cross-sections scaled from 0.5 (bottom) to 1.6 (top)"},
      {.name = "fig12-ends",
       .mesh = "armadillo.off",
       .smoother = LAM_SMOOTH_IMPLICIT,
       .t = 50,
       .def = DEF_HANDLE,
       .axis = 1,
       .fixed_frac = 0.2,
       .handle_frac = 0.2,
       .rax = 1,
       .angle = 0,
       .pivot = 0.5,
       .hscale = 1.6,
       .gscale = 0.5,
       .what = "shrink/enlarge the ends: bottom 20% scaled 0.5, top 20% scaled 1.6 (about their "
               "centroids), bi-harmonic in between"},
  };
  int nex = (int)(sizeof ex / sizeof ex[0]);

  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = dev;
  o.threads = threads;
  lam_ctx *ctx = NULL;
  if (lam_ctx_new(&ctx, &o)) return 3;
  double build_ms = 0;
  if (dev == LAM_DEVICE_CL && lam_ctx_cl_init(ctx, &build_ms) < 0) {
    fprintf(stderr, "%s\n", lam_errmsg(ctx));
    lam_ctx_free(ctx);
    return 3;
  }
  printf("bench_compare: device %s, threads %d, reps %d (OpenCL build %.0f ms)\n",
         dev == LAM_DEVICE_CL ? lam_ctx_cl_device_name(ctx) : "C", lam_ctx_threads(ctx), reps,
         build_ms);
  rows t = {NULL, 0, 0};
  int rc = 0, ran = 0;
  double t0 = bench_now_ms();
  for (int i = 0; i < nex; i++) {
    if (only && !strstr(ex[i].name, only)) continue;
    if (smoother >= 0) ex[i].smoother = (lam_smoother)smoother;
    lam_smooth_opts_default(&ex[i].smooth, ex[i].smoother);
    if (ex[i].smoother == LAM_SMOOTH_IMPLICIT) ex[i].smooth.t = ex[i].t;
    if (iters > 0) ex[i].smooth.iterations = iters;
    int st = run(ctx, &ex[i], dir, reps, &t);
    ran++;
    if (st < 0) {
      fprintf(stderr, "%s: %s\n", ex[i].name, lam_errmsg(ctx));
      rc = 2;
    }
  }
  if (!ran) {
    fprintf(stderr, "--only %s matches no experiment\n", only);
    rc = 1;
  }
  print_table(&t);
  if (!only && bvh_scaling(ctx, dir, big) < 0) {
    fprintf(stderr, "BVH timing: %s\n", lam_errmsg(ctx));
    rc = 2;
  }
  printf("\ntotal %.1f s\n", (bench_now_ms() - t0) * 1e-3);
  if (csv && t.n && write_csv(ctx, &t, csv) < 0) {
    fprintf(stderr, "%s\n", lam_errmsg(ctx));
    rc = 2;
  }
  free(t.r);
  lam_ctx_free(ctx);
  return rc;
}
