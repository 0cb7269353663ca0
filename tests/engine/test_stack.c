/* test_stack.c — detail stacks (engine/stack.c): base-first encoding and
 * its round trip (exact where the detail collapses triangles), weights
 * (a = 0 base, a = 1 full, a = 2 enhances), inversion, collapse =
 * sequential composition, sparse = dense, extract, insert /
 * remove / reorder / rank consistency, the per-level polar cache (cached =
 * uncached, kept by attribute changes, dropped with new transforms) and
 * the a = 1 path, deforming factors (rigid motion,
 * uniform scale, no deformation), the gauge rule and argument errors.
 * Device-dependent tests run on the C twin and on OpenCL. */
#include "stack_util.h"
#include "engine/stack_priv.h"

static lam_ctx *ctx_of(void **state) {
  return su_ctx(state);
}

/* The bump directions of lam_mesh_bumpy_sphere (engine/mesh.c). */
static const double bump_dir[8][3] = {
    {0.0, 0.0, 1.0},    {0.94, 0.0, -0.33},  {-0.47, 0.82, -0.33}, {-0.47, -0.82, -0.33},
    {0.58, 0.58, 0.58}, {-0.58, 0.58, 0.58}, {0.58, -0.58, 0.58},  {0.0, -0.6, 0.8}};

/* Base = unit sphere, detail = the bumpy sphere of the same connectivity. */
static void sphere_pair(lam_ctx *ctx, int level, double amp, lam_mesh **base, lam_mesh **detail) {
  assert_int_equal(lam_mesh_sphere(ctx, base, level, 1.0), LAM_OK);
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, detail, level, amp), LAM_OK);
}

/* Vertex of a unit-sphere mesh nearest to a direction. */
static int32_t nearest_vertex(const lam_mesh *m, const double d[3]) {
  double n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]), best = -2;
  int32_t bv = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = m->V + 3 * v;
    double c = (p[0] * d[0] + p[1] * d[1] + p[2] * d[2]) / n;
    if (c > best) {
      best = c;
      bv = v;
    }
  }
  return bv;
}

/* Mean over the 8 bump peaks of the offset of X from the unit sphere along
 * the base normal (the base is the unit sphere: its normal is the position). */
static double peak_offset(const lam_mesh *base, const double *X) {
  double s = 0;
  for (int k = 0; k < 8; k++) {
    int32_t v = nearest_vertex(base, bump_dir[k]);
    const double *p = base->V + 3 * v, *x = X + 3 * v;
    s += (x[0] - p[0]) * p[0] + (x[1] - p[1]) * p[1] + (x[2] - p[2]) * p[2];
  }
  return s / 8;
}

static lam_stack *stack_of(lam_ctx *ctx, const lam_mesh *base) {
  lam_stack *s = NULL;
  su_ok(ctx, lam_stack_new(ctx, &s, base, NULL));
  assert_non_null(s);
  return s;
}

/* ---- round trips ---------------------------------------------------------- */

static void roundtrip_base_first(lam_ctx *ctx, const lam_mesh *base, const lam_mesh *detail,
                                 double tol) {
  lam_stack *s = NULL;
  su_ok(ctx, lam_encode_base_first(ctx, &s, base, detail));
  assert_int_equal(lam_stack_nlevels(s), 1);
  double *X = su_compose(ctx, s, NULL);
  double e = su_maxdist(X, detail->V, detail->nv) / su_diag(detail);
  if (!(e <= tol)) fail_msg("base-first round trip error %.3e of the diagonal > %.1e", e, tol);
  /* the base alone (a = 0) is the base itself */
  su_ok(ctx, lam_stack_set_weight(ctx, s, 0, 0.0));
  double *B = su_compose(ctx, s, NULL);
  e = su_maxdist(B, base->V, base->nv) / su_diag(base);
  if (!(e <= 1e-10)) fail_msg("a = 0 gives %.3e away from the base", e);
  free(X);
  free(B);
  lam_stack_free(s);
}

