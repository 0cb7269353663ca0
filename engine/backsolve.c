/*
 * backsolve.c — forward and backward substitution over a CHOLMOD factor for
 * the three coordinate columns at once, on one or several threads.
 *
 * cholmod_l_solve works column-major (n by 3): a simplicial solve walks the
 * factor once per column, and a supernodal one calls dtrsm / dgemm per
 * supernode with 3 columns, where the BLAS call overhead outweighs the
 * arithmetic (most supernodes of a mesh Laplacian are a few columns wide),
 * and it runs on one thread. Here the right-hand sides are interleaved (row
 * k is Y[3k..3k+2]): each factor entry is loaded once and used for all three
 * columns, so the solve streams the factor twice (forward, backward).
 *
 * Threads: disjoint subtrees of the elimination tree are independent. The
 * plan cuts the tree into subtrees of at most 1/(4T) of the factor's entries
 * each (the nodes above them form the "top"), packs them onto T bins
 * (longest first), and runs the bins in parallel; the top runs on one
 * thread. Forward, a subtree's updates to top rows go to its bin's own
 * accumulator, summed in bin order afterwards (so the result depends on T,
 * not on the run); backward, the top goes first and the subtrees only read
 * it. CHOLMOD postorders the tree (common->postorder), so each subtree is a
 * contiguous range of nodes; the plan checks that and otherwise runs on one
 * thread.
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

#include <omp.h>
#include <stdlib.h>
#include <string.h>

/* Below this many factor entries the solve runs on one thread (fork/join and
 * the accumulators cost more than they save; fandisk has 0.2 M). */
#define LAM__BS_PAR_MIN 400000

typedef struct { int64_t lo, hi; } lam__range; /* nodes lo..hi, hi the root */

struct lam__bsplan {
  int T;                /* bins (1: sequential) */
  int64_t nnode;
  int64_t *bin_start;   /* ranges of bin b: rng[bin_start[b] .. bin_start[b+1]) */
  lam__range *rng;
  int64_t ntop, *top;   /* top nodes, ascending */
  int64_t ntoprow, *toprow; /* rows of the top nodes, and their index */
  int32_t *topmap;      /* row -> index in toprow (top rows only) */
  double *acc;          /* T x 3 ntoprow forward accumulators */
  double *buf;          /* T x 3 maxrow supernode buffers */
  size_t bufn;
};

int lam__backsolve3_handles(const cholmod_factor *L) {
  if (!L || L->xtype != CHOLMOD_REAL || L->dtype != CHOLMOD_DOUBLE || L->itype != CHOLMOD_LONG)
    return 0;
  if (L->is_super) return L->is_ll && L->super && L->pi && L->px && L->s && L->x;
  return L->p && L->i && L->x && L->nz;
}

/* ---- one node, forward and backward ------------------------------------------
 * Rows >= hi are outside the running subtree: their updates go to acc. */

static inline void add_row(double *restrict Y, double *restrict acc, const int32_t *topmap,
                           int64_t row, int64_t hi, double a0, double a1, double a2) {
  double *y = row < hi ? Y + 3 * row : acc + 3 * (int64_t)topmap[row];
  y[0] += a0, y[1] += a1, y[2] += a2;
}

static void simp_forward(const cholmod_factor *L, int64_t j, double *restrict Y, int64_t hi,
                         double *restrict acc, const int32_t *topmap) {
  const SuiteSparse_long *Lp = L->p, *Li = L->i, *Lnz = L->nz;
  const double *Lx = L->x;
  int64_t p = Lp[j], pe = p + Lnz[j];
  double d = Lx[p];
  double y0 = Y[3 * j], y1 = Y[3 * j + 1], y2 = Y[3 * j + 2];
  if (L->is_ll) y0 /= d, y1 /= d, y2 /= d;
  for (int64_t q = p + 1; q < pe; q++) {
    double l = -Lx[q];
    add_row(Y, acc, topmap, Li[q], hi, l * y0, l * y1, l * y2);
  }
  if (!L->is_ll) y0 /= d, y1 /= d, y2 /= d;
  Y[3 * j] = y0, Y[3 * j + 1] = y1, Y[3 * j + 2] = y2;
}

