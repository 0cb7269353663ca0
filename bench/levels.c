/*
 * bench/levels.c — the level kernels (encode, polar, weight, polar+weight,
 * compose, deform; kernels/levels.h) in OpenCL on PoCL against their C
 * twins, on an icosphere (default level 8 = 1310720 faces) with a bumpy copy
 * as the detail surface, or on a mesh file (--mesh: a CGAL mesh, say) with a
 * copy bumped along its vertex normals, and a twisted, tapered copy as the
 * deformed base.
 *
 * Reported: program build time (this process; PoCL's disk cache may hold
 * the binary already) and, per kernel, ns per triangle for the C twin and
 * for OpenCL (a full lam__k_* call: buffer wrapping, launch, map/unmap),
 * the best of --reps runs after one warm-up (the machines are shared: the
 * best run is the one least disturbed), and their speed ratio. The
 * rebuild pipeline per level of detail, as engine/stack.c runs it, is
 *   a=1:    mask*C (no polar, no weighting) -> deform, writing the
 *           divergence's corner terms B -> their sum per vertex;
 *   cached: the weighting and product fused into that deform (the level's
 *           polar from its cache) -> the sum;
 *   1st:    a weighted level's first rebuild: polar+weight (H, no polar
 *           kept) -> deform (B) with K = H -> the sum;
 *   2nd:    its second, which makes the polar cache: polar -> the cached
 *           line's deform -> the sum,
 * each line against the target of 60 ns/triangle on one thread. The former
 * pipeline (polar+weight -> compose -> deform (W) -> divergence of W) is kept
 * for comparison.
 *
 * usage: bench_levels [--reps N] [--level L | --mesh FILE] [--threads T]
 *   --threads: OpenMP threads of the C twins and PoCL's pthread count
 *              (default 1; set before the device is opened)
 */
#include "engine/domain_priv.h"
#include "kernels/kernels.h"
#include "kernels/levels.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench.h"

static void *xmalloc(size_t n) {
  void *p = malloc(n ? n : 1);
  if (!p) {
    fprintf(stderr, "bench_levels: out of memory (%zu bytes)\n", n);
    exit(2);
  }
  return p;
}

static void die(lam_ctx *ctx, int st, const char *what) {
  fprintf(stderr, "bench_levels: %s: %s (%s)\n", what, lam_errmsg(ctx), lam_strerror(st));
  exit(1);
}

/* everything one run of any kernel needs */
typedef struct bench {
  lam_mesh *A, *B;
  double *Y;                 /* deformed base */
  lam__geom_out g;           /* domain of A */
  double *tg, *gt;           /* its lam__deform_tgrad of grad and of g */
  double *K, *q, *S, *H, *Kc, *W, *Qp, *D, *C, *Bc, *b; /* Bc: corner terms */
  uint8_t *flags;
  lam_domain *dom;           /* of A: the divergence's incidence */
  int32_t nf, nv;
} bench;

enum { K_ENCODE, K_POLAR, K_WEIGHT, K_POLAR_WEIGHT, K_COMPOSE1, K_COMPOSE3, K_WEIGHT_MUL,
       K_MASK_MUL1, K_MASK_MUL3, K_DEFORM, K_DEFORM_ALL, K_DEFORM_DIV, K_DEFORM_W, K_DIVERGENCE,
       K_CORNER_SUM, K_COUNT };
static const char *kname[K_COUNT] = {"encode",         "polar (q, S)",  "weight (q, S -> H)",
                                     "polar+weight",   "compose 1 level", "compose 3 levels",
                                     "weight*C",       "mask*C 1 level", "mask*C 3 levels",
                                     "deform (W)",     "deform (W, Q', D)", "deform (B)",
                                     "weight*C+deform (B)",
                                     "divergence (W)", "corner sum (B)"};

