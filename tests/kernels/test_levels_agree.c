/* test_levels_agree.c — every level kernel (levels.cl) against its C twin
 * (ref_levels.c) on the same inputs, random and from generated meshes:
 * results equal to 1e-12 relative, flags and counts identical. */
#include "test_levels.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct agree {
  lam_ctx *c, *cl;
  /* meshes of one connectivity: smooth sphere S (the domain), bumpy B,
   * perturbed copy J of B, warped base Y */
  lam_mesh *S, *B;
  double *J, *Y;
  tl_geom g;
  int32_t nf, nv;
} agree;

static double worst_all;

static void check(const char *what, const double *a, const double *b, size_t n) {
  double e = fx_maxrel(a, b, n);
  printf("  %-28s max rel. difference %.3g\n", what, e);
  if (!(e <= 1e-12)) fail_msg("%s: CL and C differ by %.3g (relative)", what, e);
  worst_all = fmax(worst_all, e);
}

static void check_flags(const char *what, const uint8_t *a, const uint8_t *b, size_t n,
                        int32_t ca, int32_t cb) {
  assert_int_equal(ca, cb);
  for (size_t i = 0; i < n; i++)
    if (a[i] != b[i]) fail_msg("%s: flag of triangle %zu differs (CL %u, C %u)", what, i, a[i], b[i]);
}

static int setup(void **state) {
  agree *x = calloc(1, sizeof *x);
  assert_non_null(x);
  x->cl = tl_ctx(LAM_DEVICE_CL);
  if (!x->cl) {
    free(x);
    *state = NULL;
    return 0;
  }
  x->c = tl_ctx(LAM_DEVICE_C);
  assert_int_equal(lam_mesh_sphere(x->c, &x->S, 4, 1.0), LAM_OK);
  assert_int_equal(lam_mesh_bumpy_sphere(x->c, &x->B, 4, 0.2), LAM_OK);
  x->nf = x->S->nf;
  x->nv = x->S->nv;
  assert_int_equal(x->B->nf, x->nf);
  size_t nv = (size_t)x->nv;
  x->J = malloc(sizeof(double) * 3 * nv);
  x->Y = malloc(sizeof(double) * 3 * nv);
  assert_true(x->J && x->Y);
  tl_rng r = {41};
  double h = 0.3 * lam_mesh_mean_edge(x->B);
  for (size_t k = 0; k < 3 * nv; k++) x->J[k] = x->B->V[k] + h * (tl_urand(&r) - 0.5);
  for (size_t v = 0; v < nv; v++) {
    const double *p = x->S->V + 3 * v;
    double a = 1.1 * p[2], c = cos(a), s = sin(a);
    x->Y[3 * v] = (1 + 0.4 * p[2]) * (c * p[0] - s * p[1]) + 5;
    x->Y[3 * v + 1] = (1 + 0.4 * p[2]) * (s * p[0] + c * p[1]);
    x->Y[3 * v + 2] = 0.7 * p[2] + 0.2 * p[0] * p[0];
  }
  tl_geom_make(&x->g, x->S);
  *state = x;
  return 0;
}

static int teardown(void **state) {
  agree *x = *state;
  if (!x) return 0;
  lam_ctx_free(x->c);
  lam_ctx_free(x->cl);
  lam_mesh_free(x->S);
  lam_mesh_free(x->B);
  free(x->J);
  free(x->Y);
  tl_geom_free(&x->g);
  free(x);
  return 0;
}

/* K of the mesh levels S -> B and B -> J (one array of 2 #F), by C */
static double *mesh_levels(agree *x) {
  size_t nf = (size_t)x->nf;
  double *K = malloc(sizeof(double) * 18 * nf);
  assert_non_null(K);
  assert_int_equal(lam__k_encode(x->c, x->nv, x->S->V, x->B->V, x->nf, x->S->F, x->g.frame,
                                 1e-8, K, NULL, NULL), LAM_OK);
  assert_int_equal(lam__k_encode(x->c, x->nv, x->B->V, x->J, x->nf, x->S->F, x->g.frame, 1e-8,
                                 K + 9 * nf, NULL, NULL), LAM_OK);
  return K;
}

/* random matrices: stretches times rotations (both det signs), gaussians,
 * near -R */
