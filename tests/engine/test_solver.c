/* test_solver.c — the CHOLMOD Poisson solve: the identity P(J(Y)) = Y on
 * generated, multi-component, degenerate and real meshes, factor kinds and
 * orderings, refactorization, pins and failure modes. Device-dependent
 * tests run once per device. */
#include "fixtures.h"
#include "engine/domain_priv.h"

#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const lam_device dev_c = LAM_DEVICE_C, dev_cl = LAM_DEVICE_CL;

static lam_solver *solver_of(lam_ctx *ctx, const lam_domain *d, const int32_t *pins,
                             int32_t npins, const lam_solver_opts *o) {
  lam_solver *s = NULL;
  int st = lam_solver_new(ctx, &s, d, pins, npins, o);
  if (st != LAM_OK) fail_msg("lam_solver_new: %s (%s)", lam_strerror(st), lam_errmsg(ctx));
  return s;
}

/* P(J(Y)) on domain d through solver s, default pins at Y's values; returns
 * max |X - Y| / diag (diag of Y's bounding box). */
static double identity_on(lam_ctx *ctx, const lam_domain *d, lam_solver *s, const double *Y) {
  const lam_mesh *m = lam_domain_mesh(d);
  size_t nv = (size_t)m->nv, nf = (size_t)m->nf;
  double *W = malloc(sizeof(double) * 9 * nf), *X = malloc(sizeof(double) * 3 * nv);
  int32_t np;
  const int32_t *pins = lam_solver_pins(s, &np);
  double *pp = malloc(sizeof(double) * 3 * ((size_t)np + 1));
  for (int32_t i = 0; i < np; i++) memcpy(pp + 3 * i, Y + 3 * (size_t)pins[i], 3 * sizeof(double));
  assert_int_equal(lam_domain_jacobian(ctx, d, Y, W), LAM_OK);
  double res = -1;
  int st = lam_poisson(ctx, s, W, pp, X, &res);
  if (st != LAM_OK) fail_msg("lam_poisson: %s", lam_errmsg(ctx));
  assert_true(res >= 0 && res < 1e-10);
  lam_mesh tmp = {m->nv, 0, (double *)Y, NULL};
  double lo[3], hi[3], diag = lam_mesh_bbox(&tmp, lo, hi);
  double e = fx_maxabs(X, Y, 3 * nv) / diag;
  free(W);
  free(X);
  free(pp);
  return e;
}

/* The identity for the mesh's own vertices and for a smooth field. */
static double check_identity(lam_ctx *ctx, lam_mesh *m, const char *what) {
  lam_domain *d = NULL;
  int st = lam_domain_new(ctx, &d, m, NULL);
  if (st < 0) fail_msg("%s: lam_domain_new: %s", what, lam_errmsg(ctx));
  lam_solver *s = solver_of(ctx, d, NULL, 0, NULL);
  double e = identity_on(ctx, d, s, m->V);
  double *Y = malloc(sizeof(double) * 3 * (size_t)m->nv);
  fx_smooth_field(m, Y);
  double ey = identity_on(ctx, d, s, Y);
  lam_domain_info info;
  lam_domain_get_info(d, &info);
  print_message("  %-22s %6d V %2d comp %3d dropped %3d clamped: P(J(P)) err %.1e, "
                "P(J(Y)) err %.1e (of diag)\n", what, (int)m->nv, (int)info.components,
                (int)info.dropped, (int)info.clamped, e, ey);
  free(Y);
  lam_solver_free(s);
  lam_domain_free(d);
  if (!(e <= 1e-10) || !(ey <= 1e-10))
    fail_msg("%s: P(J(P)) error %g, P(J(Y)) error %g (of the diagonal)", what, e, ey);
  return e;
}

/* ---- the Poisson identity ------------------------------------------------ */

static void test_identity_generated(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL, *a = NULL, *b = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &m, 4, 1.3), LAM_OK);
  check_identity(ctx, m, "sphere");
  lam_mesh_free(m);
  assert_int_equal(lam_mesh_grid(ctx, &m, 30, 0.3), LAM_OK);
  check_identity(ctx, m, "bumpy grid");
  lam_mesh_free(m);
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &a, 3, 0.3), LAM_OK);
  assert_int_equal(lam_mesh_torus(ctx, &b, 24, 12, 1, 0.3), LAM_OK);
  for (int32_t v = 0; v < b->nv; v++) b->V[3 * v] += 3;
  assert_int_equal(lam_mesh_concat(ctx, &m, a, b), LAM_OK);
  check_identity(ctx, m, "bumpy sphere + torus");
  lam_mesh_free(m);
  lam_mesh_free(a);
  lam_mesh_free(b);
  m = fx_two_comp();
  check_identity(ctx, m, "fx_two_comp");
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* Dropped and clamped triangles: the identity holds because the divergence
 * is built from the same element matrices as L. */
