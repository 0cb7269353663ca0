/* test_decompose.c — implicit-smoothing decomposition (engine/decompose.c):
 * exact round trip of the full composition on generated meshes (closed,
 * with boundary, two components of very different sizes, an input with a
 * collinear triangle) and on CGAL meshes, the two-level prefix property,
 * that the passes really smooth, fixed boundaries, per-component time
 * steps, and enhancement of a decomposed bumpy sphere. Runs on the C twin
 * and on OpenCL. */
#include "stack_util.h"

static lam_ctx *ctx_of(void **state) {
  return su_ctx(state);
}

static lam_stack *decompose(lam_ctx *ctx, const lam_mesh *m, int passes, double t) {
  lam_stack *s = NULL;
  int st = lam_decompose_implicit(ctx, &s, m, passes, t);
  if (st < 0) fail_msg("decompose: %s", lam_errmsg(ctx));
  if (st > 0) print_message("note: %s\n", lam_errmsg(ctx));
  assert_non_null(s);
  assert_int_equal(lam_stack_nlevels(s), passes);
  return s;
}

/* Full composition = input, to 1e-8 of the diagonal; returns the error. */
static double roundtrip(lam_ctx *ctx, const lam_mesh *m, int passes, double t, const char *what) {
  double t0 = lam__test_now();
  lam_stack *s = decompose(ctx, m, passes, t);
  double *X = su_compose(ctx, s, NULL);
  double e = su_maxdist(X, m->V, m->nv) / su_diag(m);
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(s));
  double moved = su_maxdist(base->V, m->V, m->nv) / su_diag(m);
  print_message("%-22s %6d faces: round trip %.3e, base moved %.3e of the diagonal (%.0f ms)\n",
                what, m->nf, e, moved, lam__test_now() - t0);
  assert_true(moved > 1e-3); /* the base is a smoothed surface, not the input */
  if (!(e <= 1e-8)) fail_msg("%s: round trip error %.3e > 1e-8", what, e);
  free(X);
  lam_stack_free(s);
  return e;
}

static void test_roundtrip_generated(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *sp, *gr, *small, *two;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &sp, 3, 0.2), LAM_OK);
  assert_int_equal(lam_mesh_grid(ctx, &gr, 17, 0.3), LAM_OK);
  roundtrip(ctx, sp, 3, 1.0, "bumpy sphere");
  roundtrip(ctx, gr, 3, 2.0, "bumpy grid");
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &small, 2, 0.3), LAM_OK);
  for (int32_t i = 0; i < 3 * small->nv; i++)
    small->V[i] = 0.01 * small->V[i] + 5;
  assert_int_equal(lam_mesh_concat(ctx, &two, sp, small), LAM_OK);
  roundtrip(ctx, two, 2, 1.0, "two components");
  lam_mesh_free(sp);
  lam_mesh_free(gr);
  lam_mesh_free(small);
  lam_mesh_free(two);
}

static void test_roundtrip_cgal(void **state) {
  lam_ctx *ctx = ctx_of(state);
  /* fandisk: CAD part with sharp features; elephant: thin parts;
   * mannequin-devil: needles that need the cotangent clamp (DESIGN §2) */
  static const char *const names[] = {"fandisk.off", "elephant.off", "mannequin-devil.off"};
  for (size_t k = 0; k < sizeof names / sizeof names[0]; k++) {
    lam_mesh *m = fx_cgal(names[k]);
    if (!m) {
      print_message("skipping %s (LAMINA_SKIP_CGAL)\n", names[k]);
      continue;
    }
    roundtrip(ctx, m, 3, 1.0, names[k]);
    lam_mesh_free(m);
  }
}

/* An input with a collinear triangle (a corner on the opposite edge): the
 * finer surface of the first level is degenerate there, the smoothed one
 * is not, so that level encodes it and the round trip stays exact. */
static void test_roundtrip_collinear_input(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2), LAM_OK);
  const int32_t *t = m->F + 3 * 11;
  for (int c = 0; c < 3; c++)
    m->V[3 * t[2] + c] = 0.3 * m->V[3 * t[0] + c] + 0.7 * m->V[3 * t[1] + c];
  roundtrip(ctx, m, 2, 1.0, "collinear triangle");
  lam_mesh_free(m);
}

/* Level 0 alone of a 2-pass stack rebuilds the first smoothed surface, which
 * is the base of a 1-pass stack; both levels rebuild the input. */