static double *random_K(int n, uint64_t seed) {
  double *K = malloc(sizeof(double) * 9 * (size_t)n);
  assert_non_null(K);
  tl_rng r = {seed};
  for (int i = 0; i < n; i++) {
    double *k = K + 9 * i;
    double e = 1e-6;
    if (i % 7 == 6) /* near -R: the CL polar redoes these by Jacobi */
      tl_svd_mat(&r, k, -(1 + e * tl_nrand(&r)), -(1 + e * tl_nrand(&r)),
                 -(1 + e * tl_nrand(&r)));
    else if (i % 3 == 2)
      for (int e = 0; e < 9; e++) k[e] = tl_nrand(&r);
    else
      tl_svd_mat(&r, k, exp(0.7 * tl_nrand(&r)), exp(0.7 * tl_nrand(&r)),
                 (i % 3 ? -1 : 1) * exp(0.7 * tl_nrand(&r)));
  }
  return K;
}

static void test_agree_encode(void **state) {
  agree *x = *state;
  if (!x) skip();
  size_t nf = (size_t)x->nf;
  double *Kc = malloc(sizeof(double) * 9 * nf), *Kl = malloc(sizeof(double) * 9 * nf);
  uint8_t *fc = malloc(nf), *fl = malloc(nf);
  /* two mesh pairs, then degenerate triangles (collapsed, NaN) in the
   * finer surface and in the coarser one */
  double *Jd = malloc(sizeof(double) * 3 * (size_t)x->nv);
  memcpy(Jd, x->J, sizeof(double) * 3 * (size_t)x->nv);
  const int32_t *F3 = x->S->F + 9;
  for (int c = 0; c < 3; c++) Jd[3 * F3[1] + c] = Jd[3 * F3[0] + c];
  Jd[3 * x->S->F[3 * 100]] = NAN;
  const double *pairs[4][2] = {{x->S->V, x->B->V}, {x->B->V, x->J}, {x->J, Jd}, {Jd, x->J}};
  for (int p = 0; p < 4; p++) {
    int32_t cc = -1, cl = -2;
    assert_int_equal(lam__k_encode(x->c, x->nv, pairs[p][0], pairs[p][1], x->nf, x->S->F,
                                   x->g.frame, 1e-8, Kc, fc, &cc), LAM_OK);
    assert_int_equal(lam__k_encode(x->cl, x->nv, pairs[p][0], pairs[p][1], x->nf, x->S->F,
                                   x->g.frame, 1e-8, Kl, fl, &cl), LAM_OK);
    check("encode", Kl, Kc, 9 * nf);
    check_flags("encode", fl, fc, nf, cl, cc);
    if (p < 2) assert_int_equal(cc, 0);
    if (p >= 2) assert_true(cc >= 2); /* the NaN vertex's triangles */
    /* collapsed in B only: encoded (finite, unflagged), singular, and it
     * maps A's edges onto B's (one of them zero); collapsed in A: K = I,
     * flagged */
    const double *k = Kc + 27, *Q = x->g.frame + 27, *a = pairs[p][0], *b = pairs[p][1];
    if (p == 2) {
      assert_int_equal(fc[3], LAM_LV_COLLAPSED);
      for (int j = 1; j < 3; j++) {
        double e[3], q[3], r[3], g[3]; /* H e = Q0 K Q0^T e */
        for (int c = 0; c < 3; c++) e[c] = a[3 * F3[j] + c] - a[3 * F3[0] + c];
        tl_matvec_t(q, Q, e);
        tl_matvec(r, k, q);
        tl_matvec(g, Q, r);
        for (int c = 0; c < 3; c++)
          assert_true(fabs(g[c] - (b[3 * F3[j] + c] - b[3 * F3[0] + c])) <= 1e-12);
      }
      assert_true(fabs(tl_det(k)) <= 1e-12);
    }
    if (p == 3) {
      assert_int_equal(fc[3], LAM_LV_DEGENERATE);
      for (int i = 0; i < 9; i++) assert_true(k[i] == (i % 4 == 0 ? 1.0 : 0.0));
    }
  }
  /* counts without a flags array */
  int32_t cl = -1;
  assert_int_equal(lam__k_encode(x->cl, x->nv, Jd, x->J, x->nf, x->S->F, x->g.frame, 1e-8, Kl,
                                 NULL, &cl), LAM_OK);
  int32_t cc = 0;
  for (size_t i = 0; i < nf; i++) cc += (fc[i] & LAM_LV_DEGENERATE) != 0;
  assert_int_equal(cl, cc);
  free(Kc); free(Kl); free(fc); free(fl); free(Jd);
}

