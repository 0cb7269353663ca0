/* test_k_geometry.c — the lam_geometry kernel: equal to its C twin to 1e-12
 * relative (in fact to rounding) on generated and CGAL meshes, and the
 * properties of kernels.h on its own output: unit normals, gradients that sum
 * to zero and interpolate, orthonormal right-handed frames, g = A grad where
 * not clamped and g = L~ p where clamped, dropped triangles zeroed,
 * translation invariance far from the origin. */
#include "kfix.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static double v3dot(const double *a, const double *b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* Every property of one geometry output on mesh m; counts kept/clamped. */
static void check_props(const lam_mesh *m, const kf_geom *G, double cot_max, int *nkept,
                        int *nclamped) {
  const lam__geom_out *o = &G->o;
  *nkept = *nclamped = 0;
  for (size_t f = 0; f < (size_t)m->nf; f++) {
    const double *p[3];
    for (int c = 0; c < 3; c++)
      p[c] = m->V + 3 * (size_t)m->F[3 * f + c];
    const double *n = o->normal + 3 * f, *gr = o->grad + 9 * f, *Q = o->frame + 9 * f;
    const double *w = o->cot + 3 * f, *g = o->g + 9 * f;
    uint8_t fl = o->flags[f];
    assert_true((fl & ~(LAM_TRI_KEPT | LAM_TRI_CLAMPED)) == 0);
    if (!(fl & LAM_TRI_KEPT)) {
      assert_true(fl == 0);
      assert_true(o->area[f] == 0);
      for (int k = 0; k < 3; k++)
        assert_true(n[k] == 0 && w[k] == 0);
      for (int k = 0; k < 9; k++) {
        assert_true(gr[k] == 0 && g[k] == 0);
        assert_true(Q[k] == (k % 4 == 0 ? 1.0 : 0.0));
      }
      continue;
    }
    (*nkept)++;
    assert_true(o->area[f] > 0);
    assert_true(fabs(v3dot(n, n) - 1) < 1e-14);
    /* edges relative to corner 0: translation-free */
    double e[3][3], emax = 0, gmax = 0;
    for (int c = 0; c < 3; c++)
      for (int k = 0; k < 3; k++) {
        e[c][k] = p[c][k] - p[0][k];
        if (fabs(e[c][k]) > emax) emax = fabs(e[c][k]);
      }
    for (int k = 0; k < 9; k++)
      if (fabs(gr[k]) > gmax) gmax = fabs(gr[k]);
    /* rounding grows with the triangle's condition (needles: ~1e9) */
    double kappa = 4 * emax * emax / (2 * o->area[f]);
    double tol = 1e-14 * kappa;
    assert_true(fabs(v3dot(n, e[1])) <= tol * emax && fabs(v3dot(n, e[2])) <= tol * emax);
    /* gradients: sum 0; phi_c interpolates (grad phi_c . (p_u - p_c) = -1 or 0) */
    for (int k = 0; k < 3; k++)
      assert_true(fabs(gr[k] + gr[3 + k] + gr[6 + k]) <= tol * gmax);
    for (int c = 0; c < 3; c++)
      for (int u = 0; u < 3; u++) {
        double d[3] = {e[u][0] - e[c][0], e[u][1] - e[c][1], e[u][2] - e[c][2]};
        double want = u == c ? 0 : -1;
        assert_true(fabs(v3dot(gr + 3 * c, d) - want) <= 10 * tol);
      }
    /* frame: orthonormal, det +1, third column n, first along p1 - p0 */
    for (int a = 0; a < 3; a++)
      for (int b = 0; b < 3; b++) {
        double s = Q[a] * Q[b] + Q[3 + a] * Q[3 + b] + Q[6 + a] * Q[6 + b];
        assert_true(fabs(s - (a == b)) < 1e-14);
      }
    double det = Q[0] * (Q[4] * Q[8] - Q[5] * Q[7]) - Q[1] * (Q[3] * Q[8] - Q[5] * Q[6]) +
                 Q[2] * (Q[3] * Q[7] - Q[4] * Q[6]);
    assert_true(fabs(det - 1) < 1e-14);
    for (int r = 0; r < 3; r++)
      assert_true(Q[3 * r + 2] == n[r]);
    double l1 = sqrt(v3dot(e[1], e[1]));
    for (int r = 0; r < 3; r++)
      assert_true(fabs(Q[3 * r] - e[1][r] / l1) < 1e-14);
    /* element matrix from the cotangents: L~[a][b] = -w_c/2 on the edge
     * opposite c, rows summing to zero; g_c = sum_u L~[c][u] p_u */
    double Lt[3][3] = {{0}};
    for (int c = 0; c < 3; c++) {
      int a = (c + 1) % 3, b = (c + 2) % 3;
      Lt[a][b] = Lt[b][a] = -w[c] / 2;
    }
    for (int a = 0; a < 3; a++)
      Lt[a][a] = -(Lt[a][(a + 1) % 3] + Lt[a][(a + 2) % 3]);
    double wmax = fmax(fabs(w[0]), fmax(fabs(w[1]), fabs(w[2])));
    for (int c = 0; c < 3; c++)
      for (int k = 0; k < 3; k++) {
        double s = Lt[c][0] * e[0][k] + Lt[c][1] * e[1][k] + Lt[c][2] * e[2][k];
        assert_true(fabs(g[3 * c + k] - s) <= 1e-13 * wmax * emax);
      }
    if (fl & LAM_TRI_CLAMPED) {
      (*nclamped)++;
      for (int c = 0; c < 3; c++)
        assert_true(w[c] >= 0 && w[c] <= cot_max);
      /* [0, C] clamping keeps the element matrix PSD. L~ 1 = 0, so x^T L~ x
       * = y^T L~ y with y = x - x2 1: PSD iff the leading 2x2 block is. */
      double tolw = 1e-12 * wmax * wmax;
      assert_true(Lt[0][0] >= -1e-12 * wmax && Lt[1][1] >= -1e-12 * wmax);
      assert_true(Lt[0][0] * Lt[1][1] - Lt[0][1] * Lt[0][1] >= -tolw);
    } else {
      for (int c = 0; c < 3; c++)
        assert_true(fabs(w[c]) <= cot_max);
      /* not clamped: g_c = A grad(phi_c) */
      for (int k = 0; k < 9; k++)
        assert_true(fabs(g[k] - o->area[f] * gr[k]) <= 10 * tol * o->area[f] * gmax);
    }
  }
}

