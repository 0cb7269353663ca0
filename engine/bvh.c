/*
 * bvh.c — self-intersection count of a triangle mesh (metric (5) of
 * lamina.h): a median-split AABB tree over the triangles, traversed against
 * itself, and T. Moller's triangle-triangle test ("A Fast Triangle-Triangle
 * Intersection Test", JGT 1997): signed distances of each triangle's corners
 * to the other's plane, then overlap of the two intervals on the planes'
 * common line; coplanar pairs by 2D segment and containment tests.
 *
 * The pair test (skip rules, exact box rejection, predicate) is one function
 * used by both the tree and the brute-force count, so they agree exactly.
 */
#include "metrics_priv.h"

/* signed distances below this fraction of |n| * (pair size) are zero */
#define LAM__TT_EPS 1e-12
/* triangles with |cross| <= this * (longest edge)^2 are degenerate */
#define LAM__TT_DEGEN 1e-12
#define LAM__LEAF 4
/* the tree's top levels are split into 2^d self-tests (and the cross-tests
 * above them) run in parallel */
#define LAM__SPLIT_DEPTH 5

static int degenerate(const double *a, const double *b, const double *c, double *n) {
  double u[3], v[3], w[3];
  lam__sub3(u, b, a);
  lam__sub3(v, c, a);
  lam__sub3(w, c, b);
  lam__cross3(n, u, v);
  double l = fmax(lam__dot3(u, u), fmax(lam__dot3(v, v), lam__dot3(w, w)));
  return !(sqrt(lam__dot3(n, n)) > LAM__TT_DEGEN * l);
}

/* ---- 2D tests for coplanar pairs (projection on the plane of axes i, j) -- */

static double orient2(const double *a, const double *b, const double *c, int i, int j) {
  return (b[i] - a[i]) * (c[j] - a[j]) - (b[j] - a[j]) * (c[i] - a[i]);
}

static int on_segment(const double *a, const double *b, const double *p, int i, int j) {
  return fmin(a[i], b[i]) <= p[i] && p[i] <= fmax(a[i], b[i]) && fmin(a[j], b[j]) <= p[j] &&
         p[j] <= fmax(a[j], b[j]);
}

static int sign_eps(double x, double eps) {
  return x > eps ? 1 : x < -eps ? -1 : 0;
}

/* closed segments ab and cd */
static int seg_seg(const double *a, const double *b, const double *c, const double *d, int i, int j,
                   double eps) {
  int o1 = sign_eps(orient2(a, b, c, i, j), eps), o2 = sign_eps(orient2(a, b, d, i, j), eps);
  int o3 = sign_eps(orient2(c, d, a, i, j), eps), o4 = sign_eps(orient2(c, d, b, i, j), eps);
  if (o1 * o2 < 0 && o3 * o4 < 0) return 1;
  return (o1 == 0 && on_segment(a, b, c, i, j)) || (o2 == 0 && on_segment(a, b, d, i, j)) ||
         (o3 == 0 && on_segment(c, d, a, i, j)) || (o4 == 0 && on_segment(c, d, b, i, j));
}

/* p in the closed triangle abc */
static int in_tri(const double *p, const double *a, const double *b, const double *c, int i, int j,
                  double eps) {
  int s0 = sign_eps(orient2(a, b, p, i, j), eps), s1 = sign_eps(orient2(b, c, p, i, j), eps);
  int s2 = sign_eps(orient2(c, a, p, i, j), eps);
  return !((s0 < 0 || s1 < 0 || s2 < 0) && (s0 > 0 || s1 > 0 || s2 > 0));
}

static int coplanar(const double *n, const double *const V[3], const double *const U[3],
                    double size) {
  double ax = fabs(n[0]), ay = fabs(n[1]), az = fabs(n[2]);
  int i, j; /* drop the axis of the largest normal component */
  if (ax >= ay && ax >= az) {
    i = 1;
    j = 2;
  } else if (ay >= az) {
    i = 0;
    j = 2;
  } else {
    i = 0;
    j = 1;
  }
  double eps = LAM__TT_EPS * size * size;
  for (int a = 0; a < 3; a++)
    for (int b = 0; b < 3; b++)
      if (seg_seg(V[a], V[(a + 1) % 3], U[b], U[(b + 1) % 3], i, j, eps)) return 1;
  return in_tri(V[0], U[0], U[1], U[2], i, j, eps) || in_tri(U[0], V[0], V[1], V[2], i, j, eps);
}

/* Interval of a triangle on the common line: projections p[3] of its
 * corners, signed distances d[3] to the other plane. Returns 0 when all are
 * zero (coplanar). */
