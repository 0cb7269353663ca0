/* test_mesh.c — mesh containers, measures and the generators of
 * engine/mesh.c: counts, geometry and orientation (counter-clockwise =
 * outward), checked from first principles. */
#include "fixtures.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const double PI = 3.14159265358979323846;

static void cross(const double *a, const double *b, double *c) {
  c[0] = a[1] * b[2] - a[2] * b[1];
  c[1] = a[2] * b[0] - a[0] * b[2];
  c[2] = a[0] * b[1] - a[1] * b[0];
}

/* Twice the area vector of face f (its normal times 2A). */
static void area_vec(const lam_mesh *m, int32_t f, double *n) {
  const double *p = m->V + 3 * m->F[3 * f], *q = m->V + 3 * m->F[3 * f + 1],
               *r = m->V + 3 * m->F[3 * f + 2];
  double a[3], b[3];
  for (int k = 0; k < 3; k++) {
    a[k] = q[k] - p[k];
    b[k] = r[k] - p[k];
  }
  cross(a, b, n);
}

/* Signed volume enclosed (positive when faces point outward). */
static double volume(const lam_mesh *m) {
  double s = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    const double *p = m->V + 3 * m->F[3 * f], *q = m->V + 3 * m->F[3 * f + 1],
                 *r = m->V + 3 * m->F[3 * f + 2];
    double c[3];
    cross(q, r, c);
    s += (p[0] * c[0] + p[1] * c[1] + p[2] * c[2]) / 6;
  }
  return s;
}

static double total_area(const lam_mesh *m) {
  double s = 0, n[3];
  for (int32_t f = 0; f < m->nf; f++) {
    area_vec(m, f, n);
    s += 0.5 * sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  }
  return s;
}

static void assert_indices_valid(const lam_mesh *m) {
  for (int32_t i = 0; i < 3 * m->nf; i++) assert_true(m->F[i] >= 0 && m->F[i] < m->nv);
}

static int32_t count_edges(const lam_mesh *m) {
  lam_topology *t = NULL;
  assert_int_equal(lam_topology_new(NULL, &t, m, NULL), LAM_OK);
  int32_t ne = t->ne;
  lam_topology_free(t);
  return ne;
}

static void test_sphere(void **state) {
  (void)state;
  const double r = 1.7;
  for (int l = 0; l <= 4; l++) {
    lam_mesh *m = NULL;
    assert_int_equal(lam_mesh_sphere(NULL, &m, l, r), LAM_OK);
    int32_t p = 1 << (2 * l);
    assert_int_equal(m->nf, 20 * p);
    assert_int_equal(m->nv, 10 * p + 2);
    assert_indices_valid(m);
    for (int32_t v = 0; v < m->nv; v++) {
      const double *x = m->V + 3 * v;
      assert_true(fabs(sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) - r) < 1e-12 * r);
    }
    /* every face points away from the centre */
    for (int32_t f = 0; f < m->nf; f++) {
      double n[3];
      area_vec(m, f, n);
      const double *x = m->V + 3 * m->F[3 * f];
      assert_true(n[0] * x[0] + n[1] * x[1] + n[2] * x[2] > 0);
    }
    double vol = volume(m), ball = 4.0 / 3 * PI * r * r * r;
    assert_true(vol > 0 && vol < ball); /* inscribed polyhedron */
    if (l == 4) assert_true(vol > 0.99 * ball);
    lam_mesh_free(m);
  }
  lam_mesh *m = (lam_mesh *)1;
  assert_int_equal(lam_mesh_sphere(NULL, &m, -1, 1.0), LAM_EINVAL);
  assert_null(m);
  assert_int_equal(lam_mesh_sphere(NULL, &m, 11, 1.0), LAM_EINVAL);
}

