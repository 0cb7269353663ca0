/* test_retarget.c — compatible re-targeting (engine/retarget.c, DESIGN §7),
 * for both domains (source, target) on the C twin and on OpenCL: a target
 * equal to the source base gives the source's detailed surface; a rigidly
 * moved (uniformly scaled) target gives the moved (scaled) surface; variants
 * of one target are solves only and equal a fresh re-targeting; the target
 * domain reuses one symbolic analysis and re-analyzes only when the pattern
 * changes; triangles dropped on only one of source and target (a split
 * component, a vertex left on no triangle); the two domains agree for small
 * deformations and differ measurably for large ones; bad targets; the W J+
 * kernel against its C twin. */
#include "stack_util.h"
#include "engine/stack_priv.h"
#include "kernels/retarget.h"

static const lam_retarget_domain domains[2] = {LAM_RETARGET_SOURCE, LAM_RETARGET_TARGET};
static const char *dname[2] = {"source", "target"};

/* Base = unit sphere, mid = half the bumps stretched in x, detail = the bumpy
 * sphere: two encoded levels with non-zero pin offsets. */
static lam_stack *two_level_stack(lam_ctx *ctx, lam_mesh **base, lam_mesh **detail) {
  lam_mesh *mid;
  su_ok(ctx, lam_mesh_sphere(ctx, base, 3, 1.0));
  su_ok(ctx, lam_mesh_bumpy_sphere(ctx, detail, 3, 0.2));
  su_ok(ctx, lam_mesh_copy(ctx, &mid, *detail));
  for (int32_t v = 0; v < mid->nv; v++) {
    double *p = mid->V + 3 * v, *q = (*base)->V + 3 * v;
    for (int k = 0; k < 3; k++) p[k] = 0.5 * (p[k] + q[k]);
    p[0] *= 1.2;
  }
  lam_stack *s = NULL;
  su_ok(ctx, lam_stack_new(ctx, &s, *base, NULL));
  su_ok(ctx, lam_stack_insert_encoded(ctx, s, 0, "coarse", (*base)->V, mid->V));
  su_ok(ctx, lam_stack_insert_encoded(ctx, s, 1, "fine", mid->V, (*detail)->V));
  lam_mesh_free(mid);
  return s;
}

static lam_retarget *rt_new(lam_ctx *ctx, lam_stack *s, lam_retarget_domain dom) {
  lam_retarget_opts o;
  lam_retarget_opts_default(&o);
  o.domain = dom;
  lam_retarget *r = NULL;
  su_ok(ctx, lam_retarget_new(ctx, &r, s, &o));
  assert_non_null(r);
  return r;
}

/* X (#V by 3, malloc'd) re-targeted onto Y with options o (nullable). */
static double *rt_solve(lam_ctx *ctx, lam_retarget *r, const double *Y, const lam_compose_opts *o,
                        int32_t nv) {
  double *X = malloc(sizeof(double) * 3 * (size_t)nv);
  assert_non_null(X);
  if (Y) su_ok(ctx, lam_retarget_set_target(ctx, r, Y));
  lam_compose_stats cs;
  su_ok(ctx, lam_retarget_solve(ctx, r, o, X, &cs));
  return X;
}

/* Rotation about z by 0.7 then about x by -0.4, times lambda, plus t. */
static void rigid(const double *P, double *Q, int32_t nv, double lambda) {
  const double a = 0.7, bb = -0.4, t[3] = {3.0, -1.5, 10.0};
  for (int32_t v = 0; v < nv; v++) {
    const double *p = P + 3 * v;
    double x = cos(a) * p[0] - sin(a) * p[1], y = sin(a) * p[0] + cos(a) * p[1], z = p[2];
    double y2 = cos(bb) * y - sin(bb) * z, z2 = sin(bb) * y + cos(bb) * z;
    Q[3 * v] = lambda * x + t[0];
    Q[3 * v + 1] = lambda * y2 + t[1];
    Q[3 * v + 2] = lambda * z2 + t[2];
  }
}