static void test_roundtrip_sphere(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *d;
  sphere_pair(ctx, 3, 0.2, &b, &d);
  roundtrip_base_first(ctx, b, d, 1e-10);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

static void test_roundtrip_grid_boundary(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *d;
  assert_int_equal(lam_mesh_grid(ctx, &b, 17, 0.0), LAM_OK);
  assert_int_equal(lam_mesh_grid(ctx, &d, 17, 0.3), LAM_OK);
  /* an in-plane shear as well: the level is more than heights */
  for (int32_t v = 0; v < d->nv; v++)
    d->V[3 * v] += 0.2 * d->V[3 * v + 1] * d->V[3 * v + 1];
  roundtrip_base_first(ctx, b, d, 1e-10);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* A detail that collapses triangles (one corner onto the opposite edge's
 * midpoint, one triangle to a point: its neighbours go collinear too) is
 * encoded there with the detail's edges and the base's normal, so the
 * round trip stays exact and no transform is lost. Weights keep it finite,
 * and the collapsed triangles (det K ~ 0) are not counted as flipped. */
static void test_roundtrip_collapsed_detail(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *d;
  sphere_pair(ctx, 3, 0.2, &b, &d);
  const int32_t *t = d->F + 3 * 7, *u = d->F + 3 * 400;
  for (int c = 0; c < 3; c++) {
    d->V[3 * t[2] + c] = 0.5 * (d->V[3 * t[0] + c] + d->V[3 * t[1] + c]);
    d->V[3 * u[1] + c] = d->V[3 * u[2] + c] = d->V[3 * u[0] + c];
  }
  lam_stack *s = NULL;
  assert_int_equal(lam_encode_base_first(ctx, &s, b, d), LAM_OK);
  double *X = malloc(sizeof(double) * 3 * (size_t)d->nv);
  lam_compose_stats cs;
  su_ok(ctx, lam_stack_compose(ctx, s, NULL, X, &cs));
  double e = su_maxdist(X, d->V, d->nv) / su_diag(d);
  print_message("collapsed detail triangles: round trip %.3e of the diagonal\n", e);
  if (!(e <= 1e-10)) fail_msg("round trip error %.3e > 1e-10", e);
  assert_int_equal(cs.flipped, 0);
  su_ok(ctx, lam_stack_set_weight(ctx, s, 0, 0.5));
  su_ok(ctx, lam_stack_compose(ctx, s, NULL, X, &cs));
  for (size_t i = 0; i < 3 * (size_t)d->nv; i++) assert_true(isfinite(X[i]));
  assert_int_equal(cs.flipped, 0);
  free(X);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

static void test_roundtrip_two_components(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b1, *d1, *b2, *d2, *b, *d;
  sphere_pair(ctx, 2, 0.2, &b1, &d1);
  assert_int_equal(lam_mesh_grid(ctx, &b2, 9, 0.0), LAM_OK);
  assert_int_equal(lam_mesh_grid(ctx, &d2, 9, 0.2), LAM_OK);
  for (int32_t v = 0; v < b2->nv; v++) { /* move the second part away */
    b2->V[3 * v] += 3;
    d2->V[3 * v] += 3.5;
    d2->V[3 * v + 2] += 0.25;
  }
  assert_int_equal(lam_mesh_concat(ctx, &b, b1, b2), LAM_OK);
  assert_int_equal(lam_mesh_concat(ctx, &d, d1, d2), LAM_OK);
  lam_stack *s = stack_of(ctx, b);
  assert_int_equal(s->npins, 2);
  lam_stack_free(s);
  roundtrip_base_first(ctx, b, d, 1e-10);
  lam_mesh_free(b1);
  lam_mesh_free(d1);
  lam_mesh_free(b2);
  lam_mesh_free(d2);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* Two encoded levels base -> mid -> detail: each prefix of the levels gives
 * the corresponding surface. */
static lam_stack *two_level_stack(lam_ctx *ctx, lam_mesh **base, lam_mesh **mid,
                                  lam_mesh **detail) {
  sphere_pair(ctx, 3, 0.2, base, detail);
  assert_int_equal(lam_mesh_copy(ctx, mid, *detail), LAM_OK);
  /* mid: half the bumps plus an anisotropic stretch */
  for (int32_t v = 0; v < (*mid)->nv; v++) {
    double *p = (*mid)->V + 3 * v, *q = (*base)->V + 3 * v;
    for (int k = 0; k < 3; k++)
      p[k] = 0.5 * (p[k] + q[k]);
    p[0] *= 1.2;
  }
  lam_stack *s = stack_of(ctx, *base);
  su_ok(ctx, lam_stack_insert_encoded(ctx, s, 0, "coarse", (*base)->V, (*mid)->V));
  su_ok(ctx, lam_stack_insert_encoded(ctx, s, 1, "fine", (*mid)->V, (*detail)->V));
  return s;
}

static void test_two_level_prefixes(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *m, *d;
  lam_stack *s = two_level_stack(ctx, &b, &m, &d);
  double diag = su_diag(d);
  double *X = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(X, d->V, d->nv) <= 1e-10 * diag);
  uint8_t use0[2] = {1, 0};
  lam_compose_opts o = {use0, NULL, LAM_DEFORM_AREA, NULL};
  double *Y = su_compose(ctx, s, &o);
  assert_true(su_maxdist(Y, m->V, m->nv) <= 1e-10 * diag);
  /* no level at all: the base */
  uint8_t none[2] = {0, 0};
  o.use = none;
  double *B = su_compose(ctx, s, &o);
  assert_true(su_maxdist(B, b->V, b->nv) <= 1e-10 * diag);
  free(B);
  o.use = use0;
  /* disabling level 1 is the same as selecting level 0 */
  su_ok(ctx, lam_stack_set_enabled(ctx, s, 1, 0));
  double *Z = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(Z, Y, m->nv) <= 1e-12 * diag);
  free(X);
  free(Y);
  free(Z);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(m);
  lam_mesh_free(d);
}

/* ---- weights and inversion ------------------------------------------------ */

static void test_weights_enhance(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *d;
  sphere_pair(ctx, 4, 0.15, &b, &d);
  lam_stack *s = NULL;
  su_ok(ctx, lam_encode_base_first(ctx, &s, b, d));
  double off[4];
  const double a[4] = {0.0, 0.5, 1.0, 2.0};
  for (int k = 0; k < 4; k++) {
    su_ok(ctx, lam_stack_set_weight(ctx, s, 0, a[k]));
    double *X = su_compose(ctx, s, NULL);
    off[k] = peak_offset(b, X);
    free(X);
  }
  double full = peak_offset(b, d->V);
  print_message("peak offsets: a=0 %.4f, 0.5 %.4f, 1 %.4f, 2 %.4f (input %.4f)\n", off[0], off[1],
                off[2], off[3], full);
  assert_true(fabs(off[0]) < 1e-10);
  assert_true(fabs(off[2] - full) < 1e-9);
  /* suppression and enhancement scale the bumps roughly linearly */
  assert_true(off[1] > 0.3 * full && off[1] < 0.7 * full);
  assert_true(off[3] > 1.6 * full);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

static void test_invert(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *d;
  sphere_pair(ctx, 4, 0.15, &b, &d);
  lam_stack *s = NULL;
  su_ok(ctx, lam_encode_base_first(ctx, &s, b, d));
  double diag = su_diag(d);
  double *X = su_compose(ctx, s, NULL);
  su_ok(ctx, lam_stack_set_inverted(ctx, s, 0, 1));
  double *I1 = su_compose(ctx, s, NULL);
  /* bumps become dents */
  double full = peak_offset(b, X), inv = peak_offset(b, I1);
  print_message("peak offsets: level %.4f, inverted %.4f\n", full, inv);
  assert_true(inv < -0.5 * full);
  /* bake the inversion (collapse with an identity level), invert the baked
   * level: R^T S inverted is R S again, through polar + invert + bake */
  su_ok(ctx, lam_stack_insert_identity(ctx, s, 1, NULL));
  su_ok(ctx, lam_stack_collapse(ctx, s, 0));
  assert_int_equal(lam_stack_nlevels(s), 1);
  lam_level_info li;
  assert_int_equal(lam_stack_level_info(s, 0, &li), LAM_OK);
  assert_int_equal(li.inverted, 0);
  double *I2 = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(I2, I1, b->nv) <= 1e-9 * diag);
  su_ok(ctx, lam_stack_set_inverted(ctx, s, 0, 1));
  double *X2 = su_compose(ctx, s, NULL);
  double e = su_maxdist(X2, X, b->nv) / diag;
  print_message("invert(baked invert) vs level: %.3e\n", e);
  assert_true(e <= 1e-9);
  free(X);
  free(I1);
  free(I2);
  free(X2);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* ---- collapse, sparse, extract, structure edits ---------------------------------- */

static void test_collapse_sequential(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *m, *d;
  lam_stack *s = two_level_stack(ctx, &b, &m, &d);
  int32_t nf = b->nf;
  double diag = su_diag(d);
  /* attributes on both: weights (one per triangle), inversion, a mask, an
   * order swap on part of the triangles and an omission */
  double *w = malloc(sizeof(double) * nf);
  uint8_t *mask = malloc(nf);
  int32_t *rank = malloc(sizeof(int32_t) * nf);
  for (int32_t f = 0; f < nf; f++) {
    w[f] = 0.5 + (f % 7) * 0.25;
    mask[f] = f % 5 != 0;
    rank[f] = f % 3 == 0 ? -1 : f % 3 == 1 ? 0 : 7; /* before level 1, omitted, or after */
  }
  su_ok(ctx, lam_stack_set_weights(ctx, s, 0, w));
  su_ok(ctx, lam_stack_set_inverted(ctx, s, 1, 1));
  su_ok(ctx, lam_stack_set_mask(ctx, s, 1, mask));
  su_ok(ctx, lam_stack_set_weight(ctx, s, 1, 1.4));
  double *X = su_compose(ctx, s, NULL);
  su_ok(ctx, lam_stack_set_rank(ctx, s, 1, rank));
  double *Xr = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(X, Xr, b->nv) > 1e-4 * diag); /* the ranks matter */

  su_ok(ctx, lam_stack_collapse(ctx, s, 0));
  assert_int_equal(lam_stack_nlevels(s), 1);
  lam_level_info li;
  assert_int_equal(lam_stack_level_info(s, 0, &li), LAM_OK);
  assert_true(li.weight == 1 && !li.has_weights && !li.inverted && !li.has_mask);
  double *C = su_compose(ctx, s, NULL);
  double e = su_maxdist(C, Xr, b->nv) / diag;
  print_message("collapse vs sequential: %.3e\n", e);
  assert_true(e <= 1e-9);
  free(w);
  free(mask);
  free(rank);
  free(X);
  free(Xr);
  free(C);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(m);
  lam_mesh_free(d);
}

static void test_sparse_dense(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *d;
  assert_int_equal(lam_mesh_grid(ctx, &b, 21, 0.0), LAM_OK);
  assert_int_equal(lam_mesh_copy(ctx, &d, b), LAM_OK);
  /* detail only near (0.3, 0.4): most triangles keep K = I (to rounding) */
  for (int32_t v = 0; v < d->nv; v++) {
    double *p = d->V + 3 * v, x = p[0] - 0.3, y = p[1] - 0.4, r2 = x * x + y * y;
    if (r2 < 0.04) p[2] = 0.2 * (0.04 - r2) / 0.04 * (0.04 - r2) / 0.04;
  }
  lam_stack *s = NULL;
  su_ok(ctx, lam_encode_base_first(ctx, &s, b, d));
  su_ok(ctx, lam_stack_set_weight(ctx, s, 0, 1.7));
  double *X = su_compose(ctx, s, NULL);
  lam_level_info dense, sparse;
  assert_int_equal(lam_stack_level_info(s, 0, &dense), LAM_OK);
  su_ok(ctx, lam_stack_set_sparse(ctx, s, 0, 1, 1e-13));
  assert_int_equal(lam_stack_level_info(s, 0, &sparse), LAM_OK);
  print_message("dense %lld triangles (%zu bytes), sparse %lld (%zu bytes)\n",
                (long long)dense.stored, dense.bytes, (long long)sparse.stored, sparse.bytes);
  assert_true(sparse.sparse && !dense.sparse);
  assert_true(sparse.stored > 0 && sparse.stored < dense.stored / 3);
  assert_true(sparse.bytes < dense.bytes / 2);
  double *Y = su_compose(ctx, s, NULL);
  double diag = su_diag(d), e = su_maxdist(X, Y, b->nv) / diag;
  print_message("sparse vs dense: %.3e\n", e);
  assert_true(e <= 1e-11);
  /* back to dense: the same composition */
  su_ok(ctx, lam_stack_set_sparse(ctx, s, 0, 0, 0));
  assert_int_equal(lam_stack_level_info(s, 0, &dense), LAM_OK);
  assert_false(dense.sparse);
  assert_int_equal(dense.stored, b->nf);
  double *Z = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(Y, Z, b->nv) <= 1e-14 * diag);
  free(X);
  free(Y);
  free(Z);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* ---- the per-level polar cache and the a = 1 path -------------------------- */

static void composite_of(lam_ctx *ctx, lam_stack *s, double *Kc, int32_t *nfl) {
  su_ok(ctx, lam__stack_composite(ctx, s, NULL, Kc, nfl));
}

static void drop_caches(lam_stack *s) {
  for (int j = 0; j < s->nlev; j++) lam__level_drop_polar(&s->lev[j]);
}

/* The composite with every polar cache dropped first (the uncached result),
 * compared bitwise with Kc; the caches are rebuilt on the way. */
static void same_as_uncached(lam_ctx *ctx, lam_stack *s, const double *Kc, int32_t nfl,
                             const char *what) {
  size_t n = 9 * (size_t)s->base->nf;
  double *U = malloc(sizeof(double) * n);
  int32_t nu = -1;
  drop_caches(s);
  composite_of(ctx, s, U, &nu);
  if (memcmp(U, Kc, sizeof(double) * n)) fail_msg("%s: cached != uncached composite", what);
  assert_int_equal(nu, nfl);
  free(U);
}

/* A bumpy sphere of the given level decomposed by `passes` implicit steps. */
static lam_stack *bumpy_stack(lam_ctx *ctx, int level, int passes) {
  lam_mesh *d;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &d, level, 0.15), LAM_OK);
  lam_stack *s = NULL;
  su_ok(ctx, lam_decompose_implicit(ctx, &s, d, passes, 1.0));
  lam_mesh_free(d);
  return s;
}

