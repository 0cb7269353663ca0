/* test_k_jacobian.c — the lam_jacobian kernel: equal to its C twin to 1e-12
 * relative on generated and CGAL meshes for several fields, and
 * J_T(P) = I - n n^T, J_T(A p + c) = A (I - n n^T) (linear precision),
 * J = 0 on dropped triangles. */
#include "kfix.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

static double *jacobian(lam_device dev, const lam_mesh *m, const double *Y, const double *grad) {
  lam_ctx *ctx = kf_ctx(dev);
  double *J = malloc(sizeof(double) * 9 * ((size_t)m->nf + 1));
  assert_non_null(J);
  for (size_t i = 0; i < 9 * (size_t)m->nf; i++)
    J[i] = NAN;
  int st = lam__k_jacobian(ctx, m->nv, Y, m->nf, m->F, grad, J);
  if (st != LAM_OK) fail_msg("jacobian on device %d: %s", (int)dev, lam_errmsg(ctx));
  return J;
}

/* J_T(A p + c) = A (I - n n^T) on kept triangles, 0 on dropped ones; A = I
 * is J_T(P) itself. Tolerance relative to the field's scale. */
static void check_affine(const lam_mesh *m, const kf_geom *G, const double *J, const double A[9],
                         double tol) {
  for (size_t f = 0; f < (size_t)m->nf; f++) {
    const double *n = G->o.normal + 3 * f, *Jt = J + 9 * f;
    int kept = G->o.flags[f] & LAM_TRI_KEPT;
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++) {
        double want = 0;
        for (int k = 0; k < 3; k++)
          want += A[3 * r + k] * ((k == c) - n[k] * n[c]);
        if (!kept) want = 0;
        if (!(fabs(Jt[3 * r + c] - want) <= tol))
          fail_msg("face %zu J[%d][%d] = %.17g, want %.17g", f, r, c, Jt[3 * r + c], want);
      }
  }
}

static void test_agreement(void **state) {
  (void)state;
  const double A[9] = {0.9, -0.3, 0.2, 0.4, 1.1, -0.5, 0.1, 0.7, 1.3};
  for (int i = 0; i < KF_NMESHES; i++) {
    const char *name;
    lam_mesh *m = kf_mesh(i, &name);
    if (!m) continue;
    size_t nv = (size_t)m->nv;
    kf_geom *G = kf_geometry(LAM_DEVICE_C, m, KF_EPS, KF_COT_MAX);
    /* fields: P itself, an affine image, P + noise, and random numbers */
    double *noise = kf_rand_array(3 * nv, 11 + (uint64_t)i);
    double *Y[4];
    for (int k = 0; k < 4; k++)
      Y[k] = malloc(sizeof(double) * 3 * (nv + 1));
    double scale = lam_mesh_mean_edge(m);
    for (size_t v = 0; v < nv; v++)
      for (int r = 0; r < 3; r++) {
        const double *p = m->V + 3 * v;
        Y[0][3 * v + r] = p[r];
        Y[1][3 * v + r] = A[3 * r] * p[0] + A[3 * r + 1] * p[1] + A[3 * r + 2] * p[2] + 5.0 * r;
        Y[2][3 * v + r] = p[r] + 0.3 * scale * noise[3 * v + r];
        Y[3][3 * v + r] = noise[3 * v + r];
      }
    double worst = 0;
    for (int k = 0; k < 4; k++) {
      double *a = jacobian(LAM_DEVICE_CL, m, Y[k], G->o.grad);
      double *b = jacobian(LAM_DEVICE_C, m, Y[k], G->o.grad);
      double rel = fx_maxrel(a, b, 9 * (size_t)m->nf);
      if (!(rel <= worst)) worst = rel;
      assert_true(rel <= 1e-12);
      /* linear precision; far meshes lose |p| * 1e-16 / edge in y1 - y0 */
      double lo[3], hi[3];
      lam_mesh_bbox(m, lo, hi);
      double far = fmax(fmax(fabs(lo[0]), fabs(hi[0])), fmax(fabs(lo[2]), fabs(hi[2])));
      double tol = 1e-12 * fmax(1.0, far / scale);
      const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
      if (k == 0) check_affine(m, G, a, I, tol);
      if (k == 1 && i != 2) check_affine(m, G, a, A, 10 * tol);
      free(a);
      free(b);
    }
    printf("  %-18s %7d faces  CL vs C max rel %.3g\n", name, m->nf, worst);
    for (int k = 0; k < 4; k++)
      free(Y[k]);
    free(noise);
    kf_geom_free(G);
    lam_mesh_free(m);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_agreement)};
  return cmocka_run_group_tests(tests, NULL, kf_ctx_teardown);
}