static void test_agreement(void **state) {
  (void)state;
  for (int i = 0; i < KF_NMESHES; i++) {
    const char *name;
    lam_mesh *m = kf_mesh(i, &name);
    if (!m) continue;
    kf_geom *a = kf_geometry(LAM_DEVICE_CL, m, KF_EPS, KF_COT_MAX);
    kf_geom *b = kf_geometry(LAM_DEVICE_C, m, KF_EPS, KF_COT_MAX);
    double rel = kf_geom_maxrel(a, b);
    int nk, nc;
    check_props(m, a, KF_COT_MAX, &nk, &nc);
    printf("  %-18s %7d faces  kept %7d  clamped %4d  CL vs C max rel %.3g\n", name, m->nf, nk, nc,
           rel);
    assert_true(rel <= 1e-12);
    kf_geom_free(a);
    kf_geom_free(b);
    lam_mesh_free(m);
  }
}

/* slivers: (1,4,4) repeats an index; (0,1,4) and (1,5,4) have 2A = 1e-9 on
 * unit edges: dropped at eps 1e-8, kept and clamped (their angles near 0
 * and 180 degrees) at eps 1e-12. */
static void test_slivers(void **state) {
  (void)state;
  lam_mesh *s = fx_slivers();
  /* each face's corners rotated by r: every corner slot meets the tiny and
   * the obtuse angles */
  for (int r = 0; r < 3; r++) {
    lam_mesh *m = fx_from_arrays(s->nv, s->V, s->nf, s->F);
    for (size_t i = 0; i < 3 * (size_t)s->nf; i++)
      m->F[i] = s->F[i - i % 3 + (i % 3 + r) % 3];
    const double eps[2] = {1e-8, 1e-12};
    for (int k = 0; k < 2; k++) {
      kf_geom *a = kf_geometry(LAM_DEVICE_CL, m, eps[k], KF_COT_MAX);
      kf_geom *b = kf_geometry(LAM_DEVICE_C, m, eps[k], KF_COT_MAX);
      assert_true(kf_geom_maxrel(a, b) <= 1e-12);
      int nk, nc;
      check_props(m, a, KF_COT_MAX, &nk, &nc);
      assert_int_equal(a->o.flags[7], 0);
      uint8_t thin = k == 0 ? 0 : (LAM_TRI_KEPT | LAM_TRI_CLAMPED);
      assert_int_equal(a->o.flags[0], thin);
      assert_int_equal(a->o.flags[3], thin);
      assert_int_equal(nk, k == 0 ? 5 : 7);
      assert_int_equal(nc, k == 0 ? 0 : 2);
      kf_geom_free(a);
      kf_geom_free(b);
    }
    /* a tighter cot_max clamps the 45-degree triangles too (cot 1 > 0.5) */
    kf_geom *a = kf_geometry(LAM_DEVICE_CL, m, 1e-8, 0.5);
    kf_geom *b = kf_geometry(LAM_DEVICE_C, m, 1e-8, 0.5);
    assert_true(kf_geom_maxrel(a, b) <= 1e-12);
    int nk, nc;
    check_props(m, a, 0.5, &nk, &nc);
    assert_int_equal(nc, nk);
    kf_geom_free(a);
    kf_geom_free(b);
    lam_mesh_free(m);
  }
  lam_mesh_free(s);
}