static void test_polar_cache(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_stack *s = bumpy_stack(ctx, 3, 3);
  assert_int_equal(s->nlev, 3);
  size_t nf = (size_t)s->base->nf;
  double *K1 = malloc(sizeof(double) * 9 * nf), *K2 = malloc(sizeof(double) * 9 * nf);
  int32_t n1 = -1, n2 = -2;
  /* weighted, inverted, plain */
  su_ok(ctx, lam_stack_set_weight(ctx, s, 0, 0.5));
  su_ok(ctx, lam_stack_set_inverted(ctx, s, 1, 1));
  composite_of(ctx, s, K1, &n1);
  assert_non_null(s->lev[0].polar);
  assert_non_null(s->lev[1].polar);
  assert_null(s->lev[2].polar); /* a = 1: no polar at all */
  composite_of(ctx, s, K2, &n2);
  assert_memory_equal(K1, K2, sizeof(double) * 9 * nf);
  assert_int_equal(n1, n2);
  same_as_uncached(ctx, s, K1, n1, "weighted");
  /* a batch variant: the weight changes, the cache stays and serves */
  const double *c0 = s->lev[0].polar;
  su_ok(ctx, lam_stack_set_weight(ctx, s, 0, 2.0));
  uint8_t *mask = malloc(nf);
  for (size_t f = 0; f < nf; f++) mask[f] = f % 5 != 0;
  su_ok(ctx, lam_stack_set_mask(ctx, s, 1, mask));
  composite_of(ctx, s, K1, &n1);
  assert_ptr_equal(s->lev[0].polar, c0);
  same_as_uncached(ctx, s, K1, n1, "variant");
  /* new transforms (sparse storage drops near-identity triangles): the
   * cache goes with them */
  assert_non_null(s->lev[0].polar);
  su_ok(ctx, lam_stack_set_sparse(ctx, s, 0, 1, 0.06)); /* max |K - I| is 0.04 .. 0.09 */
  assert_null(s->lev[0].polar);
  assert_true(s->lev[0].nstored < (int64_t)nf);
  composite_of(ctx, s, K1, &n1);
  assert_non_null(s->lev[0].polar);
  same_as_uncached(ctx, s, K1, n1, "sparse");
  /* a = 1 path (level 2, no polar) against the general weighting at a = 1
   * (per-triangle weights of 1 force it) */
  double *ones = malloc(sizeof(double) * nf);
  for (size_t f = 0; f < nf; f++) ones[f] = 1;
  composite_of(ctx, s, K1, &n1);
  su_ok(ctx, lam_stack_set_weights(ctx, s, 2, ones));
  composite_of(ctx, s, K2, &n2);
  assert_non_null(s->lev[2].polar);
  assert_int_equal(n1, n2);
  double e = 0;
  for (size_t k = 0; k < 9 * nf; k++) e = fmax(e, fabs(K1[k] - K2[k]));
  print_message("a = 1 path vs general weighting: %.3g\n", e);
  assert_true(e <= 1e-12);
  free(K1); free(K2); free(mask); free(ones);
  lam_stack_free(s);
}