static void simp_backward(const cholmod_factor *L, int64_t j, double *restrict Y) {
  const SuiteSparse_long *Lp = L->p, *Li = L->i, *Lnz = L->nz;
  const double *Lx = L->x;
  int64_t p = Lp[j], pe = p + Lnz[j];
  double s0 = 0, s1 = 0, s2 = 0;
  for (int64_t q = p + 1; q < pe; q++) {
    const double *xi = Y + 3 * Li[q];
    double l = Lx[q];
    s0 += l * xi[0], s1 += l * xi[1], s2 += l * xi[2];
  }
  double *yj = Y + 3 * j;
  yj[0] -= s0, yj[1] -= s1, yj[2] -= s2;
  if (L->is_ll) {
    double d = Lx[p];
    yj[0] /= d, yj[1] /= d, yj[2] /= d;
  }
}

/* The supernode's rows are gathered into buf as three separate columns
 * (b0 | b1 | b2, each bufn/3 long) so that the loops over a column of L
 * vectorize. */

/* Supernode s forward: its nsrow rows are gathered (its own columns from Y,
 * the rows below as 0), the dense lower-trapezoidal block is applied column
 * by column (stride-1 reads of L), then the columns go back to Y and the
 * rows below receive their update. */
static void super_forward(const cholmod_factor *L, int64_t s, double *restrict Y, int64_t hi,
                          double *restrict acc, const int32_t *topmap, double *restrict buf,
                          size_t ld) {
  const SuiteSparse_long *super = L->super, *pi = L->pi, *px = L->px;
  const SuiteSparse_long *Ls = (const SuiteSparse_long *)L->s + pi[s];
  const double *Lx = (const double *)L->x + px[s];
  int64_t k1 = super[s], nscol = super[s + 1] - k1, nsrow = pi[s + 1] - pi[s];
  double *restrict b0 = buf, *restrict b1 = buf + ld, *restrict b2 = buf + 2 * ld;
  for (int64_t ii = 0; ii < nscol; ii++) {
    const double *y = Y + 3 * (k1 + ii);
    b0[ii] = y[0], b1[ii] = y[1], b2[ii] = y[2];
  }
  for (int64_t ii = nscol; ii < nsrow; ii++) b0[ii] = b1[ii] = b2[ii] = 0;
  for (int64_t jj = 0; jj < nscol; jj++) {
    const double *restrict l = Lx + jj * nsrow;
    double d = l[jj];
    double y0 = b0[jj] / d, y1 = b1[jj] / d, y2 = b2[jj] / d;
    b0[jj] = y0, b1[jj] = y1, b2[jj] = y2;
    for (int64_t ii = jj + 1; ii < nsrow; ii++) {
      b0[ii] -= l[ii] * y0;
      b1[ii] -= l[ii] * y1;
      b2[ii] -= l[ii] * y2;
    }
  }
  for (int64_t ii = 0; ii < nscol; ii++) {
    double *y = Y + 3 * (k1 + ii);
    y[0] = b0[ii], y[1] = b1[ii], y[2] = b2[ii];
  }
  for (int64_t ii = nscol; ii < nsrow; ii++) add_row(Y, acc, topmap, Ls[ii], hi, b0[ii], b1[ii], b2[ii]);
}

/* Supernode s backward: the rows below (final) are gathered after its own
 * columns, then each column, last first, is a dot product of L's column
 * with them (two partial sums per coordinate, so that it vectorizes). */
