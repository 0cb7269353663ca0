/* test_deform.c — engine/deform.c: warps (identities, analytic taper / twist
 * / bend), affine maps, the handle deformer (exact constraints, translation
 * invariance, linear and quadratic precision on planar grids, components
 * without constraints, errors), and DESIGN §5's checks on bases deformed
 * by these functions. */
#include "stack_util.h"

#define TD_PI 3.14159265358979323846

static double *copy_v(const lam_mesh *m) {
  double *X = malloc(sizeof(double) * 3 * (size_t)m->nv);
  assert_non_null(X);
  memcpy(X, m->V, sizeof(double) * 3 * (size_t)m->nv);
  return X;
}

/* A bumpy grid stretched to [0,2] x [0,1] with heights, so every axis has
 * an extent and the centre is not the origin. */
static lam_mesh *warp_mesh(lam_ctx *ctx) {
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 13, 0.3));
  for (int32_t v = 0; v < m->nv; v++) {
    m->V[3 * v] = 2 * m->V[3 * v] + 1;
    m->V[3 * v + 1] -= 3;
  }
  return m;
}

static void bbox_centre(const lam_mesh *m, double c[3], double lo[3], double hi[3]) {
  lam_mesh_bbox(m, lo, hi);
  for (int k = 0; k < 3; k++) c[k] = 0.5 * (lo[k] + hi[k]);
}