/* A weighted last level's first rebuild takes its weighted transforms
 * straight from K and keeps no polar; the second makes the cache, the third
 * uses it: the three rebuilds are equal (the same arithmetic in other
 * kernels), with the level alone and on top of the others, on a twisted
 * base. */
static void test_rebuild_first_weighted(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_stack *s = bumpy_stack(ctx, 3, 3);
  size_t nv = (size_t)s->base->nv;
  double *P = malloc(sizeof(double) * 3 * nv), *X[3];
  for (size_t v = 0; v < nv; v++) {
    const double *p = s->base->V + 3 * v;
    double a = 0.8 * p[2], c = cos(a), sn = sin(a);
    P[3 * v] = c * p[0] - sn * p[1];
    P[3 * v + 1] = sn * p[0] + c * p[1];
    P[3 * v + 2] = 1.1 * p[2];
  }
  for (int k = 0; k < 3; k++) X[k] = malloc(sizeof(double) * 3 * nv);
  const uint8_t alone[3] = {0, 0, 1};
  for (int all = 0; all < 2; all++) {
    drop_caches(s);
    su_ok(ctx, lam_stack_set_weight(ctx, s, 2, 1.8));
    su_ok(ctx, lam_stack_set_weight(ctx, s, 0, all ? 0.6 : 1.0));
    lam_compose_opts o = {all ? NULL : alone, P, LAM_DEFORM_AREA, NULL};
    int32_t fl[3];
    for (int k = 0; k < 3; k++) {
      lam_compose_stats cs;
      su_ok(ctx, lam_stack_compose(ctx, s, &o, X[k], &cs));
      fl[k] = cs.flipped;
      if (k == 0) assert_null(s->lev[2].polar);
      else assert_non_null(s->lev[2].polar);
    }
    assert_memory_equal(X[1], X[2], sizeof(double) * 3 * nv);
    assert_int_equal(fl[0], fl[1]);
    assert_int_equal(fl[1], fl[2]);
    double e = 0;
    for (size_t i = 0; i < 3 * nv; i++) e = fmax(e, fabs(X[0][i] - X[1][i]));
    print_message("first weighted rebuild vs cached (%s): %.3g\n", all ? "all levels" : "alone", e);
    assert_true(e == 0);
  }
  for (int k = 0; k < 3; k++) free(X[k]);
  free(P);
  lam_stack_free(s);
}

