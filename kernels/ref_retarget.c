/*
 * ref_retarget.c — plain-C twin of the re-targeting kernel retarget.cl
 * (W_dst = W J+, kernels/retarget.h). Same formulas in the same order as the
 * kernel (and as lam__ref_jacobian for J+), selects instead of branches.
 */
#include "retarget.h"

void lam__ref_pullback(const lam__pullback_in *in, double *Wd, int threads) {
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < in->nf; f++) {
    const int32_t *t = in->F + 3 * (size_t)f;
    const double *p0 = in->P + 3 * (size_t)t[0];
    const double *p1 = in->P + 3 * (size_t)t[1];
    const double *p2 = in->P + 3 * (size_t)t[2];
    const double *g = in->gt + 9 * (size_t)f, *W = in->W + 9 * (size_t)f;
    const double *n = in->nt + 3 * (size_t)f, *m = in->ns + 3 * (size_t)f;
    double Jp[9], Wp[9], T[9];
    for (int r = 0; r < 3; r++) {
      double d1 = p1[r] - p0[r], d2 = p2[r] - p0[r];
      for (int k = 0; k < 3; k++) Jp[3 * r + k] = g[3 + k] * d1 + g[6 + k] * d2;
    }
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++)
        Wp[3 * r + c] = W[3 * r] * Jp[c] + W[3 * r + 1] * Jp[3 + c] + W[3 * r + 2] * Jp[6 + c];
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++) T[3 * r + c] = r == c ? 1.0 - n[r] * n[c] : -(n[r] * n[c]);
    int skept = m[0] * m[0] + m[1] * m[1] + m[2] * m[2] > 0.5;
    int tkept = n[0] * n[0] + n[1] * n[1] + n[2] * n[2] > 0.5;
    double *o = Wd + 9 * (size_t)f;
    for (int k = 0; k < 9; k++) o[k] = tkept ? (skept ? Wp[k] : T[k]) : 0.0;
  }
}
