/* test_metrics.c — quality metrics (engine/metrics.c, engine/bvh.c):
 * distances with analytic answers and rigid-alignment invariance; the
 * detail field against lam_stack_compose (same field up to the gauge, on a
 * non-rigid deformation) and its fit residual under scaling; normal
 * deviation of a rotation; inverted triangles of a mirrored and a folded
 * grid; self-intersections of known configurations, a clean sphere, and BVH
 * against brute force on perturbed meshes and triangle soups. */
#include "stack_util.h"

static const double PI = 3.14159265358979323846;

static lam_ctx *ctx_c(void) {
  return fx_ctx(LAM_DEVICE_C);
}

static double *alloc3(int32_t nv) {
  double *X = malloc(sizeof(double) * 3 * (size_t)nv);
  assert_non_null(X);
  return X;
}

static void rotate(const double R[9], const double t[3], int32_t nv, const double *X, double *Y) {
  for (int32_t v = 0; v < nv; v++) {
    double p[3] = {X[3 * v], X[3 * v + 1], X[3 * v + 2]};
    for (int r = 0; r < 3; r++)
      Y[3 * v + r] = R[3 * r] * p[0] + R[3 * r + 1] * p[1] + R[3 * r + 2] * p[2] + t[r];
  }
}

/* (1) */
static void test_distance(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  lam_mesh *m;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 2, 0.2), LAM_OK);
  int32_t nv = m->nv;
  double diag = su_diag(m);
  double *X = alloc3(nv);
  memcpy(X, m->V, sizeof(double) * 3 * (size_t)nv);
  X[3 * 7 + 1] += 0.3;
  lam_metric_dist r;
  su_ok(ctx, lam_metric_distance(ctx, nv, X, m->V, NULL, &r));
  assert_int_equal(r.n, nv);
  assert_true(fabs(r.max - 0.3 / diag) <= 1e-14);
  assert_true(fabs(r.rms - 0.3 / sqrt((double)nv) / diag) <= 1e-14);
  assert_true(r.rms_rigid < r.rms && r.max_rigid < r.max);
  /* a rigid motion: large raw distance, none after alignment */
  double c = cos(2.5), s = sin(2.5);
  const double R[9] = {c, 0, s, 0, 1, 0, -s, 0, c}, t[3] = {1, 2, 3};
  rotate(R, t, nv, m->V, X);
  uint8_t *sel = calloc((size_t)nv, 1);
  assert_non_null(sel);
  for (int32_t v = 0; v < nv; v += 3)
    sel[v] = 1;
  su_ok(ctx, lam_metric_distance(ctx, nv, X, m->V, sel, &r));
  assert_int_equal(r.n, (nv + 2) / 3);
  assert_true(r.max > 0.5);
  print_message("rigid motion: raw max %.3f, after alignment %.2e of the diagonal\n", r.max,
                r.max_rigid);
  assert_true(r.max_rigid <= 1e-13 && r.rms_rigid <= 1e-13);
  memset(sel, 0, (size_t)nv);
  assert_int_equal(lam_metric_distance(ctx, nv, X, m->V, sel, &r), LAM_EINVAL);
  free(sel);
  free(X);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* (2): the detail field is what compose solves for (the difference of the two
 * rebuilds is the gauge: one translation), and J(lambda D) against W(D) is off
 * by |lambda - 1| on every triangle */