static void run(lam_ctx *ctx, bench *b, int k) {
  int st = LAM_OK;
  lam__weight w = {0.8, NULL, 0, NULL};
  lam__deform_in in = {b->nv, b->Y, b->nf, b->A->F, b->g.flags, b->g.frame, b->tg,
                       b->Kc, LAM_DEFORM_AREA, b->gt, NULL};
  int wantB = k == K_DEFORM_DIV || k == K_DEFORM_W;
  lam__deform_level lev = {b->q, b->S, w};
  if (k == K_DEFORM_W) in.lev = &lev; /* the weighting of weight*C fused in */
  lam__deform_out o = {wantB ? NULL : b->W, k == K_DEFORM_ALL ? b->Qp : NULL,
                       k == K_DEFORM_ALL ? b->D : NULL, b->flags, wantB ? b->Bc : NULL};
  switch (k) {
  case K_ENCODE:
    st = lam__k_encode(ctx, b->nv, b->A->V, b->B->V, b->nf, b->A->F, b->g.frame, 1e-8, b->K,
                       b->flags, NULL);
    break;
  case K_POLAR: st = lam__k_polar(ctx, b->nf, b->K, b->q, b->S, b->flags, NULL); break;
  case K_WEIGHT: st = lam__k_weight(ctx, b->nf, b->q, b->S, &w, b->H); break;
  case K_POLAR_WEIGHT:
    st = lam__k_polar_weight(ctx, b->nf, b->K, &w, b->H, b->flags, NULL);
    break;
  case K_COMPOSE1: st = lam__k_compose(ctx, b->nf, 1, b->H, NULL, b->Kc); break;
  case K_COMPOSE3: st = lam__k_compose(ctx, b->nf, 3, b->H, NULL, b->Kc); break;
  case K_WEIGHT_MUL:
    memcpy(b->C, b->Kc, sizeof(double) * 9 * (size_t)b->nf); /* stays bounded over reruns */
    st = lam__k_weight_mul(ctx, b->nf, b->q, b->S, &w, b->C);
    break;
  case K_MASK_MUL1:
  case K_MASK_MUL3: {
    size_t m9 = 9 * (size_t)b->nf;
    const double *Kl[3] = {b->H, b->H + m9, b->H + 2 * m9};
    const uint8_t *ml[3] = {NULL, NULL, NULL};
    st = lam__k_mask_mul(ctx, b->nf, k == K_MASK_MUL1 ? 1 : 3, Kl, ml, 1, b->C);
    break;
  }
  case K_DIVERGENCE: st = lam_domain_divergence(ctx, b->dom, b->W, b->b); break;
  case K_CORNER_SUM:
    st = lam__k_corner_sum(ctx, b->nv, b->nf, b->dom->topo->vt_off, b->dom->topo->vt, b->Bc, b->b);
    break;
  default: st = lam__k_deform(ctx, &in, &o, NULL); break;
  }
  if (st < 0) die(ctx, st, kname[k]);
}

/* The detail surface of a mesh file: its vertices moved along their
 * (area-weighted) normals by bumps of 2 % of the bounding radius; also
 * the bounding sphere (centre of the box, largest distance to it). */
static void bumped(lam_ctx *ctx, const lam_mesh *A, double ctr[3], double *rad, lam_mesh **out) {
  size_t nv = (size_t)A->nv, nf = (size_t)A->nf;
  double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
  for (size_t v = 0; v < nv; v++)
    for (int k = 0; k < 3; k++) {
      lo[k] = fmin(lo[k], A->V[3 * v + k]);
      hi[k] = fmax(hi[k], A->V[3 * v + k]);
    }
  double r2 = 0;
  for (int k = 0; k < 3; k++) ctr[k] = 0.5 * (lo[k] + hi[k]);
  for (size_t v = 0; v < nv; v++) {
    double d2 = 0;
    for (int k = 0; k < 3; k++) d2 += (A->V[3 * v + k] - ctr[k]) * (A->V[3 * v + k] - ctr[k]);
    r2 = fmax(r2, d2);
  }
  *rad = r2 > 0 ? sqrt(r2) : 1;
  double *n = calloc(3 * nv, sizeof *n);
  if (!n || lam_mesh_copy(ctx, out, A)) {
    fprintf(stderr, "bench_levels: out of memory\n");
    exit(2);
  }
  for (size_t f = 0; f < nf; f++) {
    const int32_t *t = A->F + 3 * f;
    const double *p0 = A->V + 3 * (size_t)t[0], *p1 = A->V + 3 * (size_t)t[1],
                 *p2 = A->V + 3 * (size_t)t[2];
    double e1[3], e2[3];
    for (int k = 0; k < 3; k++) {
      e1[k] = p1[k] - p0[k];
      e2[k] = p2[k] - p0[k];
    }
    double N[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                   e1[0] * e2[1] - e1[1] * e2[0]};
    for (int c = 0; c < 3; c++)
      for (int k = 0; k < 3; k++) n[3 * (size_t)t[c] + k] += N[k];
  }
  for (size_t v = 0; v < nv; v++) {
    double *p = (*out)->V + 3 * v, *nn = n + 3 * v;
    double l = sqrt(nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]);
    double h = 0.02 * *rad * sin(9 * (p[0] - ctr[0]) / *rad) * sin(9 * (p[1] - ctr[1]) / *rad) *
               sin(9 * (p[2] - ctr[2]) / *rad);
    for (int k = 0; k < 3; k++) p[k] += l > 0 ? h * nn[k] / l : 0;
  }
  free(n);
}

