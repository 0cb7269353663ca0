/* test_deformspec.c — jobs/deformspec.c: option parsing and combination
 * errors, the handle transform (T R S about the handle's centroid), the
 * order of global maps, the default warp axis, and the report. */
#include "fixtures.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "jobs/deformspec.h"

#define TS_PI 3.14159265358979323846

static lam_deformspec *spec(const char *const *kv) {
  lam_deformspec *d = NULL;
  char err[256];
  assert_int_equal(lam_deformspec_new(&d), LAM_OK);
  for (int k = 0; kv[k]; k += 2)
    if (lam_deformspec_set(d, kv[k], kv[k + 1], err, sizeof err))
      fail_msg("--%s %s: %s", kv[k], kv[k + 1], err);
  if (lam_deformspec_check(d, err, sizeof err)) fail_msg("check: %s", err);
  return d;
}

static void expect_set_error(const char *key, const char *value, const char *pattern) {
  lam_deformspec *d = NULL;
  char err[256] = "";
  assert_int_equal(lam_deformspec_new(&d), LAM_OK);
  if (!strcmp(key, "twist")) assert_int_equal(lam_deformspec_set(d, key, value, err, sizeof err), 0);
  assert_int_equal(lam_deformspec_set(d, key, value, err, sizeof err), -1);
  if (!strstr(err, pattern)) fail_msg("--%s %s: '%s' lacks '%s'", key, value, err, pattern);
  lam_deformspec_free(d);
}

static void test_set_errors(void **state) {
  (void)state;
  expect_set_error("frob", "1", "unknown option '--frob'");
  expect_set_error("frob", NULL, "unknown option");
  expect_set_error("bend", NULL, "--bend needs a value");
  expect_set_error("twist", "0,10", "--twist given twice");
  expect_set_error("rotate", "10,0,0,0", "axis");
  expect_set_error("matrix", "1,0,0,0,0,1,0,0,0,0,0,0", "determinant 0");
  expect_set_error("affine", "1,2,3", "12 or 16");
  expect_set_error("handle", "ball:1,2,3", "bad region");
  expect_set_error("taper", "1,-1,z", "must be > 0");
  expect_set_error("axis", "q", "x, y or z");

  lam_deformspec *d = NULL;
  char err[256] = "";
  assert_int_equal(lam_deformspec_new(&d), LAM_OK);
  assert_int_equal(lam_deformspec_check(d, err, sizeof err), -1);
  assert_non_null(strstr(err, "nothing to deform"));
  assert_int_equal(lam_deformspec_set(d, "scale", "2", err, sizeof err), 0);
  assert_int_equal(lam_deformspec_check(d, err, sizeof err), -1);
  assert_non_null(strstr(err, "--handle"));
  /* apply checks too (a job step may skip check) */
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = fx_one_ring();
  double X[21];
  assert_int_equal(lam_deformspec_apply(ctx, d, m, X), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "--handle"));
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  lam_deformspec_free(d);
}

/* x -> R_axis(deg) x (row-major 3x3) */
static void rot(double R[9], int axis, double deg) {
  double t = deg * TS_PI / 180, c = cos(t), s = sin(t);
  int u = (axis + 1) % 3, q = (axis + 2) % 3;
  memset(R, 0, 9 * sizeof *R);
  R[4 * axis] = 1;
  R[3 * u + u] = c, R[3 * u + q] = -s, R[3 * q + u] = s, R[3 * q + q] = c;
}