static void super_backward(const cholmod_factor *L, int64_t s, double *restrict Y,
                           double *restrict buf, size_t ld) {
  const SuiteSparse_long *super = L->super, *pi = L->pi, *px = L->px;
  const SuiteSparse_long *Ls = (const SuiteSparse_long *)L->s + pi[s];
  const double *Lx = (const double *)L->x + px[s];
  int64_t k1 = super[s], nscol = super[s + 1] - k1, nsrow = pi[s + 1] - pi[s];
  double *restrict b0 = buf, *restrict b1 = buf + ld, *restrict b2 = buf + 2 * ld;
  for (int64_t ii = 0; ii < nsrow; ii++) {
    const double *y = Y + 3 * (ii < nscol ? k1 + ii : Ls[ii]);
    b0[ii] = y[0], b1[ii] = y[1], b2[ii] = y[2];
  }
  for (int64_t jj = nscol - 1; jj >= 0; jj--) {
    const double *restrict l = Lx + jj * nsrow;
    double s0[2] = {0, 0}, s1[2] = {0, 0}, s2[2] = {0, 0};
    int64_t ii = jj + 1;
    for (; ii + 1 < nsrow; ii += 2)
      for (int u = 0; u < 2; u++) {
        s0[u] += l[ii + u] * b0[ii + u];
        s1[u] += l[ii + u] * b1[ii + u];
        s2[u] += l[ii + u] * b2[ii + u];
      }
    if (ii < nsrow) s0[0] += l[ii] * b0[ii], s1[0] += l[ii] * b1[ii], s2[0] += l[ii] * b2[ii];
    double d = l[jj];
    b0[jj] = (b0[jj] - (s0[0] + s0[1])) / d;
    b1[jj] = (b1[jj] - (s1[0] + s1[1])) / d;
    b2[jj] = (b2[jj] - (s2[0] + s2[1])) / d;
  }
  for (int64_t ii = 0; ii < nscol; ii++) {
    double *y = Y + 3 * (k1 + ii);
    y[0] = b0[ii], y[1] = b1[ii], y[2] = b2[ii];
  }
}

/* ---- the plan ------------------------------------------------------------------ */

/* First column of node k (columns of node k: col0(k) .. col0(k+1)-1). */
static inline int64_t col0(const cholmod_factor *L, int64_t k) {
  return L->is_super ? ((const SuiteSparse_long *)L->super)[k] : k;
}

typedef struct { double w; int64_t k; } lam__wk;

static int cmp_wk_desc(const void *a, const void *b) {
  const lam__wk *x = a, *y = b;
  if (x->w != y->w) return x->w < y->w ? 1 : -1;
  return (x->k > y->k) - (x->k < y->k);
}

void lam__backsolve3_plan_free(lam__bsplan *p) {
  if (!p) return;
  free(p->bin_start);
  free(p->rng);
  free(p->top);
  free(p->toprow);
  free(p->topmap);
  free(p->acc);
  free(p->buf);
  free(p);
}

int lam__backsolve3_plan_threads(const lam__bsplan *p) { return p->T; }

/* Cuts the tree (see the top of the file). Returns 0 when it cannot be cut
 * (too small, not postordered): the plan stays sequential. -1: no memory. */