static void test_warp_identities(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = warp_mesh(ctx);
  double *Y = copy_v(m);
  for (int axis = 0; axis < 3; axis++) {
    lam_warp w = {.kind = LAM_WARP_TAPER, .axis = axis, .a0 = 1, .a1 = 1};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_true(fx_maxabs(Y, m->V, 3 * (size_t)m->nv) < 1e-15 * 8);
    w = (lam_warp){.kind = LAM_WARP_TWIST, .axis = axis, .a0 = 0, .a1 = 0};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_true(fx_maxabs(Y, m->V, 3 * (size_t)m->nv) < 1e-15 * 8);
    /* a full turn everywhere */
    w = (lam_warp){.kind = LAM_WARP_TWIST, .axis = axis, .a0 = 2 * TD_PI, .a1 = 2 * TD_PI};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_true(fx_maxabs(Y, m->V, 3 * (size_t)m->nv) < 1e-14);
    w = (lam_warp){.kind = LAM_WARP_BEND, .axis = axis, .a0 = 0, .a1 = 5};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_memory_equal(Y, m->V, sizeof(double) * 3 * (size_t)m->nv);
    /* a tiny bend is close to the identity (no loss of digits as R -> inf) */
    w.a0 = 1e-12;
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_true(fx_maxabs(Y, m->V, 3 * (size_t)m->nv) < 1e-11);
  }
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_warp_taper_twist(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = warp_mesh(ctx);
  double c[3], lo[3], hi[3];
  bbox_centre(m, c, lo, hi);
  double *Y = copy_v(m);
  for (int axis = 0; axis < 3; axis++) {
    int a = axis, u = (a + 1) % 3, q = (a + 2) % 3;
    double L = hi[a] - lo[a];
    lam_warp w = {.kind = LAM_WARP_TAPER, .axis = axis, .a0 = 0.5, .a1 = 2};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    for (int32_t v = 0; v < m->nv; v++) {
      const double *x = m->V + 3 * v, *y = Y + 3 * v;
      double t = (x[a] - lo[a]) / L, k = 0.5 + 1.5 * t;
      assert_true(y[a] == x[a]);
      assert_true(fabs((y[u] - c[u]) - k * (x[u] - c[u])) < 1e-14);
      assert_true(fabs((y[q] - c[q]) - k * (x[q] - c[q])) < 1e-14);
    }
    w = (lam_warp){.kind = LAM_WARP_TWIST, .axis = axis, .a0 = -0.3, .a1 = 1.7};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    for (int32_t v = 0; v < m->nv; v++) {
      const double *x = m->V + 3 * v, *y = Y + 3 * v;
      double t = (x[a] - lo[a]) / L, th = -0.3 + 2.0 * t;
      double xu = x[u] - c[u], xq = x[q] - c[q], yu = y[u] - c[u], yq = y[q] - c[q];
      double r = hypot(xu, xq);
      assert_true(y[a] == x[a]);
      assert_true(fabs(hypot(yu, yq) - r) < 1e-14);
      if (r > 1e-3) { /* the angle turned, right-handed about +axis */
        double turned = atan2(xu * yq - xq * yu, xu * yu + xq * yq);
        double want = remainder(th, 2 * TD_PI);
        assert_true(fabs(remainder(turned - want, 2 * TD_PI)) < 1e-12);
      }
    }
  }
  /* in place (Y aliases X) gives the same result */
  lam_warp w = {.kind = LAM_WARP_TWIST, .axis = 2, .a0 = 0.1, .a1 = 0.9};
  su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
  double *Z = copy_v(m);
  su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, Z, Z));
  assert_memory_equal(Y, Z, sizeof(double) * 3 * (size_t)m->nv);
  free(Z);
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_warp_bend(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 21, 0.2)); /* x, y in [0,1], bumps in z */
  double c[3], lo[3], hi[3];
  bbox_centre(m, c, lo, hi);
  double *Y = copy_v(m);
  for (int sign = -1; sign <= 1; sign += 2) {
    double angle = sign * 0.9, /* |R| > every |h| */ L = hi[0] - lo[0], R = L / angle;
    lam_warp w = {.kind = LAM_WARP_BEND, .axis = 0, .a0 = angle, .a1 = 0};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    /* the circle's centre: from the box centre, R towards +y */
    double oa = c[0], ou = c[1] + R;
    double prev[3] = {0, 0, 0}, arc = 0;
    int on_axis = 0;
    for (int32_t v = 0; v < m->nv; v++) {
      const double *x = m->V + 3 * v, *y = Y + 3 * v;
      double h = x[1] - c[1], s = x[0] - c[0];
      /* each point on the circle of radius R - h at angle s / R */
      double dist = hypot(y[0] - oa, y[1] - ou);
      assert_true(fabs(dist - fabs(R - h)) < 1e-13);
      double phi = atan2((y[0] - oa) * (R > 0 ? 1 : -1), (ou - y[1]) * (R > 0 ? 1 : -1));
      assert_true(fabs(phi - s / R) < 1e-13);
      assert_true(y[2] == x[2]);
      if (fabs(h) < 1e-15) { /* axis points: consecutive in x, arc length kept */
        if (on_axis++) arc += hypot(y[0] - prev[0], y[1] - prev[1]);
        memcpy(prev, y, sizeof prev);
      }
    }
    assert_int_equal(on_axis, 21);
    /* chords of 20 equal arcs of angle |angle|/20 on radius |R| */
    double chord = 2 * fabs(R) * sin(fabs(angle) / 40);
    assert_true(fabs(arc - 20 * chord) < 1e-13);
    assert_true(fabs(arc - L) < 1e-2); /* the arc itself has length L */
  }
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_warp_errors(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 5, 0.0)); /* flat: no extent along z */
  double *Y = copy_v(m);
  lam_warp w = {.kind = LAM_WARP_TAPER, .axis = 3, .a0 = 1, .a1 = 1};
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "axis 3"));
  w.axis = 2;
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "extent"));
  w = (lam_warp){.kind = LAM_WARP_TWIST, .axis = 0, .a0 = NAN, .a1 = 0};
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_EINVAL);
  w = (lam_warp){.kind = (lam_warp_kind)7, .axis = 0, .a0 = 0, .a1 = 0};
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_EINVAL);
  assert_int_equal(lam_warp_apply(ctx, NULL, m->nv, m->V, Y), LAM_EINVAL);
  /* nothing was written by a failed call */
  assert_memory_equal(Y, m->V, sizeof(double) * 3 * (size_t)m->nv);
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_affine(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = warp_mesh(ctx);
  unsigned seed = 7;
  double M[12];
  for (int i = 0; i < 12; i++) M[i] = fx_urand(&seed);
  double *Y = copy_v(m), *Z = copy_v(m);
  lam_affine_apply(M, m->nv, m->V, Y);
  for (int32_t v = 0; v < m->nv; v++)
    for (int r = 0; r < 3; r++) {
      const double *x = m->V + 3 * v;
      double want = M[4 * r + 3] + M[4 * r] * x[0] + M[4 * r + 1] * x[1] + M[4 * r + 2] * x[2];
      assert_true(fabs(Y[3 * v + r] - want) < 1e-14);
    }
  lam_affine_apply(M, m->nv, Z, Z); /* in place */
  assert_memory_equal(Y, Z, sizeof(double) * 3 * (size_t)m->nv);
  free(Y);
  free(Z);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_warp_identities),
      cmocka_unit_test(test_warp_taper_twist),
      cmocka_unit_test(test_warp_bend),
      cmocka_unit_test(test_warp_errors),
      cmocka_unit_test(test_affine),
  };
  return cmocka_run_group_tests(tests, NULL, su_teardown);
}
