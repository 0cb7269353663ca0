/* test_baseline.c — the displacement baseline (engine/baseline.c): exact
 * reproduction of the detail on the undeformed base (closed, open, CGAL),
 * rigid motion of the base => rigidly moved result (both variants), a pure
 * normal offset reproduced exactly by the normal-only variant, displacements
 * that do not scale with the base, world-frame fallback, bad input. */
#include "stack_util.h"

static lam_ctx *ctx_c(void) {
  return fx_ctx(LAM_DEVICE_C);
}

static double *apply(lam_ctx *ctx, const lam_displacement *d, const double *P) {
  double *X = malloc(sizeof(double) * 3 * (size_t)lam_displacement_nv(d));
  assert_non_null(X);
  su_ok(ctx, lam_displacement_apply(ctx, d, P, X, NULL));
  return X;
}

static lam_displacement *encode(lam_ctx *ctx, const lam_mesh *base, const double *detail,
                                lam_disp_kind kind) {
  lam_displacement *d = NULL;
  int32_t nfb = -1;
  su_ok(ctx, lam_displacement_encode(ctx, &d, base, detail, kind, &nfb));
  assert_int_equal(nfb, 0);
  return d;
}

/* base: sphere; detail: the bumpy sphere (same connectivity) with a
 * tangential swirl so that every displacement has all three components */
static void sphere_pair(lam_ctx *ctx, lam_mesh **base, lam_mesh **detail) {
  assert_int_equal(lam_mesh_sphere(ctx, base, 3, 1.0), LAM_OK);
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, detail, 3, 0.2), LAM_OK);
  assert_int_equal((*base)->nf, (*detail)->nf);
  for (int32_t v = 0; v < (*detail)->nv; v++) {
    double *p = (*detail)->V + 3 * (size_t)v;
    double x = p[0], y = p[1];
    p[0] += 0.05 * sin(3 * y);
    p[1] += 0.05 * cos(2 * x);
  }
}

static void check_reproduce(lam_ctx *ctx, const lam_mesh *base, const double *detail,
                            const char *what) {
  lam_displacement *d = encode(ctx, base, detail, LAM_DISP_FULL);
  double *X = apply(ctx, d, base->V);
  lam_mesh dm = {base->nv, base->nf, (double *)detail, base->F};
  double e = su_maxdist(X, detail, base->nv) / su_diag(&dm);
  print_message("%-14s full displacement on its base: max error %.2e of the diagonal\n", what, e);
  if (!(e <= 1e-14)) fail_msg("%s: error %.3e", what, e);
  free(X);
  lam_displacement_free(d);
}

static void test_reproduce(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  lam_mesh *b, *dt;
  sphere_pair(ctx, &b, &dt);
  check_reproduce(ctx, b, dt->V, "sphere");
  lam_mesh_free(b);
  lam_mesh_free(dt);
  /* open grid: boundary vertices have one-sided fans */
  assert_int_equal(lam_mesh_grid(ctx, &b, 17, 0.0), LAM_OK);
  assert_int_equal(lam_mesh_grid(ctx, &dt, 17, 0.2), LAM_OK);
  check_reproduce(ctx, b, dt->V, "grid");
  lam_mesh_free(b);
  lam_mesh_free(dt);
  /* fandisk over its implicitly smoothed base */
  lam_mesh *fan = fx_cgal("fandisk.off");
  if (fan) {
    lam_stack *s = NULL;
    su_ok(ctx, lam_decompose_implicit(ctx, &s, fan, 1, 2.0));
    check_reproduce(ctx, lam_domain_mesh(lam_stack_domain(s)), fan->V, "fandisk");
    lam_stack_free(s);
    lam_mesh_free(fan);
  }
  lam_ctx_free(ctx);
}