/* A deformed base collapsed to a point has no surface to carry detail:
 * refused, where one collapsed triangle among others is not. */
static void test_collapsed_base(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_stack *s = bumpy_stack(ctx, 2, 2);
  size_t nv = (size_t)s->base->nv;
  double *P = calloc(3 * nv, sizeof(double)), *X = malloc(sizeof(double) * 3 * nv);
  lam_compose_opts o = {NULL, P, LAM_DEFORM_AREA, NULL};
  assert_int_equal(lam_stack_compose(ctx, s, &o, X, NULL), LAM_EEMPTY);
  assert_non_null(strstr(lam_errmsg(ctx), "every triangle of the deformed base has zero area"));
  memcpy(P, s->base->V, sizeof(double) * 3 * nv);
  const int32_t *t = s->base->F; /* one triangle collapsed */
  for (int c = 0; c < 3; c++) P[3 * t[1] + c] = P[3 * t[2] + c] = P[3 * t[0] + c];
  assert_true(lam_stack_compose(ctx, s, &o, X, NULL) >= 0);
  free(P);
  free(X);
  lam_stack_free(s);
}

static void test_extract_sphere(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *d;
  sphere_pair(ctx, 4, 0.15, &b, &d);
  lam_stack *s = NULL;
  su_ok(ctx, lam_encode_base_first(ctx, &s, b, d));
  double c[3], n = 0;
  for (int k = 0; k < 3; k++)
    n += bump_dir[1][k] * bump_dir[1][k];
  for (int k = 0; k < 3; k++)
    c[k] = bump_dir[1][k] / sqrt(n);
  lam_region r;
  memset(&r, 0, sizeof r);
  r.kind = LAM_REGION_SPHERE;
  memcpy(r.center, c, sizeof c);
  r.radius = 0.45;
  r.falloff = 0.2;
  su_ok(ctx, lam_stack_extract(ctx, s, 0, &r, 1, "one bump"));
  assert_int_equal(lam_stack_nlevels(s), 2);
  lam_level_info li;
  assert_int_equal(lam_stack_level_info(s, 1, &li), LAM_OK);
  assert_string_equal(li.name, "one bump");
  assert_true(li.has_weights);
  su_ok(ctx, lam_stack_set_enabled(ctx, s, 0, 0));
  double *X = su_compose(ctx, s, NULL);
  /* inside: the bump; outside the band: the base */
  double in_max = 0, out_max = 0;
  for (int32_t v = 0; v < b->nv; v++) {
    const double *p = b->V + 3 * v;
    double dx = p[0] - c[0], dy = p[1] - c[1], dz = p[2] - c[2];
    double dist = sqrt(dx * dx + dy * dy + dz * dz);
    double dv = su_maxdist(X + 3 * v, p, 1);
    if (dist < 0.1) in_max = fmax(in_max, dv);
    if (dist > r.radius + r.falloff + 0.05) out_max = fmax(out_max, dv);
  }
  double bump = su_maxdist(d->V + 3 * nearest_vertex(b, c), b->V + 3 * nearest_vertex(b, c), 1);
  print_message("extract: bump %.4f, inside %.4f, outside the band %.2e\n", bump, in_max, out_max);
  assert_true(in_max > 0.8 * bump);
  assert_true(out_max < 0.01 * bump);

  /* The scalar weight scales the per-triangle weights: weight 2 on the
   * extracted level = weight 1 with the region's weights doubled, and it
   * changes the result (it is not ignored). */
  su_ok(ctx, lam_stack_set_weight(ctx, s, 1, 2.0));
  double *X2 = su_compose(ctx, s, NULL);
  double *w = malloc((size_t)b->nf * sizeof *w);
  assert_non_null(w);
  su_ok(ctx, lam_region_weights(ctx, lam_stack_domain(s), &r, w));
  for (int32_t f = 0; f < b->nf; f++)
    w[f] *= 2;
  su_ok(ctx, lam_stack_set_weight(ctx, s, 1, 1.0));
  su_ok(ctx, lam_stack_set_weights(ctx, s, 1, w));
  double *X2w = su_compose(ctx, s, NULL);
  double diag = su_diag(b);
  assert_true(su_maxdist(X2, X2w, b->nv) < 1e-12 * diag);
  assert_true(su_maxdist(X2, X, b->nv) > 0.5 * bump);
  free(w);
  free(X2);
  free(X2w);
  free(X);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

static void test_insert_remove_reorder(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *m, *d;
  lam_stack *s = two_level_stack(ctx, &b, &m, &d);
  int32_t nf = b->nf;
  double diag = su_diag(d);
  double *X = su_compose(ctx, s, NULL);
  /* an identity level anywhere changes nothing */
  su_ok(ctx, lam_stack_insert_identity(ctx, s, 1, "id"));
  assert_int_equal(lam_stack_nlevels(s), 3);
  lam_level_info li;
  assert_int_equal(lam_stack_level_info(s, 1, &li), LAM_OK);
  assert_true(li.sparse && li.stored == 0);
  double *Y = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(X, Y, b->nv) <= 1e-13 * diag);
  su_ok(ctx, lam_stack_remove(ctx, s, 1));
  assert_int_equal(lam_stack_nlevels(s), 2);
  assert_int_equal(lam_stack_level_info(s, 1, &li), LAM_OK);
  assert_string_equal(li.name, "fine");
  /* reversed order: another surface; the same order by ranks: the same */
  const int rev[2] = {1, 0};
  su_ok(ctx, lam_stack_reorder(ctx, s, rev));
  assert_int_equal(lam_stack_level_info(s, 0, &li), LAM_OK);
  assert_string_equal(li.name, "fine");
  double *R = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(R, X, b->nv) > 1e-3 * diag);
  su_ok(ctx, lam_stack_reorder(ctx, s, rev));
  double *Z = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(Z, X, b->nv) <= 1e-13 * diag);
  int32_t *rank = malloc(sizeof(int32_t) * nf);
  for (int32_t f = 0; f < nf; f++)
    rank[f] = 5;
  su_ok(ctx, lam_stack_set_rank(ctx, s, 0, rank)); /* level 0 after level 1 (key 1) */
  double *Rr = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(Rr, R, b->nv) <= 1e-12 * diag);
  /* omission everywhere = not selected */
  for (int32_t f = 0; f < nf; f++)
    rank[f] = -1;
  su_ok(ctx, lam_stack_set_rank(ctx, s, 1, rank));
  su_ok(ctx, lam_stack_set_rank(ctx, s, 0, NULL));
  double *O = su_compose(ctx, s, NULL);
  assert_true(su_maxdist(O, m->V, b->nv) <= 1e-10 * diag);
  free(rank);
  free(X);
  free(Y);
  free(R);
  free(Z);
  free(Rr);
  free(O);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(m);
  lam_mesh_free(d);
}