static int interval(const double p[3], const double d[3], double out[2]) {
  int a; /* the corner alone on its side */
  if (d[0] * d[1] > 0)
    a = 2;
  else if (d[0] * d[2] > 0)
    a = 1;
  else if (d[1] * d[2] > 0 || d[0] != 0)
    a = 0;
  else if (d[1] != 0)
    a = 1;
  else if (d[2] != 0)
    a = 2;
  else
    return 0;
  int b = (a + 1) % 3, c = (a + 2) % 3;
  double t0 = p[a] + (p[b] - p[a]) * d[a] / (d[a] - d[b]);
  double t1 = p[a] + (p[c] - p[a]) * d[a] / (d[a] - d[c]);
  out[0] = fmin(t0, t1);
  out[1] = fmax(t0, t1);
  return 1;
}

int lam_tri_tri_intersect(const double a0[3], const double a1[3], const double a2[3],
                          const double b0[3], const double b1[3], const double b2[3]) {
  const double *V[3] = {a0, a1, a2}, *U[3] = {b0, b1, b2};
  double n1[3], n2[3];
  if (degenerate(a0, a1, a2, n1) || degenerate(b0, b1, b2, n2)) return 0;
  double lo[3], hi[3];
  for (int k = 0; k < 3; k++) {
    lo[k] = fmin(fmin(fmin(a0[k], a1[k]), fmin(a2[k], b0[k])), fmin(b1[k], b2[k]));
    hi[k] = fmax(fmax(fmax(a0[k], a1[k]), fmax(a2[k], b0[k])), fmax(b1[k], b2[k]));
  }
  double size = sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                     (hi[2] - lo[2]) * (hi[2] - lo[2]));
  double du[3], dv[3], e[3];
  double eu = LAM__TT_EPS * sqrt(lam__dot3(n1, n1)) * size,
         ev = LAM__TT_EPS * sqrt(lam__dot3(n2, n2)) * size;
  for (int k = 0; k < 3; k++) {
    lam__sub3(e, U[k], a0);
    du[k] = lam__dot3(n1, e);
    if (fabs(du[k]) < eu) du[k] = 0;
  }
  if ((du[0] > 0 && du[1] > 0 && du[2] > 0) || (du[0] < 0 && du[1] < 0 && du[2] < 0)) return 0;
  if (du[0] == 0 && du[1] == 0 && du[2] == 0) return coplanar(n1, V, U, size);
  for (int k = 0; k < 3; k++) {
    lam__sub3(e, V[k], b0);
    dv[k] = lam__dot3(n2, e);
    if (fabs(dv[k]) < ev) dv[k] = 0;
  }
  if ((dv[0] > 0 && dv[1] > 0 && dv[2] > 0) || (dv[0] < 0 && dv[1] < 0 && dv[2] < 0)) return 0;
  if (dv[0] == 0 && dv[1] == 0 && dv[2] == 0) return coplanar(n2, V, U, size);
  double D[3];
  lam__cross3(D, n1, n2);
  int ax = 0;
  for (int k = 1; k < 3; k++)
    if (fabs(D[k]) > fabs(D[ax])) ax = k;
  double pv[3] = {a0[ax], a1[ax], a2[ax]}, pu[3] = {b0[ax], b1[ax], b2[ax]};
  double iv[2], iu[2];
  if (!interval(pv, dv, iv) || !interval(pu, du, iu)) return coplanar(n1, V, U, size);
  return !(iv[1] < iu[0] || iu[1] < iv[0]);
}

/* ---- the pair test shared by the tree and brute force -------------------- */

typedef struct sx {
  const double *X;
  const int32_t *F;
  const double *box;   /* #F by 6: lo, hi */
  const uint8_t *skip; /* #F: repeated index */
  int64_t count;
} sx;

static int boxes_overlap(const double *a, const double *b) {
  return a[0] <= b[3] && b[0] <= a[3] && a[1] <= b[4] && b[1] <= a[4] && a[2] <= b[5] &&
         b[2] <= a[5];
}

static void test_pair(sx *s, int32_t f, int32_t g) {
  if (s->skip[f] || s->skip[g]) return;
  const int32_t *a = s->F + 3 * (size_t)f, *b = s->F + 3 * (size_t)g;
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++)
      if (a[i] == b[j]) return;
  if (!boxes_overlap(s->box + 6 * (size_t)f, s->box + 6 * (size_t)g)) return;
  const double *X = s->X;
  s->count +=
      lam_tri_tri_intersect(X + 3 * (size_t)a[0], X + 3 * (size_t)a[1], X + 3 * (size_t)a[2],
                            X + 3 * (size_t)b[0], X + 3 * (size_t)b[1], X + 3 * (size_t)b[2]);
}