static void test_fit(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *m;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2), LAM_OK);
  int32_t nv = m->nv, nf = m->nf;
  lam_stack *s = NULL;
  su_ok(ctx, lam_decompose_implicit(ctx, &s, m, 2, 1.0));
  const lam_domain *d = lam_stack_domain(s);
  const lam_mesh *b = lam_domain_mesh(d);
  double *W = malloc(sizeof(double) * 9 * (size_t)nf), *P = alloc3(nv);
  assert_non_null(W);
  /* undeformed: the detail fits its own field exactly */
  lam_metric_fit fit;
  su_ok(ctx, lam_detail_field(ctx, d, m->V, NULL, LAM_DEFORM_AREA, W, NULL));
  su_ok(ctx, lam_metric_fit_residual(ctx, d, W, m->V, NULL, &fit, NULL));
  assert_int_equal(fit.n, nf);
  assert_true(fit.max <= 1e-12);
  double *X = alloc3(nv);
  for (int32_t i = 0; i < 3 * nv; i++)
    X[i] = 1.25 * m->V[i] - 4;
  double *r = malloc(sizeof(double) * (size_t)nf);
  assert_non_null(r);
  su_ok(ctx, lam_metric_fit_residual(ctx, d, W, X, NULL, &fit, r));
  assert_true(fabs(fit.mean - 0.25) <= 1e-12 && fabs(fit.max - 0.25) <= 1e-12);
  assert_true(fabs(r[nf / 2] - 0.25) <= 1e-12);
  /* a non-rigid deformation (taper + bend), every mode */
  for (int32_t v = 0; v < nv; v++) {
    const double *p = b->V + 3 * (size_t)v;
    P[3 * v] = p[0] * (1 + 0.4 * p[2]);
    P[3 * v + 1] = p[1] * (1 + 0.4 * p[2]) + 0.3 * p[2] * p[2];
    P[3 * v + 2] = p[2];
  }
  lam_solver *sv = NULL;
  su_ok(ctx, lam_solver_new(ctx, &sv, d, NULL, 0, NULL));
  for (int mode = 0; mode < 3; mode++) {
    lam_compose_opts o = {.base = P, .deform = (lam_deform_mode)mode};
    double *Xc = su_compose(ctx, s, &o), *Xp = alloc3(nv);
    su_ok(ctx, lam_detail_field(ctx, d, m->V, P, (lam_deform_mode)mode, W, NULL));
    su_ok(ctx, lam_poisson(ctx, sv, W, NULL, Xp, NULL));
    double e = 0, t0[3] = {Xc[0] - Xp[0], Xc[1] - Xp[1], Xc[2] - Xp[2]};
    for (int32_t v = 0; v < nv; v++)
      for (int k = 0; k < 3; k++)
        e = fmax(e, fabs(Xc[3 * v + k] - Xp[3 * v + k] - t0[k]));
    lam_metric_fit fc, fp;
    su_ok(ctx, lam_metric_fit_residual(ctx, d, W, Xc, NULL, &fc, NULL));
    su_ok(ctx, lam_metric_fit_residual(ctx, d, W, Xp, NULL, &fp, NULL));
    print_message("mode %d: compose vs Poisson of the detail field: %.2e beyond a translation; "
                  "fit residual mean %.4f max %.4f\n",
                  mode, e / su_diag(m), fc.mean, fc.max);
    assert_true(e <= 1e-9 * su_diag(m));
    assert_true(fabs(fc.mean - fp.mean) <= 1e-9 && fc.mean > 1e-3); /* a real residual */
    free(Xc);
    free(Xp);
  }
  /* C twin and kernels agree */
  if (SU_DEV(state) == LAM_DEVICE_CL) {
    lam_ctx *cc = ctx_c();
    double *Wc = malloc(sizeof(double) * 9 * (size_t)nf);
    assert_non_null(Wc);
    su_ok(cc, lam_detail_field(cc, d, m->V, P, LAM_DEFORM_LINEAR, Wc, NULL));
    assert_true(fx_maxrel(W, Wc, 9 * (size_t)nf) <= 1e-12);
    free(Wc);
    lam_ctx_free(cc);
  }
  P[5] = NAN;
  assert_int_equal(lam_detail_field(ctx, d, m->V, P, LAM_DEFORM_AREA, W, NULL), LAM_ENONFINITE);
  assert_non_null(strstr(lam_errmsg(ctx), "deformed base"));
  lam_solver_free(sv);
  free(r);
  free(X);
  free(W);
  free(P);
  lam_stack_free(s);
  lam_mesh_free(m);
}