/* Twist about the z axis through the bounding-box centre, by `twist`
 * radians over the height, and taper (scale across the axis from 1 at the
 * bottom to `taper` at the top). */
static void twist_taper(const double *P, double *Q, int32_t nv, double twist, double taper) {
  double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
  for (int32_t v = 0; v < nv; v++)
    for (int k = 0; k < 3; k++) {
      lo[k] = fmin(lo[k], P[3 * v + k]);
      hi[k] = fmax(hi[k], P[3 * v + k]);
    }
  double cx = 0.5 * (lo[0] + hi[0]), cy = 0.5 * (lo[1] + hi[1]);
  for (int32_t v = 0; v < nv; v++) {
    const double *p = P + 3 * v;
    double t = (p[2] - lo[2]) / (hi[2] - lo[2]), a = twist * t, s = 1 + (taper - 1) * t;
    double x = p[0] - cx, y = p[1] - cy;
    Q[3 * v] = cx + s * (cos(a) * x - sin(a) * y);
    Q[3 * v + 1] = cy + s * (sin(a) * x + cos(a) * y);
    Q[3 * v + 2] = p[2];
  }
}

/* root mean square of |a_v - b_v| */
static double rms_dist(const double *a, const double *b, int32_t nv) {
  double s = 0;
  for (size_t i = 0; i < 3 * (size_t)nv; i++) s += (a[i] - b[i]) * (a[i] - b[i]);
  return sqrt(s / nv);
}

/* ---- round trip, rigid motion, uniform scale -------------------------------------------- */