static void test_identity_degenerate(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = fx_slivers();
  check_identity(ctx, m, "fx_slivers");
  lam_mesh_free(m);
  m = fx_needle_grid(ctx);
  check_identity(ctx, m, "needle grid");
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* Real meshes: ChineseDragon and mannequin-devil have clamped triangles
 * (where DESIGN §2 measured 2e-2..1e-1 errors with a divergence not built
 * from the element matrices), blobby_3cc three components, degtri_sliding
 * dropped triangles that split it in two. */
#define NCGAL 6
static const char *cgal_names[NCGAL] = {"fandisk.off", "bunny00.off", "ChineseDragon-10kv.off",
                                        "mannequin-devil.off", "blobby_3cc.off",
                                        "degtri_sliding.off"};
static lam_mesh *cgal_cache[NCGAL]; /* read once for both devices */

static void test_identity_cgal(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  for (int i = 0; i < NCGAL; i++) {
    if (!cgal_cache[i]) cgal_cache[i] = fx_cgal(cgal_names[i]);
    if (!cgal_cache[i]) {
      lam_ctx_free(ctx);
      skip();
    }
    check_identity(ctx, cgal_cache[i], cgal_names[i]);
  }
  lam_ctx_free(ctx);
}

static int free_cgal(void **state) {
  (void)state;
  for (int i = 0; i < NCGAL; i++) lam_mesh_free(cgal_cache[i]);
  return 0;
}

/* ---- solver mechanics -------------------------------------------------------- */

/* Three columns solved together equal three separate solves. */
static void test_columns_together(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2), LAM_OK);
  lam_domain *d = fx_domain(ctx, m, NULL);
  /* a few pins, so the pin columns of L matter */
  const int32_t pins[] = {0, 17, 100, 333};
  lam_solver *s = solver_of(ctx, d, pins, 4, NULL);
  size_t nv = (size_t)m->nv;
  double *b = malloc(sizeof(double) * 3 * nv), *X = malloc(sizeof(double) * 3 * nv);
  double *b1 = calloc(3 * nv, sizeof(double)), *X1 = malloc(sizeof(double) * 3 * nv);
  double pp[12], pp1[12];
  unsigned seed = 11;
  for (size_t k = 0; k < 3 * nv; k++) b[k] = fx_urand(&seed);
  for (int k = 0; k < 12; k++) pp[k] = fx_urand(&seed);
  double res;
  assert_int_equal(lam_solver_solve(ctx, s, b, pp, X, &res), LAM_OK);
  assert_true(res < 1e-12);
  /* at scales whose squares leave the double range (1e+-200) the solve
   * scales, and its residual is still measured, not inf/inf or 0/0 */
  for (int e10 = -1; e10 <= 1; e10 += 2) {
    double f = pow(10.0, 200 * e10), rs;
    for (size_t k = 0; k < 3 * nv; k++) b1[k] = f * b[k];
    for (int k = 0; k < 12; k++) pp1[k] = f * pp[k];
    assert_int_equal(lam_solver_solve(ctx, s, b1, pp1, X1, &rs), LAM_OK);
    assert_true(rs < 1e-12);
    for (size_t k = 0; k < 3 * nv; k++) assert_true(fabs(X1[k] - f * X[k]) <= 1e-12 * f * 10);
  }
  for (int c = 0; c < 3; c++) {
    memset(b1, 0, sizeof(double) * 3 * nv);
    memset(pp1, 0, sizeof pp1);
    for (size_t v = 0; v < nv; v++) b1[3 * v + c] = b[3 * v + c];
    for (int i = 0; i < 4; i++) pp1[3 * i + c] = pp[3 * i + c];
    assert_int_equal(lam_solver_solve(ctx, s, b1, pp1, X1, NULL), LAM_OK);
    double e = 0, sc = 0;
    for (size_t v = 0; v < nv; v++) {
      e = fmax(e, fabs(X1[3 * v + c] - X[3 * v + c]));
      sc = fmax(sc, fabs(X[3 * v + c]));
      for (int o = 1; o < 3; o++) assert_true(X1[3 * v + (c + o) % 3] == 0);
    }
    assert_true(e <= 1e-12 * sc);
  }
  /* pins are copied */
  for (int i = 0; i < 4; i++)
    for (int c = 0; c < 3; c++) assert_true(X[3 * pins[i] + c] == pp[3 * i + c]);
  /* L_ff X_f = b_f - L_fc X_c, checked with the domain's L directly */
  double *r = calloc(3 * nv, sizeof(double));
  for (int32_t v = 0; v < m->nv; v++)
    for (int64_t k = d->Lp[v]; k < d->Lp[v + 1]; k++) {
      int64_t u = d->Li[k];
      for (int c = 0; c < 3; c++) {
        r[3 * u + c] += d->Lx[k] * X[3 * v + c];
        if (u != v) r[3 * v + c] += d->Lx[k] * X[3 * u + c];
      }
    }
  double e = 0, sb = 0;
  for (size_t v = 0, i = 0; v < nv; v++) {
    if (i < 4 && (int32_t)v == pins[i]) {
      i++;
      continue;
    }
    for (int c = 0; c < 3; c++) {
      e = fmax(e, fabs(r[3 * v + c] - b[3 * v + c]));
      sb = fmax(sb, fabs(b[3 * v + c]));
    }
  }
  assert_true(e <= 1e-10 * sb);
  lam_solver_stats st;
  lam_solver_get_stats(s, &st);
  assert_int_equal(st.n_free, m->nv - 4);
  assert_int_equal(st.kind, LAM_FACTOR_SIMPLICIAL);
  assert_int_equal(st.ordering, LAM_ORDER_AMD);
  assert_true(st.nnz_factor >= (double)st.nnz_A && st.flops > 0);
  assert_true(st.factor_ms >= 0 && st.solve_ms >= 0 && st.analyze_ms >= 0);
  int32_t np;
  const int32_t *sp = lam_solver_pins(s, &np);
  assert_int_equal(np, 4);
  assert_memory_equal(sp, pins, sizeof pins);
  free(b);
  free(X);
  free(b1);
  free(X1);
  free(r);
  lam_solver_free(s);
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_kinds_orderings(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.3), LAM_OK);
  lam_domain *d = fx_domain(ctx, m, NULL);
  size_t nv = (size_t)m->nv;
  double *W = malloc(sizeof(double) * 9 * (size_t)m->nf), *X0 = malloc(sizeof(double) * 3 * nv),
         *X = malloc(sizeof(double) * 3 * nv), *Y = malloc(sizeof(double) * 3 * nv);
  fx_smooth_field(m, Y);
  assert_int_equal(lam_domain_jacobian(ctx, d, Y, W), LAM_OK);
  int first = 1;
  const lam_factor_kind kinds[] = {LAM_FACTOR_SIMPLICIAL, LAM_FACTOR_SUPERNODAL};
  const lam_ordering ords[] = {LAM_ORDER_AMD, LAM_ORDER_METIS, LAM_ORDER_NESDIS};
  for (int k = 0; k < 2; k++)
    for (int o = 0; o < 3; o++) {
      lam_solver_opts so;
      lam_solver_opts_default(&so);
      so.kind = kinds[k];
      so.ordering = ords[o];
      lam_solver *s = solver_of(ctx, d, NULL, 0, &so);
      lam_solver_stats st;
      lam_solver_get_stats(s, &st);
      assert_int_equal(st.kind, kinds[k]);
      assert_int_equal(st.ordering, ords[o]);
      assert_int_equal(lam_poisson(ctx, s, W, NULL, first ? X0 : X, NULL), LAM_OK);
      if (!first) assert_true(fx_maxrel(X, X0, 3 * nv) <= 1e-10);
      first = 0;
      lam_solver_free(s);
    }
  free(W);
  free(X0);
  free(X);
  free(Y);
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_refactor(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL, *m2 = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2), LAM_OK);
  assert_int_equal(lam_mesh_copy(ctx, &m2, m), LAM_OK);
  unsigned seed = 5;
  for (int32_t k = 0; k < 3 * m2->nv; k++) m2->V[k] = 2.5 * m2->V[k] + 0.01 * fx_urand(&seed);
  lam_domain *d = fx_domain(ctx, m, NULL), *d2 = fx_domain(ctx, m2, NULL);
  size_t nv = (size_t)m->nv;
  double *b = malloc(sizeof(double) * 3 * nv), *X1 = malloc(sizeof(double) * 3 * nv),
         *X2 = malloc(sizeof(double) * 3 * nv);
  for (size_t k = 0; k < 3 * nv; k++) b[k] = fx_urand(&seed);
  double pp[3] = {1, 2, 3};
  for (int k = 0; k < 2; k++) {
    lam_solver_opts so;
    lam_solver_opts_default(&so);
    so.kind = k ? LAM_FACTOR_SUPERNODAL : LAM_FACTOR_SIMPLICIAL;
    lam_solver *s = solver_of(ctx, d, NULL, 0, &so), *f = solver_of(ctx, d2, NULL, 0, &so);
    assert_int_equal(lam_solver_solve(ctx, s, b, pp, X1, NULL), LAM_OK);
    assert_int_equal(lam_solver_refactor(ctx, s, d2), LAM_OK);
    assert_int_equal(lam_solver_solve(ctx, s, b, pp, X1, NULL), LAM_OK);
    assert_int_equal(lam_solver_solve(ctx, f, b, pp, X2, NULL), LAM_OK);
    assert_true(fx_maxrel(X1, X2, 3 * nv) <= 1e-12);
    /* and back: the first domain's solution again */
    assert_int_equal(lam_solver_refactor(ctx, s, d), LAM_OK);
    lam_solver *g = solver_of(ctx, d, NULL, 0, &so);
    assert_int_equal(lam_solver_solve(ctx, s, b, pp, X1, NULL), LAM_OK);
    assert_int_equal(lam_solver_solve(ctx, g, b, pp, X2, NULL), LAM_OK);
    assert_true(fx_maxrel(X1, X2, 3 * nv) <= 1e-12);
    lam_solver_free(s);
    lam_solver_free(f);
    lam_solver_free(g);
  }
  free(b);
  free(X1);
  free(X2);
  lam_domain_free(d);
  lam_domain_free(d2);
  lam_mesh_free(m);
  lam_mesh_free(m2);
  lam_ctx_free(ctx);
}

