/* test_k_divergence.c — the lam_divergence kernel: equal to its C twin to
 * 1e-12 relative on generated and CGAL meshes, and bitwise to the sum of its
 * corner terms (lam_corner_sum) on both devices, also past the size where
 * the sum prefetches; and on its own terms: the b_v sum to zero, dropped
 * triangles contribute nothing, vertices on no triangle get 0, and div(J(P))
 * is the cotangent Laplacian of the positions (computed here from angles),
 * which vanishes inside a flat grid. */
#include "kfix.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static double *divergence(lam_device dev, const lam_mesh *m, const int32_t *off, const int32_t *vt,
                          const double *g, const double *W) {
  lam_ctx *ctx = kf_ctx(dev);
  double *b = malloc(sizeof(double) * 3 * ((size_t)m->nv + 1));
  assert_non_null(b);
  for (size_t i = 0; i < 3 * (size_t)m->nv; i++)
    b[i] = NAN;
  int st = lam__k_divergence(ctx, m->nv, m->nf, off, vt, g, W, b);
  if (st != LAM_OK) fail_msg("divergence on device %d: %s", (int)dev, lam_errmsg(ctx));
  return b;
}

static void test_agreement(void **state) {
  (void)state;
  for (int i = 0; i < KF_NMESHES; i++) {
    const char *name;
    lam_mesh *m = kf_mesh(i, &name);
    if (!m) continue;
    size_t nf = (size_t)m->nf, nv = (size_t)m->nv;
    kf_geom *G = kf_geometry(LAM_DEVICE_C, m, KF_EPS, KF_COT_MAX);
    int32_t *off, *vt;
    kf_incidence(m, &off, &vt);
    double *W = kf_rand_array(9 * nf, 3 + (uint64_t)i);
    double *a = divergence(LAM_DEVICE_CL, m, off, vt, G->o.g, W);
    double *b = divergence(LAM_DEVICE_C, m, off, vt, G->o.g, W);
    double rel = fx_maxrel(a, b, 3 * nv);
    printf("  %-18s %7d vertices  CL vs C max rel %.3g\n", name, m->nv, rel);
    assert_true(rel <= 1e-12);
    /* sum_v b_v = sum_T W_T sum_c g_c = 0 */
    double s[3] = {0, 0, 0}, mag = 0;
    for (size_t v = 0; v < nv; v++)
      for (int r = 0; r < 3; r++) {
        s[r] += a[3 * v + r];
        mag += fabs(a[3 * v + r]);
      }
    for (int r = 0; r < 3; r++)
      assert_true(fabs(s[r]) <= 1e-12 * fmax(mag, 1e-300));
    /* split in two (corner terms B[3f+c] = W_f g_{f,c}, then their sum per
     * vertex) it is the same divergence bitwise, on both devices */
    double *B = malloc(sizeof(double) * 9 * nf), *bs = malloc(sizeof(double) * 3 * nv);
    assert_non_null(B);
    assert_non_null(bs);
    for (size_t f = 0; f < nf; f++)
      for (int c = 0; c < 3; c++)
        for (int r = 0; r < 3; r++) {
          const double *w = W + 9 * f + 3 * r, *gc = G->o.g + 9 * f + 3 * c;
          B[9 * f + 3 * c + r] = w[0] * gc[0] + w[1] * gc[1] + w[2] * gc[2];
        }
    for (int d = 0; d < 2; d++) {
      lam_ctx *ctx = kf_ctx(d ? LAM_DEVICE_CL : LAM_DEVICE_C);
      assert_int_equal(lam__k_corner_sum(ctx, m->nv, m->nf, off, vt, B, bs), LAM_OK);
      assert_memory_equal(bs, d ? a : b, sizeof(double) * 3 * nv);
    }
    free(B);
    free(bs);
    /* dropped triangles have g = 0: changing their W changes nothing */
    int changed = 0;
    for (size_t f = 0; f < nf; f++)
      if (!(G->o.flags[f] & LAM_TRI_KEPT)) {
        for (int k = 0; k < 9; k++)
          W[9 * f + k] = 1e6;
        changed = 1;
      }
    if (changed) {
      double *c = divergence(LAM_DEVICE_CL, m, off, vt, G->o.g, W);
      assert_memory_equal(a, c, sizeof(double) * 3 * nv);
      free(c);
    }
    free(a);
    free(b);
    free(W);
    free(off);
    free(vt);
    kf_geom_free(G);
    lam_mesh_free(m);
  }
}

