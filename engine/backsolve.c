/*
 * backsolve.c — forward and backward substitution over a CHOLMOD factor for
 * the three coordinate columns at once.
 *
 * cholmod_l_solve works column-major (n by 3): a simplicial solve walks the
 * factor once per column, and a supernodal one calls dtrsm / dgemm per
 * supernode with 3 columns, where the BLAS call overhead outweighs the
 * arithmetic (most supernodes of a mesh Laplacian are a few columns wide).
 * Here the right-hand sides are interleaved (row k is Y[3k..3k+2]): each
 * factor entry is loaded once and used for all three columns, so the solve
 * streams the factor twice (forward, backward) and touches Y in rows.
 *
 * Layouts (cholmod_core.h, SuiteSparse 5.12):
 * - simplicial: column j is i/x[p[j] .. p[j]+nz[j]), row indices ascending,
 *   the first entry is the diagonal: D_jj for LDL' (unit L), L_jj for LL'.
 *   Columns need not be in order in memory (is_monotonic); p[j] finds them.
 * - supernodal (always LL'): supernode s holds columns super[s] ..
 *   super[s+1]-1; its row indices are s[pi[s] .. pi[s+1]) (nsrow of them, the
 *   first nscol being the columns themselves) and its values a column-major
 *   nsrow by nscol block at x[px[s]], lower triangular on top (only the lower
 *   triangle of that square is read).
 */
#include "backsolve.h"

#include <string.h>

int lam__backsolve3_handles(const cholmod_factor *L) {
  if (!L || L->xtype != CHOLMOD_REAL || L->dtype != CHOLMOD_DOUBLE || L->itype != CHOLMOD_LONG)
    return 0;
  if (L->is_super) return L->is_ll && L->super && L->pi && L->px && L->s && L->x;
  return L->p && L->i && L->x && L->nz;
}

size_t lam__backsolve3_work(const cholmod_factor *L) {
  if (!L->is_super) return 0;
  const SuiteSparse_long *pi = L->pi;
  size_t m = 0;
  for (size_t s = 0; s < L->nsuper; s++)
    if ((size_t)(pi[s + 1] - pi[s]) > m) m = (size_t)(pi[s + 1] - pi[s]);
  return 3 * m;
}

/* ---- simplicial ------------------------------------------------------------- */

static void simplicial(const cholmod_factor *L, double *restrict Y) {
  const SuiteSparse_long *Lp = L->p, *Li = L->i, *Lnz = L->nz;
  const double *Lx = L->x;
  int64_t n = (int64_t)L->n;
  int ll = L->is_ll;
  /* forward: L z = b, column by column (z_j is final when j is reached);
   * LDL' then scales by D^{-1} */
  for (int64_t j = 0; j < n; j++) {
    int64_t p = Lp[j], pe = p + Lnz[j];
    double d = Lx[p];
    double y0 = Y[3 * j], y1 = Y[3 * j + 1], y2 = Y[3 * j + 2];
    if (ll) y0 /= d, y1 /= d, y2 /= d;
    for (int64_t q = p + 1; q < pe; q++) {
      double *yi = Y + 3 * Li[q], l = Lx[q];
      yi[0] -= l * y0;
      yi[1] -= l * y1;
      yi[2] -= l * y2;
    }
    if (!ll) y0 /= d, y1 /= d, y2 /= d;
    Y[3 * j] = y0, Y[3 * j + 1] = y1, Y[3 * j + 2] = y2;
  }
  /* backward: L' x = w, the rows below j are final when j is reached */
  for (int64_t j = n - 1; j >= 0; j--) {
    int64_t p = Lp[j], pe = p + Lnz[j];
    double s0 = 0, s1 = 0, s2 = 0;
    for (int64_t q = p + 1; q < pe; q++) {
      const double *xi = Y + 3 * Li[q];
      double l = Lx[q];
      s0 += l * xi[0];
      s1 += l * xi[1];
      s2 += l * xi[2];
    }
    double *yj = Y + 3 * j;
    yj[0] -= s0, yj[1] -= s1, yj[2] -= s2;
    if (ll) {
      double d = Lx[p];
      yj[0] /= d, yj[1] /= d, yj[2] /= d;
    }
  }
}