static void test_refactor_mismatch(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL, *o = NULL, *p = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &m, 2, 1), LAM_OK);
  assert_int_equal(lam_mesh_sphere(ctx, &o, 3, 1), LAM_OK);
  assert_int_equal(lam_mesh_copy(ctx, &p, m), LAM_OK);
  int32_t t = p->F[30]; /* same counts, one face re-wired */
  p->F[30] = p->F[31];
  p->F[31] = t;
  lam_domain *d = fx_domain(ctx, m, NULL), *dd = fx_domain(ctx, o, NULL), *dp = fx_domain(ctx, p, NULL);
  lam_solver *s = solver_of(ctx, d, NULL, 0, NULL);
  assert_int_equal(lam_solver_refactor(ctx, s, dd), LAM_EMISMATCH);
  assert_int_equal(lam_solver_refactor(ctx, s, dp), LAM_EMISMATCH);
  assert_non_null(strstr(lam_errmsg(ctx), "face 10"));
  /* same faces, but a triangle dropped in only one of the two */
  lam_mesh *q = NULL;
  assert_int_equal(lam_mesh_copy(ctx, &q, m), LAM_OK);
  const int32_t *f = q->F + 3 * 7;
  memcpy(q->V + 3 * f[2], q->V + 3 * f[1], 3 * sizeof(double));
  lam_domain *dq = NULL;
  assert_int_equal(lam_domain_new(ctx, &dq, q, NULL), LAM_WDEGENERATE);
  assert_int_equal(lam_solver_refactor(ctx, s, dq), LAM_EMISMATCH);
  /* the solver still works on its own domain after the refusals */
  size_t nv = (size_t)m->nv;
  double *W = malloc(sizeof(double) * 9 * (size_t)m->nf), *X = malloc(sizeof(double) * 3 * nv);
  assert_int_equal(lam_domain_jacobian(ctx, d, m->V, W), LAM_OK);
  assert_int_equal(lam_poisson(ctx, s, W, NULL, X, NULL), LAM_OK);
  assert_true(fx_maxabs(X, m->V, 3 * nv) < 1e-12);
  free(W);
  free(X);
  lam_solver_free(s);
  lam_domain_free(d);
  lam_domain_free(dd);
  lam_domain_free(dp);
  lam_domain_free(dq);
  lam_mesh_free(m);
  lam_mesh_free(o);
  lam_mesh_free(p);
  lam_mesh_free(q);
  lam_ctx_free(ctx);
}