/* The corner sum over a B larger than the caches, where the kernel
 * prefetches rows ahead (kernels.c: past 8 MB of B): the C twin's sum,
 * bitwise, with a last vertex on no triangle (the prefetch's bound on the
 * incidence list). */
static void test_corner_sum_large(void **state) {
  (void)state;
  lam_ctx *ctx = kf_ctx(LAM_DEVICE_C);
  lam_mesh *s = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &s, 7, 1.0), LAM_OK); /* 327 680 faces: 23.6 MB of B */
  lam_mesh m = *s;
  m.nv = s->nv + 1; /* an extra vertex on no face */
  double *V = malloc(sizeof(double) * 3 * (size_t)m.nv);
  assert_non_null(V);
  memcpy(V, s->V, sizeof(double) * 3 * (size_t)s->nv);
  V[3 * (size_t)s->nv] = V[3 * (size_t)s->nv + 1] = V[3 * (size_t)s->nv + 2] = 2.0;
  m.V = V;
  int32_t *off, *vt;
  kf_incidence(&m, &off, &vt);
  double *B = kf_rand_array(9 * (size_t)m.nf, 5);
  double *b[2];
  for (int d = 0; d < 2; d++) {
    b[d] = malloc(sizeof(double) * 3 * (size_t)m.nv);
    assert_non_null(b[d]);
    assert_int_equal(lam__k_corner_sum(kf_ctx(d ? LAM_DEVICE_CL : LAM_DEVICE_C), m.nv, m.nf, off,
                                       vt, B, b[d]), LAM_OK);
  }
  assert_memory_equal(b[1], b[0], sizeof(double) * 3 * (size_t)m.nv);
  for (int c = 0; c < 3; c++) assert_true(b[1][3 * (size_t)s->nv + c] == 0);
  free(b[0]);
  free(b[1]);
  free(B);
  free(off);
  free(vt);
  free(V);
  lam_mesh_free(s);
}

/* b = div(J(P)) = sum over edges (v,u) of (cot a + cot b)/2 (p_v - p_u),
 * the cotangent Laplacian with angles from atan2 (independent of the
 * kernels' dot / 2A). On a flat grid it is 0 at interior vertices. */
static void cot_laplacian(const lam_mesh *m, double *Lp) {
  memset(Lp, 0, sizeof(double) * 3 * (size_t)m->nv);
  for (size_t f = 0; f < (size_t)m->nf; f++)
    for (int c = 0; c < 3; c++) {
      int32_t i = m->F[3 * f + c], j = m->F[3 * f + (c + 1) % 3], k = m->F[3 * f + (c + 2) % 3];
      const double *pi = m->V + 3 * (size_t)i, *pj = m->V + 3 * (size_t)j,
                   *pk = m->V + 3 * (size_t)k;
      double u[3], w[3], x[3];
      for (int r = 0; r < 3; r++) {
        u[r] = pj[r] - pi[r];
        w[r] = pk[r] - pi[r];
      }
      x[0] = u[1] * w[2] - u[2] * w[1];
      x[1] = u[2] * w[0] - u[0] * w[2];
      x[2] = u[0] * w[1] - u[1] * w[0];
      double ang = atan2(sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]),
                         u[0] * w[0] + u[1] * w[1] + u[2] * w[2]);
      double cot = cos(ang) / sin(ang); /* angle at i, opposite edge (j,k) */
      for (int r = 0; r < 3; r++) {
        Lp[3 * (size_t)j + r] += 0.5 * cot * (pj[r] - pk[r]);
        Lp[3 * (size_t)k + r] += 0.5 * cot * (pk[r] - pj[r]);
      }
    }
}