static void test_roundtrip(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *b, *d;
  lam_stack *s = two_level_stack(ctx, &b, &d);
  int32_t nv = b->nv;
  double diag = su_diag(d);
  double *Y = malloc(sizeof(double) * 3 * nv);
  memcpy(Y, b->V, sizeof(double) * 3 * nv); /* a copy: not the stack's own array */
  for (int k = 0; k < 2; k++) {
    lam_retarget *r = rt_new(ctx, s, domains[k]);
    double *X = rt_solve(ctx, r, Y, NULL, nv);
    double e = su_maxdist(X, d->V, nv) / diag;
    print_message("%s domain: round trip %.3e of the diagonal\n", dname[k], e);
    if (!(e <= 1e-10)) fail_msg("%s domain: round trip %.3e > 1e-10", dname[k], e);
    free(X);
    lam_retarget_free(r);
  }
  free(Y);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

static void test_rigid_and_scale(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *b, *d;
  lam_stack *s = two_level_stack(ctx, &b, &d);
  su_ok(ctx, lam_stack_set_weight(ctx, s, 1, 1.5)); /* not a plain round trip */
  int32_t nv = b->nv;
  double diag = su_diag(d);
  double *P = malloc(sizeof(double) * 3 * nv), *RX = malloc(sizeof(double) * 3 * nv);
  double *X0 = su_compose(ctx, s, NULL);
  for (int k = 0; k < 2; k++) {
    lam_retarget *r = rt_new(ctx, s, domains[k]);
    for (int mode = 0; mode < 3; mode++) {
      lam_compose_opts o = {NULL, NULL, (lam_deform_mode)mode, NULL};
      rigid(b->V, P, nv, 1.0);
      rigid(X0, RX, nv, 1.0);
      double *X = rt_solve(ctx, r, P, &o, nv);
      double e = su_maxdist(X, RX, nv) / diag;
      print_message("%s domain, mode %d: rigid motion %.3e\n", dname[k], mode, e);
      if (!(e <= 1e-9)) fail_msg("%s domain, mode %d: rigid motion error %.3e", dname[k], mode, e);
      free(X);
      rigid(b->V, P, nv, 2.5);
      rigid(X0, RX, nv, 2.5);
      X = rt_solve(ctx, r, P, &o, nv);
      e = su_maxdist(X, RX, nv) / (2.5 * diag);
      print_message("%s domain, mode %d: uniform scale %.3e\n", dname[k], mode, e);
      if (mode != LAM_DEFORM_NONE) {
        if (!(e <= 1e-9)) fail_msg("%s domain, mode %d: scale error %.3e", dname[k], mode, e);
      } else {
        assert_true(e > 1e-3); /* heights not rescaled */
      }
      free(X);
    }
    lam_retarget_free(r);
  }
  free(P);
  free(RX);
  free(X0);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* A real decomposition (3 implicit passes of CGAL's elephant: 90 of its
 * triangles have clamped cotangents, so the divergence rows g differ from
 * A grad phi there): round trip and rigid motion in both domains. */
static void test_cgal_elephant(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *m = fx_cgal("elephant.off");
  if (!m) skip();
  lam_stack *s = NULL;
  int st = lam_decompose_implicit(ctx, &s, m, 3, 1.0);
  if (st < 0) fail_msg("decompose: %s", lam_errmsg(ctx));
  const lam_mesh *b = lam_domain_mesh(lam_stack_domain(s));
  int32_t nv = m->nv;
  double diag = su_diag(m);
  double *X0 = su_compose(ctx, s, NULL);
  double *P = malloc(sizeof(double) * 3 * nv), *RX = malloc(sizeof(double) * 3 * nv);
  rigid(X0, RX, nv, 1.0);
  for (int k = 0; k < 2; k++) {
    lam_retarget *r = rt_new(ctx, s, domains[k]);
    memcpy(P, b->V, sizeof(double) * 3 * nv);
    double *X = rt_solve(ctx, r, P, NULL, nv);
    double e0 = su_maxdist(X, m->V, nv) / diag;
    free(X);
    rigid(b->V, P, nv, 1.0);
    X = rt_solve(ctx, r, P, NULL, nv);
    double e1 = su_maxdist(X, RX, nv) / diag;
    print_message("elephant, %s domain: round trip %.3e, rigid motion %.3e\n", dname[k], e0, e1);
    assert_true(e0 <= 1e-10);
    /* rounding of the rotated field amplified by the conditioning of the
     * solve (thin legs and trunk): 1.7e-9 measured on the source domain */
    assert_true(e1 <= 1e-8);
    free(X);
    lam_retarget_free(r);
  }
  free(P);
  free(RX);
  free(X0);
  lam_stack_free(s);
  lam_mesh_free(m);
}

/* ---- the two domains ----------------------------------------------------------------------- */

static void test_domains_compare(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *b, *d;
  lam_stack *s = two_level_stack(ctx, &b, &d);
  int32_t nv = b->nv;
  double diag = su_diag(d);
  double *P = malloc(sizeof(double) * 3 * nv);
  lam_retarget *rs = rt_new(ctx, s, LAM_RETARGET_SOURCE);
  lam_retarget *rt = rt_new(ctx, s, LAM_RETARGET_TARGET);
  const double twist[3] = {0.02, 0.2, 1.5707963267948966}, taper[3] = {0.99, 0.9, 0.5};
  double emax[3], moved_large = 0;
  for (int i = 0; i < 3; i++) {
    twist_taper(b->V, P, nv, twist[i], taper[i]);
    double *Xs = rt_solve(ctx, rs, P, NULL, nv);
    double *Xt = rt_solve(ctx, rt, P, NULL, nv);
    emax[i] = su_maxdist(Xs, Xt, nv) / diag;
    double erms = rms_dist(Xs, Xt, nv) / diag;
    /* the detail is transferred at all: both are far from the bare target */
    double moved = su_maxdist(Xs, P, nv) / diag;
    print_message("twist %.2f rad, taper %.2f: domains differ by %.3e max, %.3e RMS of the "
                  "diagonal (detail height %.3e)\n",
                  twist[i], taper[i], emax[i], erms, moved);
    assert_true(moved > 0.02);
    moved_large = moved;
    free(Xs);
    free(Xt);
  }
  /* The domains agree to second order in the deformation (measured: 3.5e-7,
   * 3.3e-5, 7.2e-4 of the diagonal for the three: x10 in twist gives ~x100)
   * and differ measurably for the large one, by a small fraction of the
   * detail's own height (DESIGN §7's 3e-3 to 5e-2 are for CGAL meshes with
   * taller detail; bench/retarget measures those). */
  assert_true(emax[0] <= 1e-5);
  assert_true(emax[0] < 0.03 * emax[1] && emax[1] < 0.2 * emax[2]);
  assert_true(emax[2] >= 1e-4 && emax[2] <= 0.05 * moved_large);
  lam_retarget_free(rs);
  lam_retarget_free(rt);
  free(P);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* ---- variants of one target, analysis reuse -------------------------------------------- */

static void test_variants_are_solves(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *b, *d;
  lam_stack *s = two_level_stack(ctx, &b, &d);
  int32_t nv = b->nv, nf = b->nf;
  double diag = su_diag(d);
  double *P = malloc(sizeof(double) * 3 * nv);
  uint8_t *mask = malloc((size_t)nf);
  for (int32_t f = 0; f < nf; f++) mask[f] = b->V[3 * b->F[3 * f] + 2] > 0;
  twist_taper(b->V, P, nv, 0.6, 0.8);
  for (int k = 0; k < 2; k++) {
    lam_retarget *r = rt_new(ctx, s, domains[k]);
    double *X0 = rt_solve(ctx, r, P, NULL, nv);
    lam_retarget_stats st0, st1;
    lam_retarget_get_stats(r, &st0);
    assert_int_equal(st0.factorizations, 1);
    uint8_t use1[2] = {0, 1};
    for (int v = 0; v < 5; v++) {
      lam_compose_opts o = {NULL, NULL, LAM_DEFORM_AREA, NULL};
      if (v == 0) su_ok(ctx, lam_stack_set_weight(ctx, s, 1, 2.0));
      if (v == 1) su_ok(ctx, lam_stack_set_mask(ctx, s, 0, mask));
      if (v == 2) su_ok(ctx, lam_stack_set_inverted(ctx, s, 1, 1));
      if (v >= 3) o.use = use1;
      if (v == 4) o.deform = LAM_DEFORM_NONE;
      double *X = rt_solve(ctx, r, NULL, &o, nv);
      /* the same as a fresh re-targeting of the edited stack */
      lam_retarget *f = rt_new(ctx, s, domains[k]);
      double *F = rt_solve(ctx, f, P, &o, nv);
      double e = su_maxdist(X, F, nv) / diag, dv = su_maxdist(X, X0, nv) / diag;
      print_message("%s domain, variant %d: %.3e from the default, %.3e from a fresh one\n",
                    dname[k], v, dv, e);
      assert_true(e <= 1e-13);
      assert_true(dv > 1e-3); /* the variant changed something */
      if (domains[k] == LAM_RETARGET_SOURCE) {
        /* the source domain is compose on the deformed base, exactly */
        lam_compose_opts c = o;
        c.base = P;
        double *C = su_compose(ctx, s, &c);
        assert_true(su_maxdist(X, C, nv) <= 1e-15 * diag);
        free(C);
      }
      free(X);
      free(F);
      lam_retarget_free(f);
    }
    lam_retarget_get_stats(r, &st1);
    assert_int_equal(st1.factorizations, st0.factorizations); /* solves only */
    assert_int_equal(st1.analyses, st0.analyses);
    assert_int_equal(st1.solves, 6);
    /* composed again for each change of the levels, not for the deform mode */
    assert_int_equal(st1.composes, 5);
    assert_int_equal(st1.targets, 1);
    su_ok(ctx, lam_stack_set_weight(ctx, s, 1, 1.0));
    su_ok(ctx, lam_stack_set_mask(ctx, s, 0, NULL));
    su_ok(ctx, lam_stack_set_inverted(ctx, s, 1, 0));
    /* setting attributes to the values they have (a batch variant's restore)
     * keeps the composite: the next targets are solves only, no recompose */
    free(rt_solve(ctx, r, NULL, NULL, nv));
    lam_retarget_get_stats(r, &st0);
    for (int j = 0; j < 2; j++) {
      su_ok(ctx, lam_stack_set_weight(ctx, s, j, 1.0));
      su_ok(ctx, lam_stack_set_inverted(ctx, s, j, 0));
      su_ok(ctx, lam_stack_set_enabled(ctx, s, j, 1));
    }
    free(rt_solve(ctx, r, NULL, NULL, nv));
    lam_retarget_get_stats(r, &st1);
    assert_int_equal(st1.composes, st0.composes);
    free(X0);
    lam_retarget_free(r);
  }
  free(P);
  free(mask);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

static void test_analysis_reuse(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *b, *d;
  lam_stack *s = two_level_stack(ctx, &b, &d);
  int32_t nv = b->nv;
  double *P = malloc(sizeof(double) * 3 * nv);
  lam_retarget *rs = rt_new(ctx, s, LAM_RETARGET_SOURCE);
  lam_retarget *rt = rt_new(ctx, s, LAM_RETARGET_TARGET);
  lam_retarget_stats st;
  for (int i = 0; i < 4; i++) {
    twist_taper(b->V, P, nv, 0.3 * i, 1 - 0.1 * i);
    free(rt_solve(ctx, rs, P, NULL, nv));
    free(rt_solve(ctx, rt, P, NULL, nv));
  }
  lam_retarget_get_stats(rt, &st);
  assert_int_equal(st.targets, 4);
  assert_int_equal(st.analyses, 1);
  assert_int_equal(st.factorizations, 4);
  assert_int_equal(st.extra_pins, 0);
  assert_int_equal(st.composes, 1); /* the levels did not change */
  /* the source domain: the stack's one factor for all four */
  lam_retarget_get_stats(rs, &st);
  assert_int_equal(st.analyses, 1);
  assert_int_equal(st.factorizations, 1);
  assert_int_equal(st.composes, 1);
  assert_non_null(s->solver);
  /* a target that drops a triangle changes the pattern: a fresh analysis,
   * counted; the next ordinary target is one more */
  const int32_t *t = b->F + 3 * 10;
  memcpy(P, b->V, sizeof(double) * 3 * nv);
  for (int k = 0; k < 3; k++) /* corner 2 onto the midpoint of edge 0-1 */
    P[3 * t[2] + k] = 0.5 * (b->V[3 * t[0] + k] + b->V[3 * t[1] + k]);
  double *X = malloc(sizeof(double) * 3 * nv);
  int w = lam_retarget_set_target(ctx, rt, P);
  assert_int_equal(w, LAM_WDEGENERATE);
  su_ok(ctx, lam_retarget_solve(ctx, rt, NULL, X, NULL));
  for (size_t i = 0; i < 3 * (size_t)nv; i++) assert_true(isfinite(X[i]));
  lam_retarget_get_stats(rt, &st);
  assert_true(st.dropped >= 1);
  assert_int_equal(st.analyses, 2);
  free(rt_solve(ctx, rt, b->V, NULL, nv));
  lam_retarget_get_stats(rt, &st);
  assert_int_equal(st.analyses, 3);
  assert_int_equal(st.factorizations, 6);
  free(X);
  free(P);
  lam_retarget_free(rs);
  lam_retarget_free(rt);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* ---- triangles dropped on one side only ---------------------------------------------- */

/* Two bumpy 5x5 grids side by side, joined by one bridge triangle
 * (a1, b1, a2): a1 = A's corner (1, 0), a2 = A's (1, 0.25), b1 = B's corner
 * (1.5, 0). *bridge = its face id, *b1 = its vertex on B. */
static lam_mesh *bridged_grids(lam_ctx *ctx, int32_t *bridge, int32_t *b1) {
  lam_mesh *A, *B, *AB, *m;
  su_ok(ctx, lam_mesh_grid(ctx, &A, 5, 0.05));
  su_ok(ctx, lam_mesh_grid(ctx, &B, 5, 0.05));
  for (int32_t v = 0; v < B->nv; v++) B->V[3 * v] += 1.5;
  su_ok(ctx, lam_mesh_concat(ctx, &AB, A, B));
  su_ok(ctx, lam_mesh_new(ctx, &m, AB->nv, AB->nf + 1));
  memcpy(m->V, AB->V, sizeof(double) * 3 * AB->nv);
  memcpy(m->F, AB->F, sizeof(int32_t) * 3 * AB->nf);
  int32_t a1 = 4, a2 = 9; /* grid vertex (i, j) is i * n + j, x = j / 4, y = i / 4 */
  *b1 = A->nv + 0;
  *bridge = AB->nf;
  int32_t *f = m->F + 3 * AB->nf;
  f[0] = a1;
  f[1] = *b1;
  f[2] = a2;
  lam_mesh_free(A);
  lam_mesh_free(B);
  lam_mesh_free(AB);
  return m;
}

static void test_dropped_one_side(void **state) {
  lam_ctx *ctx = su_ctx(state);
  int32_t bridge, b1;
  lam_mesh *m = bridged_grids(ctx, &bridge, &b1);
  int32_t nv = m->nv;
  double diag = su_diag(m);
  /* flat: the bridge collapsed onto the line a1 a2 (b1 moved there) */
  lam_mesh *flat;
  su_ok(ctx, lam_mesh_copy(ctx, &flat, m));
  {
    const int32_t *t = m->F + 3 * bridge; /* (a1, b1, a2): b1 := a1 - 0.4 (a2 - a1) */
    for (int k = 0; k < 3; k++)
      flat->V[3 * b1 + k] = m->V[3 * t[0] + k] - 0.4 * (m->V[3 * t[2] + k] - m->V[3 * t[0] + k]);
  }
  lam_mesh *bm;
  su_ok(ctx, lam_mesh_copy(ctx, &bm, m));
  for (int32_t v = 0; v < nv; v++) bm->V[3 * v + 2] += 0.02 * sin(7 * bm->V[3 * v]);
  for (int pass = 0; pass < 2; pass++) {
    /* pass 0: source intact, target drops the bridge (split component);
     * pass 1: source drops it, target keeps it */
    const lam_mesh *src = pass ? flat : m, *tgt = pass ? m : flat;
    lam_stack *s = NULL;
    int w = lam_stack_new(ctx, &s, src, NULL);
    assert_int_equal(w, pass ? LAM_WDEGENERATE : LAM_OK);
    assert_non_null(s);
    su_ok(ctx, lam_stack_insert_identity(ctx, s, 0, NULL));
    for (int k = 0; k < 2; k++) {
      lam_retarget *r = rt_new(ctx, s, domains[k]);
      w = lam_retarget_set_target(ctx, r, tgt->V);
      assert_int_equal(w, pass == 0 && k == 1 ? LAM_WDEGENERATE : LAM_OK);
      double *X = rt_solve(ctx, r, NULL, NULL, nv);
      lam_retarget_stats st;
      lam_retarget_get_stats(r, &st);
      /* no detail: the target itself, across the split or the join */
      double e = su_maxdist(X, tgt->V, nv) / diag;
      print_message("pass %d, %s domain: identity level gives the target to %.3e (extra pins "
                    "%d)\n", pass, dname[k], e, st.extra_pins);
      assert_true(e <= 1e-12);
      if (k == 1) assert_int_equal(st.extra_pins, pass == 0 ? 1 : 0);
      free(X);
      lam_retarget_free(r);
    }
    lam_stack_free(s);
  }
  /* a real level across the split: finite, and the part with the stack's
   * pin keeps its detail (identical to the source domain's solution there
   * only for rigid targets; here just finite and close) */
  lam_stack *s = NULL;
  su_ok(ctx, lam_encode_base_first(ctx, &s, m, bm));
  lam_retarget *r = rt_new(ctx, s, LAM_RETARGET_TARGET);
  assert_int_equal(lam_retarget_set_target(ctx, r, flat->V), LAM_WDEGENERATE);
  double *X = rt_solve(ctx, r, NULL, NULL, nv);
  for (size_t i = 0; i < 3 * (size_t)nv; i++) assert_true(isfinite(X[i]));
  assert_true(su_maxdist(X, flat->V, nv) < 0.1 * diag);
  free(X);
  lam_retarget_free(r);
  lam_stack_free(s);
  lam_mesh_free(m);
  lam_mesh_free(flat);
  lam_mesh_free(bm);
}

/* ---- bad input ------------------------------------------------------------------------ */

static void test_errors(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *b, *d;
  lam_stack *s = two_level_stack(ctx, &b, &d);
  int32_t nv = b->nv;
  double *X = malloc(sizeof(double) * 3 * nv), *Y = malloc(sizeof(double) * 3 * nv);
  lam_retarget *r = NULL;
  lam_retarget_opts o;
  lam_retarget_opts_default(&o);
  assert_int_equal(o.domain, LAM_RETARGET_SOURCE);
  o.domain = (lam_retarget_domain)5;
  assert_int_equal(lam_retarget_new(ctx, &r, s, &o), LAM_EINVAL);
  assert_null(r);
  assert_int_equal(lam_retarget_new(ctx, &r, NULL, NULL), LAM_EINVAL);
  for (int k = 0; k < 2; k++) {
    r = rt_new(ctx, s, domains[k]);
    /* no target yet */
    assert_int_equal(lam_retarget_solve(ctx, r, NULL, X, NULL), LAM_EINVAL);
    assert_non_null(strstr(lam_errmsg(ctx), "no target"));
    assert_int_equal(lam_retarget_set_target(ctx, r, NULL), LAM_EINVAL);
    /* a failed set_target leaves no target, not the previous one */
    su_ok(ctx, lam_retarget_set_target(ctx, r, b->V));
    su_ok(ctx, lam_retarget_solve(ctx, r, NULL, X, NULL));
    assert_int_equal(lam_retarget_set_target(ctx, r, NULL), LAM_EINVAL);
    assert_int_equal(lam_retarget_solve(ctx, r, NULL, X, NULL), LAM_EINVAL);
    /* not finite (after a good target: that one is dropped) */
    su_ok(ctx, lam_retarget_set_target(ctx, r, b->V));
    memcpy(Y, b->V, sizeof(double) * 3 * nv);
    Y[3 * 17 + 1] = NAN;
    assert_int_equal(lam_retarget_set_target(ctx, r, Y), LAM_ENONFINITE);
    assert_non_null(strstr(lam_errmsg(ctx), "target vertex 17"));
    assert_int_equal(lam_retarget_solve(ctx, r, NULL, X, NULL), LAM_EINVAL);
    /* connectivity */
    lam_mesh *other;
    su_ok(ctx, lam_mesh_sphere(ctx, &other, 2, 1.0));
    assert_int_equal(lam_retarget_set_target_mesh(ctx, r, other), LAM_EMISMATCH);
    assert_non_null(strstr(lam_errmsg(ctx), "not compatible"));
    lam_mesh_free(other);
    su_ok(ctx, lam_mesh_copy(ctx, &other, b));
    int32_t tmp = other->F[3 * 40];
    other->F[3 * 40] = other->F[3 * 40 + 1];
    other->F[3 * 40 + 1] = tmp;
    assert_int_equal(lam_retarget_set_target_mesh(ctx, r, other), LAM_EMISMATCH);
    assert_non_null(strstr(lam_errmsg(ctx), "face 40"));
    assert_int_equal(lam_retarget_solve(ctx, r, NULL, X, NULL), LAM_EINVAL);
    /* a good mesh target after the failures works */
    memcpy(other->F, b->F, sizeof(int32_t) * 3 * b->nf);
    su_ok(ctx, lam_retarget_set_target_mesh(ctx, r, other));
    su_ok(ctx, lam_retarget_solve(ctx, r, NULL, X, NULL));
    assert_true(su_maxdist(X, d->V, nv) <= 1e-10 * su_diag(d));
    assert_int_equal(lam_retarget_solve(ctx, r, NULL, NULL, NULL), LAM_EINVAL);
    /* a bad deform mode reaches the compose path's check */
    lam_compose_opts co = {NULL, NULL, (lam_deform_mode)9, NULL};
    assert_int_equal(lam_retarget_solve(ctx, r, &co, X, NULL), LAM_EINVAL);
    lam_mesh_free(other);
    lam_retarget_free(r);
  }
  lam_retarget_free(NULL);
  free(X);
  free(Y);
  lam_stack_free(s);
  lam_mesh_free(b);
  lam_mesh_free(d);
}

/* ---- the W J+ kernel against its twin --------------------------------------------------- */

static void test_pullback_twin(void **state) {
  (void)state;
  lam_ctx *c = fx_ctx(LAM_DEVICE_C), *cl = fx_ctx(LAM_DEVICE_CL);
  if (lam_ctx_cl_init(cl, NULL) != LAM_OK) fail_msg("OpenCL: %s", lam_errmsg(cl));
  lam_mesh *S, *B;
  su_ok(c, lam_mesh_sphere(c, &S, 4, 1.0));
  su_ok(c, lam_mesh_bumpy_sphere(c, &B, 4, 0.3));
  int32_t nv = S->nv, nf = S->nf;
  lam_domain *ds = fx_domain(c, S, NULL), *dt = fx_domain(c, B, NULL);
  double *W = malloc(sizeof(double) * 9 * nf), *ns = malloc(sizeof(double) * 3 * nf);
  double *nt = malloc(sizeof(double) * 3 * nf);
  double *A = malloc(sizeof(double) * 9 * nf), *Bc = malloc(sizeof(double) * 9 * nf);
  unsigned seed = 7;
  for (size_t i = 0; i < 9 * (size_t)nf; i++) W[i] = fx_urand(&seed);
  memcpy(ns, lam_domain_normals(ds), sizeof(double) * 3 * nf);
  memcpy(nt, lam_domain_normals(dt), sizeof(double) * 3 * nf);
  /* some triangles dropped on either side */
  for (int32_t f = 0; f < nf; f += 97) memset(ns + 3 * f, 0, 3 * sizeof(double));
  for (int32_t f = 5; f < nf; f += 101) memset(nt + 3 * f, 0, 3 * sizeof(double));
  lam__pullback_in in = {nv, S->V, nf, S->F, ns, nt, lam_domain_gradients(dt), W};
  su_ok(c, lam__k_pullback(c, &in, Bc));
  su_ok(cl, lam__k_pullback(cl, &in, A));
  double e = fx_maxrel(A, Bc, 9 * (size_t)nf);
  print_message("pull-back kernel: CL and C differ by %.3g (relative)\n", e);
  assert_true(e <= 1e-12);
  /* on the source domain itself, J+ = I - n n^T: W J+ = W for W n = 0 */
  const double *n0 = lam_domain_normals(ds);
  for (int32_t f = 0; f < nf; f++) /* W := W (I - n n^T) */
    for (int r = 0; r < 3; r++) {
      double *w = W + 9 * f + 3 * r, wn = w[0] * n0[3 * f] + w[1] * n0[3 * f + 1] +
                                          w[2] * n0[3 * f + 2];
      for (int k = 0; k < 3; k++) w[k] -= wn * n0[3 * f + k];
    }
  lam__pullback_in self = {nv, S->V, nf, S->F, n0, n0, lam_domain_gradients(ds), W};
  su_ok(cl, lam__k_pullback(cl, &self, A));
  assert_true(fx_maxrel(A, W, 9 * (size_t)nf) <= 1e-13);
  free(W);
  free(ns);
  free(nt);
  free(A);
  free(Bc);
  lam_domain_free(ds);
  lam_domain_free(dt);
  lam_mesh_free(S);
  lam_mesh_free(B);
  lam_ctx_free(c);
  lam_ctx_free(cl);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      SU_BOTH(test_roundtrip),         SU_BOTH(test_rigid_and_scale),
      SU_BOTH(test_domains_compare),   SU_BOTH(test_variants_are_solves),
      SU_BOTH(test_analysis_reuse),    SU_BOTH(test_dropped_one_side),
      SU_BOTH(test_errors),            SU_BOTH(test_cgal_elephant),
      cmocka_unit_test(test_pullback_twin),
  };
  return cmocka_run_group_tests(tests, NULL, su_teardown);
}