static void test_subdivide(void **state) {
  (void)state;
  lam_mesh *g = NULL, *s = NULL, *c = NULL;
  assert_int_equal(lam_mesh_grid(NULL, &g, 5, 0.2), LAM_OK);
  assert_int_equal(lam_mesh_sphere(NULL, &s, 1, 1.0), LAM_OK);
  /* the sphere un-normalized after subdividing keeps planar children */
  assert_int_equal(lam_mesh_concat(NULL, &c, g, s), LAM_OK);
  lam_mesh *in[3] = {g, s, c};
  for (int k = 0; k < 3; k++) {
    const lam_mesh *m = in[k];
    lam_mesh *d = NULL;
    assert_int_equal(lam_mesh_subdivide(NULL, &d, m), LAM_OK);
    assert_int_equal(d->nf, 4 * m->nf);
    /* one new vertex per edge: midpoints are shared across faces */
    assert_int_equal(d->nv, m->nv + count_edges(m));
    assert_indices_valid(d);
    assert_memory_equal(d->V, m->V, sizeof(double) * 3 * (size_t)m->nv);
    for (int32_t f = 0; f < m->nf; f++) {
      const int32_t *t = m->F + 3 * f;
      /* children keep the parent's corners ... */
      assert_int_equal(d->F[12 * f], t[0]);
      assert_int_equal(d->F[12 * f + 4], t[1]);
      assert_int_equal(d->F[12 * f + 8], t[2]);
      /* ... put edge midpoints between them ... */
      for (int e = 0; e < 3; e++) {
        int32_t mid = e == 0 ? d->F[12 * f + 1] : e == 1 ? d->F[12 * f + 5] : d->F[12 * f + 2];
        const double *a = m->V + 3 * t[e], *b = m->V + 3 * t[(e + 1) % 3];
        assert_true(mid >= m->nv);
        for (int x = 0; x < 3; x++)
          assert_true(fabs(d->V[3 * mid + x] - 0.5 * (a[x] + b[x])) < 1e-15);
      }
      /* ... and tile the parent with its orientation */
      double pn[3], sum[3] = {0, 0, 0};
      area_vec(m, f, pn);
      for (int q = 0; q < 4; q++) {
        double n[3];
        area_vec(d, 4 * f + q, n);
        for (int x = 0; x < 3; x++) sum[x] += n[x];
        assert_true(n[0] * pn[0] + n[1] * pn[1] + n[2] * pn[2] > 0);
      }
      for (int x = 0; x < 3; x++) assert_true(fabs(sum[x] - pn[x]) < 1e-12);
    }
    assert_true(fabs(total_area(d) - total_area(m)) < 1e-12 * total_area(m));
    lam_mesh_free(d);
  }
  lam_mesh_free(g);
  lam_mesh_free(s);
  lam_mesh_free(c);
}

static void test_concat(void **state) {
  (void)state;
  lam_mesh *a = fx_two_comp(), *b = fx_nm_edge(), *c = NULL;
  assert_int_equal(lam_mesh_concat(NULL, &c, a, b), LAM_OK);
  assert_int_equal(c->nv, a->nv + b->nv);
  assert_int_equal(c->nf, a->nf + b->nf);
  assert_memory_equal(c->V, a->V, sizeof(double) * 3 * (size_t)a->nv);
  assert_memory_equal(c->V + 3 * a->nv, b->V, sizeof(double) * 3 * (size_t)b->nv);
  assert_memory_equal(c->F, a->F, sizeof(int32_t) * 3 * (size_t)a->nf);
  for (int32_t i = 0; i < 3 * b->nf; i++) assert_int_equal(c->F[3 * a->nf + i], b->F[i] + a->nv);
  lam_mesh_free(c);
  lam_mesh_free(a);
  lam_mesh_free(b);
}

static void test_grid(void **state) {
  (void)state;
  const int n = 7;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_grid(NULL, &m, n, 0.0), LAM_OK);
  assert_int_equal(m->nv, n * n);
  assert_int_equal(m->nf, 2 * (n - 1) * (n - 1));
  assert_indices_valid(m);
  double lo[3], hi[3];
  double diag = lam_mesh_bbox(m, lo, hi);
  assert_true(lo[0] == 0 && lo[1] == 0 && lo[2] == 0);
  assert_true(hi[0] == 1 && hi[1] == 1 && hi[2] == 0);
  assert_true(fabs(diag - sqrt(2.0)) < 1e-15);
  /* counter-clockwise seen from +z, tiling the unit square */
  for (int32_t f = 0; f < m->nf; f++) {
    double nrm[3];
    area_vec(m, f, nrm);
    assert_true(nrm[2] > 0);
  }
  assert_true(fabs(total_area(m) - 1.0) < 1e-12);
  lam_mesh_free(m);

  assert_int_equal(lam_mesh_grid(NULL, &m, n, 0.5), LAM_OK);
  diag = lam_mesh_bbox(m, lo, hi);
  assert_true(lo[0] == 0 && hi[0] == 1 && lo[1] == 0 && hi[1] == 1);
  assert_true(lo[2] >= 0 && hi[2] > 0.1 && hi[2] <= 0.5 * 4);
  lam_mesh_free(m);

  m = (lam_mesh *)1;
  assert_int_equal(lam_mesh_grid(NULL, &m, 1, 0.0), LAM_EINVAL);
  assert_null(m);
}