static void check_laplacian(lam_mesh *m, int flat) {
  size_t nf = (size_t)m->nf, nv = (size_t)m->nv;
  kf_geom *G = kf_geometry(LAM_DEVICE_CL, m, KF_EPS, KF_COT_MAX);
  for (size_t f = 0; f < nf; f++)
    assert_int_equal(G->o.flags[f], LAM_TRI_KEPT);
  double *J = malloc(sizeof(double) * 9 * nf), *Lp = malloc(sizeof(double) * 3 * nv);
  assert_int_equal(lam__k_jacobian(kf_ctx(LAM_DEVICE_CL), m->nv, m->V, m->nf, m->F, G->o.grad, J),
                   LAM_OK);
  int32_t *off, *vt;
  kf_incidence(m, &off, &vt);
  double *b = divergence(LAM_DEVICE_CL, m, off, vt, G->o.g, J);
  cot_laplacian(m, Lp);
  double h = lam_mesh_mean_edge(m);
  assert_true(fx_maxabs(b, Lp, 3 * nv) <= 1e-12 * h);
  if (flat) {
    /* interior vertices of the n x n grid: linear precision */
    int n = (int)lround(sqrt((double)nv));
    for (int y = 1; y < n - 1; y++)
      for (int x = 1; x < n - 1; x++)
        for (int r = 0; r < 3; r++)
          assert_true(fabs(b[3 * (size_t)(y * n + x) + r]) <= 1e-14);
  }
  free(b);
  free(J);
  free(Lp);
  free(off);
  free(vt);
  kf_geom_free(G);
}

static void test_laplacian(void **state) {
  (void)state;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_grid(NULL, &m, 25, 0.0), LAM_OK);
  check_laplacian(m, 1);
  lam_mesh_free(m);
  assert_int_equal(lam_mesh_grid(NULL, &m, 25, 0.3), LAM_OK);
  check_laplacian(m, 0);
  lam_mesh_free(m);
  assert_int_equal(lam_mesh_sphere(NULL, &m, 2, 1.0), LAM_OK);
  check_laplacian(m, 0);
  lam_mesh_free(m);
}

/* Vertices on no triangle (isolated, or only on dropped ones) get 0, and a
 * repeated run gives the same bits. */
static void test_isolated_and_repeat(void **state) {
  (void)state;
  lam_mesh *s = fx_slivers();
  /* append two isolated vertices */
  double *V = malloc(sizeof(double) * 3 * ((size_t)s->nv + 2));
  memcpy(V, s->V, sizeof(double) * 3 * (size_t)s->nv);
  for (int k = 0; k < 6; k++)
    V[3 * (size_t)s->nv + k] = 10 + k;
  lam_mesh *m = fx_from_arrays(s->nv + 2, V, s->nf, s->F);
  free(V);
  kf_geom *G = kf_geometry(LAM_DEVICE_CL, m, KF_EPS, KF_COT_MAX);
  int32_t *off, *vt;
  kf_incidence(m, &off, &vt);
  double *W = kf_rand_array(9 * (size_t)m->nf, 99);
  double *a = divergence(LAM_DEVICE_CL, m, off, vt, G->o.g, W);
  double *b = divergence(LAM_DEVICE_CL, m, off, vt, G->o.g, W);
  double *c = divergence(LAM_DEVICE_C, m, off, vt, G->o.g, W);
  assert_memory_equal(a, b, sizeof(double) * 3 * (size_t)m->nv);
  assert_true(fx_maxrel(a, c, 3 * (size_t)m->nv) <= 1e-12);
  for (int v = s->nv; v < m->nv; v++)
    for (int r = 0; r < 3; r++)
      assert_true(a[3 * v + r] == 0.0);
  free(a);
  free(b);
  free(c);
  free(W);
  free(off);
  free(vt);
  kf_geom_free(G);
  lam_mesh_free(m);
  lam_mesh_free(s);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_agreement),
      cmocka_unit_test(test_corner_sum_large),
      cmocka_unit_test(test_laplacian),
      cmocka_unit_test(test_isolated_and_repeat),
  };
  return cmocka_run_group_tests(tests, NULL, kf_ctx_teardown);
}