static int prepare(lam_ctx *ctx, sx *s, int32_t nv, const double *X, int32_t nf, const int32_t *F,
                   double **box, uint8_t **skip) {
  *box = lam__alloc(ctx, (size_t)nf + 1, 6 * sizeof **box, "triangle boxes");
  *skip = lam__alloc(ctx, (size_t)nf + 1, 1, "triangle skip flags");
  if (!*box || !*skip) return LAM_ENOMEM;
  int st = lam__check_faces(ctx, nv, nf, F, "self-intersections");
  if (!st) st = lam__check_finite(ctx, nv, X, "surface");
  if (st) return st;
  for (int32_t f = 0; f < nf; f++) {
    const int32_t *t = F + 3 * (size_t)f;
    (*skip)[f] = t[0] == t[1] || t[1] == t[2] || t[0] == t[2];
    double *b = *box + 6 * (size_t)f;
    for (int k = 0; k < 3; k++) {
      double p = X[3 * (size_t)t[0] + k], q = X[3 * (size_t)t[1] + k], r = X[3 * (size_t)t[2] + k];
      b[k] = fmin(p, fmin(q, r));
      b[3 + k] = fmax(p, fmax(q, r));
    }
  }
  *s = (sx){X, F, *box, *skip, 0};
  return LAM_OK;
}

int64_t lam_metric_self_intersections_brute(lam_ctx *ctx, int32_t nv, const double *X, int32_t nf,
                                            const int32_t *F) {
  double *box = NULL;
  uint8_t *skip = NULL;
  sx s;
  int st = prepare(ctx, &s, nv, X, nf, F, &box, &skip);
  if (st == LAM_OK)
    for (int32_t f = 0; f < nf; f++)
      for (int32_t g = f + 1; g < nf; g++)
        test_pair(&s, f, g);
  free(box);
  free(skip);
  return st < 0 ? st : s.count;
}

/* ---- median-split AABB tree ---------------------------------------------- */

typedef struct bnode {
  double box[6];
  int32_t left, right; /* children, -1 for a leaf */
  int32_t begin, end;  /* leaf: ids[begin..end) */
} bnode;

typedef struct btree {
  bnode *node;
  int32_t nnode;
  int32_t *ids;
  const double *cent; /* #F by 3 centroids (x3, no division) */
} btree;

/* Quickselect ids[lo..hi) so ids[k] is the k-th by centroid on axis ax. */
static void select_k(int32_t *ids, int32_t lo, int32_t hi, int32_t k, const double *cent, int ax) {
  while (hi - lo > 1) {
    int32_t mid = lo + (hi - lo) / 2;
    /* median of three as pivot */
    double a = cent[3 * (size_t)ids[lo] + ax], b = cent[3 * (size_t)ids[mid] + ax],
           c = cent[3 * (size_t)ids[hi - 1] + ax];
    double piv = a < b ? (b < c ? b : (a < c ? c : a)) : (a < c ? a : (b < c ? c : b));
    int32_t i = lo, j = hi - 1;
    while (i <= j) {
      while (cent[3 * (size_t)ids[i] + ax] < piv)
        i++;
      while (cent[3 * (size_t)ids[j] + ax] > piv)
        j--;
      if (i <= j) {
        int32_t t = ids[i];
        ids[i] = ids[j];
        ids[j] = t;
        i++;
        j--;
      }
    }
    if (k <= j)
      hi = j + 1;
    else if (k >= i)
      lo = i;
    else
      return;
  }
}

static int32_t build(btree *t, const double *box, int32_t begin, int32_t end) {
  int32_t id = t->nnode++;
  bnode *n = &t->node[id];
  for (int k = 0; k < 3; k++) {
    n->box[k] = INFINITY;
    n->box[3 + k] = -INFINITY;
  }
  double clo[3] = {INFINITY, INFINITY, INFINITY}, chi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (int32_t i = begin; i < end; i++) {
    const double *b = box + 6 * (size_t)t->ids[i], *c = t->cent + 3 * (size_t)t->ids[i];
    for (int k = 0; k < 3; k++) {
      n->box[k] = fmin(n->box[k], b[k]);
      n->box[3 + k] = fmax(n->box[3 + k], b[3 + k]);
      clo[k] = fmin(clo[k], c[k]);
      chi[k] = fmax(chi[k], c[k]);
    }
  }
  n->begin = begin;
  n->end = end;
  n->left = n->right = -1;
  if (end - begin <= LAM__LEAF) return id;
  int ax = 0;
  for (int k = 1; k < 3; k++)
    if (chi[k] - clo[k] > chi[ax] - clo[ax]) ax = k;
  int32_t mid = begin + (end - begin) / 2;
  select_k(t->ids, begin, end, mid, t->cent, ax);
  int32_t l = build(t, box, begin, mid);
  int32_t r = build(t, box, mid, end);
  n->left = l; /* the node array is allocated once: n stays valid */
  n->right = r;
  return id;
}