static double time_ns(lam_ctx *ctx, bench *b, int k, int reps) {
  run(ctx, b, k); /* warm-up: first launch compiles the work-group function */
  double t[64];
  if (reps > 64) reps = 64;
  for (int r = 0; r < reps; r++) {
    double t0 = lam__now_ms();
    run(ctx, b, k);
    t[r] = (lam__now_ms() - t0) * 1e6 / b->nf;
  }
  qsort(t, (size_t)reps, sizeof *t, bench_cmp_double);
  return t[0];
}

int main(int argc, char **argv) {
  bench_start(argv);
  int reps = 5, level = 8, threads = 1;
  const char *mesh = NULL;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--reps") && i + 1 < argc) reps = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--level") && i + 1 < argc) level = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--mesh") && i + 1 < argc) mesh = argv[++i];
    else if (!strcmp(argv[i], "--threads") && i + 1 < argc) threads = atoi(argv[++i]);
    else {
      fprintf(stderr, "usage: bench_levels [--reps N] [--level L | --mesh FILE] [--threads T]\n");
      return 2;
    }
  }
  if (reps < 1 || threads < 1) return 2;
  char tbuf[32];
  snprintf(tbuf, sizeof tbuf, "%d", threads);
  setenv("POCL_MAX_PTHREAD_COUNT", tbuf, 1); /* read once, when PoCL starts */

  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.threads = threads;
  lam_ctx *cl = NULL, *c = NULL;
  o.device = LAM_DEVICE_CL;
  if (lam_ctx_new(&cl, &o)) return 1;
  o.device = LAM_DEVICE_C;
  if (lam_ctx_new(&c, &o)) return 1;
  double build_ms = 0;
  int st = lam_ctx_cl_init(cl, &build_ms);
  if (st) die(cl, st, "OpenCL");

  bench b;
  memset(&b, 0, sizeof b);
  double ctr[3] = {0, 0, 0}, rad = 1; /* the unit sphere's */
  if (mesh) {
    if ((st = lam_mesh_read(c, &b.A, mesh, LAM_FMT_AUTO, NULL)) < 0) die(c, st, mesh);
    bumped(c, b.A, ctr, &rad, &b.B);
  } else {
    if ((st = lam_mesh_sphere(c, &b.A, level, 1.0))) die(c, st, "sphere");
    if ((st = lam_mesh_bumpy_sphere(c, &b.B, level, 0.2))) die(c, st, "bumpy sphere");
  }
  b.nf = b.A->nf;
  b.nv = b.A->nv;
  size_t nf = (size_t)b.nf, nv = (size_t)b.nv, m9 = sizeof(double) * 9 * nf;
  b.Y = xmalloc(sizeof(double) * 3 * nv);
  for (size_t v = 0; v < nv; v++) { /* in units of the bounding sphere */
    double p[3];
    for (int k = 0; k < 3; k++) p[k] = (b.A->V[3 * v + k] - ctr[k]) / rad;
    double a = 1.1 * p[2], cs = cos(a), sn = sin(a), sc = 1 + 0.3 * p[2];
    b.Y[3 * v] = ctr[0] + rad * sc * (cs * p[0] - sn * p[1]);
    b.Y[3 * v + 1] = ctr[1] + rad * sc * (sn * p[0] + cs * p[1]);
    b.Y[3 * v + 2] = ctr[2] + rad * 1.2 * p[2];
  }
  b.g.area = xmalloc(sizeof(double) * nf);
  b.g.normal = xmalloc(sizeof(double) * 3 * nf);
  b.g.grad = xmalloc(m9);
  b.g.frame = xmalloc(m9);
  b.g.cot = xmalloc(sizeof(double) * 3 * nf);
  b.g.g = xmalloc(m9);
  b.g.flags = xmalloc(nf);
  lam__ref_geometry(b.nv, b.A->V, b.nf, b.A->F, 1e-8, 57.29, &b.g, threads);
  b.tg = xmalloc(sizeof(double) * 4 * nf);
  lam__deform_tgrad(b.nf, b.g.grad, b.g.frame, b.tg, threads);
  b.gt = xmalloc(sizeof(double) * 4 * nf);
  lam__deform_tgrad(b.nf, b.g.g, b.g.frame, b.gt, threads);
  b.K = xmalloc(m9);
  b.q = xmalloc(sizeof(double) * 4 * nf);
  b.S = xmalloc(m9);
  b.H = xmalloc(3 * m9);
  b.Kc = xmalloc(m9);
  b.W = xmalloc(m9);
  b.Qp = xmalloc(m9);
  b.D = xmalloc(m9);
  b.flags = xmalloc(nf);
  b.C = xmalloc(m9);
  b.Bc = xmalloc(m9);
  b.b = xmalloc(sizeof(double) * 3 * nv);
  if ((st = lam_domain_new(c, &b.dom, b.A, NULL)) < 0) die(c, st, "domain");
  /* inputs in order: K = encode, (q, S) = polar, three levels of H */
  run(c, &b, K_ENCODE);
  run(c, &b, K_POLAR);
  for (int l = 0; l < 3; l++) {
    lam__weight w = {0.5 + 0.5 * l, NULL, l == 1, NULL};
    if ((st = lam__k_polar_weight(c, b.nf, b.K, &w, b.H + 9 * nf * (size_t)l, NULL, NULL)))
      die(c, st, "levels");
  }
  run(c, &b, K_COMPOSE3);
  run(c, &b, K_DEFORM);
  run(c, &b, K_DEFORM_DIV);

  char what[300];
  if (mesh)
    snprintf(what, sizeof what, "%s", mesh);
  else
    snprintf(what, sizeof what, "icosphere level %d", level);
  printf("bench_levels: %s, %d triangles, %d thread%s, device %s\n", what, b.nf, threads,
         threads > 1 ? "s" : "", lam_ctx_cl_device_name(cl));
  printf("OpenCL program build (this process): %.0f ms\n\n", build_ms);
  printf("%-20s %12s %12s %10s\n", "kernel", "C ns/tri", "CL ns/tri", "C / CL");
  double tc[K_COUNT], tl[K_COUNT];
  for (int k = 0; k < K_COUNT; k++) {
    /* keep the inputs of later kernels intact: weight and compose write H
     * and Kc, which compose3/deform read; the values stay those of the
     * same kernels, so reruns change nothing */
    tc[k] = time_ns(c, &b, k, reps);
    tl[k] = time_ns(cl, &b, k, reps);
    printf("%-20s %12.1f %12.1f %10.2f\n", kname[k], tc[k], tl[k], tc[k] / tl[k]);
  }
  /* per level: the weighting (+ product), then one deform and divergence */
  const char *target = "   (target <= 60 ns/tri on PoCL, one thread, and >= 0.8x C)";
  struct {
    const char *name;
    int k[4];
  } pipe[] = {
      {"pipeline a=1", {K_MASK_MUL1, K_DEFORM_DIV, K_CORNER_SUM, -1}},
      {"pipeline cached", {K_DEFORM_W, K_CORNER_SUM, -1, -1}},
      {"pipeline 1st", {K_POLAR_WEIGHT, K_DEFORM_DIV, K_CORNER_SUM, -1}},
      {"pipeline 2nd", {K_POLAR, K_DEFORM_W, K_CORNER_SUM, -1}},
      {"former pipeline", {K_POLAR_WEIGHT, K_COMPOSE1, K_DEFORM, K_DIVERGENCE}},
  };
  for (int p = 0; p < 5; p++) {
    double pc = 0, pl = 0;
    for (int j = 0; j < 4 && pipe[p].k[j] >= 0; j++) {
      pc += tc[pipe[p].k[j]];
      pl += tl[pipe[p].k[j]];
    }
    const char *verdict = threads > 1 ? "" : pl <= 60 && pc / pl >= 0.8 ? ": met" : ": missed";
    printf("%-20s %12.1f %12.1f %10.2f%s%s\n", pipe[p].name, pc, pl, pc / pl,
           p < 4 ? target : "", p < 4 ? verdict : "");
  }
  double p3c = 3 * tc[K_POLAR_WEIGHT] + tc[K_COMPOSE3] + tc[K_DEFORM];
  double p3l = 3 * tl[K_POLAR_WEIGHT] + tl[K_COMPOSE3] + tl[K_DEFORM];
  printf("%-20s %12.1f %12.1f %10.2f\n", "former, 3 levels", p3c, p3l, p3c / p3l);
  double a3c = tc[K_MASK_MUL3] + tc[K_DEFORM_DIV] + tc[K_CORNER_SUM];
  double a3l = tl[K_MASK_MUL3] + tl[K_DEFORM_DIV] + tl[K_CORNER_SUM];
  printf("%-20s %12.1f %12.1f %10.2f\n", "a=1, 3 levels", a3c, a3l, a3c / a3l);

  lam_mesh_free(b.A);
  lam_mesh_free(b.B);
  free(b.Y);
  free(b.g.area); free(b.g.normal); free(b.g.grad); free(b.g.frame); free(b.g.cot);
  free(b.g.g); free(b.g.flags); free(b.tg); free(b.gt);
  free(b.K); free(b.q); free(b.S); free(b.H); free(b.Kc); free(b.W); free(b.Qp); free(b.D);
  free(b.flags); free(b.C); free(b.Bc); free(b.b);
  lam_domain_free(b.dom);
  lam_ctx_free(cl);
  lam_ctx_free(c);
  return 0;
}