static void test_bad_pins(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = fx_two_comp();
  lam_domain *d = fx_domain(ctx, m, NULL);
  lam_solver *s = NULL;
  int32_t np;
  const int32_t *dp = lam_domain_pins(d, &np);
  assert_int_equal(np, 2);
  assert_int_equal(dp[0], 0);
  assert_int_equal(dp[1], 4);
  const int32_t one[] = {2};
  assert_int_equal(lam_solver_new(ctx, &s, d, one, 1, NULL), LAM_EINVAL);
  assert_null(s);
  assert_non_null(strstr(lam_errmsg(ctx), "component 1 (lowest vertex 4) has no pin"));
  const int32_t unsorted[] = {5, 1}, dup[] = {1, 1, 5}, range[] = {1, 8}, neg[] = {-1, 5};
  assert_int_equal(lam_solver_new(ctx, &s, d, unsorted, 2, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "sorted"));
  assert_int_equal(lam_solver_new(ctx, &s, d, dup, 3, NULL), LAM_EINVAL);
  assert_int_equal(lam_solver_new(ctx, &s, d, range, 2, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "out of range"));
  assert_int_equal(lam_solver_new(ctx, &s, d, neg, 2, NULL), LAM_EINVAL);
  assert_int_equal(lam_solver_new(ctx, &s, d, one, -1, NULL), LAM_EINVAL);
  assert_null(s);
  /* every vertex pinned: nothing to solve, pins copied */
  const int32_t all[] = {0, 1, 2, 3, 4, 5, 6, 7};
  s = solver_of(ctx, d, all, 8, NULL);
  double b[24] = {0}, X[24], pp[24];
  for (int k = 0; k < 24; k++) pp[k] = k;
  assert_int_equal(lam_solver_solve(ctx, s, b, pp, X, NULL), LAM_OK);
  assert_memory_equal(X, pp, sizeof X);
  lam_solver_free(s);
  lam_domain_free(d);
  lam_mesh_free(m);
  /* a vertex on no kept triangle must be pinned */
  lam_mesh *c = fx_cone(), *iso = NULL, *ci = NULL;
  assert_int_equal(lam_mesh_new(ctx, &iso, 1, 0), LAM_OK);
  iso->V[0] = iso->V[1] = iso->V[2] = 4;
  assert_int_equal(lam_mesh_concat(ctx, &ci, c, iso), LAM_OK);
  d = fx_domain(ctx, ci, NULL);
  const int32_t p0[] = {0};
  assert_int_equal(lam_solver_new(ctx, &s, d, p0, 1, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "vertex 7 is on no kept triangle"));
  s = solver_of(ctx, d, NULL, 0, NULL); /* the default pins include it */
  lam_solver_free(s);
  lam_domain_free(d);
  lam_mesh_free(c);
  lam_mesh_free(iso);
  lam_mesh_free(ci);
  lam_ctx_free(ctx);
}