static void test_agree_polar(void **state) {
  agree *x = *state;
  if (!x) skip();
  double *Km = mesh_levels(x);
  int nr = 60005; /* not a multiple of LAM_LV_CHUNK: a partial last chunk */
  double *Kr = random_K(nr, 43);
  const double *sets[2] = {Km, Kr};
  const int sizes[2] = {2 * x->nf, nr};
  for (int t = 0; t < 2; t++) {
    size_t n = (size_t)sizes[t];
    double *qc = malloc(sizeof(double) * 4 * n), *ql = malloc(sizeof(double) * 4 * n);
    double *Sc = malloc(sizeof(double) * 9 * n), *Sl = malloc(sizeof(double) * 9 * n);
    uint8_t *fc = malloc(n), *fl = malloc(n);
    int32_t cc = -1, cl = -2;
    assert_int_equal(lam__k_polar(x->c, (int32_t)n, sets[t], qc, Sc, fc, &cc), LAM_OK);
    assert_int_equal(lam__k_polar(x->cl, (int32_t)n, sets[t], ql, Sl, fl, &cl), LAM_OK);
    check(t ? "polar q (random)" : "polar q (mesh levels)", ql, qc, 4 * n);
    check(t ? "polar S (random)" : "polar S (mesh levels)", Sl, Sc, 9 * n);
    check_flags("polar", fl, fc, n, cl, cc);
    if (t == 1) assert_true(cc > 0 && cc < (int32_t)n);
    free(qc); free(ql); free(Sc); free(Sl); free(fc); free(fl);
  }
  free(Km);
  free(Kr);
}

static void test_agree_weight(void **state) {
  agree *x = *state;
  if (!x) skip();
  double *Km = mesh_levels(x);
  int nr = 30003;
  double *Kr = random_K(nr, 47);
  const double *sets[2] = {Km, Kr};
  const int sizes[2] = {2 * x->nf, nr};
  for (int t = 0; t < 2; t++) {
    size_t n = (size_t)sizes[t];
    double *at = malloc(sizeof(double) * n), *Hc = malloc(sizeof(double) * 9 * n);
    double *Hl = malloc(sizeof(double) * 9 * n), *q = malloc(sizeof(double) * 4 * n);
    double *S = malloc(sizeof(double) * 9 * n);
    uint8_t *mask = malloc(n), *fc = malloc(n), *fl = malloc(n);
    tl_rng r = {53};
    for (size_t i = 0; i < n; i++) {
      at[i] = -1.5 + 4.5 * tl_urand(&r);
      mask[i] = tl_urand(&r) < 0.8;
    }
    assert_int_equal(lam__k_polar(x->c, (int32_t)n, sets[t], q, S, NULL, NULL), LAM_OK);
    /* scalar / per-triangle weight, with and without mask and inversion */
    for (int v = 0; v < 4; v++) {
      lam__weight w = {v == 0 ? 0.6 : 2.5, v & 1 ? at : NULL, v >= 2, v >= 1 ? mask : NULL};
      int32_t cc = -1, cl = -2;
      assert_int_equal(lam__k_polar_weight(x->c, (int32_t)n, sets[t], &w, Hc, fc, &cc), LAM_OK);
      assert_int_equal(lam__k_polar_weight(x->cl, (int32_t)n, sets[t], &w, Hl, fl, &cl), LAM_OK);
      check("polar+weight H", Hl, Hc, 9 * n);
      check_flags("polar+weight", fl, fc, n, cl, cc);
      assert_int_equal(lam__k_weight(x->c, (int32_t)n, q, S, &w, Hc), LAM_OK);
      assert_int_equal(lam__k_weight(x->cl, (int32_t)n, q, S, &w, Hl), LAM_OK);
      check("weight H", Hl, Hc, 9 * n);
    }
    free(at); free(Hc); free(Hl); free(q); free(S); free(mask); free(fc); free(fl);
  }
  free(Km);
  free(Kr);
}