static int cut_tree(const cholmod_factor *L, lam__bsplan *p, int T, double total) {
  int64_t n = (int64_t)L->n, nn = p->nnode;
  const SuiteSparse_long *super = L->super, *pi = L->pi, *Ls = L->s;
  const SuiteSparse_long *Lp = L->p, *Li = L->i, *Lnz = L->nz;
  int64_t *parent = malloc(sizeof(int64_t) * (size_t)nn), *first = malloc(sizeof(int64_t) * (size_t)nn),
          *cnt = malloc(sizeof(int64_t) * (size_t)nn), *c2n = NULL;
  double *W = malloc(sizeof(double) * (size_t)nn);
  lam__wk *cand = NULL;
  int ret = -1;
  if (!parent || !first || !cnt || !W) goto out;
  if (L->is_super && !(c2n = malloc(sizeof(int64_t) * (size_t)n))) goto out;
  for (int64_t k = 0; k < nn; k++) {
    if (L->is_super) {
      int64_t nscol = super[k + 1] - super[k], nsrow = pi[k + 1] - pi[k];
      for (int64_t j = super[k]; j < super[k + 1]; j++) c2n[j] = k;
      W[k] = (double)nscol * (double)nsrow;
    } else {
      W[k] = (double)Lnz[k];
    }
    first[k] = k, cnt[k] = 1;
  }
  /* parent: the node of the first row below the node's own columns */
  for (int64_t k = 0; k < nn; k++) {
    int64_t row = -1;
    if (L->is_super) {
      int64_t nscol = super[k + 1] - super[k];
      if (pi[k + 1] - pi[k] > nscol) row = Ls[pi[k] + nscol];
    } else if (Lnz[k] > 1) {
      row = Li[Lp[k] + 1];
    }
    parent[k] = row < 0 ? -1 : L->is_super ? c2n[row] : row;
    if (parent[k] >= 0 && parent[k] <= k) { ret = 0; goto out; } /* not topological */
  }
  for (int64_t k = 0; k < nn; k++) /* subtree work, size, first node */
    if (parent[k] >= 0) {
      int64_t q = parent[k];
      W[q] += W[k], cnt[q] += cnt[k];
      if (first[k] < first[q]) first[q] = first[k];
    }
  /* here W is the subtree work; candidates: maximal subtrees within target */
  double target = total / (4.0 * T);
  int64_t ncand = 0;
  for (int64_t k = 0; k < nn; k++) {
    int cand_k = W[k] <= target && (parent[k] < 0 || W[parent[k]] > target);
    if (cand_k && cnt[k] != k - first[k] + 1) { ret = 0; goto out; } /* not postordered */
    ncand += cand_k;
    p->ntop += W[k] > target;
  }
  if (ncand < 2) { ret = 0; goto out; }
  cand = malloc(sizeof *cand * (size_t)ncand);
  p->rng = malloc(sizeof *p->rng * (size_t)ncand);
  p->bin_start = calloc((size_t)T + 1, sizeof *p->bin_start);
  p->top = malloc(sizeof *p->top * (size_t)(p->ntop ? p->ntop : 1));
  p->topmap = malloc(sizeof *p->topmap * (size_t)n);
  if (!cand || !p->rng || !p->bin_start || !p->top || !p->topmap) goto out;
  int64_t nc = 0, nt = 0;
  for (int64_t k = 0; k < nn; k++) {
    if (W[k] > target) {
      p->top[nt++] = k;
      for (int64_t j = col0(L, k); j < col0(L, k + 1); j++) p->topmap[j] = (int32_t)p->ntoprow++;
    } else if (parent[k] < 0 || W[parent[k]] > target) {
      cand[nc++] = (lam__wk){W[k], k};
    }
  }
  p->toprow = malloc(sizeof *p->toprow * (size_t)(p->ntoprow ? p->ntoprow : 1));
  if (!p->toprow) goto out;
  for (int64_t t = 0, i = 0; t < p->ntop; t++)
    for (int64_t j = col0(L, p->top[t]); j < col0(L, p->top[t] + 1); j++) p->toprow[i++] = j;
  /* longest first onto the least loaded bin; then the ranges bin by bin */
  qsort(cand, (size_t)ncand, sizeof *cand, cmp_wk_desc);
  double load[64] = {0};
  int *bin_of = malloc(sizeof(int) * (size_t)ncand);
  if (!bin_of) goto out;
  for (int64_t c = 0; c < ncand; c++) {
    int b = 0;
    for (int i = 1; i < T; i++)
      if (load[i] < load[b]) b = i;
    load[b] += cand[c].w;
    bin_of[c] = b;
    p->bin_start[b + 1]++;
  }
  for (int b = 0; b < T; b++) p->bin_start[b + 1] += p->bin_start[b];
  int64_t fill[65];
  memcpy(fill, p->bin_start, sizeof(int64_t) * (size_t)(T + 1));
  for (int64_t c = 0; c < ncand; c++) {
    int64_t k = cand[c].k;
    p->rng[fill[bin_of[c]]++] = (lam__range){first[k], k};
  }
  free(bin_of);
  ret = 1;
out:
  free(parent), free(first), free(cnt), free(c2n), free(W), free(cand);
  return ret;
}