static void test_two_levels(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2), LAM_OK);
  lam_stack *s2 = decompose(ctx, m, 2, 1.5), *s1 = decompose(ctx, m, 1, 1.5);
  double diag = su_diag(m);
  uint8_t use[2] = {1, 0};
  lam_compose_opts o = {use, NULL, LAM_DEFORM_AREA, NULL};
  double *Y1 = su_compose(ctx, s2, &o);
  const lam_mesh *b1 = lam_domain_mesh(lam_stack_domain(s1));
  double e = su_maxdist(Y1, b1->V, m->nv) / diag;
  print_message("level 0 of 2 vs the 1-pass base: %.3e\n", e);
  assert_true(e <= 1e-8);
  double *X = su_compose(ctx, s2, NULL);
  assert_true(su_maxdist(X, m->V, m->nv) <= 1e-8 * diag);
  lam_level_info li;
  assert_int_equal(lam_stack_level_info(s2, 0, &li), LAM_OK);
  assert_string_equal(li.name, "implicit 2");
  assert_int_equal(lam_stack_level_info(s2, 1, &li), LAM_OK);
  assert_string_equal(li.name, "implicit 1");
  free(Y1);
  free(X);
  lam_stack_free(s1);
  lam_stack_free(s2);
  lam_mesh_free(m);
}

/* Radial spread (max - min of |v|) of a sphere-like surface. */
static double radial_spread(const double *V, int32_t nv) {
  double lo = INFINITY, hi = 0;
  for (int32_t v = 0; v < nv; v++) {
    double r =
        sqrt(V[3 * v] * V[3 * v] + V[3 * v + 1] * V[3 * v + 1] + V[3 * v + 2] * V[3 * v + 2]);
    lo = fmin(lo, r);
    hi = fmax(hi, r);
  }
  return hi - lo;
}

static void test_smoothing(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2), LAM_OK);
  /* more passes and larger steps smooth more */
  lam_stack *a = decompose(ctx, m, 1, 1.0), *b = decompose(ctx, m, 3, 1.0),
            *c = decompose(ctx, m, 3, 4.0);
  double s0 = radial_spread(m->V, m->nv);
  double sa = radial_spread(lam_domain_mesh(lam_stack_domain(a))->V, m->nv);
  double sb = radial_spread(lam_domain_mesh(lam_stack_domain(b))->V, m->nv);
  double sc = radial_spread(lam_domain_mesh(lam_stack_domain(c))->V, m->nv);
  print_message("radial spread: input %.4f, 1x1.0 %.4f, 3x1.0 %.4f, 3x4.0 %.4f\n", s0, sa, sb, sc);
  assert_true(sa < 0.9 * s0 && sb < sa && sc < sb);
  lam_stack_free(a);
  lam_stack_free(b);
  lam_stack_free(c);

  /* boundary vertices stay where they are */
  lam_mesh *g;
  assert_int_equal(lam_mesh_grid(ctx, &g, 13, 0.3), LAM_OK);
  for (int32_t v = 0; v < g->nv; v++)
    g->V[3 * v + 2] += 0.1 * sin(7 * g->V[3 * v]);
  lam_stack *s = decompose(ctx, g, 2, 3.0);
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(s));
  double inner = 0;
  for (int32_t v = 0; v < g->nv; v++) {
    int i = v / 13, j = v % 13;
    double dv = su_maxdist(base->V + 3 * v, g->V + 3 * v, 1);
    if (i == 0 || j == 0 || i == 12 || j == 12)
      assert_true(dv == 0);
    else
      inner = fmax(inner, dv);
  }
  assert_true(inner > 1e-2);
  lam_stack_free(s);

  /* per-component time step: a tiny copy is smoothed like the big one,
   * relative to its size (a global mean edge would flatten it) */
  lam_mesh *small, *two;
  assert_int_equal(lam_mesh_copy(ctx, &small, m), LAM_OK);
  for (int32_t i = 0; i < 3 * small->nv; i++)
    small->V[i] *= 0.01;
  assert_int_equal(lam_mesh_concat(ctx, &two, m, small), LAM_OK);
  lam_stack *t2 = decompose(ctx, two, 2, 1.0), *t1 = decompose(ctx, m, 2, 1.0);
  const double *B2 = lam_domain_mesh(lam_stack_domain(t2))->V;
  const double *B1 = lam_domain_mesh(lam_stack_domain(t1))->V;
  double e_big = su_maxdist(B2, B1, m->nv), e_small = 0;
  for (int32_t v = 0; v < m->nv; v++)
    for (int k = 0; k < 3; k++)
      e_small = fmax(e_small, fabs(B2[3 * (m->nv + v) + k] - 0.01 * B1[3 * v + k]));
  print_message("per-component t: big part %.2e, small part %.2e (relative to its size)\n", e_big,
                e_small / 0.01);
  assert_true(e_big <= 1e-10 && e_small <= 1e-10 * 0.01);
  lam_stack_free(t1);
  lam_stack_free(t2);
  lam_mesh_free(small);
  lam_mesh_free(two);
  lam_mesh_free(g);
  lam_mesh_free(m);
}