/* rigid motion of the base => the same rigid motion of the result */
static void test_rigid(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  lam_mesh *b, *dt;
  sphere_pair(ctx, &b, &dt);
  /* the base deformed first (a non-rigid warp), then moved rigidly */
  double *P = malloc(sizeof(double) * 3 * (size_t)b->nv),
         *Q = malloc(sizeof(double) * 3 * (size_t)b->nv);
  assert_non_null(P);
  assert_non_null(Q);
  for (int32_t v = 0; v < b->nv; v++) {
    const double *p = b->V + 3 * (size_t)v;
    P[3 * v] = p[0] * (1 + 0.3 * p[2]);
    P[3 * v + 1] = p[1] + 0.2 * p[0] * p[0];
    P[3 * v + 2] = p[2];
  }
  double c = cos(0.7), s = sin(0.7), c2 = cos(-1.1), s2 = sin(-1.1);
  /* R = Rz(0.7) Rx(-1.1), t = (3, -2, 5) */
  const double R[9] = {c, -s * c2, s * s2, s, c * c2, -c * s2, 0, s2, c2};
  const double t[3] = {3, -2, 5};
  for (int32_t v = 0; v < b->nv; v++)
    for (int r = 0; r < 3; r++)
      Q[3 * v + r] =
          R[3 * r] * P[3 * v] + R[3 * r + 1] * P[3 * v + 1] + R[3 * r + 2] * P[3 * v + 2] + t[r];
  for (int k = 0; k < 2; k++) {
    lam_displacement *d = encode(ctx, b, dt->V, k ? LAM_DISP_NORMAL : LAM_DISP_FULL);
    double *X = apply(ctx, d, P), *Y = apply(ctx, d, Q);
    double e = 0;
    for (int32_t v = 0; v < b->nv; v++)
      for (int r = 0; r < 3; r++) {
        double m =
            R[3 * r] * X[3 * v] + R[3 * r + 1] * X[3 * v + 1] + R[3 * r + 2] * X[3 * v + 2] + t[r];
        e = fmax(e, fabs(m - Y[3 * v + r]));
      }
    print_message("%s: rigid motion of the deformed base, result off by %.2e\n",
                  k ? "normal-only" : "full", e);
    assert_true(e <= 1e-13);
    /* the deformation itself changed the result (the test is not vacuous) */
    assert_true(su_maxdist(X, dt->V, b->nv) > 0.1);
    free(X);
    free(Y);
    lam_displacement_free(d);
  }
  free(P);
  free(Q);
  lam_mesh_free(b);
  lam_mesh_free(dt);
  lam_ctx_free(ctx);
}

/* a detail that is a pure normal offset of the base is reproduced exactly by
 * the normal-only variant; a tangential offset is lost by it */
static void test_normal_only(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  lam_mesh *b, *dt;
  sphere_pair(ctx, &b, &dt);
  int32_t nv = b->nv;
  double *fr = malloc(sizeof(double) * 9 * (size_t)nv),
         *D = malloc(sizeof(double) * 3 * (size_t)nv);
  assert_non_null(fr);
  assert_non_null(D);
  /* a non-rigid base so that vertex normals are not the radial directions */
  for (int32_t i = 0; i < 3 * nv; i++)
    b->V[i] = dt->V[i];
  int32_t nfb = -1;
  su_ok(ctx, lam_vertex_frames(ctx, nv, b->V, b->nf, b->F, fr, &nfb));
  assert_int_equal(nfb, 0);
  for (int32_t v = 0; v < nv; v++) {
    double h = 0.03 * sin(5.0 * v / nv * 6.28) + 0.01;
    for (int r = 0; r < 3; r++)
      D[3 * v + r] = b->V[3 * v + r] + h * fr[9 * v + 3 * r + 2];
  }
  lam_displacement *d = encode(ctx, b, D, LAM_DISP_NORMAL);
  double *X = apply(ctx, d, b->V);
  double e = su_maxdist(X, D, nv);
  print_message("normal-only on a pure normal offset: max error %.2e\n", e);
  assert_true(e <= 1e-15 * 4);
  /* frames are orthonormal */
  for (int32_t v = 0; v < nv; v++) {
    const double *q = fr + 9 * v;
    for (int a = 0; a < 3; a++)
      for (int c = 0; c < 3; c++) {
        double g = q[a] * q[c] + q[3 + a] * q[3 + c] + q[6 + a] * q[6 + c];
        assert_true(fabs(g - (a == c)) <= 1e-14);
      }
  }
  free(X);
  lam_displacement_free(d);
  /* a tangential offset: the normal-only result moves along n only */
  for (int32_t v = 0; v < nv; v++)
    for (int r = 0; r < 3; r++)
      D[3 * v + r] += 0.02 * fr[9 * v + 3 * r];
  d = encode(ctx, b, D, LAM_DISP_NORMAL);
  X = apply(ctx, d, b->V);
  double lost = su_maxdist(X, D, nv), off = 0;
  for (int32_t v = 0; v < nv; v++) {
    const double *q = fr + 9 * v;
    for (int a = 0; a < 2; a++) /* tangential components of X - base */
      off = fmax(off, fabs(q[a] * (X[3 * v] - b->V[3 * v]) +
                           q[3 + a] * (X[3 * v + 1] - b->V[3 * v + 1]) +
                           q[6 + a] * (X[3 * v + 2] - b->V[3 * v + 2])));
  }
  assert_true(fabs(lost - 0.02) <= 1e-12);
  assert_true(off <= 1e-15 * 4);
  free(X);
  lam_displacement_free(d);
  free(fr);
  free(D);
  lam_mesh_free(b);
  lam_mesh_free(dt);
  lam_ctx_free(ctx);
}