static void test_handle_transform(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 2, 0.2), LAM_OK);
  double c[3] = {0, 0, 0};
  for (int32_t v = 0; v < m->nv; v++)
    for (int k = 0; k < 3; k++) c[k] += m->V[3 * v + k] / m->nv;
  double *X = malloc(sizeof(double) * 3 * m->nv);
  lam_deformspec_report rep;
  /* every vertex on the handle: the transform is applied exactly */
  static const char *const kv1[] = {"handle", "box:-9,-9,-9,9,9,9", "scale", "1.5",
                                    "rotate", "30,1,0,0", "translate", "1,2,3", NULL};
  lam_deformspec *d = spec(kv1);
  if (lam_deformspec_apply_report(ctx, d, m, X, &rep) < 0) fail_msg("%s", lam_errmsg(ctx));
  assert_int_equal(rep.handle.handle, m->nv);
  assert_true(fabs(rep.centroid[0] - c[0]) + fabs(rep.centroid[1] - c[1]) +
                  fabs(rep.centroid[2] - c[2]) < 1e-14);
  double R[9];
  rot(R, 0, 30);
  for (int32_t v = 0; v < m->nv; v++)
    for (int r = 0; r < 3; r++) {
      double y = c[r] + (r == 0 ? 1 : r == 1 ? 2 : 3); /* T R S about c */
      for (int j = 0; j < 3; j++) y += R[3 * r + j] * 1.5 * (m->V[3 * v + j] - c[j]);
      assert_true(fabs(X[3 * v + r] - y) < 1e-13);
    }
  lam_deformspec_free(d);
  /* explicit centres */
  static const char *const kv2[] = {"handle", "box:-9,-9,-9,9,9,9", "rotate", "90,0,0,1,1,0,0",
                                    NULL};
  d = spec(kv2);
  if (lam_deformspec_apply(ctx, d, m, X) < 0) fail_msg("%s", lam_errmsg(ctx));
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = m->V + 3 * v;
    assert_true(fabs(X[3 * v] - (1 - p[1])) + fabs(X[3 * v + 1] - (p[0] - 1)) +
                    fabs(X[3 * v + 2] - p[2]) < 1e-13);
  }
  lam_deformspec_free(d);
  free(X);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* Global maps run in the order given, each on the current shape; the
 * default warp axis is the longest side of the current box. */
static void test_global_order(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 2, 0.2), LAM_OK);
  for (int32_t v = 0; v < m->nv; v++) m->V[3 * v + 1] *= 3; /* longest along y */
  size_t n = 3 * (size_t)m->nv;
  double *X = malloc(sizeof(double) * n), *Y = malloc(sizeof(double) * n),
         *Z = malloc(sizeof(double) * n);
  static const double A[12] = {2, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0}; /* x doubled */
  static const char *const kv1[] = {"affine", "2,0,0,0.5,0,1,0,0,0,0,1,0", "twist", "0,90", NULL};
  static const char *const kv2[] = {"twist", "0,90", "affine", "2,0,0,0.5,0,1,0,0,0,0,1,0", NULL};
  lam_deformspec_report rep;
  lam_deformspec *d = spec(kv1);
  if (lam_deformspec_apply_report(ctx, d, m, X, &rep) < 0) fail_msg("%s", lam_errmsg(ctx));
  lam_deformspec_free(d);
  assert_int_equal(rep.handle.handle, 0);
  assert_int_equal(rep.warp_axis[LAM_WARP_TWIST], 1); /* y: 6 against 4 in x */
  assert_int_equal(rep.warp_axis[LAM_WARP_TAPER], -1);
  lam_warp w = {.kind = LAM_WARP_TWIST, .axis = 1, .a0 = 0, .a1 = TS_PI / 2};
  lam_affine_apply(A, m->nv, m->V, Y);
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, Y, Y), LAM_OK);
  assert_true(fx_maxabs(X, Y, n) < 1e-14);

  d = spec(kv2);
  if (lam_deformspec_apply_report(ctx, d, m, Z, &rep) < 0) fail_msg("%s", lam_errmsg(ctx));
  lam_deformspec_free(d);
  assert_int_equal(rep.warp_axis[LAM_WARP_TWIST], 1); /* y: 6 */
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_OK);
  lam_affine_apply(A, m->nv, Y, Y);
  assert_true(fx_maxabs(Z, Y, n) < 1e-14);
  assert_true(fx_maxabs(X, Z, n) > 1e-2); /* the order matters */
  free(X);
  free(Y);
  free(Z);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_set_errors),
      cmocka_unit_test(test_handle_transform),
      cmocka_unit_test(test_global_order),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
