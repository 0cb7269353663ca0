/*
 * ref_geometry.c — plain-C twins of the geometry, Jacobian and divergence
 * kernels (DESIGN.md §2, §9). The OpenCL kernels must match these to 1e-12
 * relative; tests compare both.
 *
 * Per triangle T = (p0, p1, p2), with edge vectors e_c = p_{c+2} - p_{c+1}
 * (the edge opposite corner c, cyclic) and N = (p1 - p0) x (p2 - p0):
 *   2A = |N|, n = N / 2A,
 *   grad(phi_c) = n x e_c / 2A,
 *   w_c = cot at corner c = dot(p_{c+1} - p_c, p_{c+2} - p_c) / 2A,
 *   element matrix L~[c+1][c+2] = -w_c / 2, L~[a][a] = (w_{a+1} + w_{a+2}) / 2,
 *   g_c = sum_u L~[c][u] p_u = (w_{c+2} (p_c - p_{c+1}) + w_{c+1} (p_c - p_{c+2})) / 2,
 *   Q = [t, n x t, n], t = (p1 - p0) / |p1 - p0|.
 * Only edge vectors enter (never absolute positions), so a mesh far from the
 * origin loses nothing. The code is written with selects rather than early
 * returns, as the CL twins are.
 */
#include "kernels.h"

#include <math.h>

static inline void sub3(double r[3], const double a[3], const double b[3]) {
  r[0] = a[0] - b[0];
  r[1] = a[1] - b[1];
  r[2] = a[2] - b[2];
}
static inline double dot3(const double a[3], const double b[3]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static inline void cross3(double r[3], const double a[3], const double b[3]) {
  r[0] = a[1] * b[2] - a[2] * b[1];
  r[1] = a[2] * b[0] - a[0] * b[2];
  r[2] = a[0] * b[1] - a[1] * b[0];
}

static void geometry_one(const double *V, const int32_t *Ft, double eps,
                         double cot_max, const lam__geom_out *o, size_t f) {
  const double *p[3] = {V + 3 * (size_t)Ft[0], V + 3 * (size_t)Ft[1],
                        V + 3 * (size_t)Ft[2]};
  double e[3][3]; /* e[c] = p_{c+2} - p_{c+1}: edge opposite corner c */
  for (int c = 0; c < 3; c++) sub3(e[c], p[(c + 2) % 3], p[(c + 1) % 3]);

  /* N = (p1 - p0) x (p2 - p0) = e2 x (-e1) = e1 x e2 */
  double N[3];
  cross3(N, e[1], e[2]);
  double twoA = sqrt(dot3(N, N));
  double l0 = dot3(e[0], e[0]), l1 = dot3(e[1], e[1]), l2 = dot3(e[2], e[2]);
  double lmax = fmax(l0, fmax(l1, l2));
  /* a NaN or Inf area (overflowing coordinates) compares false: dropped */
  int kept = twoA > eps * lmax;
  double inv2A = kept ? 1.0 / twoA : 0.0;

  double n[3] = {N[0] * inv2A, N[1] * inv2A, N[2] * inv2A};
  o->area[f] = kept ? 0.5 * twoA : 0.0;
  o->normal[3 * f] = n[0];
  o->normal[3 * f + 1] = n[1];
  o->normal[3 * f + 2] = n[2];

  for (int c = 0; c < 3; c++) {
    double gr[3];
    cross3(gr, n, e[c]);
    for (int k = 0; k < 3; k++) o->grad[9 * f + 3 * c + k] = gr[k] * inv2A;
  }

  /* cot at corner c from the two edges leaving it: p_{c+1} - p_c = -e_{c+2},
   * p_{c+2} - p_c = e_{c+1}; |cross| = 2A at every corner */
  double w[3];
  int big = 0;
  for (int c = 0; c < 3; c++) {
    w[c] = -dot3(e[(c + 2) % 3], e[(c + 1) % 3]) * inv2A;
    big |= fabs(w[c]) > cot_max;
  }
  /* [0, C] (not [-C, C]) keeps the 3x3 element matrix PSD (DESIGN §2) */
  for (int c = 0; c < 3; c++) {
    double cl = fmin(fmax(w[c], 0.0), cot_max);
    w[c] = big ? cl : w[c];
    o->cot[3 * f + c] = w[c];
  }
  o->flags[f] = (uint8_t)(kept ? (LAM_TRI_KEPT | (big ? LAM_TRI_CLAMPED : 0u)) : 0u);

  /* g_c = ½(w_{c+2}(p_c - p_{c+1}) + w_{c+1}(p_c - p_{c+2}))
   *     = ½(-w_{c+2} e_{c+2} + w_{c+1} e_{c+1}) */
  for (int c = 0; c < 3; c++) {
    int c1 = (c + 1) % 3, c2 = (c + 2) % 3;
    for (int k = 0; k < 3; k++)
      o->g[9 * f + 3 * c + k] = 0.5 * (w[c1] * e[c1][k] - w[c2] * e[c2][k]);
  }

  /* frame Q = [t, n x t, n], row-major; identity when dropped */
  double l2s = sqrt(l2);
  double invl = kept ? 1.0 / l2s : 0.0;
  double t[3] = {e[2][0] * invl, e[2][1] * invl, e[2][2] * invl};
  double b[3];
  cross3(b, n, t);
  double *Q = o->frame + 9 * f;
  for (int r = 0; r < 3; r++) {
    Q[3 * r] = kept ? t[r] : (r == 0);
    Q[3 * r + 1] = kept ? b[r] : (r == 1);
    Q[3 * r + 2] = kept ? n[r] : (r == 2);
  }
}

void lam__ref_geometry(int32_t nv, const double *V, int32_t nf,
                       const int32_t *F, double eps, double cot_max,
                       const lam__geom_out *out, int threads) {
  (void)nv;
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++)
    geometry_one(V, F + 3 * (size_t)f, eps, cot_max, out, (size_t)f);
}