/* An indefinite L_ff must fail in the factorization, for both factor kinds,
 * never yield a solution. The hook: flip the sign of one free vertex's
 * diagonal in the domain's L (no real mesh gives that: element matrices are
 * PSD after the clamp). */
static void test_indefinite(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_grid(ctx, &m, 12, 0.2), LAM_OK);
  lam_domain *d = fx_domain(ctx, m, NULL);
  int32_t v = 70;
  double *diag = &d->Lx[d->Lp[v + 1] - 1];
  double keep = *diag;
  for (int k = 0; k < 2; k++) {
    lam_solver_opts so;
    lam_solver_opts_default(&so);
    so.kind = k ? LAM_FACTOR_SUPERNODAL : LAM_FACTOR_SIMPLICIAL;
    lam_solver *s = NULL;
    *diag = -keep;
    assert_int_equal(lam_solver_new(ctx, &s, d, NULL, 0, &so), LAM_ESOLVER);
    assert_null(s);
    assert_non_null(strstr(lam_errmsg(ctx), "not positive definite at column"));
    /* refactor onto the broken values fails the same way */
    *diag = keep;
    s = solver_of(ctx, d, NULL, 0, &so);
    *diag = -keep;
    assert_int_equal(lam_solver_refactor(ctx, s, d), LAM_ESOLVER);
    assert_non_null(strstr(lam_errmsg(ctx), "not positive definite"));
    /* a failed factor never serves a solve */
    size_t nv = (size_t)m->nv;
    double *b = calloc(3 * nv, sizeof(double)), *X = malloc(sizeof(double) * 3 * nv);
    double pp[3] = {0, 0, 0};
    assert_int_equal(lam_solver_solve(ctx, s, b, pp, X, NULL), LAM_ESOLVER);
    /* back to the real values: usable again, and right */
    *diag = keep;
    assert_int_equal(lam_solver_refactor(ctx, s, d), LAM_OK);
    double *W = malloc(sizeof(double) * 9 * (size_t)m->nf);
    assert_int_equal(lam_domain_jacobian(ctx, d, m->V, W), LAM_OK);
    assert_int_equal(lam_poisson(ctx, s, W, NULL, X, NULL), LAM_OK);
    assert_true(fx_maxabs(X, m->V, 3 * nv) < 1e-12);
    free(b);
    free(X);
    free(W);
    lam_solver_free(s);
  }
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* The tiny island is pinned whole; the identity holds on the rest. */
static void test_island(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *a = NULL, *b = NULL, *m = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &a, 3, 1), LAM_OK);
  assert_int_equal(lam_mesh_sphere(ctx, &b, 1, 1e-12), LAM_OK);
  for (int32_t v = 0; v < b->nv; v++) b->V[3 * v] += 3;
  assert_int_equal(lam_mesh_concat(ctx, &m, a, b), LAM_OK);
  lam_domain *d = NULL;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_WDEGENERATE);
  int32_t np;
  lam_domain_pins(d, &np);
  assert_int_equal(np, 1 + b->nv);
  lam_domain_free(d);
  check_identity(ctx, m, "sphere + tiny island");
  lam_mesh_free(a);
  lam_mesh_free(b);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* Far from the origin: the solve works relative to a pin of each component,
 * so an offset of 1e6 costs no more than the rounding of the coordinates. */