/* ---- supernodal ------------------------------------------------------------- */

/* Forward step on one supernode: the nsrow rows of the supernode are
 * gathered into buf (its own columns from Y, the rows below as 0), the
 * dense lower-trapezoidal block is applied column by column (stride-1 reads
 * of L), then the supernode's columns go back to Y and the rows below
 * receive their update. */
static void super_forward(const double *restrict Lx, const SuiteSparse_long *restrict Ls,
                          int64_t k1, int64_t nscol, int64_t nsrow, double *restrict Y,
                          double *restrict buf) {
  memcpy(buf, Y + 3 * k1, sizeof(double) * 3 * (size_t)nscol);
  memset(buf + 3 * nscol, 0, sizeof(double) * 3 * (size_t)(nsrow - nscol));
  for (int64_t jj = 0; jj < nscol; jj++) {
    const double *l = Lx + jj * nsrow;
    double d = l[jj];
    double y0 = buf[3 * jj] / d, y1 = buf[3 * jj + 1] / d, y2 = buf[3 * jj + 2] / d;
    buf[3 * jj] = y0, buf[3 * jj + 1] = y1, buf[3 * jj + 2] = y2;
    for (int64_t ii = jj + 1; ii < nsrow; ii++) {
      buf[3 * ii] -= l[ii] * y0;
      buf[3 * ii + 1] -= l[ii] * y1;
      buf[3 * ii + 2] -= l[ii] * y2;
    }
  }
  memcpy(Y + 3 * k1, buf, sizeof(double) * 3 * (size_t)nscol);
  for (int64_t ii = nscol; ii < nsrow; ii++) {
    double *yi = Y + 3 * Ls[ii];
    yi[0] += buf[3 * ii];
    yi[1] += buf[3 * ii + 1];
    yi[2] += buf[3 * ii + 2];
  }
}

/* Backward step on one supernode: the rows below (final) are gathered into
 * buf after the supernode's own columns, then each column, last first, is a
 * dot product of L's column with buf. */
static void super_backward(const double *restrict Lx, const SuiteSparse_long *restrict Ls,
                           int64_t k1, int64_t nscol, int64_t nsrow, double *restrict Y,
                           double *restrict buf) {
  memcpy(buf, Y + 3 * k1, sizeof(double) * 3 * (size_t)nscol);
  for (int64_t ii = nscol; ii < nsrow; ii++) {
    const double *yi = Y + 3 * Ls[ii];
    buf[3 * ii] = yi[0], buf[3 * ii + 1] = yi[1], buf[3 * ii + 2] = yi[2];
  }
  for (int64_t jj = nscol - 1; jj >= 0; jj--) {
    const double *l = Lx + jj * nsrow;
    double s0 = buf[3 * jj], s1 = buf[3 * jj + 1], s2 = buf[3 * jj + 2];
    for (int64_t ii = jj + 1; ii < nsrow; ii++) {
      s0 -= l[ii] * buf[3 * ii];
      s1 -= l[ii] * buf[3 * ii + 1];
      s2 -= l[ii] * buf[3 * ii + 2];
    }
    double d = l[jj];
    buf[3 * jj] = s0 / d, buf[3 * jj + 1] = s1 / d, buf[3 * jj + 2] = s2 / d;
  }
  memcpy(Y + 3 * k1, buf, sizeof(double) * 3 * (size_t)nscol);
}

static void supernodal(const cholmod_factor *L, double *restrict Y, double *restrict buf) {
  const SuiteSparse_long *super = L->super, *pi = L->pi, *px = L->px, *Ls = L->s;
  const double *Lx = L->x;
  int64_t ns = (int64_t)L->nsuper;
  for (int64_t s = 0; s < ns; s++)
    super_forward(Lx + px[s], Ls + pi[s], super[s], super[s + 1] - super[s], pi[s + 1] - pi[s],
                  Y, buf);
  for (int64_t s = ns - 1; s >= 0; s--)
    super_backward(Lx + px[s], Ls + pi[s], super[s], super[s + 1] - super[s], pi[s + 1] - pi[s],
                   Y, buf);
}

void lam__backsolve3(const cholmod_factor *L, double *Y, double *work) {
  if (L->is_super) supernodal(L, Y, work);
  else simplicial(L, Y);
}