/* (3) */
static void test_normals(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  lam_mesh *m;
  assert_int_equal(lam_mesh_torus(ctx, &m, 24, 12, 1.0, 0.3), LAM_OK);
  double *X = alloc3(m->nv);
  /* a flat grid tilted about x: every normal turns by exactly the tilt */
  lam_mesh *g;
  assert_int_equal(lam_mesh_grid(ctx, &g, 9, 0.0), LAM_OK);
  double a = 0.3, c = cos(a), s = sin(a);
  const double R[9] = {1, 0, 0, 0, c, -s, 0, s, c}, t[3] = {0, 0, 0};
  double *Y = alloc3(g->nv);
  rotate(R, t, g->nv, g->V, Y);
  lam_metric_normals r;
  su_ok(ctx, lam_metric_normal_deviation(ctx, g->nv, Y, g->V, g->nf, g->F, NULL, &r));
  assert_int_equal(r.n, g->nf);
  assert_true(fabs(r.mean_deg - a * 180 / PI) <= 1e-10);
  assert_true(fabs(r.max_deg - a * 180 / PI) <= 1e-10);
  /* the torus against itself: 0; against its half turn about x: normals
   * turn by angles up to 180 deg */
  memcpy(X, m->V, sizeof(double) * 3 * (size_t)m->nv);
  su_ok(ctx, lam_metric_normal_deviation(ctx, m->nv, X, m->V, m->nf, m->F, NULL, &r));
  assert_true(r.max_deg <= 1e-6);
  const double Rx[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1};
  rotate(Rx, t, m->nv, m->V, X);
  su_ok(ctx, lam_metric_normal_deviation(ctx, m->nv, X, m->V, m->nf, m->F, NULL, &r));
  assert_true(r.max_deg > 170 && r.max_deg <= 180 && r.mean_deg > 30);
  free(X);
  free(Y);
  lam_mesh_free(g);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* a flat n x n grid whose part x > 0.5 is turned by `angle` about the line
 * x = 0.5, z = 0 (n odd: the fold line is a grid line) */
static lam_mesh *folded_grid(lam_ctx *ctx, int n, double angle) {
  lam_mesh *g;
  assert_int_equal(lam_mesh_grid(ctx, &g, n, 0.0), LAM_OK);
  for (int32_t v = 0; v < g->nv; v++) {
    double *p = g->V + 3 * (size_t)v;
    if (p[0] <= 0.5) continue;
    double u = p[0] - 0.5;
    p[0] = 0.5 + u * cos(angle);
    p[2] = u * sin(angle);
  }
  return g;
}

/* (4) */
static void test_inverted(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  lam_mesh *g;
  assert_int_equal(lam_mesh_grid(ctx, &g, 9, 0.0), LAM_OK);
  double *X = alloc3(g->nv);
  for (int32_t v = 0; v < g->nv; v++) {
    X[3 * v] = -g->V[3 * v];
    X[3 * v + 1] = g->V[3 * v + 1];
    X[3 * v + 2] = 0.1 * g->V[3 * v + 1];
  }
  assert_int_equal(lam_metric_inverted(ctx, g->nv, X, g->V, g->nf, g->F, NULL), g->nf);
  assert_int_equal(lam_metric_inverted(ctx, g->nv, g->V, g->V, g->nf, g->F, NULL), 0);
  /* folded past 90 degrees: the turned half is inverted, nothing else */
  lam_mesh *f = folded_grid(ctx, 9, 0.9 * PI);
  uint8_t *flip = malloc((size_t)g->nf);
  assert_non_null(flip);
  assert_int_equal(lam_metric_inverted(ctx, g->nv, f->V, g->V, g->nf, g->F, flip), g->nf / 2);
  for (int32_t k = 0; k < g->nf; k++) {
    const int32_t *t = g->F + 3 * k;
    int right = g->V[3 * t[0]] + g->V[3 * t[1]] + g->V[3 * t[2]] > 1.5;
    assert_int_equal(flip[k], right);
  }
  lam_mesh *f2 = folded_grid(ctx, 9, 0.4 * PI);
  assert_int_equal(lam_metric_inverted(ctx, g->nv, f2->V, g->V, g->nf, g->F, NULL), 0);
  /* bad input */
  g->F[4] = g->nv;
  assert_int_equal(lam_metric_inverted(ctx, g->nv, f2->V, g->V, g->nf, g->F, NULL), LAM_EINDEX);
  lam_metric_normals nd;
  assert_int_equal(lam_metric_normal_deviation(ctx, g->nv, f2->V, g->V, g->nf, g->F, NULL, &nd),
                   LAM_EINDEX);
  free(flip);
  free(X);
  lam_mesh_free(f);
  lam_mesh_free(f2);
  lam_mesh_free(g);
  lam_ctx_free(ctx);
}

static int64_t count_both(lam_ctx *ctx, const lam_mesh *m) {
  int64_t a = lam_metric_self_intersections(ctx, m->nv, m->V, m->nf, m->F);
  int64_t b = lam_metric_self_intersections_brute(ctx, m->nv, m->V, m->nf, m->F);
  if (a < 0) fail_msg("%s", lam_errmsg(ctx));
  assert_int_equal(a, b);
  return a;
}

static int tt(const double *a, const double *b) {
  return lam_tri_tri_intersect(a, a + 3, a + 6, b, b + 3, b + 6);
}

/* (5) known configurations */
static void test_tri_tri(void **state) {
  (void)state;
  const double A[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  const double cross[9] = {0.2, 0.2, -1, 0.3, 0.2, 1, 0.2, 0.3, 1};   /* pierces A */
  const double above[9] = {0.2, 0.2, 0.1, 0.3, 0.2, 1, 0.2, 0.3, 1};  /* misses */
  const double touch[9] = {0.2, 0.2, 0, 0.3, 0.2, 1, 0.2, 0.3, 1};    /* a corner on A */
  const double edge[9] = {-1, 0.5, 0.5, 2, 0.5, 0.5, 0.5, 0.5, -0.5}; /* edge through A */
  const double cop_in[9] = {0.1, 0.1, 0, 0.2, 0.1, 0, 0.1, 0.2, 0};   /* coplanar, inside */
  const double cop_x[9] = {0.6, -0.2, 0, 0.6, 0.9, 0, -0.3, 0.4, 0};  /* coplanar, crossing */
  const double cop_out[9] = {0.6, 0.6, 0, 1.6, 0.6, 0, 0.6, 1.6, 0};  /* coplanar, apart */
  const double plane_x[9] = {2, 0, -1, 2, 0, 1, 2, 1, 0};             /* plane hit outside */
  assert_true(tt(A, cross) && tt(cross, A));
  assert_false(tt(A, above) || tt(above, A));
  assert_true(tt(A, touch) && tt(touch, A));
  assert_true(tt(A, edge) && tt(edge, A));
  assert_true(tt(A, cop_in) && tt(cop_in, A));
  assert_true(tt(A, cop_x) && tt(cop_x, A));
  assert_false(tt(A, cop_out) || tt(cop_out, A));
  assert_false(tt(A, plane_x) || tt(plane_x, A));
  /* through the mesh API: the crossing pair counts once, a pair sharing a
   * vertex index is skipped */
  lam_ctx *ctx = ctx_c();
  double V[18];
  memcpy(V, A, sizeof A);
  memcpy(V + 9, cross, sizeof cross);
  const int32_t F[6] = {0, 1, 2, 3, 4, 5}, Fs[6] = {0, 1, 2, 0, 4, 5};
  lam_mesh *m = fx_from_arrays(6, V, 2, F), *ms = fx_from_arrays(6, V, 2, Fs);
  assert_int_equal(count_both(ctx, m), 1);
  assert_int_equal(count_both(ctx, ms), 0);
  lam_mesh_free(m);
  lam_mesh_free(ms);
  lam_ctx_free(ctx);
}

static void test_self_known(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  /* a big vertical triangle in the plane y = c through a flat grid: it cuts
   * both triangles of each of the n-1 cells of one row */
  int n = 9;
  lam_mesh *g, *big, *u;
  assert_int_equal(lam_mesh_grid(ctx, &g, n, 0.0), LAM_OK);
  const double c = 0.5 + 0.3 / (n - 1);
  const double BV[9] = {-1, c, -1, 3, c, -1, 1, c, 2};
  const int32_t BF[3] = {0, 1, 2};
  big = fx_from_arrays(3, BV, 1, BF);
  assert_int_equal(lam_mesh_concat(ctx, &u, g, big), LAM_OK);
  assert_int_equal(count_both(ctx, u), 2 * (n - 1));
  /* grids folded by 0.9 pi (the flap above) touch only along the fold: 0;
   * folded flat onto itself (pi) they overlap in the plane */
  lam_mesh *f = folded_grid(ctx, n, 0.9 * PI);
  assert_int_equal(count_both(ctx, f), 0);
  lam_mesh_free(f);
  f = folded_grid(ctx, n, PI);
  int64_t k = count_both(ctx, f);
  print_message("grid folded onto itself: %lld intersecting pairs\n", (long long)k);
  assert_true(k >= g->nf / 2);
  lam_mesh_free(f);
  /* clean closed surfaces: none */
  lam_mesh *sp, *to;
  assert_int_equal(lam_mesh_sphere(ctx, &sp, 4, 1.0), LAM_OK);
  assert_int_equal(lam_mesh_torus(ctx, &to, 48, 24, 1.0, 0.3), LAM_OK);
  assert_int_equal(lam_metric_self_intersections(ctx, sp->nv, sp->V, sp->nf, sp->F), 0);
  assert_int_equal(lam_metric_self_intersections(ctx, to->nv, to->V, to->nf, to->F), 0);
  /* bad input */
  sp->V[7] = NAN;
  assert_int_equal(lam_metric_self_intersections(ctx, sp->nv, sp->V, sp->nf, sp->F),
                   LAM_ENONFINITE);
  sp->V[7] = 0;
  sp->F[10] = -1;
  assert_int_equal(lam_metric_self_intersections(ctx, sp->nv, sp->V, sp->nf, sp->F), LAM_EINDEX);
  lam_mesh_free(sp);
  lam_mesh_free(to);
  lam_mesh_free(g);
  lam_mesh_free(big);
  lam_mesh_free(u);
  lam_ctx_free(ctx);
}

/* BVH and brute force agree on perturbed meshes and triangle soups */
static void test_self_brute(void **state) {
  (void)state;
  lam_ctx *ctx = ctx_c();
  unsigned seed = 12345;
  for (int trial = 0; trial < 6; trial++) {
    lam_mesh *m;
    assert_int_equal(lam_mesh_sphere(ctx, &m, 2 + trial % 2, 1.0), LAM_OK);
    double amp = 0.05 + 0.1 * trial;
    for (int32_t i = 0; i < 3 * m->nv; i++)
      m->V[i] += amp * fx_urand(&seed);
    int64_t k = count_both(ctx, m);
    print_message("perturbed sphere (%d faces, noise %.2f): %lld pairs\n", m->nf, amp,
                  (long long)k);
    if (trial >= 2) assert_true(k > 0);
    lam_mesh_free(m);
  }
  /* soup: 400 independent small triangles in the unit cube, a flat family
   * in z = 0.5 (coplanar pairs) */
  int nt = 400;
  double *V = malloc(sizeof(double) * 9 * (size_t)nt);
  int32_t *F = malloc(sizeof(int32_t) * 3 * (size_t)nt);
  assert_non_null(V);
  assert_non_null(F);
  for (int t = 0; t < nt; t++) {
    double c[3] = {0.5 + 0.5 * fx_urand(&seed), 0.5 + 0.5 * fx_urand(&seed),
                   0.5 + 0.5 * fx_urand(&seed)};
    for (int k = 0; k < 3; k++) {
      for (int j = 0; j < 3; j++)
        V[9 * t + 3 * k + j] = c[j] + 0.12 * fx_urand(&seed);
      if (t % 4 == 0) V[9 * t + 3 * k + 2] = 0.5;
      F[3 * t + k] = 3 * t + k;
    }
  }
  lam_mesh *soup = fx_from_arrays(3 * nt, V, nt, F);
  int64_t k = count_both(ctx, soup);
  print_message("soup of %d triangles: %lld pairs\n", nt, (long long)k);
  assert_true(k > 10);
  free(V);
  free(F);
  lam_mesh_free(soup);
  lam_ctx_free(ctx);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_distance),   SU_BOTH(test_fit),
      cmocka_unit_test(test_normals),    cmocka_unit_test(test_inverted),
      cmocka_unit_test(test_tri_tri),    cmocka_unit_test(test_self_known),
      cmocka_unit_test(test_self_brute),
  };
  if (getenv("LAM_TEST_FILTER")) cmocka_set_test_filter(getenv("LAM_TEST_FILTER"));
  return cmocka_run_group_tests(tests, NULL, su_teardown);
}