lam__bsplan *lam__backsolve3_plan(const cholmod_factor *L, int threads) {
  lam__bsplan *p = calloc(1, sizeof *p);
  if (!p) return NULL;
  p->nnode = L->is_super ? (int64_t)L->nsuper : (int64_t)L->n;
  const SuiteSparse_long *pi = L->pi;
  size_t maxrow = 1;
  double total = 0;
  for (int64_t k = 0; k < p->nnode; k++) {
    if (L->is_super) {
      size_t nsrow = (size_t)(pi[k + 1] - pi[k]);
      if (nsrow > maxrow) maxrow = nsrow;
      total += (double)nsrow * (double)(((const SuiteSparse_long *)L->super)[k + 1] -
                                        ((const SuiteSparse_long *)L->super)[k]);
    } else {
      total += (double)((const SuiteSparse_long *)L->nz)[k];
    }
  }
  int T = threads < 1 ? 1 : threads > 64 ? 64 : threads;
  int cut = T > 1 && total >= LAM__BS_PAR_MIN ? cut_tree(L, p, T, total) : 0;
  if (cut < 0) goto fail;
  if (cut == 0) { /* sequential (a cut that gives up allocates nothing) */
    p->ntop = 0;
    T = 1;
  }
  p->T = T;
  p->bufn = 3 * maxrow;
  p->buf = malloc(sizeof(double) * p->bufn * (size_t)T);
  if (T > 1) p->acc = malloc(sizeof(double) * 3 * (size_t)(p->ntoprow ? p->ntoprow : 1) * (size_t)T);
  if (!p->buf || (T > 1 && !p->acc)) goto fail;
  return p;
fail:
  lam__backsolve3_plan_free(p);
  return NULL;
}

/* ---- the solve ------------------------------------------------------------------ */

static inline void node_forward(const cholmod_factor *L, int64_t k, double *Y, int64_t hi,
                                double *acc, const int32_t *topmap, double *buf, size_t ld) {
  if (L->is_super) super_forward(L, k, Y, hi, acc, topmap, buf, ld);
  else simp_forward(L, k, Y, hi, acc, topmap);
}

static inline void node_backward(const cholmod_factor *L, int64_t k, double *Y, double *buf,
                                 size_t ld) {
  if (L->is_super) super_backward(L, k, Y, buf, ld);
  else simp_backward(L, k, Y);
}

void lam__backsolve3(const cholmod_factor *L, lam__bsplan *p, double *Y) {
  int64_t n = (int64_t)L->n, nn = p->nnode;
  size_t ld = p->bufn / 3;
  if (p->T == 1) {
    for (int64_t k = 0; k < nn; k++) node_forward(L, k, Y, n, NULL, NULL, p->buf, ld);
    for (int64_t k = nn - 1; k >= 0; k--) node_backward(L, k, Y, p->buf, ld);
    return;
  }
  size_t na = 3 * (size_t)p->ntoprow;
#pragma omp parallel num_threads(p->T)
  {
    int nt = omp_get_num_threads();
    for (int b = omp_get_thread_num(); b < p->T; b += nt) {
      double *acc = p->acc + (size_t)b * na, *buf = p->buf + (size_t)b * p->bufn;
      memset(acc, 0, sizeof(double) * na);
      for (int64_t r = p->bin_start[b]; r < p->bin_start[b + 1]; r++) {
        int64_t hi = col0(L, p->rng[r].hi + 1);
        for (int64_t k = p->rng[r].lo; k <= p->rng[r].hi; k++)
          node_forward(L, k, Y, hi, acc, p->topmap, buf, ld);
      }
    }
  }
  for (int64_t i = 0; i < p->ntoprow; i++)
    for (int b = 0; b < p->T; b++) {
      const double *a = p->acc + (size_t)b * na + 3 * i;
      double *y = Y + 3 * p->toprow[i];
      y[0] += a[0], y[1] += a[1], y[2] += a[2];
    }
  for (int64_t t = 0; t < p->ntop; t++) node_forward(L, p->top[t], Y, n, NULL, NULL, p->buf, ld);
  for (int64_t t = p->ntop - 1; t >= 0; t--) node_backward(L, p->top[t], Y, p->buf, ld);
#pragma omp parallel num_threads(p->T)
  {
    int nt = omp_get_num_threads();
    for (int b = omp_get_thread_num(); b < p->T; b += nt) {
      double *buf = p->buf + (size_t)b * p->bufn;
      for (int64_t r = p->bin_start[b]; r < p->bin_start[b + 1]; r++)
        for (int64_t k = p->rng[r].hi; k >= p->rng[r].lo; k--) node_backward(L, k, Y, buf, ld);
    }
  }
}