static void leaf_pairs(sx *s, const btree *t, const bnode *a, const bnode *b) {
  for (int32_t i = a->begin; i < a->end; i++)
    for (int32_t j = b->begin; j < b->end; j++)
      test_pair(s, t->ids[i], t->ids[j]);
}

static void cross_nodes(sx *s, const btree *t, int32_t ia, int32_t ib) {
  const bnode *a = &t->node[ia], *b = &t->node[ib];
  if (!boxes_overlap(a->box, b->box)) return;
  int la = a->left < 0, lb = b->left < 0;
  if (la && lb) {
    leaf_pairs(s, t, a, b);
  } else if (lb || (!la && a->end - a->begin >= b->end - b->begin)) {
    cross_nodes(s, t, a->left, ib);
    cross_nodes(s, t, a->right, ib);
  } else {
    cross_nodes(s, t, ia, b->left);
    cross_nodes(s, t, ia, b->right);
  }
}

static void self_node(sx *s, const btree *t, int32_t ia) {
  const bnode *a = &t->node[ia];
  if (a->left < 0) {
    for (int32_t i = a->begin; i < a->end; i++)
      for (int32_t j = i + 1; j < a->end; j++)
        test_pair(s, t->ids[i], t->ids[j]);
    return;
  }
  self_node(s, t, a->left);
  self_node(s, t, a->right);
  cross_nodes(s, t, a->left, a->right);
}

/* Splits the traversal of node ia into items: (node, -1) = its self-test,
 * (a, b) = the cross-test of two nodes. */
static void collect(const btree *t, int32_t ia, int depth, int32_t (*item)[2], int *n) {
  const bnode *a = &t->node[ia];
  if (depth == 0 || a->left < 0) {
    item[*n][0] = ia;
    item[*n][1] = -1;
    (*n)++;
    return;
  }
  collect(t, a->left, depth - 1, item, n);
  collect(t, a->right, depth - 1, item, n);
  item[*n][0] = a->left;
  item[*n][1] = a->right;
  (*n)++;
}

int64_t lam_metric_self_intersections(lam_ctx *ctx, int32_t nv, const double *X, int32_t nf,
                                      const int32_t *F) {
  double *box = NULL, *cent = NULL;
  uint8_t *skip = NULL;
  btree t = {NULL, 0, NULL, NULL};
  sx s;
  int st = prepare(ctx, &s, nv, X, nf, F, &box, &skip);
  if (st < 0) goto cleanup;
  if (nf == 0) goto cleanup;
  /* at most 2 nf / LAM__LEAF * 2 nodes; 2 nf bounds it for any leaf size */
  t.node = lam__alloc(ctx, 2 * (size_t)nf, sizeof *t.node, "intersection tree");
  t.ids = lam__alloc(ctx, (size_t)nf, sizeof *t.ids, "intersection tree ids");
  cent = lam__alloc(ctx, (size_t)nf, 3 * sizeof *cent, "triangle centroids");
  if (!t.node || !t.ids || !cent) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t f = 0; f < nf; f++) {
    t.ids[f] = f;
    const int32_t *tr = F + 3 * (size_t)f;
    for (int k = 0; k < 3; k++)
      cent[3 * (size_t)f + k] =
          X[3 * (size_t)tr[0] + k] + X[3 * (size_t)tr[1] + k] + X[3 * (size_t)tr[2] + k];
  }
  t.cent = cent;
  build(&t, box, 0, nf);
  /* independent work items for the threads: the self-tests of the nodes
   * LAM__SPLIT_DEPTH levels down and the cross-tests of sibling pairs above */
  int32_t item[2 * (1 << (LAM__SPLIT_DEPTH + 1))][2];
  int nitem = 0;
  collect(&t, 0, LAM__SPLIT_DEPTH, item, &nitem);
  int64_t count = 0;
#pragma omp parallel for reduction(+ : count) schedule(dynamic, 1) num_threads(ctx->threads)
  for (int i = 0; i < nitem; i++) {
    sx local = s;
    local.count = 0;
    if (item[i][1] < 0)
      self_node(&local, &t, item[i][0]);
    else
      cross_nodes(&local, &t, item[i][0], item[i][1]);
    count += local.count;
  }
  s.count = count;
cleanup:
  free(box);
  free(skip);
  free(cent);
  free(t.node);
  free(t.ids);
  return st < 0 ? st : s.count;
}