static void test_agree_compose(void **state) {
  agree *x = *state;
  if (!x) skip();
  size_t nf = (size_t)x->nf;
  enum { NL = 3 };
  double *H = malloc(sizeof(double) * 9 * nf * NL);
  double *Km = mesh_levels(x);
  memcpy(H, Km, sizeof(double) * 18 * nf);
  tl_rng r = {59};
  for (size_t k = 0; k < 9 * nf; k++) H[18 * nf + k] = ((k % 9) % 4 == 0) + 0.3 * tl_nrand(&r);
  int8_t *order = malloc(nf * NL);
  for (size_t i = 0; i < nf * NL; i++) order[i] = (int8_t)((int)(tl_urand(&r) * (NL + 1)) - 1);
  double *Kc = malloc(sizeof(double) * 9 * nf), *Kl = malloc(sizeof(double) * 9 * nf);
  for (int o = 0; o < 2; o++) {
    assert_int_equal(lam__k_compose(x->c, x->nf, NL, H, o ? order : NULL, Kc), LAM_OK);
    assert_int_equal(lam__k_compose(x->cl, x->nf, NL, H, o ? order : NULL, Kl), LAM_OK);
    check(o ? "compose (per-triangle order)" : "compose", Kl, Kc, 9 * nf);
  }
  assert_int_equal(lam__k_compose(x->cl, x->nf, 0, NULL, NULL, Kl), LAM_OK);
  assert_int_equal(lam__k_compose(x->c, x->nf, 0, NULL, NULL, Kc), LAM_OK);
  check("compose (no level)", Kl, Kc, 9 * nf);
  free(H); free(Km); free(order); free(Kc); free(Kl);
}

/* the fused weight / mask steps of compose: CL vs C, and each equal
 * (bitwise) to the unfused weight then compose of [H, C] on its own device */
static void test_agree_weight_mul(void **state) {
  agree *x = *state;
  if (!x) skip();
  int nr = 30013; /* a partial last chunk of 13: one full vector of 8 in it */
  size_t n = (size_t)nr;
  double *K = random_K(nr, 61), *C0 = random_K(nr, 67);
  double *q = malloc(sizeof(double) * 4 * n), *S = malloc(sizeof(double) * 9 * n);
  double *at = malloc(sizeof(double) * n), *HC = malloc(sizeof(double) * 18 * n);
  double *Cc = malloc(sizeof(double) * 9 * n), *Cl = malloc(sizeof(double) * 9 * n);
  double *Ku = malloc(sizeof(double) * 9 * n);
  uint8_t *mask = malloc(n);
  tl_rng r = {71};
  for (size_t i = 0; i < n; i++) {
    at[i] = -1.5 + 4.5 * tl_urand(&r);
    mask[i] = tl_urand(&r) < 0.7;
  }
  assert_int_equal(lam__k_polar(x->c, nr, K, q, S, NULL, NULL), LAM_OK);
  lam_ctx *dev[2] = {x->c, x->cl};
  double *out[2] = {Cc, Cl};
  for (int v = 0; v < 4; v++) {
    lam__weight w = {v == 0 ? 0.6 : 2.5, v & 1 ? at : NULL, v >= 2, v >= 1 ? mask : NULL};
    for (int d = 0; d < 2; d++) {
      memcpy(out[d], C0, sizeof(double) * 9 * n);
      assert_int_equal(lam__k_weight_mul(dev[d], nr, q, S, &w, out[d]), LAM_OK);
      /* unfused: H = weight, then compose [C0 (as level 0), H] */
      memcpy(HC, C0, sizeof(double) * 9 * n);
      assert_int_equal(lam__k_weight(dev[d], nr, q, S, &w, HC + 9 * n), LAM_OK);
      assert_int_equal(lam__k_compose(dev[d], nr, 2, HC, NULL, Ku), LAM_OK);
      assert_true(fx_maxabs(out[d], Ku, 9 * n) == 0);
    }
    check("weight*C", Cl, Cc, 9 * n);
  }
  /* mask_mul of 0..4 levels (K, C0, K, C0 with masks on the odd ones),
   * onto C0 or from I; equal bitwise to a chain of one-level steps */
  const double *Kv[4] = {K, C0, K, C0};
  const uint8_t *mv[4] = {NULL, mask, NULL, mask};
  for (int nk = 0; nk <= 4; nk++)
    for (int first = 0; first < 2; first++) {
      for (int d = 0; d < 2; d++) {
        memcpy(out[d], C0, sizeof(double) * 9 * n);
        assert_int_equal(lam__k_mask_mul(dev[d], nr, nk, Kv, mv, first, out[d]), LAM_OK);
        memcpy(Ku, C0, sizeof(double) * 9 * n);
        if (first) assert_int_equal(lam__k_mask_mul(dev[d], nr, 0, NULL, NULL, 1, Ku), LAM_OK);
        for (int l = 0; l < nk; l++)
          assert_int_equal(lam__k_mask_mul(dev[d], nr, 1, Kv + l, mv + l, 0, Ku), LAM_OK);
        assert_true(fx_maxabs(out[d], Ku, 9 * n) == 0);
      }
      check("mask*C", Cl, Cc, 9 * n);
    }
  /* one step from I is the masked level itself */
  assert_int_equal(lam__k_mask_mul(x->cl, nr, 1, Kv + 1, mv + 1, 1, Cl), LAM_OK);
  for (size_t i = 0; i < n; i++)
    for (int e = 0; e < 9; e++)
      assert_true(Cl[9 * i + e] == (mask[i] ? C0[9 * i + e] : (double)(e % 4 == 0)));
  free(K); free(C0); free(q); free(S); free(at); free(HC); free(Cc); free(Cl); free(Ku);
  free(mask);
}