void lam__ref_jacobian(int32_t nv, const double *Y, int32_t nf,
                       const int32_t *F, const double *grad, double *J,
                       int threads) {
  (void)nv;
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    const int32_t *t = F + 3 * (size_t)f;
    const double *y0 = Y + 3 * (size_t)t[0];
    const double *y1 = Y + 3 * (size_t)t[1];
    const double *y2 = Y + 3 * (size_t)t[2];
    const double *g = grad + 9 * (size_t)f;
    double *Jt = J + 9 * (size_t)f;
    /* relative to y0: the grad(phi_0) term drops out since grads sum to 0 */
    for (int r = 0; r < 3; r++) {
      double d1 = y1[r] - y0[r], d2 = y2[r] - y0[r];
      for (int k = 0; k < 3; k++) Jt[3 * r + k] = d1 * g[3 + k] + d2 * g[6 + k];
    }
  }
}

void lam__ref_divergence(int32_t nv, int32_t nf, const int32_t *vt_off,
                         const int32_t *vt, const double *g, const double *W,
                         double *b, int threads) {
  (void)nf;
  /* gather per vertex in vt order: deterministic, no atomics */
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t v = 0; v < nv; v++) {
    double s[3] = {0, 0, 0};
    for (int32_t i = vt_off[v]; i < vt_off[v + 1]; i++) {
      size_t e = (size_t)vt[i], f = e / 3, c = e % 3;
      const double *Wf = W + 9 * f;
      const double *gc = g + 9 * f + 3 * c;
      for (int r = 0; r < 3; r++)
        s[r] += Wf[3 * r] * gc[0] + Wf[3 * r + 1] * gc[1] + Wf[3 * r + 2] * gc[2];
    }
    b[3 * (size_t)v] = s[0];
    b[3 * (size_t)v + 1] = s[1];
    b[3 * (size_t)v + 2] = s[2];
  }
}

void lam__ref_corner_sum(int32_t nv, const int32_t *vt_off, const int32_t *vt,
                         const double *B, double *b, int threads) {
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t v = 0; v < nv; v++) {
    double s[3] = {0, 0, 0};
    for (int32_t i = vt_off[v]; i < vt_off[v + 1]; i++) {
      const double *t = B + 3 * (size_t)vt[i];
      for (int r = 0; r < 3; r++) s[r] += t[r];
    }
    for (int r = 0; r < 3; r++) b[3 * (size_t)v + r] = s[r];
  }
}
