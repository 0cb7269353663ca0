/* test_levels_util.c — see test_levels.h. */
#include "test_levels.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

double tl_urand(tl_rng *r) {
  uint64_t z = (r->s += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  z ^= z >> 31;
  return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

double tl_nrand(tl_rng *r) {
  double u = tl_urand(r), v = tl_urand(r);
  return sqrt(-2 * log(1 - u)) * cos(2 * TL_PI * v);
}

void tl_unit3(tl_rng *r, double u[3]) {
  double n;
  do {
    for (int k = 0; k < 3; k++) u[k] = tl_nrand(r);
    n = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
  } while (n < 1e-3);
  for (int k = 0; k < 3; k++) u[k] /= n;
}

void tl_quat_rot(double R[9], const double q[4]) {
  /* from the axis-angle form, not the polynomial the kernels use */
  double w = q[0], v[3] = {q[1], q[2], q[3]};
  double s = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  double th = 2 * atan2(s, w);
  double u[3] = {1, 0, 0};
  if (s > 0)
    for (int k = 0; k < 3; k++) u[k] = v[k] / s;
  tl_axis_angle(R, NULL, u, th);
}

void tl_axis_angle(double R[9], double q[4], const double u[3], double th) {
  /* Rodrigues: R = c I + s [u]x + (1 - c) u u^T */
  double c = cos(th), s = sin(th), C = 1 - c;
  double x = u[0], y = u[1], z = u[2];
  R[0] = c + x * x * C;     R[1] = x * y * C - z * s; R[2] = x * z * C + y * s;
  R[3] = y * x * C + z * s; R[4] = c + y * y * C;     R[5] = y * z * C - x * s;
  R[6] = z * x * C - y * s; R[7] = z * y * C + x * s; R[8] = c + z * z * C;
  if (q) {
    double h = th / 2, sg = cos(h) < 0 ? -1 : 1;
    q[0] = sg * cos(h);
    for (int k = 0; k < 3; k++) q[k + 1] = sg * sin(h) * u[k];
  }
}

void tl_rand_rot(tl_rng *r, double R[9], double q[4]) {
  double u[3];
  tl_unit3(r, u);
  /* angle density of the uniform (Haar) measure: (1 - cos t) / pi */
  double th;
  do th = TL_PI * tl_urand(r);
  while (tl_urand(r) * 2 > 1 - cos(th));
  tl_axis_angle(R, q, u, th);
}

void tl_svd_mat(tl_rng *r, double K[9], double s0, double s1, double s2) {
  double U[9], V[9], D[9] = {s0, 0, 0, 0, s1, 0, 0, 0, s2}, T[9];
  tl_rand_rot(r, U, NULL);
  tl_rand_rot(r, V, NULL);
  tl_mul(T, U, D);
  tl_mul_nt(K, T, V);
}

void tl_mul(double C[9], const double A[9], const double B[9]) {
  double T[9];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double s = 0;
      for (int k = 0; k < 3; k++) s += A[3 * i + k] * B[3 * k + j];
      T[3 * i + j] = s;
    }
  memcpy(C, T, sizeof T);
}

void tl_mul_tn(double C[9], const double A[9], const double B[9]) {
  double T[9];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double s = 0;
      for (int k = 0; k < 3; k++) s += A[3 * k + i] * B[3 * k + j];
      T[3 * i + j] = s;
    }
  memcpy(C, T, sizeof T);
}

void tl_mul_nt(double C[9], const double A[9], const double B[9]) {
  double T[9];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double s = 0;
      for (int k = 0; k < 3; k++) s += A[3 * i + k] * B[3 * j + k];
      T[3 * i + j] = s;
    }
  memcpy(C, T, sizeof T);
}

void tl_matvec(double y[3], const double A[9], const double x[3]) {
  double t[3];
  for (int i = 0; i < 3; i++) t[i] = A[3 * i] * x[0] + A[3 * i + 1] * x[1] + A[3 * i + 2] * x[2];
  memcpy(y, t, sizeof t);
}

void tl_matvec_t(double y[3], const double A[9], const double x[3]) {
  double t[3];
  for (int i = 0; i < 3; i++) t[i] = A[i] * x[0] + A[3 + i] * x[1] + A[6 + i] * x[2];
  memcpy(y, t, sizeof t);
}

double tl_det(const double A[9]) {
  return A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) +
         A[2] * (A[3] * A[7] - A[4] * A[6]);
}

double tl_maxabs9(const double A[9]) {
  double m = 0;
  for (int k = 0; k < 9; k++) m = fmax(m, fabs(A[k]));
  return m;
}

double tl_diff9(const double A[9], const double B[9]) {
  double m = 0;
  for (int k = 0; k < 9; k++) {
    double d = fabs(A[k] - B[k]);
    if (!(d <= m)) m = d; /* NaN wins */
  }
  return m;
}

void tl_ident(double A[9]) {
  for (int k = 0; k < 9; k++) A[k] = (k % 4 == 0);
}

int tl_finite(const double *a, size_t n) {
  for (size_t i = 0; i < n; i++)
    if (!isfinite(a[i])) return 0;
  return 1;
}

lam_ctx *tl_ctx(lam_device dev) {
  lam_ctx *ctx = fx_ctx(dev);
  if (dev == LAM_DEVICE_CL) {
    int st = lam_ctx_cl_init(ctx, NULL);
    if (st != LAM_OK) {
      const char *skip = getenv("LAMINA_SKIP_CL");
      if (skip && strcmp(skip, "1") == 0) {
        lam_ctx_free(ctx);
        return NULL;
      }
      fail_msg("OpenCL device unavailable (set LAMINA_SKIP_CL=1 to skip): %s",
               lam_errmsg(ctx));
    }
  }
  return ctx;
}

void tl_geom_make(tl_geom *g, const lam_mesh *m) {
  size_t n = (size_t)m->nf;
  g->nf = m->nf;
  g->area = malloc(sizeof(double) * n);
  g->normal = malloc(sizeof(double) * 3 * n);
  g->grad = malloc(sizeof(double) * 9 * n);
  g->frame = malloc(sizeof(double) * 9 * n);
  g->cot = malloc(sizeof(double) * 3 * n);
  g->g = malloc(sizeof(double) * 9 * n);
  g->flags = malloc(n ? n : 1);
  g->tg = malloc(sizeof(double) * 4 * (n ? n : 1));
  g->gt = malloc(sizeof(double) * 4 * (n ? n : 1));
  assert_true(g->area && g->normal && g->grad && g->frame && g->cot && g->g && g->flags && g->tg &&
              g->gt);
  lam__geom_out o = {g->area, g->normal, g->grad, g->frame, g->cot, g->g, g->flags};
  lam__ref_geometry(m->nv, m->V, m->nf, m->F, 1e-8, 57.28996163075943, &o, 1);
  lam__deform_tgrad(m->nf, g->grad, g->frame, g->tg, 1);
  lam__deform_tgrad(m->nf, g->g, g->frame, g->gt, 1);
}

void tl_geom_free(tl_geom *g) {
  free(g->area);
  free(g->normal);
  free(g->grad);
  free(g->frame);
  free(g->cot);
  free(g->g);
  free(g->flags);
  free(g->tg);
  free(g->gt);
}