static void test_torus(void **state) {
  (void)state;
  const int nu = 64, nv = 48;
  const double R = 2.0, r = 0.5;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_torus(NULL, &m, nu, nv, R, r), LAM_OK);
  assert_int_equal(m->nv, nu * nv);
  assert_int_equal(m->nf, 2 * nu * nv);
  assert_indices_valid(m);
  double lo[3], hi[3];
  lam_mesh_bbox(m, lo, hi);
  assert_true(fabs(hi[0] - (R + r)) < 1e-12 && fabs(lo[0] + (R + r)) < 1e-12);
  assert_true(fabs(hi[2] - r) < 1e-12 && fabs(lo[2] + r) < 1e-12);
  for (int32_t v = 0; v < m->nv; v++) {
    /* on the torus: (sqrt(x^2+y^2) - R)^2 + z^2 = r^2 */
    const double *x = m->V + 3 * v;
    double q = sqrt(x[0] * x[0] + x[1] * x[1]) - R;
    assert_true(fabs(q * q + x[2] * x[2] - r * r) < 1e-12);
  }
  double vol = volume(m), exact = 2 * PI * PI * R * r * r;
  assert_true(vol > 0.99 * exact && vol < exact); /* outward, inscribed */
  lam_mesh_free(m);
  m = (lam_mesh *)1;
  assert_int_equal(lam_mesh_torus(NULL, &m, 2, 8, R, r), LAM_EINVAL);
  assert_null(m);
}

static void test_bumpy_sphere(void **state) {
  (void)state;
  lam_mesh *s = NULL, *b0 = NULL, *b = NULL;
  assert_int_equal(lam_mesh_sphere(NULL, &s, 3, 1.0), LAM_OK);
  assert_int_equal(lam_mesh_bumpy_sphere(NULL, &b0, 3, 0.0), LAM_OK);
  assert_int_equal(lam_mesh_bumpy_sphere(NULL, &b, 3, 0.2), LAM_OK);
  assert_int_equal(b->nv, s->nv);
  assert_int_equal(b->nf, s->nf);
  assert_memory_equal(b->F, s->F, sizeof(int32_t) * 3 * (size_t)s->nf);
  assert_true(fx_maxabs(b0->V, s->V, 3 * (size_t)s->nv) < 1e-15);
  double rmax = 0;
  for (int32_t v = 0; v < b->nv; v++) {
    const double *x = b->V + 3 * v, *y = s->V + 3 * v;
    double rr = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    assert_true(rr >= 1 - 1e-12);
    if (rr > rmax) rmax = rr;
    /* moved along its own direction only */
    double c[3];
    cross(x, y, c);
    assert_true(sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) < 1e-12 * rr);
  }
  assert_true(rmax > 1.1);
  lam_mesh_free(s);
  lam_mesh_free(b0);
  lam_mesh_free(b);
}

static void test_containers(void **state) {
  (void)state;
  lam_mesh *m = (lam_mesh *)1;
  assert_int_equal(lam_mesh_new(NULL, &m, -1, 3), LAM_EINVAL);
  assert_null(m);
  const double V[] = {0, 0, 0, 3, 0, 0, 0, 4, 0};
  const int32_t F[] = {0, 1, 2};
  m = fx_from_arrays(3, V, 1, F);
  lam_mesh *c = NULL;
  assert_int_equal(lam_mesh_copy(NULL, &c, m), LAM_OK);
  assert_int_equal(c->nv, 3);
  assert_int_equal(c->nf, 1);
  assert_memory_equal(c->V, V, sizeof V);
  assert_memory_equal(c->F, F, sizeof F);
  assert_true(c->V != m->V);
  double lo[3], hi[3];
  assert_true(fabs(lam_mesh_bbox(c, lo, hi) - 5) < 1e-15);
  assert_true(fabs(lam_mesh_mean_edge(c) - 4) < 1e-15); /* (3 + 5 + 4) / 3 */
  lam_mesh_free(c);
  lam_mesh_free(m);
  lam_mesh_free(NULL);
}

int main(void) {
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(test_sphere),
    cmocka_unit_test(test_subdivide),
    cmocka_unit_test(test_concat),
    cmocka_unit_test(test_grid),
    cmocka_unit_test(test_torus),
    cmocka_unit_test(test_bumpy_sphere),
    cmocka_unit_test(test_containers),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