/* ---- deforming the base -------------------------------------------------------------- */

static void rigid(const double *P, double *Q, int32_t nv, double lambda) {
  const double a = 0.7, bb = -0.4; /* rotation about z by a, then about x by bb */
  const double t[3] = {3.0, -1.5, 10.0};
  for (int32_t v = 0; v < nv; v++) {
    const double *p = P + 3 * v;
    double x = cos(a) * p[0] - sin(a) * p[1], y = sin(a) * p[0] + cos(a) * p[1], z = p[2];
    double y2 = cos(bb) * y - sin(bb) * z, z2 = sin(bb) * y + cos(bb) * z;
    Q[3 * v] = lambda * x + t[0];
    Q[3 * v + 1] = lambda * y2 + t[1];
    Q[3 * v + 2] = lambda * z2 + t[2];
  }
}

static void test_deform_rigid_and_scale(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *m, *d;
  lam_stack *s = two_level_stack(ctx, &b, &m, &d);
  su_ok(ctx, lam_stack_set_weight(ctx, s, 1, 1.5)); /* not a plain round trip */
  int32_t nv = b->nv;
  double diag = su_diag(d);
  double *P = malloc(sizeof(double) * 3 * nv), *RX = malloc(sizeof(double) * 3 * nv);
  double *X = su_compose(ctx, s, NULL);
  /* no deformation: the base given explicitly is the plain rebuild */
  lam_compose_opts o = {NULL, b->V, LAM_DEFORM_AREA, NULL};
  double *Y = su_compose(ctx, s, &o);
  assert_true(su_maxdist(X, Y, nv) <= 1e-12 * diag);
  free(Y);
  for (int mode = 0; mode < 3; mode++) {
    o.deform = (lam_deform_mode)mode;
    /* rigid motion */
    rigid(b->V, P, nv, 1.0);
    rigid(X, RX, nv, 1.0);
    o.base = P;
    Y = su_compose(ctx, s, &o);
    double e = su_maxdist(Y, RX, nv) / diag;
    print_message("mode %d: rigid motion error %.3e\n", mode, e);
    assert_true(e <= 1e-9);
    free(Y);
    /* uniform scale (with a rigid motion) */
    rigid(b->V, P, nv, 2.5);
    rigid(X, RX, nv, 2.5);
    Y = su_compose(ctx, s, &o);
    e = su_maxdist(Y, RX, nv) / (2.5 * diag);
    print_message("mode %d: uniform scale error %.3e\n", mode, e);
    if (mode != LAM_DEFORM_NONE)
      assert_true(e <= 1e-9);
    else
      assert_true(e > 1e-3); /* heights are not rescaled */
    free(Y);
  }
  /* a non-uniform deformation: area and none differ, and a bent base still
   * rebuilds finitely */
  for (int32_t v = 0; v < nv; v++) {
    const double *p = b->V + 3 * v;
    P[3 * v] = p[0] * (1 + 0.5 * p[2]);
    P[3 * v + 1] = p[1];
    P[3 * v + 2] = p[2] + 0.3 * p[0] * p[0];
  }
  o.base = P;
  o.deform = LAM_DEFORM_AREA;
  double *A = su_compose(ctx, s, &o);
  o.deform = LAM_DEFORM_NONE;
  double *N = su_compose(ctx, s, &o);
  o.deform = LAM_DEFORM_LINEAR;
  double *L = su_compose(ctx, s, &o);
  assert_true(su_maxdist(A, N, nv) > 1e-3 * diag);
  assert_true(su_maxdist(A, L, nv) > 1e-5 * diag);
  for (int32_t i = 0; i < 3 * nv; i++)
    assert_true(isfinite(A[i]) && isfinite(L[i]));
  free(A);
  free(N);
  free(L);
  free(P);
  free(RX);
  free(X);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(m);
  lam_mesh_free(d);
}