static void test_far_from_origin(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2), LAM_OK);
  for (int32_t k = 0; k < 3 * m->nv; k++) m->V[k] += 1e6;
  check_identity(ctx, m, "bumpy sphere at 1e6");
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* The reduced matrix is lent as it was factorized. */
static void test_matrix(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = fx_two_comp();
  lam_domain *d = fx_domain(ctx, m, NULL);
  lam_domain_info info;
  lam_domain_get_info(d, &info);
  assert_true(info.geometry_ms >= 0 && info.assemble_ms >= 0);
  const int32_t pins[] = {0, 5};
  lam_solver *s = solver_of(ctx, d, pins, 2, NULL);
  int64_t n;
  const int64_t *Ap, *Ai;
  const double *Ax;
  const int32_t *fv;
  lam_solver_matrix(s, &n, &Ap, &Ai, &Ax, &fv);
  assert_int_equal(n, 6);
  const int32_t want_fv[] = {1, 2, 3, 4, 6, 7};
  assert_memory_equal(fv, want_fv, sizeof want_fv);
  lam_solver_stats st;
  lam_solver_get_stats(s, &st);
  assert_int_equal(Ap[n], st.nnz_A);
  /* each entry is L at the corresponding vertex pair */
  for (int64_t j = 0; j < n; j++)
    for (int64_t k = Ap[j]; k < Ap[j + 1]; k++) {
      int32_t u = fv[Ai[k]], v = fv[j];
      assert_true(Ai[k] <= j);
      int found = 0;
      for (int64_t q = d->Lp[v]; q < d->Lp[v + 1]; q++)
        if (d->Li[q] == u) {
          assert_true(d->Lx[q] == Ax[k]);
          found = 1;
        }
      assert_true(found);
    }
  /* a tetrahedron is complete: upper triangle of the 3 free vertices of each
   * component = 6 entries each */
  assert_int_equal(Ap[n], 12);
  lam_solver_free(s);
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* Screened system (M + tL) X = M Y: no pins needed, pins honoured when
 * given, the residual checked against the domain's L directly. */
static void test_screened(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.3), LAM_OK);
  lam_domain *d = fx_domain(ctx, m, NULL);
  int32_t nv = m->nv;
  double *mass = calloc((size_t)nv, sizeof(double)), *b = malloc(sizeof(double) * 3 * nv);
  double *X = malloc(sizeof(double) * 3 * nv), *r = malloc(sizeof(double) * 3 * nv);
  for (int32_t f = 0; f < m->nf; f++)
    for (int k = 0; k < 3; k++) mass[m->F[3 * f + k]] += lam_domain_areas(d)[f] / 3;
  for (int32_t v = 0; v < nv; v++)
    for (int k = 0; k < 3; k++) b[3 * v + k] = mass[v] * m->V[3 * v + k];
  const double t = 0.01;
  const int32_t pins[] = {3, 40};
  double pp[6] = {0, 0, 2, 0.5, 0.5, 0.5};
  for (int withpins = 0; withpins < 2; withpins++) {
    lam_solver *s = NULL;
    assert_int_equal(lam_solver_new_screened(ctx, &s, d, mass, t, withpins ? pins : NULL,
                                             withpins ? 2 : 0, NULL), LAM_OK);
    double res;
    assert_int_equal(lam_solver_solve(ctx, s, b, pp, X, &res), LAM_OK);
    assert_true(res < 1e-12);
    /* r = (M + tL) X - b on the free rows */
    for (int32_t v = 0; v < nv; v++)
      for (int k = 0; k < 3; k++) r[3 * v + k] = mass[v] * X[3 * v + k] - b[3 * v + k];
    for (int32_t v = 0; v < nv; v++)
      for (int64_t q = d->Lp[v]; q < d->Lp[v + 1]; q++) {
        int64_t u = d->Li[q];
        for (int k = 0; k < 3; k++) {
          r[3 * u + k] += t * d->Lx[q] * X[3 * v + k];
          if (u != v) r[3 * v + k] += t * d->Lx[q] * X[3 * u + k];
        }
      }
    double e = 0, sb = 0;
    for (int32_t v = 0; v < nv; v++) {
      if (withpins && (v == 3 || v == 40)) continue;
      for (int k = 0; k < 3; k++) e = fmax(e, fabs(r[3 * v + k])), sb = fmax(sb, fabs(b[3 * v + k]));
    }
    assert_true(e <= 1e-10 * sb);
    if (withpins) {
      assert_memory_equal(X + 9, pp, 3 * sizeof(double));
      assert_memory_equal(X + 120, pp + 3, 3 * sizeof(double));
    } else {
      /* smoothing shrinks a closed surface a little, but keeps it near */
      double dmax = fx_maxabs(X, m->V, 3 * (size_t)nv);
      assert_true(dmax > 1e-4 && dmax < 0.2);
    }
    lam_solver_free(s);
  }
  lam_solver *s = NULL;
  assert_int_equal(lam_solver_new_screened(ctx, &s, d, mass, 0, NULL, 0, NULL), LAM_EINVAL);
  assert_int_equal(lam_solver_new_screened(ctx, &s, d, mass, NAN, NULL, 0, NULL), LAM_EINVAL);
  mass[5] = -1;
  assert_int_equal(lam_solver_new_screened(ctx, &s, d, mass, t, NULL, 0, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "vertex 5"));
  memset(mass, 0, sizeof(double) * nv);
  assert_int_equal(lam_solver_new_screened(ctx, &s, d, mass, t, NULL, 0, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "no pin and no mass"));
  assert_null(s);
  free(mass);
  free(b);
  free(X);
  free(r);
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* lamina's interleaved back-substitution (engine/backsolve.c) against
 * cholmod_l_solve on the same factor, for both factor kinds and 1, 2 and 3
 * threads (the elimination tree cut into subtrees), with several components
 * (one pin each) and an off-centre right-hand side. */