static void test_agree_deform(void **state) {
  agree *x = *state;
  if (!x) skip();
  size_t nf = (size_t)x->nf;
  double *Km = mesh_levels(x), *K = malloc(sizeof(double) * 9 * nf);
  assert_int_equal(lam__k_compose(x->c, x->nf, 2, Km, NULL, K), LAM_OK);
  double *out[2][3];
  uint8_t *fl[2];
  for (int d = 0; d < 2; d++) {
    for (int k = 0; k < 3; k++) out[d][k] = malloc(sizeof(double) * 9 * nf);
    fl[d] = malloc(nf);
  }
  /* a collapsed triangle in the warped base */
  double *Yd = malloc(sizeof(double) * 3 * (size_t)x->nv);
  memcpy(Yd, x->Y, sizeof(double) * 3 * (size_t)x->nv);
  const int32_t *F7 = x->S->F + 21;
  for (int c = 0; c < 3; c++) Yd[3 * F7[2] + c] = Yd[3 * F7[1] + c] = Yd[3 * F7[0] + c];
  const double *bases[3] = {x->S->V, x->Y, Yd};
  for (int b = 0; b < 3; b++)
    for (int mode = 0; mode < 3; mode++) {
      lam__deform_in in = {x->nv, bases[b], x->nf, x->S->F, x->g.flags, x->g.frame, x->g.tg,
                           K, mode, x->g.gt, NULL};
      int32_t cnt[2];
      for (int d = 0; d < 2; d++) {
        lam__deform_out o = {out[d][0], out[d][1], out[d][2], fl[d], NULL};
        assert_int_equal(lam__k_deform(d ? x->cl : x->c, &in, &o, &cnt[d]), LAM_OK);
      }
      check("deform W", out[1][0], out[0][0], 9 * nf);
      check("deform Q'", out[1][1], out[0][1], 9 * nf);
      check("deform D", out[1][2], out[0][2], 9 * nf);
      check_flags("deform", fl[1], fl[0], nf, cnt[1], cnt[0]);
      if (b == 2) assert_true(cnt[0] >= 1);
      /* W alone (no Q', D, flags) is the same W */
      lam__deform_out o1 = {out[1][1], NULL, NULL, NULL, NULL};
      assert_int_equal(lam__k_deform(x->cl, &in, &o1, NULL), LAM_OK);
      assert_true(fx_maxabs(out[1][1], out[1][0], 9 * nf) == 0);
      /* the divergence's corner terms instead of W: the twin's bitwise, and
       * W_f g_{f,c} to rounding (|W| |g| scale); 0 on dropped triangles */
      for (int d = 0; d < 2; d++) {
        lam__deform_out ob = {NULL, NULL, NULL, fl[d], out[d][1]};
        assert_int_equal(lam__k_deform(d ? x->cl : x->c, &in, &ob, NULL), LAM_OK);
      }
      assert_memory_equal(out[1][1], out[0][1], sizeof(double) * 9 * nf);
      /* the CL kernel's mark for the twin's redo of the collapsed one is gone */
      assert_memory_equal(fl[1], fl[0], nf);
      double worst = 0;
      for (size_t f = 0; f < nf; f++)
        for (int c = 0; c < 3; c++) {
          const double *gc = x->g.g + 9 * f + 3 * c;
          double gn = sqrt(gc[0] * gc[0] + gc[1] * gc[1] + gc[2] * gc[2]);
          for (int r = 0; r < 3; r++) {
            const double *w = out[0][0] + 9 * f + 3 * r;
            double t = w[0] * gc[0] + w[1] * gc[1] + w[2] * gc[2];
            double wn = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
            double e = fabs(t - out[0][1][9 * f + 3 * c + r]), s = wn * gn;
            if (!(x->g.flags[f] & LAM_TRI_KEPT)) assert_true(out[0][1][9 * f + 3 * c + r] == 0);
            if (s > 0 && e / s > worst) worst = e / s;
            assert_true(e <= 1e-14 * s);
          }
        }
      if (b == 0 && mode == 0) printf("  deform B vs W g: worst %.3g of |W| |g|\n", worst);
    }
  /* a weighted level fused in (per-triangle weights past 1 and below 0, a
   * mask, inverted; onto the composite K or onto I; the base with the
   * collapsed triangle): bitwise weight_mul, then the corner terms, on
   * either device */
  double *q = malloc(sizeof(double) * 4 * nf), *S = malloc(sizeof(double) * 9 * nf);
  double *at = malloc(sizeof(double) * nf), *C = malloc(sizeof(double) * 9 * nf);
  uint8_t *mask = malloc(nf);
  assert_int_equal(lam__k_polar(x->c, x->nf, Km, q, S, NULL, NULL), LAM_OK);
  for (size_t f = 0; f < nf; f++) {
    at[f] = -0.7 + 2.9 * (double)(f % 13) / 12.0;
    mask[f] = f % 5 != 0;
  }
  for (int withC = 0; withC < 2; withC++) {
    lam__deform_level lev = {q, S, {0.6, withC ? at : NULL, withC, withC ? mask : NULL}};
    if (withC)
      memcpy(C, K, sizeof(double) * 9 * nf);
    else
      for (size_t f = 0; f < nf; f++)
        for (int e = 0; e < 9; e++) C[9 * f + e] = e % 4 == 0;
    assert_int_equal(lam__k_weight_mul(x->c, x->nf, q, S, &lev.w, C), LAM_OK);
    lam__deform_in in = {x->nv, withC ? Yd : x->Y, x->nf, x->S->F, x->g.flags, x->g.frame,
                         x->g.tg, C, LAM_DEFORM_AREA, x->g.gt, NULL};
    lam__deform_out ob = {NULL, NULL, NULL, fl[0], out[0][0]};
    assert_int_equal(lam__k_deform(x->c, &in, &ob, NULL), LAM_OK);
    in.K = withC ? K : NULL;
    in.lev = &lev;
    /* all triangles, then a prefix that ends in a partial chunk */
    for (int part = 0; part < 2; part++) {
      size_t m = part ? nf - 5 : nf;
      in.nf = (int32_t)m;
      for (int d = 0; d < 2; d++) {
        memset(out[d][1], 0, sizeof(double) * 9 * nf);
        lam__deform_out of = {NULL, NULL, NULL, fl[1], out[d][1]};
        assert_int_equal(lam__k_deform(d ? x->cl : x->c, &in, &of, NULL), LAM_OK);
        assert_memory_equal(out[d][1], out[0][0], sizeof(double) * 9 * m);
        assert_memory_equal(fl[1], fl[0], m);
        for (size_t e = 9 * m; e < 9 * nf; e++) assert_true(out[d][1][e] == 0);
      }
    }
  }
  free(q); free(S); free(at); free(C); free(mask);
  for (int d = 0; d < 2; d++) {
    for (int k = 0; k < 3; k++) free(out[d][k]);
    free(fl[d]);
  }
  free(Yd); free(Km); free(K);
  printf("worst CL-vs-C difference over all kernels: %.3g\n", worst_all);
}

int tl_group_agree(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_agree_encode),  cmocka_unit_test(test_agree_polar),
      cmocka_unit_test(test_agree_weight),  cmocka_unit_test(test_agree_compose),
      cmocka_unit_test(test_agree_weight_mul), cmocka_unit_test(test_agree_deform),
  };
  return cmocka_run_group_tests_name("levels_agree", tests, setup, teardown);
}