/* Enhancing the finest level of a decomposed bumpy sphere raises the bumps. */
static void test_enhance_decomposed(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 4, 0.15), LAM_OK);
  lam_stack *s = decompose(ctx, m, 2, 4.0);
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(s));
  double *X1 = su_compose(ctx, s, NULL);
  for (int j = 0; j < 2; j++)
    su_ok(ctx, lam_stack_set_weight(ctx, s, j, 2.0));
  double *X2 = su_compose(ctx, s, NULL);
  /* offsets along the radial direction of the base at the 8 peaks (the
   * vertices farthest out in the input, one per bump direction) */
  static const double dir[8][3] = {{0.0, 0.0, 1.0},       {0.94, 0.0, -0.33}, {-0.47, 0.82, -0.33},
                                   {-0.47, -0.82, -0.33}, {0.58, 0.58, 0.58}, {-0.58, 0.58, 0.58},
                                   {0.58, -0.58, 0.58},   {0.0, -0.6, 0.8}};
  double o1 = 0, o2 = 0;
  for (int k = 0; k < 8; k++) {
    int32_t bv = 0;
    double best = -2;
    for (int32_t v = 0; v < m->nv; v++) {
      const double *p = base->V + 3 * v;
      double r = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
      double c = (p[0] * dir[k][0] + p[1] * dir[k][1] + p[2] * dir[k][2]) / r;
      if (c > best) {
        best = c;
        bv = v;
      }
    }
    const double *p = base->V + 3 * bv;
    double r = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    for (int c = 0; c < 3; c++) {
      o1 += (X1[3 * bv + c] - p[c]) * p[c] / r / 8;
      o2 += (X2[3 * bv + c] - p[c]) * p[c] / r / 8;
    }
  }
  print_message("bump offset from the base: a=1 %.4f, a=2 %.4f\n", o1, o2);
  assert_true(o1 > 0.02);
  assert_true(o2 > 1.6 * o1);
  free(X1);
  free(X2);
  lam_stack_free(s);
  lam_mesh_free(m);
}

static void test_errors(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m;
  assert_int_equal(lam_mesh_sphere(ctx, &m, 1, 1.0), LAM_OK);
  lam_stack *s = NULL;
  assert_int_equal(lam_decompose_implicit(ctx, &s, m, 0, 1.0), LAM_EINVAL);
  assert_int_equal(lam_decompose_implicit(ctx, &s, m, 2, 0.0), LAM_EINVAL);
  assert_int_equal(lam_decompose_implicit(ctx, &s, m, 2, NAN), LAM_EINVAL);
  m->V[4] = INFINITY;
  assert_int_equal(lam_decompose_implicit(ctx, &s, m, 2, 1.0), LAM_ENONFINITE);
  m->V[4] = 0;
  m->F[5] = 999;
  assert_int_equal(lam_decompose_implicit(ctx, &s, m, 2, 1.0), LAM_EINDEX);
  assert_null(s);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      SU_BOTH(test_roundtrip_generated), SU_BOTH(test_roundtrip_cgal),
      SU_BOTH(test_two_levels),          SU_BOTH(test_smoothing),
      SU_BOTH(test_enhance_decomposed),  SU_BOTH(test_roundtrip_collinear_input),
      cmocka_unit_test(test_errors),
  };
  /* LAM_TEST_FILTER=pattern runs the matching tests only */
  if (getenv("LAM_TEST_FILTER")) cmocka_set_test_filter(getenv("LAM_TEST_FILTER"));
  return cmocka_run_group_tests(tests, NULL, su_teardown);
}