static void test_backsolve(void **state) {
  const lam_device *dev = *state;
  lam_ctx *ctx0 = fx_ctx(*dev);
  lam_mesh *a = NULL, *b = NULL, *m = NULL;
  /* above LAM__BS_PAR_MIN factor entries, so that threads are used */
  assert_int_equal(lam_mesh_bumpy_sphere(ctx0, &a, 6, 0.3), LAM_OK);
  assert_int_equal(lam_mesh_torus(ctx0, &b, 96, 48, 1.0, 0.3), LAM_OK);
  assert_int_equal(lam_mesh_concat(ctx0, &m, a, b), LAM_OK);
  lam_domain *d = fx_domain(ctx0, m, NULL);
  size_t nv = (size_t)m->nv;
  double *B = malloc(sizeof(double) * 3 * nv), *X0 = malloc(sizeof(double) * 3 * nv),
         *X1 = malloc(sizeof(double) * 3 * nv);
  uint64_t r = 12345;
  for (size_t i = 0; i < 3 * nv; i++) {
    r = r * 6364136223846793005ull + 1442695040888963407ull;
    B[i] = (double)(r >> 11) / 9007199254740992.0 - 0.3 + (double)(i % 3);
  }
  const lam_factor_kind kinds[] = {LAM_FACTOR_SIMPLICIAL, LAM_FACTOR_SUPERNODAL};
  for (int k = 0; k < 2; k++)
    for (int T = 1; T <= 3; T++) {
      lam_ctx_opts o;
      lam_ctx_opts_default(&o);
      o.device = *dev;
      o.threads = T;
      lam_ctx *ctx = NULL;
      assert_int_equal(lam_ctx_new(&ctx, &o), LAM_OK);
      lam_solver_opts so;
      lam_solver_opts_default(&so);
      so.kind = kinds[k];
      lam_solver *s = solver_of(ctx, d, NULL, 0, &so);
      int32_t np;
      lam_solver_pins(s, &np);
      double *pp = calloc(3 * (size_t)np + 1, sizeof(double));
      for (int32_t i = 0; i < 3 * np; i++) pp[i] = 0.25 * i - 1;
      double r0 = -1, r1 = -1;
      lam_solver_stats st;
      assert_int_equal(lam_solver_set_backsolve(s, LAM_BACKSOLVE_CHOLMOD), LAM_OK);
      assert_int_equal(lam_solver_solve(ctx, s, B, pp, X0, &r0), LAM_OK);
      lam_solver_get_stats(s, &st);
      assert_int_equal(st.solve_threads, 0);
      assert_int_equal(lam_solver_set_backsolve(s, LAM_BACKSOLVE_AUTO), LAM_OK);
      assert_int_equal(lam_solver_solve(ctx, s, B, pp, X1, &r1), LAM_OK);
      lam_solver_get_stats(s, &st);
      assert_int_equal(st.solve_threads, T);
      double e = fx_maxrel(X1, X0, 3 * nv);
      print_message("  %s, %d thread(s): |lamina - cholmod| %.1e (rel), residuals %.1e / %.1e\n",
                    k ? "supernodal" : "simplicial", T, e, r1, r0);
      assert_true(e <= 1e-12);
      assert_true(r1 >= 0 && r1 < 1e-10 && r0 >= 0 && r0 < 1e-10);
      /* a second solve gives the same bits (the summation order is fixed) */
      memcpy(X0, X1, sizeof(double) * 3 * nv);
      assert_int_equal(lam_solver_solve(ctx, s, B, pp, X1, &r1), LAM_OK);
      assert_memory_equal(X0, X1, sizeof(double) * 3 * nv);
      assert_int_equal(lam_solver_set_backsolve(s, (lam_backsolve)7), LAM_EINVAL);
      free(pp);
      lam_solver_free(s);
      lam_ctx_free(ctx);
    }
  free(B);
  free(X0);
  free(X1);
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_mesh_free(a);
  lam_mesh_free(b);
  lam_ctx_free(ctx0);
}