/* The factor is made once and reused; timings are filled. */
static void test_factor_reuse(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *b, *d;
  sphere_pair(ctx, 3, 0.2, &b, &d);
  lam_stack *s = NULL;
  su_ok(ctx, lam_encode_base_first(ctx, &s, b, d));
  double *X = malloc(sizeof(double) * 3 * b->nv);
  lam_compose_stats c1, c2;
  su_ok(ctx, lam_stack_compose(ctx, s, NULL, X, &c1));
  lam_solver *first = s->solver;
  assert_non_null(first);
  su_ok(ctx, lam_stack_set_weight(ctx, s, 0, 0.3));
  su_ok(ctx, lam_stack_compose(ctx, s, NULL, X, &c2));
  assert_ptr_equal(s->solver, first);
  assert_true(c1.factor_ms > 0 && c2.factor_ms == 0);
  assert_true(c2.solve_ms > 0 && c2.residual < 1e-8);
  free(X);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* ---- gauge ------------------------------------------------------------------------- */

/* Lowest-index kept triangle at v, by brute force (-1 if none). */
static int32_t brute_own(const lam_mesh *m, const uint8_t *kept, int32_t v) {
  for (int32_t f = 0; f < m->nf; f++)
    if (kept[f] && (m->F[3 * f] == v || m->F[3 * f + 1] == v || m->F[3 * f + 2] == v)) return f;
  return -1;
}

static void test_gauge_rule(void **state) {
  lam_ctx *ctx = ctx_of(state);
  /* a 3x3 grid (vertices 0..8, faces 1..8), a zero-area face 0 = (2, 9, 10)
   * hanging off vertex 2 (9, 10 collinear with 2), vertex 11 on no face, and
   * a part of only degenerate faces (12, 13, 14) */
  lam_mesh *g;
  assert_int_equal(lam_mesh_grid(ctx, &g, 3, 0.1), LAM_OK);
  int32_t nv = 15, nf = 10;
  double V[15 * 3];
  int32_t F[10 * 3];
  memcpy(V, g->V, sizeof(double) * 27);
  const double extra[6][3] = {{2, 0, 0}, {3, 0, 0}, {5, 5, 5}, {6, 6, 6}, {7, 7, 7}, {8, 8, 8}};
  memcpy(V + 27, extra, sizeof extra);
  V[3 * 9 + 2] = V[3 * 10 + 2] = V[3 * 2 + 2]; /* collinear with vertex 2 */
  const int32_t deg[3] = {2, 9, 10};
  memcpy(F, deg, sizeof deg);
  memcpy(F + 3, g->F, sizeof(int32_t) * 24);
  const int32_t deg2[3] = {12, 13, 14};
  memcpy(F + 27, deg2, sizeof deg2);
  lam_mesh *m = fx_from_arrays(nv, V, nf, F);
  lam_stack *s = NULL;
  int st = lam_stack_new(ctx, &s, m, NULL);
  assert_int_equal(st, LAM_WDEGENERATE);
  const uint8_t *kept = lam_domain_kept(lam_stack_domain(s));
  assert_int_equal(kept[0], 0);
  assert_int_equal(kept[9], 0);
  /* pins: 0 (the grid), 9, 10, 11, 12, 13, 14 (on no kept triangle) */
  assert_int_equal(s->npins, 7);
  for (int32_t k = 0; k < s->npins; k++) {
    int32_t p = s->pins[k], want;
    if (p == 0)
      want = brute_own(m, kept, 0);
    else if (p == 9 || p == 10)
      want = brute_own(m, kept, 2); /* one edge to vertex 2 */
    else
      want = 1; /* no kept triangle reachable: the mesh's lowest kept one */
    if (s->pin_tri[k] != want)
      fail_msg("pin %d: reference triangle %d, want %d", (int)p, (int)s->pin_tri[k], (int)want);
  }
  assert_true(brute_own(m, kept, 2) != 1); /* the rules are told apart */
  /* every pin follows the detail exactly, on kept triangles or not */
  double D[15 * 3];
  for (int32_t v = 0; v < nv; v++) {
    D[3 * v] = V[3 * v] * 1.1 + 0.3 * V[3 * v + 1];
    D[3 * v + 1] = V[3 * v + 1] - 0.2;
    D[3 * v + 2] = V[3 * v + 2] + 0.5 * V[3 * v] * V[3 * v];
  }
  lam_mesh *dm = fx_from_arrays(nv, D, nf, F);
  lam_stack *e = NULL;
  st = lam_encode_base_first(ctx, &e, m, dm);
  assert_true(st >= 0);
  double *X = su_compose(ctx, e, NULL);
  double err = su_maxdist(X, D, nv) / su_diag(dm);
  print_message("gauge mesh round trip: %.3e\n", err);
  assert_true(err <= 1e-10);
  free(X);
  lam_stack_free(e);
  lam_stack_free(s);
  lam_mesh_free(dm);
  lam_mesh_free(m);
  lam_mesh_free(g);
}

/* ---- errors ------------------------------------------------------------------------ */

static void test_errors(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *b, *d, *g;
  sphere_pair(ctx, 2, 0.2, &b, &d);
  assert_int_equal(lam_mesh_grid(ctx, &g, 5, 0.0), LAM_OK);
  lam_stack *s = NULL;
  assert_int_equal(lam_encode_base_first(ctx, &s, b, g), LAM_EMISMATCH);
  assert_null(s);
  lam_mesh *d2;
  assert_int_equal(lam_mesh_copy(ctx, &d2, d), LAM_OK);
  int32_t t = d2->F[0];
  d2->F[0] = d2->F[1];
  d2->F[1] = t;
  assert_int_equal(lam_encode_base_first(ctx, &s, b, d2), LAM_EMISMATCH);
  assert_non_null(strstr(lam_errmsg(ctx), "face 0"));
  su_ok(ctx, lam_encode_base_first(ctx, &s, b, d));
  assert_int_equal(lam_stack_remove(ctx, s, 1), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "out of range"));
  assert_int_equal(lam_stack_collapse(ctx, s, 0), LAM_EINVAL);
  assert_int_equal(lam_stack_insert_identity(ctx, s, 3, NULL), LAM_EINVAL);
  const int bad[2] = {0, 0};
  su_ok(ctx, lam_stack_insert_identity(ctx, s, 1, NULL));
  assert_int_equal(lam_stack_reorder(ctx, s, bad), LAM_EINVAL);
  assert_int_equal(lam_stack_set_weight(ctx, s, 0, NAN), LAM_EINVAL);
  assert_int_equal(lam_stack_set_sparse(ctx, s, 0, 1, -1), LAM_EINVAL);
  char longname[200];
  memset(longname, 'x', sizeof longname - 1);
  longname[sizeof longname - 1] = 0;
  assert_int_equal(lam_stack_set_name(ctx, s, 0, longname), LAM_EINVAL);
  /* names are UTF-8: a stray byte, a cut sequence, an overlong form and a
   * surrogate are refused; accents and CJK are fine */
  static const char *const bad_utf8[] = {"a\xff" "b", "caf\xc3", "\xc0\xaf", "\xed\xa0\x80" "x"};
  for (int k = 0; k < 4; k++) {
    assert_int_equal(lam_stack_set_name(ctx, s, 0, bad_utf8[k]), LAM_EINVAL);
    assert_non_null(strstr(lam_errmsg(ctx), "not UTF-8"));
  }
  su_ok(ctx, lam_stack_set_name(ctx, s, 0, "gr\xc3\xbcn \xe6\x97\xa5\xe6\x9c\xac"));
  double *A = malloc(sizeof(double) * 3 * b->nv);
  memcpy(A, b->V, sizeof(double) * 3 * b->nv);
  A[7] = NAN;
  assert_int_equal(lam_stack_insert_encoded(ctx, s, 0, NULL, A, d->V), LAM_ENONFINITE);
  assert_int_equal(lam_stack_nlevels(s), 2);
  lam_compose_opts o = {NULL, A, LAM_DEFORM_AREA, NULL};
  double *X = malloc(sizeof(double) * 3 * b->nv);
  assert_int_equal(lam_stack_compose(ctx, s, &o, X, NULL), LAM_ENONFINITE);
  o.base = NULL;
  o.deform = (lam_deform_mode)7;
  assert_int_equal(lam_stack_compose(ctx, s, &o, X, NULL), LAM_EINVAL);
  lam_level_info li;
  assert_int_equal(lam_stack_level_info(s, 5, &li), LAM_EINVAL);
  lam_region r;
  memset(&r, 0, sizeof r);
  r.kind = LAM_REGION_SPHERE;
  r.radius = -1;
  assert_int_equal(lam_stack_extract(ctx, s, 0, &r, 0, NULL), LAM_EINVAL);
  assert_int_equal(lam_stack_nlevels(s), 2);
  /* a level stretched 1e150 composes a surface past the domain's range:
   * refused (it could be written, not read back) */
  for (size_t i = 0; i < 9 * (size_t)s->lev[0].nstored; i++) s->lev[0].K[i] *= 1e150;
  assert_int_equal(lam_stack_compose(ctx, s, NULL, X, NULL), LAM_ENONFINITE);
  assert_non_null(strstr(lam_errmsg(ctx), "the composed surface is out of range"));
  lam_stack_free(s);
  lam_stack_free(NULL);
  free(A);
  free(X);
  lam_mesh_free(b);
  lam_mesh_free(d);
  lam_mesh_free(d2);
  lam_mesh_free(g);
  lam_ctx_free(ctx);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      SU_BOTH(test_roundtrip_sphere),
      SU_BOTH(test_roundtrip_grid_boundary),
      SU_BOTH(test_roundtrip_two_components),
      SU_BOTH(test_roundtrip_collapsed_detail),
      SU_BOTH(test_two_level_prefixes),
      SU_BOTH(test_weights_enhance),
      SU_BOTH(test_invert),
      SU_BOTH(test_collapse_sequential),
      SU_BOTH(test_sparse_dense),
      SU_BOTH(test_polar_cache),
      SU_BOTH(test_rebuild_first_weighted),
      SU_BOTH(test_collapsed_base), SU_BOTH(test_extract_sphere),
      SU_BOTH(test_insert_remove_reorder),
      SU_BOTH(test_deform_rigid_and_scale),
      SU_BOTH(test_factor_reuse),
      SU_BOTH(test_gauge_rule),
      cmocka_unit_test(test_errors),
  };
  /* LAM_TEST_FILTER=pattern runs the matching tests only */
  if (getenv("LAM_TEST_FILTER")) cmocka_set_test_filter(getenv("LAM_TEST_FILTER"));
  return cmocka_run_group_tests(tests, NULL, su_teardown);
}
