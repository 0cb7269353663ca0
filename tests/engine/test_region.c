/* test_region.c — lam_region_weights: sphere and box by centroid, face and
 * vertex lists, the smoothstep falloff band (Euclidean and through the
 * vertex graph), and argument errors. */
#include "stack_util.h"

static lam_domain *grid_domain(lam_ctx *ctx, int n) {
  lam_mesh *m;
  assert_int_equal(lam_mesh_grid(ctx, &m, n, 0.0), LAM_OK);
  lam_domain *d = NULL;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_OK);
  lam_mesh_free(m);
  return d;
}

static void centroid(const lam_mesh *m, int32_t f, double c[3]) {
  for (int k = 0; k < 3; k++)
    c[k] = (m->V[3 * m->F[3 * f] + k] + m->V[3 * m->F[3 * f + 1] + k] +
            m->V[3 * m->F[3 * f + 2] + k]) /
           3;
}

static void test_sphere_box(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_domain *d = grid_domain(ctx, 21);
  const lam_mesh *m = lam_domain_mesh(d);
  double *w = malloc(sizeof(double) * m->nf);
  lam_region r;
  memset(&r, 0, sizeof r);
  r.kind = LAM_REGION_SPHERE;
  r.center[0] = 0.5;
  r.center[1] = 0.5;
  r.radius = 0.2;
  r.falloff = 0.1;
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  int n_in = 0, n_band = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    double c[3];
    centroid(m, f, c);
    double dist = sqrt((c[0] - 0.5) * (c[0] - 0.5) + (c[1] - 0.5) * (c[1] - 0.5)) - 0.2;
    if (dist <= 0) {
      assert_true(w[f] == 1);
      n_in++;
    } else if (dist >= 0.1) {
      assert_true(w[f] == 0);
    } else {
      double x = dist / 0.1, want = 1 - x * x * (3 - 2 * x);
      assert_true(fabs(w[f] - want) < 1e-14);
      assert_true(w[f] > 0 && w[f] < 1);
      n_band++;
    }
  }
  assert_true(n_in > 50 && n_band > 50);
  /* hard edge */
  r.falloff = 0;
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  for (int32_t f = 0; f < m->nf; f++)
    assert_true(w[f] == 0 || w[f] == 1);

  memset(&r, 0, sizeof r);
  r.kind = LAM_REGION_BOX;
  r.lo[0] = 0.1, r.lo[1] = 0.2, r.lo[2] = -1;
  r.hi[0] = 0.4, r.hi[1] = 0.9, r.hi[2] = 1;
  r.falloff = 0.05;
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  for (int32_t f = 0; f < m->nf; f++) {
    double c[3];
    centroid(m, f, c);
    double ex = fmax(fmax(0.1 - c[0], c[0] - 0.4), 0), ey = fmax(fmax(0.2 - c[1], c[1] - 0.9), 0);
    double dist = sqrt(ex * ex + ey * ey);
    if (dist == 0)
      assert_true(w[f] == 1);
    else if (dist >= 0.05)
      assert_true(w[f] == 0);
    else
      assert_true(w[f] > 0 && w[f] < 1);
  }
  r.kind = LAM_REGION_ALL;
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  for (int32_t f = 0; f < m->nf; f++)
    assert_true(w[f] == 1);
  free(w);
  lam_domain_free(d);
  lam_ctx_free(ctx);
}

static void test_lists(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_domain *d = grid_domain(ctx, 11);
  const lam_mesh *m = lam_domain_mesh(d);
  double *w = malloc(sizeof(double) * m->nf);
  int32_t faces[3] = {100, 101, 102};
  lam_region r;
  memset(&r, 0, sizeof r);
  r.kind = LAM_REGION_FACES;
  r.ids = faces;
  r.nids = 3;
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  for (int32_t f = 0; f < m->nf; f++)
    assert_true(w[f] == (f >= 100 && f <= 102 ? 1 : 0));
  /* band through the mesh: neighbours of the faces get 0 < w < 1, and the
   * weight decreases with the distance */
  r.falloff = 0.35;
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  int n_band = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    if (f >= 100 && f <= 102) {
      assert_true(w[f] == 1);
      continue;
    }
    /* graph distances are at least Euclidean: beyond the band measured
     * straight from the region's corners the weight is 0 */
    double c[3], e = INFINITY;
    centroid(m, f, c);
    for (int q = 0; q < 3; q++)
      for (int k = 0; k < 3; k++) {
        const double *p = m->V + 3 * m->F[3 * faces[q] + k];
        e = fmin(e, sqrt((c[0] - p[0]) * (c[0] - p[0]) + (c[1] - p[1]) * (c[1] - p[1])));
      }
    if (e >= 0.35) assert_true(w[f] == 0);
    n_band += w[f] > 0 && w[f] < 1;
  }
  assert_true(n_band > 10);

  /* vertices: triangles with all three corners listed */
  int32_t verts[4] = {12, 13, 23, 24}; /* one grid cell = 2 triangles */
  r.kind = LAM_REGION_VERTICES;
  r.ids = verts;
  r.nids = 4;
  r.falloff = 0;
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  int n_in = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    const int32_t *t = m->F + 3 * f;
    int all = 1;
    for (int k = 0; k < 3; k++) {
      int in = 0;
      for (int q = 0; q < 4; q++)
        in |= t[k] == verts[q];
      all &= in;
    }
    assert_true(w[f] == all);
    n_in += all;
  }
  assert_int_equal(n_in, 2);
  free(w);
  lam_domain_free(d);
  lam_ctx_free(ctx);
}

static void test_errors(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_domain *d = grid_domain(ctx, 5);
  const lam_mesh *m = lam_domain_mesh(d);
  double *w = malloc(sizeof(double) * m->nf);
  lam_region r;
  memset(&r, 0, sizeof r);
  r.kind = LAM_REGION_FACES;
  int32_t ids[2] = {0, 32};
  r.ids = ids;
  r.nids = 2;
  assert_int_equal(lam_region_weights(ctx, d, &r, w), LAM_EINDEX);
  assert_non_null(strstr(lam_errmsg(ctx), "32"));
  r.kind = LAM_REGION_VERTICES;
  ids[1] = 25;
  assert_int_equal(lam_region_weights(ctx, d, &r, w), LAM_EINDEX);
  ids[1] = -1;
  assert_int_equal(lam_region_weights(ctx, d, &r, w), LAM_EINDEX);
  r.kind = LAM_REGION_BOX;
  r.lo[1] = 1;
  assert_int_equal(lam_region_weights(ctx, d, &r, w), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "axis y"));
  r.kind = LAM_REGION_SPHERE;
  r.radius = -0.5;
  assert_int_equal(lam_region_weights(ctx, d, &r, w), LAM_EINVAL);
  r.radius = 0.5;
  r.falloff = NAN;
  assert_int_equal(lam_region_weights(ctx, d, &r, w), LAM_EINVAL);
  r.falloff = 0;
  r.kind = (lam_region_kind)42;
  assert_int_equal(lam_region_weights(ctx, d, &r, w), LAM_EINVAL);
  free(w);
  lam_domain_free(d);
  lam_ctx_free(ctx);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_sphere_box),
      cmocka_unit_test(test_lists),
      cmocka_unit_test(test_errors),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