/* blas_release: OpenBLAS's threads are stopped after each factorization
 * (its server flag down), start again at the next one, and the factors and
 * solves are bitwise those of a context that leaves them running. */
static void test_blas_release(void **state) {
  (void)state;
  const int *avail = dlsym(RTLD_DEFAULT, "blas_server_avail");
  lam_ctx *ctx[2];
  for (int r = 0; r < 2; r++) {
    lam_ctx_opts o;
    lam_ctx_opts_default(&o);
    o.device = LAM_DEVICE_C;
    o.threads = 2;
    o.blas_release = r;
    assert_int_equal(lam_ctx_new(&ctx[r], &o), LAM_OK);
  }
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx[0], &m, 5, 0.3), LAM_OK);
  lam_domain *d = fx_domain(ctx[0], m, NULL);
  size_t nv = (size_t)m->nv;
  double *W = malloc(sizeof(double) * 9 * (size_t)m->nf), *Y = malloc(sizeof(double) * 3 * nv);
  double *X[3] = {malloc(sizeof(double) * 3 * nv), malloc(sizeof(double) * 3 * nv),
                  malloc(sizeof(double) * 3 * nv)};
  fx_smooth_field(m, Y);
  assert_int_equal(lam_domain_jacobian(ctx[0], d, Y, W), LAM_OK);
  lam_solver_opts so;
  lam_solver_opts_default(&so);
  so.kind = LAM_FACTOR_SUPERNODAL; /* the kind that calls the BLAS */
  /* running, released, then running again (OpenBLAS restarts its threads) */
  const int order[3] = {0, 1, 0};
  for (int k = 0; k < 3; k++) {
    lam_solver *s = solver_of(ctx[order[k]], d, NULL, 0, &so);
    if (avail && order[k]) assert_int_equal(*avail, 0);
    assert_int_equal(lam_poisson(ctx[order[k]], s, W, NULL, X[k], NULL), LAM_OK);
    lam_solver_free(s);
  }
  print_message("  OpenBLAS server flag after a released factorization: %s\n",
                avail ? "down" : "(not OpenBLAS)");
  assert_memory_equal(X[0], X[1], sizeof(double) * 3 * nv);
  assert_memory_equal(X[0], X[2], sizeof(double) * 3 * nv);
  for (int k = 0; k < 3; k++) free(X[k]);
  free(W);
  free(Y);
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_ctx_free(ctx[0]);
  lam_ctx_free(ctx[1]);
}

#define BOTH(fn) \
  {#fn "/C", fn, NULL, NULL, (void *)&dev_c}, {#fn "/CL", fn, NULL, NULL, (void *)&dev_cl}

int main(void) {
  const struct CMUnitTest tests[] = {
      BOTH(test_identity_generated),
      BOTH(test_identity_degenerate),
      BOTH(test_identity_cgal),
      BOTH(test_island),
      BOTH(test_columns_together),
      BOTH(test_kinds_orderings),
      {"test_backsolve", test_backsolve, NULL, NULL, (void *)&dev_c}, /* device-free */
      {"test_blas_release", test_blas_release, NULL, NULL, NULL},
      BOTH(test_refactor),
      BOTH(test_refactor_mismatch),
      BOTH(test_bad_pins),
      BOTH(test_indefinite),
      BOTH(test_far_from_origin),
      BOTH(test_matrix),
      BOTH(test_screened),
  };
  return cmocka_run_group_tests(tests, NULL, free_cgal);
}