/* displacements do not scale with the base: apply(lambda P) = lambda P + (D - P)
 * (frames are scale invariant), the defect the paper's deforming factors fix */
static void test_scale(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  lam_mesh *b, *dt;
  sphere_pair(ctx, &b, &dt);
  int32_t nv = b->nv;
  lam_displacement *d = encode(ctx, b, dt->V, LAM_DISP_FULL);
  double *P = malloc(sizeof(double) * 3 * (size_t)nv);
  assert_non_null(P);
  for (int32_t i = 0; i < 3 * nv; i++)
    P[i] = 2.5 * b->V[i];
  double *X = apply(ctx, d, P);
  double e = 0;
  for (int32_t i = 0; i < 3 * nv; i++)
    e = fmax(e, fabs(X[i] - (P[i] + dt->V[i] - b->V[i])));
  assert_true(e <= 1e-13);
  /* X may alias P */
  su_ok(ctx, lam_displacement_apply(ctx, d, P, P, NULL));
  assert_true(fx_maxabs(P, X, 3 * (size_t)nv) == 0);
  free(P);
  free(X);
  lam_displacement_free(d);
  lam_mesh_free(b);
  lam_mesh_free(dt);
  lam_ctx_free(ctx);
}

/* a vertex on no triangle falls back to the world frame (counted) and is
 * still reproduced on the undeformed base */
static void test_fallback(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  const double V[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 5, 5};
  const int32_t F[] = {0, 1, 2};
  lam_mesh *b = fx_from_arrays(4, V, 1, F);
  double D[12];
  for (int i = 0; i < 12; i++)
    D[i] = V[i] + 0.1 * (i % 5) - 0.15;
  lam_displacement *d = NULL;
  int32_t nfb = -1;
  su_ok(ctx, lam_displacement_encode(ctx, &d, b, D, LAM_DISP_FULL, &nfb));
  assert_int_equal(nfb, 1);
  double X[12];
  su_ok(ctx, lam_displacement_apply(ctx, d, V, X, &nfb));
  assert_int_equal(nfb, 1);
  assert_true(fx_maxabs(X, D, 12) <= 1e-15);
  lam_displacement_free(d);
  lam_mesh_free(b);
  lam_ctx_free(ctx);
}

static void test_errors(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  lam_mesh *b;
  assert_int_equal(lam_mesh_sphere(ctx, &b, 1, 1.0), LAM_OK);
  double *D = malloc(sizeof(double) * 3 * (size_t)b->nv);
  assert_non_null(D);
  memcpy(D, b->V, sizeof(double) * 3 * (size_t)b->nv);
  lam_displacement *d = NULL;
  assert_int_equal(lam_displacement_encode(ctx, &d, b, NULL, LAM_DISP_FULL, NULL), LAM_EINVAL);
  assert_int_equal(lam_displacement_encode(ctx, &d, b, D, (lam_disp_kind)7, NULL), LAM_EINVAL);
  D[5] = NAN;
  assert_int_equal(lam_displacement_encode(ctx, &d, b, D, LAM_DISP_FULL, NULL), LAM_ENONFINITE);
  assert_non_null(strstr(lam_errmsg(ctx), "detail"));
  D[5] = 0;
  b->F[4] = b->nv;
  assert_int_equal(lam_displacement_encode(ctx, &d, b, D, LAM_DISP_FULL, NULL), LAM_EINDEX);
  assert_null(d);
  b->F[4] = 0;
  su_ok(ctx, lam_displacement_encode(ctx, &d, b, D, LAM_DISP_NORMAL, NULL));
  assert_int_equal(lam_displacement_kind(d), LAM_DISP_NORMAL);
  D[0] = INFINITY;
  double *X = malloc(sizeof(double) * 3 * (size_t)b->nv);
  assert_non_null(X);
  assert_int_equal(lam_displacement_apply(ctx, d, D, X, NULL), LAM_ENONFINITE);
  assert_non_null(strstr(lam_errmsg(ctx), "deformed base"));
  free(X);
  free(D);
  lam_displacement_free(d);
  lam_displacement_free(NULL);
  lam_mesh_free(b);
  lam_ctx_free(ctx);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_reproduce),   cmocka_unit_test(test_rigid),
      cmocka_unit_test(test_normal_only), cmocka_unit_test(test_scale),
      cmocka_unit_test(test_fallback),    cmocka_unit_test(test_errors),
  };
  if (getenv("LAM_TEST_FILTER")) cmocka_set_test_filter(getenv("LAM_TEST_FILTER"));
  return cmocka_run_group_tests(tests, NULL, NULL);
}