/* The inscribed icosphere: total area just under 4 pi, every face kept. */
static void test_sphere_area(void **state) {
  (void)state;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_sphere(NULL, &m, 4, 2.0), LAM_OK);
  kf_geom *a = kf_geometry(LAM_DEVICE_CL, m, KF_EPS, KF_COT_MAX);
  double s = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    s += a->o.area[f];
    assert_int_equal(a->o.flags[f], LAM_TRI_KEPT);
    /* outward normals: n . centroid > 0 */
    double c = 0;
    for (int k = 0; k < 3; k++)
      c += a->o.normal[3 * f + k] * (m->V[3 * m->F[3 * f] + k] + m->V[3 * m->F[3 * f + 1] + k] +
                                     m->V[3 * m->F[3 * f + 2] + k]);
    assert_true(c > 0);
  }
  double exact = 16 * 3.14159265358979323846; /* 4 pi r^2 */
  assert_true(s < exact && s > 0.995 * exact);
  kf_geom_free(a);
  lam_mesh_free(m);
}

/* Far from the origin only edge vectors enter: the translated mesh has the
 * geometry of the original up to the rounding of its coordinates (~1e-9
 * relative here; absolute-coordinate cross products would lose ~1e-2). */
static void test_far_from_origin(void **state) {
  (void)state;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(NULL, &m, 3, 0.2), LAM_OK);
  lam_mesh *far = kf_translated(m, KF_FAR_X, KF_FAR_Y, KF_FAR_Z);
  kf_geom *a = kf_geometry(LAM_DEVICE_CL, m, KF_EPS, KF_COT_MAX);
  kf_geom *b = kf_geometry(LAM_DEVICE_CL, far, KF_EPS, KF_COT_MAX);
  size_t n = (size_t)m->nf;
  double amax = 0;
  for (size_t f = 0; f < n; f++)
    amax = fmax(amax, a->o.area[f]);
  assert_true(fx_maxabs(a->o.area, b->o.area, n) <= 1e-6 * amax);
  assert_true(fx_maxrel(a->o.normal, b->o.normal, 3 * n) <= 1e-6);
  assert_true(fx_maxrel(a->o.frame, b->o.frame, 9 * n) <= 1e-6);
  assert_true(fx_maxrel(a->o.grad, b->o.grad, 9 * n) <= 1e-6);
  assert_true(fx_maxrel(a->o.cot, b->o.cot, 3 * n) <= 1e-6);
  assert_memory_equal(a->o.flags, b->o.flags, n);
  kf_geom_free(a);
  kf_geom_free(b);
  lam_mesh_free(far);
  lam_mesh_free(m);
}

/* Launches are repeatable bit for bit and independent of the thread count
 * of the C twin. */
static void test_deterministic(void **state) {
  (void)state;
  lam_mesh *m = kf_mesh(1, NULL);
  kf_geom *a = kf_geometry(LAM_DEVICE_CL, m, KF_EPS, KF_COT_MAX);
  kf_geom *b = kf_geometry(LAM_DEVICE_CL, m, KF_EPS, KF_COT_MAX);
  assert_true(kf_geom_maxrel(a, b) == 0.0);
  lam__ref_geometry(m->nv, m->V, m->nf, m->F, KF_EPS, KF_COT_MAX, &b->o, 1);
  assert_true(kf_geom_maxrel(a, b) <= 1e-12);
  kf_geom_free(a);
  kf_geom_free(b);
  lam_mesh_free(m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_agreement),     cmocka_unit_test(test_slivers),
      cmocka_unit_test(test_sphere_area),   cmocka_unit_test(test_far_from_origin),
      cmocka_unit_test(test_deterministic),
  };
  return cmocka_run_group_tests(tests, NULL, kf_ctx_teardown);
}
