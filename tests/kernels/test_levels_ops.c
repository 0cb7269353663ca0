/* test_levels_ops.c — properties of the level kernels other than the polar
 * decomposition itself (levels.h, DESIGN §3-5), on the C twin and on OpenCL:
 * weight / invert / mask, compose, encode, deform. Every expectation is
 * computed here independently (Rodrigues rotations, explicit products). */
#include "test_levels.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static lam_device dev_c = LAM_DEVICE_C, dev_cl = LAM_DEVICE_CL;
#define DEV(state) (*(lam_device *)*(state))

/* H of n matrices through the fused kernel, with a scalar weight */
static void pw(lam_ctx *ctx, int n, const double *K, double a, int inv, double *H) {
  lam__weight w = {a, NULL, inv, NULL};
  assert_int_equal(lam__k_polar_weight(ctx, n, K, &w, H, NULL, NULL), LAM_OK);
}

/* K = R_true S_true with known parts */
static void rand_rs(tl_rng *r, double K[9], double R[9], double S[9], double spread) {
  double V[9], D[9] = {0}, T[9];
  for (int k = 0; k < 3; k++) D[4 * k] = exp(spread * tl_nrand(r));
  tl_rand_rot(r, V, NULL);
  tl_mul(T, V, D);
  tl_mul_nt(S, T, V);
  tl_rand_rot(r, R, NULL);
  tl_mul(K, R, S);
}

/* ---- weight ---------------------------------------------------------------- */

static void test_weight_endpoints(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  enum { N = 2000 };
  static double K[9 * N], R[9 * N], S[9 * N], H[9 * N];
  tl_rng r = {7};
  for (int i = 0; i < N; i++) rand_rs(&r, K + 9 * i, R + 9 * i, S + 9 * i, 0.4);
  double I[9];
  tl_ident(I);
  /* a = 0: exactly the identity */
  pw(ctx, N, K, 0.0, 0, H);
  for (int i = 0; i < N; i++) assert_true(tl_diff9(H + 9 * i, I) == 0);
  /* a = 1: K */
  pw(ctx, N, K, 1.0, 0, H);
  for (int i = 0; i < N; i++)
    assert_true(tl_diff9(H + 9 * i, K + 9 * i) <= 1e-12 * tl_maxabs9(K + 9 * i));
  /* a = 2: R^2 ((1 - 2) I + 2 S) */
  pw(ctx, N, K, 2.0, 0, H);
  for (int i = 0; i < N; i++) {
    double R2[9], B[9], E[9];
    tl_mul(R2, R + 9 * i, R + 9 * i);
    for (int k = 0; k < 9; k++) B[k] = 2 * S[9 * i + k] - (k % 4 == 0);
    tl_mul(E, R2, B);
    assert_true(tl_diff9(H + 9 * i, E) <= 1e-12 * tl_maxabs9(E));
  }
  /* mask 0 => I, mask 1 => K^a; per-triangle weights override a */
  static uint8_t mask[N];
  static double at[N];
  for (int i = 0; i < N; i++) {
    mask[i] = (uint8_t)(i % 3 != 0);
    at[i] = i % 2 ? 1.0 : 0.0;
  }
  lam__weight w = {0.3, at, 0, mask};
  assert_int_equal(lam__k_polar_weight(ctx, N, K, &w, H, NULL, NULL), LAM_OK);
  for (int i = 0; i < N; i++) {
    const double *want = (mask[i] && at[i] == 1.0) ? K + 9 * i : I;
    assert_true(tl_diff9(H + 9 * i, want) <= 1e-12 * tl_maxabs9(want));
  }
  lam_ctx_free(ctx);
}

/* Pure rotations: R^a R^b = R^(a+b), (R^(1/2))^2 = R, R^2 = R R, R^-1 = R^T,
 * invert twice = identity, and R^a = the rotation by a*theta about R's axis
 * for theta near 0 and near pi, continuous in a. */
static void test_weight_rotations(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  enum { N = 600 };
  static double K[9 * N], ax[3 * N], th[N], Ha[9 * N], Hb[9 * N], Hab[9 * N];
  tl_rng r = {11};
  for (int i = 0; i < N; i++) {
    tl_unit3(&r, ax + 3 * i);
    int kind = i % 3;
    th[i] = kind == 0 ? TL_PI * tl_urand(&r)                      /* anywhere */
            : kind == 1 ? pow(10, -12 + 9 * tl_urand(&r))         /* near 0 */
                        : TL_PI - pow(10, -9 + 6 * tl_urand(&r)); /* near pi */
    tl_axis_angle(K + 9 * i, NULL, ax + 3 * i, th[i]);
  }
  const double ab[][2] = {{0.3, 0.45}, {1.5, 1.0}, {-0.7, 2.2}, {2.5, -1.25}, {0.5, 0.5}};
  for (size_t t = 0; t < sizeof ab / sizeof ab[0]; t++) {
    double a = ab[t][0], b = ab[t][1];
    pw(ctx, N, K, a, 0, Ha);
    pw(ctx, N, K, b, 0, Hb);
    pw(ctx, N, K, a + b, 0, Hab);
    for (int i = 0; i < N; i++) {
      double P[9], E[9];
      tl_mul(P, Ha + 9 * i, Hb + 9 * i);
      assert_true(tl_diff9(P, Hab + 9 * i) <= 1e-12);
      /* against Rodrigues with angle a*theta about the same axis */
      tl_axis_angle(E, NULL, ax + 3 * i, a * th[i]);
      double e = tl_diff9(Ha + 9 * i, E);
      if (!(e <= 1e-12)) fail_msg("R^%g at theta %.17g: off by %.3g", a, th[i], e);
    }
  }
  /* a = 2: K K; a = -1 and invert: K^T; invert of the inverse: K */
  pw(ctx, N, K, 2.0, 0, Ha);
  pw(ctx, N, K, -1.0, 0, Hb);
  pw(ctx, N, K, 1.0, 1, Hab);
  for (int i = 0; i < N; i++) {
    double KK[9], Kt[9], I[9];
    tl_mul(KK, K + 9 * i, K + 9 * i);
    tl_ident(I);
    tl_mul_tn(Kt, K + 9 * i, I);
    assert_true(tl_diff9(Ha + 9 * i, KK) <= 1e-12);
    assert_true(tl_diff9(Hb + 9 * i, Kt) <= 1e-12);
    assert_true(tl_diff9(Hab + 9 * i, Kt) <= 1e-12);
  }
  pw(ctx, N, Hab, 1.0, 1, Ha);
  for (int i = 0; i < N; i++) assert_true(tl_diff9(Ha + 9 * i, K + 9 * i) <= 1e-12);
  /* continuity in a near theta = pi and theta = 0: a step of 1e-7 in a moves
   * H by at most ~theta * 1e-7 */
  static double at0[N], at1[N];
  for (int i = 0; i < N; i++) {
    at0[i] = 0.37 + 0.01 * (i % 7);
    at1[i] = at0[i] + 1e-7;
  }
  lam__weight w0 = {0, at0, 0, NULL}, w1 = {0, at1, 0, NULL};
  assert_int_equal(lam__k_polar_weight(ctx, N, K, &w0, Ha, NULL, NULL), LAM_OK);
  assert_int_equal(lam__k_polar_weight(ctx, N, K, &w1, Hb, NULL, NULL), LAM_OK);
  for (int i = 0; i < N; i++)
    assert_true(tl_diff9(Ha + 9 * i, Hb + 9 * i) <= 2 * 1e-7 * th[i] + 1e-15);
  lam_ctx_free(ctx);
}

/* With stretch: invert twice gives K back; polar then weight equals the fused
 * kernel; per-triangle weights equal scalar runs. */
static void test_weight_invert_stretch(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  enum { N = 1000 };
  static double K[9 * N], R[9 * N], S[9 * N], H1[9 * N], H2[9 * N], q[4 * N], Sp[9 * N];
  static double at[N];
  tl_rng r = {13};
  for (int i = 0; i < N; i++) rand_rs(&r, K + 9 * i, R + 9 * i, S + 9 * i, 0.5);
  pw(ctx, N, K, 1.0, 1, H1);
  for (int i = 0; i < N; i++) { /* R^T S */
    double E[9];
    tl_mul_tn(E, R + 9 * i, S + 9 * i);
    assert_true(tl_diff9(H1 + 9 * i, E) <= 1e-12 * tl_maxabs9(E));
  }
  pw(ctx, N, H1, 1.0, 1, H2);
  for (int i = 0; i < N; i++)
    assert_true(tl_diff9(H2 + 9 * i, K + 9 * i) <= 1e-12 * tl_maxabs9(K + 9 * i));
  /* split (polar, weight) = fused, with per-triangle weights and inversion */
  for (int i = 0; i < N; i++) at[i] = -1 + 4 * tl_urand(&r);
  lam__weight w = {0, at, 1, NULL};
  assert_int_equal(lam__k_polar(ctx, N, K, q, Sp, NULL, NULL), LAM_OK);
  assert_int_equal(lam__k_weight(ctx, N, q, Sp, &w, H1), LAM_OK);
  assert_int_equal(lam__k_polar_weight(ctx, N, K, &w, H2, NULL, NULL), LAM_OK);
  assert_true(fx_maxabs(H1, H2, 9 * (size_t)N) <= 1e-14 * 64);
  for (int i = 0; i < N; i += 97) {
    double Hs[9];
    pw(ctx, 1, K + 9 * i, at[i], 1, Hs);
    assert_true(tl_diff9(Hs, H2 + 9 * i) <= 1e-14 * 64);
  }
  lam_ctx_free(ctx);
}

/* ---- compose ----------------------------------------------------------------- */

static void test_compose(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  enum { NF = 257, NL = 4 };
  static double H[NL * NF * 9], K[NF * 9];
  static int8_t order[NF * NL];
  tl_rng r = {17};
  for (int k = 0; k < NL * NF * 9; k++) H[k] = tl_nrand(&r) + ((k % 9) % 4 == 0 ? 1 : 0);
#define HL(l, f) (H + 9 * ((size_t)(l) * NF + (size_t)(f)))
  /* default order: H3 H2 H1 H0 */
  assert_int_equal(lam__k_compose(ctx, NF, NL, H, NULL, K), LAM_OK);
  for (int f = 0; f < NF; f++) {
    double E[9];
    tl_mul(E, HL(1, f), HL(0, f));
    tl_mul(E, HL(2, f), E);
    tl_mul(E, HL(3, f), E);
    assert_true(tl_diff9(K + 9 * f, E) <= 1e-13 * tl_maxabs9(E));
  }
  /* custom orders and omissions: random permutations of a random subset */
  for (int f = 0; f < NF; f++) {
    int8_t p[NL] = {0, 1, 2, 3};
    for (int i = NL - 1; i > 0; i--) {
      int j = (int)(tl_urand(&r) * (i + 1));
      int8_t t = p[i];
      p[i] = p[j];
      p[j] = t;
    }
    for (int k = 0; k < NL; k++) order[f * NL + k] = tl_urand(&r) < 0.25 ? -1 : p[k];
  }
  assert_int_equal(lam__k_compose(ctx, NF, NL, H, order, K), LAM_OK);
  for (int f = 0; f < NF; f++) {
    double E[9];
    tl_ident(E);
    for (int k = 0; k < NL; k++)
      if (order[f * NL + k] >= 0) tl_mul(E, HL(order[f * NL + k], f), E);
    assert_true(tl_diff9(K + 9 * f, E) <= 1e-13 * fmax(1, tl_maxabs9(E)));
  }
  /* a 3-level order written out: [2, -1, 0, 1] = H1 H0 H2 */
  int8_t o1[NL] = {2, -1, 0, 1};
  for (int f = 0; f < NF; f++) memcpy(order + f * NL, o1, NL);
  assert_int_equal(lam__k_compose(ctx, NF, NL, H, order, K), LAM_OK);
  {
    double E[9];
    tl_mul(E, HL(1, 5), HL(0, 5));
    tl_mul(E, E, HL(2, 5));
    assert_true(tl_diff9(K + 9 * 5, E) <= 1e-13 * tl_maxabs9(E));
  }
  /* no levels: I; an order entry out of range: LAM_EINVAL naming it */
  double I[9];
  tl_ident(I);
  assert_int_equal(lam__k_compose(ctx, NF, 0, NULL, NULL, K), LAM_OK);
  for (int f = 0; f < NF; f++) assert_true(tl_diff9(K + 9 * f, I) == 0);
  order[3 * NL + 2] = NL;
  assert_int_equal(lam__k_compose(ctx, NF, NL, H, order, K), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "triangle 3"));
#undef HL
  lam_ctx_free(ctx);
}

/* ---- encode ------------------------------------------------------------------ */

static void encode(lam_ctx *ctx, const lam_mesh *A, const double *B, const double *Q0,
                   double *K, uint8_t *fl, int32_t *ndeg) {
  assert_int_equal(lam__k_encode(ctx, A->nv, A->V, B, A->nf, A->F, Q0, 1e-8, K, fl, ndeg),
                   LAM_OK);
}

/* K of triangle t maps Q0^T(a1 - a0), Q0^T(a2 - a0), Q0^T n_A onto B's,
 * with n_B = nb (for the frames of A, Q0^T n_A = e3). */
static void check_maps(const lam_mesh *A, const double *B, const int32_t *t, const double *Q,
                       const double *Kf, const double nb[3]) {
  double ea[3][3], eb[3][3], x[3], y[3], z[3];
  for (int c = 0; c < 3; c++) {
    ea[0][c] = A->V[3 * t[1] + c] - A->V[3 * t[0] + c];
    ea[1][c] = A->V[3 * t[2] + c] - A->V[3 * t[0] + c];
    eb[0][c] = B[3 * t[1] + c] - B[3 * t[0] + c];
    eb[1][c] = B[3 * t[2] + c] - B[3 * t[0] + c];
    ea[2][c] = Q[3 * c + 2];
    eb[2][c] = nb[c];
  }
  for (int e = 0; e < 3; e++) {
    tl_matvec_t(x, Q, ea[e]);
    tl_matvec(y, Kf, x);
    tl_matvec_t(z, Q, eb[e]);
    for (int c = 0; c < 3; c++) assert_true(fabs(y[c] - z[c]) <= 1e-12);
  }
  assert_true(fabs(x[0]) <= 1e-15 && fabs(x[1]) <= 1e-15 && fabs(x[2] - 1) <= 1e-15);
}

static void test_encode(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  lam_mesh *A = NULL, *Bm = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &A, 3, 0.15), LAM_OK);
  assert_int_equal(lam_mesh_sphere(ctx, &Bm, 3, 1.3), LAM_OK);
  int32_t nf = A->nf, nv = A->nv;
  tl_geom g;
  tl_geom_make(&g, A);
  double *K = malloc(sizeof(double) * 9 * (size_t)nf);
  double *K2 = malloc(sizeof(double) * 9 * (size_t)nf);
  double *X = malloc(sizeof(double) * 3 * (size_t)nv);
  uint8_t *fl = malloc((size_t)nf);
  int32_t ndeg = -1;
  double I[9];
  tl_ident(I);
  /* B = A: identity */
  encode(ctx, A, A->V, g.frame, K, fl, &ndeg);
  assert_int_equal(ndeg, 0);
  for (int32_t f = 0; f < nf; f++) assert_true(tl_diff9(K + 9 * f, I) <= 1e-12);
  /* K maps A's edges and normal onto B's */
  encode(ctx, A, Bm->V, g.frame, K, fl, &ndeg);
  assert_int_equal(ndeg, 0);
  for (int32_t f = 0; f < nf; f++) {
    const int32_t *t = A->F + 3 * f;
    double u[3], v[3], nb[3];
    for (int c = 0; c < 3; c++) {
      u[c] = Bm->V[3 * t[1] + c] - Bm->V[3 * t[0] + c];
      v[c] = Bm->V[3 * t[2] + c] - Bm->V[3 * t[0] + c];
    }
    nb[0] = u[1] * v[2] - u[2] * v[1];
    nb[1] = u[2] * v[0] - u[0] * v[2];
    nb[2] = u[0] * v[1] - u[1] * v[0];
    double l = sqrt(nb[0] * nb[0] + nb[1] * nb[1] + nb[2] * nb[2]);
    for (int c = 0; c < 3; c++) nb[c] /= l;
    check_maps(A, Bm->V, t, g.frame + 9 * f, K + 9 * f, nb);
  }
  /* rigid motion B = Rg A + t: H = Rg, so K = Q0^T Rg Q0 */
  double Rg[9], tr[3] = {3.5, -2, 40};
  tl_rng r = {23};
  tl_rand_rot(&r, Rg, NULL);
  for (int32_t v = 0; v < nv; v++) {
    tl_matvec(X + 3 * v, Rg, A->V + 3 * v);
    for (int c = 0; c < 3; c++) X[3 * v + c] += tr[c];
  }
  encode(ctx, A, X, g.frame, K, fl, &ndeg);
  for (int32_t f = 0; f < nf; f++) {
    double E[9];
    tl_mul_tn(E, g.frame + 9 * f, Rg);
    tl_mul(E, E, g.frame + 9 * f);
    assert_true(tl_diff9(K + 9 * f, E) <= 1e-11);
  }
  /* chaining: K(A->C) = K(B->C) K(A->B) for one Q0 (E_C E_A^-1 =
   * E_C E_B^-1 E_B E_A^-1), checked through the compose kernel */
  double *H2 = malloc(sizeof(double) * 18 * (size_t)nf);
  double *Kc = malloc(sizeof(double) * 9 * (size_t)nf);
  encode(ctx, A, Bm->V, g.frame, H2, fl, &ndeg);
  assert_int_equal(lam__k_encode(ctx, nv, Bm->V, X, nf, A->F, g.frame, 1e-8,
                                 H2 + 9 * (size_t)nf, fl, &ndeg), LAM_OK);
  assert_int_equal(lam__k_compose(ctx, nf, 2, H2, NULL, Kc), LAM_OK);
  encode(ctx, A, X, g.frame, K2, fl, &ndeg);
  assert_true(fx_maxrel(Kc, K2, 9 * (size_t)nf) <= 1e-11);
  /* a triangle collapsed in B is encoded with A's normal (finite, singular,
   * A's edges onto B's); one with a NaN corner in B gets I and a flag; the
   * others keep their K exactly */
  encode(ctx, A, Bm->V, g.frame, K2, fl, &ndeg);
  memcpy(X, Bm->V, sizeof(double) * 3 * (size_t)nv);
  int32_t t5 = 5, t9 = 9;
  const int32_t *F5 = A->F + 3 * t5, *F9 = A->F + 3 * t9;
  for (int c = 0; c < 3; c++) X[3 * F5[1] + c] = X[3 * F5[0] + c]; /* B collapses T5 */
  X[3 * F9[2]] = NAN;
  encode(ctx, A, X, g.frame, K, fl, &ndeg);
  int32_t nflag = 0;
  for (int32_t f = 0; f < nf; f++) {
    nflag += (fl[f] & LAM_LV_DEGENERATE) != 0;
    assert_true(tl_finite(K + 9 * f, 9));
  }
  assert_int_equal(ndeg, nflag);
  assert_true(ndeg >= 1);
  assert_int_equal(fl[t5], LAM_LV_COLLAPSED);
  assert_int_equal(fl[t9], LAM_LV_DEGENERATE);
  assert_true(tl_diff9(K + 9 * t9, I) == 0);
  const double *Q5 = g.frame + 9 * t5;
  const double n5[3] = {Q5[2], Q5[5], Q5[8]};
  check_maps(A, X, F5, Q5, K + 9 * t5, n5);
  assert_true(fabs(tl_det(K + 9 * t5)) <= 1e-12);
  for (int32_t f = 0; f < nf; f++) {
    const int32_t *t = A->F + 3 * f;
    int touched = 0;
    for (int c = 0; c < 3; c++) touched |= t[c] == F5[1] || t[c] == F9[2];
    if (!touched) assert_true(fl[f] == 0 && tl_diff9(K + 9 * f, K2 + 9 * f) == 0);
    else if (!(fl[f] & LAM_LV_DEGENERATE)) assert_true(tl_diff9(K + 9 * f, K2 + 9 * f) > 1e-6);
  }
  free(H2);
  free(Kc);
  free(K);
  free(K2);
  free(X);
  free(fl);
  tl_geom_free(&g);
  lam_mesh_free(A);
  lam_mesh_free(Bm);
  lam_ctx_free(ctx);
}

/* ---- deform ------------------------------------------------------------------ */

typedef struct dfx {
  lam_mesh *P;   /* domain mesh */
  tl_geom g;
  double *K;     /* composite detail, #F by 9 */
} dfx;

static void dfx_make(dfx *x) {
  x->P = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(NULL, &x->P, 3, 0.2), LAM_OK);
  tl_geom_make(&x->g, x->P);
  /* a detail: encode of the bumpy sphere onto a smoother one, then a
   * perturbation so that k_nt (heights) are nonzero everywhere */
  size_t nf = (size_t)x->P->nf;
  x->K = malloc(sizeof(double) * 9 * nf);
  tl_rng r = {29};
  for (size_t f = 0; f < nf; f++)
    for (int k = 0; k < 9; k++) x->K[9 * f + k] = (k % 4 == 0) + 0.2 * tl_nrand(&r);
}

static void dfx_free(dfx *x) {
  tl_geom_free(&x->g);
  lam_mesh_free(x->P);
  free(x->K);
}

static int32_t deform(lam_ctx *ctx, dfx *x, const double *Pp, int mode, double *W, double *Qp,
                      double *D, uint8_t *fl) {
  lam__deform_in in = {x->P->nv, Pp, x->P->nf, x->P->F, x->g.flags, x->g.frame, x->g.tg,
                       x->K, mode, NULL, NULL};
  lam__deform_out out = {W, Qp, D, fl, NULL};
  int32_t n = -1;
  assert_int_equal(lam__k_deform(ctx, &in, &out, &n), LAM_OK);
  return n;
}

/* P' = P: W = Q0 K Q0^T (I - n n^T) in every mode; Q' = Q0; D = I */
static void test_deform_identity(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  dfx x;
  dfx_make(&x);
  size_t nf = (size_t)x.P->nf;
  double *W = malloc(sizeof(double) * 9 * nf), *Qp = malloc(sizeof(double) * 9 * nf);
  double *D = malloc(sizeof(double) * 9 * nf);
  uint8_t *fl = malloc(nf);
  for (int mode = 0; mode < 3; mode++) {
    assert_int_equal(deform(ctx, &x, x.P->V, mode, W, Qp, D, fl), 0);
    for (size_t f = 0; f < nf; f++) {
      const double *Q = x.g.frame + 9 * f, *n = x.g.normal + 3 * f;
      double E[9], Pn[9], I[9];
      tl_mul(E, Q, x.K + 9 * f);
      tl_mul_nt(E, E, Q);
      for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) Pn[3 * a + b] = (a == b) - n[a] * n[b];
      tl_mul(E, E, Pn);
      assert_true(tl_diff9(W + 9 * f, E) <= 1e-12 * tl_maxabs9(E));
      assert_true(tl_diff9(Qp + 9 * f, Q) <= 1e-13);
      tl_ident(I);
      assert_true(tl_diff9(D + 9 * f, I) <= 1e-13);
    }
  }
  free(W); free(Qp); free(D); free(fl);
  dfx_free(&x);
  lam_ctx_free(ctx);
}

/* A smooth non-rigid warp of the sphere (twist + taper + shear). */
static void warp(const lam_mesh *m, double *Y) {
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = m->V + 3 * v;
    double a = 0.8 * p[2], c = cos(a), s = sin(a), sc = 1 + 0.3 * p[2];
    Y[3 * v] = sc * (c * p[0] - s * p[1]) + 0.2 * p[2];
    Y[3 * v + 1] = sc * (s * p[0] + c * p[1]);
    Y[3 * v + 2] = 1.4 * p[2] + 0.1 * p[0] * p[1];
  }
}

/* Rigid motion of a deformed base moves W by the rotation: W(Rg P' + t) =
 * Rg W(P'); Q' likewise; D unchanged. Uniform scale: area and linear give
 * lambda W, none does not (heights unscaled). */
static void test_deform_equivariance(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  dfx x;
  dfx_make(&x);
  size_t nf = (size_t)x.P->nf, nv = (size_t)x.P->nv;
  double *Y = malloc(sizeof(double) * 3 * nv), *Z = malloc(sizeof(double) * 3 * nv);
  double *W0 = malloc(sizeof(double) * 9 * nf), *W1 = malloc(sizeof(double) * 9 * nf);
  double *Q0p = malloc(sizeof(double) * 9 * nf), *Q1p = malloc(sizeof(double) * 9 * nf);
  double *D0 = malloc(sizeof(double) * 9 * nf), *D1 = malloc(sizeof(double) * 9 * nf);
  uint8_t *fl = malloc(nf);
  double Rg[9], tr[3] = {-7, 2.5, 100};
  tl_rng r = {31};
  tl_rand_rot(&r, Rg, NULL);
  /* a 180-degree turn about x too: normals reverse exactly */
  const double Rpi[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1};
  for (int base = 0; base < 2; base++) {
    if (base == 0) memcpy(Y, x.P->V, sizeof(double) * 3 * nv);
    else warp(x.P, Y);
    for (int rot = 0; rot < 2; rot++) {
      const double *Rm = rot ? Rpi : Rg;
      for (size_t v = 0; v < nv; v++) {
        tl_matvec(Z + 3 * v, Rm, Y + 3 * v);
        for (int c = 0; c < 3; c++) Z[3 * v + c] += tr[c];
      }
      for (int mode = 0; mode < 3; mode++) {
        assert_int_equal(deform(ctx, &x, Y, mode, W0, Q0p, D0, fl), 0);
        assert_int_equal(deform(ctx, &x, Z, mode, W1, Q1p, D1, fl), 0);
        for (size_t f = 0; f < nf; f++) {
          double E[9];
          tl_mul(E, Rm, W0 + 9 * f);
          double e = tl_diff9(W1 + 9 * f, E);
          if (!(e <= 1e-11 * fmax(1, tl_maxabs9(E))))
            fail_msg("base %d rot %d mode %d tri %zu: |W' - Rg W| = %.3g", base, rot, mode, f, e);
          tl_mul(E, Rm, Q0p + 9 * f);
          assert_true(tl_diff9(Q1p + 9 * f, E) <= 1e-11);
          assert_true(tl_diff9(D1 + 9 * f, D0 + 9 * f) <= 1e-11);
        }
      }
    }
  }
  /* uniform scale of the (warped) base */
  const double lam = 1.7;
  warp(x.P, Y);
  for (size_t k = 0; k < 3 * nv; k++) Z[k] = lam * Y[k];
  double worst_none = 0;
  for (int mode = 0; mode < 3; mode++) {
    deform(ctx, &x, Y, mode, W0, NULL, D0, fl);
    deform(ctx, &x, Z, mode, W1, NULL, D1, fl);
    for (size_t f = 0; f < nf; f++) {
      double E[9];
      for (int k = 0; k < 9; k++) E[k] = lam * W0[9 * f + k];
      double e = tl_diff9(W1 + 9 * f, E) / fmax(1, tl_maxabs9(E));
      if (mode == LAM_DEFORM_NONE) worst_none = fmax(worst_none, e);
      else if (!(e <= 1e-11)) fail_msg("scale, mode %d tri %zu: off by %.3g", mode, f, e);
      /* D scales with lambda except for none */
      double Dd = mode == LAM_DEFORM_NONE ? 1 : lam;
      for (int k = 0; k < 9; k++) assert_true(fabs(D1[9 * f + k] - Dd * D0[9 * f + k]) <= 1e-11);
    }
  }
  /* none keeps heights: W differs from lambda W by the normal rows */
  assert_true(worst_none > 1e-3);
  /* ... and from area itself, on the undeformed-but-scaled sphere */
  for (size_t k = 0; k < 3 * nv; k++) Z[k] = lam * x.P->V[k];
  deform(ctx, &x, Z, LAM_DEFORM_NONE, W0, NULL, NULL, NULL);
  deform(ctx, &x, Z, LAM_DEFORM_AREA, W1, NULL, NULL, NULL);
  assert_true(fx_maxabs(W0, W1, 9 * nf) > 1e-2);
  free(Y); free(Z); free(W0); free(W1); free(Q0p); free(Q1p); free(D0); free(D1); free(fl);
  dfx_free(&x);
  lam_ctx_free(ctx);
}

/* On a generic warp the outputs are the polar decomposition of G = J + n' n^T:
 * Q' is a rotation with Q' e3 = n', and Q' blockdiag(U2, 1) Q0^T = G with
 * U2 symmetric positive definite and s^2 = det G (linear mode exposes U2 and
 * s through D). W n = 0 (third column zero in the frame). */
static void test_deform_polar(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  dfx x;
  dfx_make(&x);
  size_t nf = (size_t)x.P->nf, nv = (size_t)x.P->nv;
  double *Y = malloc(sizeof(double) * 3 * nv), *W = malloc(sizeof(double) * 9 * nf);
  double *Qp = malloc(sizeof(double) * 9 * nf), *D = malloc(sizeof(double) * 9 * nf);
  uint8_t *fl = malloc(nf);
  warp(x.P, Y);
  assert_int_equal(deform(ctx, &x, Y, LAM_DEFORM_LINEAR, W, Qp, D, fl), 0);
  double worst = 0;
  for (size_t f = 0; f < nf; f++) {
    const int32_t *t = x.P->F + 3 * f;
    const double *g = x.g.grad + 9 * f, *n = x.g.normal + 3 * f, *Q0 = x.g.frame + 9 * f;
    const double *Q = Qp + 9 * f, *Df = D + 9 * f;
    double G[9], d1[3], d2[3], np[3];
    for (int c = 0; c < 3; c++) {
      d1[c] = Y[3 * t[1] + c] - Y[3 * t[0] + c];
      d2[c] = Y[3 * t[2] + c] - Y[3 * t[0] + c];
    }
    np[0] = d1[1] * d2[2] - d1[2] * d2[1];
    np[1] = d1[2] * d2[0] - d1[0] * d2[2];
    np[2] = d1[0] * d2[1] - d1[1] * d2[0];
    double l = sqrt(np[0] * np[0] + np[1] * np[1] + np[2] * np[2]);
    for (int c = 0; c < 3; c++) np[c] /= l;
    for (int a = 0; a < 3; a++)
      for (int b = 0; b < 3; b++)
        G[3 * a + b] = d1[a] * g[3 + b] + d2[a] * g[6 + b] + np[a] * n[b];
    double QtQ[9], I[9], U[9], E[9];
    tl_ident(I);
    tl_mul_tn(QtQ, Q, Q);
    assert_true(tl_diff9(QtQ, I) <= 1e-13);
    assert_true(fabs(tl_det(Q) - 1) <= 1e-13);
    for (int c = 0; c < 3; c++) assert_true(fabs(Q[3 * c + 2] - np[c]) <= 1e-13);
    memcpy(U, Df, sizeof U);
    U[8] = 1; /* blockdiag(U2, 1) */
    assert_true(Df[1] == Df[3]);
    assert_true(Df[0] > 0 && Df[0] * Df[4] - Df[1] * Df[3] > 0);
    tl_mul(E, Q, U);
    tl_mul_nt(E, E, Q0);
    worst = fmax(worst, tl_diff9(E, G));
    assert_true(fabs(Df[8] * Df[8] - tl_det(G)) <= 1e-12 * fabs(tl_det(G)));
    double Wn[3];
    tl_matvec(Wn, W + 9 * f, n);
    for (int c = 0; c < 3; c++) assert_true(fabs(Wn[c]) <= 1e-13);
  }
  assert_true(worst <= 1e-12);
  /* M = Q'^T W Q0 per mode against DESIGN §5, with U2 and s from above:
   * [K_tt U2 ; s k_nt] (area), [K_tt U2 ; k_nt] (none), [K_tt U2 ; k_nt U2]
   * (linear), third column 0 */
  double *W2 = malloc(sizeof(double) * 9 * nf);
  for (int mode = 0; mode < 3; mode++) {
    assert_int_equal(deform(ctx, &x, Y, mode, W2, NULL, NULL, NULL), 0);
    for (size_t f = 0; f < nf; f++) {
      const double *Kf = x.K + 9 * f, *Df = D + 9 * f;
      double M[9], E[9] = {0};
      tl_mul_tn(M, Qp + 9 * f, W2 + 9 * f);
      tl_mul(M, M, x.g.frame + 9 * f);
      for (int a = 0; a < 3; a++)
        for (int b = 0; b < 2; b++) {
          double ku = Kf[3 * a] * Df[b] + Kf[3 * a + 1] * Df[3 + b]; /* (K U2)[a][b] */
          E[3 * a + b] = a < 2 ? ku
                         : mode == LAM_DEFORM_AREA ? Df[8] * Kf[6 + b]
                         : mode == LAM_DEFORM_NONE ? Kf[6 + b] : ku;
        }
      double e = tl_diff9(M, E);
      if (!(e <= 1e-12 * fmax(1, tl_maxabs9(E))))
        fail_msg("mode %d tri %zu: M off by %.3g", mode, f, e);
    }
  }
  free(W2);
  free(Y); free(W); free(Qp); free(D); free(fl);
  dfx_free(&x);
  lam_ctx_free(ctx);
}

/* Collapsed and domain-dropped triangles: flagged and counted, never NaN;
 * dropped ones get W = 0 and no flag. A triangle reflected through its edge
 * (orientation flipped in the deformed base) has det G = A'/A > 0 with its
 * own normal n' (G maps n to the reversed n'): not flagged, R turns n by
 * about pi, W finite. */
static void test_deform_special(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  dfx x;
  dfx_make(&x);
  size_t nf = (size_t)x.P->nf, nv = (size_t)x.P->nv;
  double *Y = malloc(sizeof(double) * 3 * nv), *W = malloc(sizeof(double) * 9 * nf);
  double *Qp = malloc(sizeof(double) * 9 * nf), *D = malloc(sizeof(double) * 9 * nf);
  uint8_t *fl = malloc(nf);
  memcpy(Y, x.P->V, sizeof(double) * 3 * nv);
  /* collapse face 0 onto one point; reflect vertex of face 40 through its
   * opposite edge (flips the faces around it) */
  const int32_t *F0 = x.P->F, *F40 = x.P->F + 3 * 40;
  for (int c = 0; c < 3; c++) Y[3 * F0[1] + c] = Y[3 * F0[2] + c] = Y[3 * F0[0] + c];
  {
    double *p = Y + 3 * F40[0], *a = Y + 3 * F40[1], *b = Y + 3 * F40[2], e[3], m[3];
    double ee = 0, t = 0;
    for (int c = 0; c < 3; c++) {
      e[c] = b[c] - a[c];
      ee += e[c] * e[c];
    }
    for (int c = 0; c < 3; c++) t += (p[c] - a[c]) * e[c];
    for (int c = 0; c < 3; c++) {
      m[c] = a[c] + e[c] * t / ee;
      p[c] = 2 * m[c] - p[c];
    }
  }
  /* domain-dropped triangle 77: not kept, zero gradients */
  x.g.flags[77] = 0;
  memset(x.g.tg + 4 * 77, 0, 4 * sizeof(double));
  for (int mode = 0; mode < 3; mode++) {
    int32_t n = deform(ctx, &x, Y, mode, W, Qp, D, fl);
    int32_t cnt = 0;
    for (size_t f = 0; f < nf; f++) cnt += fl[f] != 0;
    assert_int_equal(n, cnt);
    assert_true(tl_finite(W, 9 * nf) && tl_finite(Qp, 9 * nf) && tl_finite(D, 9 * nf));
    assert_true(fl[0] & LAM_LV_DEGENERATE);
    assert_int_equal(fl[40], 0);
    double dn = 0;
    for (int c = 0; c < 3; c++) dn += Qp[9 * 40 + 3 * c + 2] * x.g.normal[3 * 40 + c];
    assert_true(dn < -0.9);
    assert_int_equal(fl[77], 0);
    for (int k = 0; k < 9; k++) assert_true(W[9 * 77 + k] == 0);
    assert_true(n >= 2 && n < 20);
    /* Q' stays a rotation even where flipped or collapsed */
    for (size_t f = 0; f < nf; f++) {
      if (!fl[f]) continue;
      double QtQ[9], I[9];
      tl_mul_tn(QtQ, Qp + 9 * f, Qp + 9 * f);
      tl_ident(I);
      assert_true(tl_diff9(QtQ, I) <= 1e-13 && fabs(tl_det(Qp + 9 * f) - 1) <= 1e-13);
    }
  }
  free(Y); free(W); free(Qp); free(D); free(fl);
  dfx_free(&x);
  lam_ctx_free(ctx);
}

static void test_bad_args(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  double K[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, q[4], S[9];
  assert_int_equal(lam__k_polar(ctx, -1, K, q, S, NULL, NULL), LAM_EINVAL);
  assert_int_equal(lam__k_compose(ctx, 1, -2, K, NULL, K), LAM_EINVAL);
  lam__deform_in in = {3, K, 0, (const int32_t *)K, (const uint8_t *)K, K, K, K, 7, NULL, NULL};
  lam__deform_out out = {K, NULL, NULL, NULL, NULL};
  assert_int_equal(lam__k_deform(ctx, &in, &out, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "mode 7"));
  /* zero triangles: fine, counts zero */
  int32_t n = 5;
  assert_int_equal(lam__k_polar(ctx, 0, K, q, S, NULL, &n), LAM_OK);
  assert_int_equal(n, 0);
  lam_ctx_free(ctx);
}

/* The a = 1 path (mask_mul: H = delta K + (1 - delta) I, no polar) equals
 * the general weighting at a = 1 (weight_mul of the polar's q, S) to
 * 1e-12 |K| |C|, on stretches of both det signs, rank-deficient and near -R
 * matrices; and lam__polar_nflipped counts what the polar flags. */
static void test_weight_one_fast(void **state) {
  lam_ctx *ctx = tl_ctx(DEV(state));
  if (!ctx) skip();
  enum { N = 4000 };
  double *K = malloc(sizeof(double) * 9 * N), *q = malloc(sizeof(double) * 4 * N);
  double *S = malloc(sizeof(double) * 9 * N), *Cf = malloc(sizeof(double) * 9 * N);
  double *Cg = malloc(sizeof(double) * 9 * N);
  uint8_t *mask = malloc(N);
  tl_rng r = {83};
  for (int i = 0; i < N; i++) {
    double *k = K + 9 * i, e = 1e-6;
    switch (i % 4) {
    case 0: tl_svd_mat(&r, k, exp(tl_nrand(&r)), exp(tl_nrand(&r)), exp(tl_nrand(&r))); break;
    case 1: tl_svd_mat(&r, k, 1 + tl_urand(&r), tl_urand(&r), -tl_urand(&r)); break;
    case 2: tl_svd_mat(&r, k, 1, tl_urand(&r) < 0.5 ? 0 : 1e-9, 0); break;
    default: tl_svd_mat(&r, k, -(1 + e * tl_nrand(&r)), -1, -(1 - e * tl_nrand(&r))); break;
    }
    mask[i] = i % 3 != 0;
  }
  int32_t nfl = -1;
  assert_int_equal(lam__k_polar(ctx, N, K, q, S, NULL, &nfl), LAM_OK);
  assert_int_equal(lam__polar_nflipped(N, K, 1), nfl);
  assert_true(nfl > N / 4);
  for (int m = 0; m < 2; m++) {
    for (int i = 0; i < N; i++) tl_rand_rot(&r, Cf + 9 * i, NULL);
    memcpy(Cg, Cf, sizeof(double) * 9 * N);
    lam__weight w = {1, NULL, 0, m ? mask : NULL};
    const double *Kl = K;
    const uint8_t *ml = m ? mask : NULL;
    assert_int_equal(lam__k_mask_mul(ctx, N, 1, &Kl, &ml, 0, Cf), LAM_OK);
    assert_int_equal(lam__k_weight_mul(ctx, N, q, S, &w, Cg), LAM_OK);
    for (int i = 0; i < N; i++) {
      double e = tl_diff9(Cf + 9 * i, Cg + 9 * i) / fmax(tl_maxabs9(K + 9 * i), 1e-300);
      if (!(e <= 1e-12)) fail_msg("matrix %d: a = 1 fast path off by %.3g", i, e);
    }
  }
  free(K); free(q); free(S); free(Cf); free(Cg); free(mask);
  lam_ctx_free(ctx);
}

#define BOTH(t) cmocka_unit_test_prestate(t, &dev_c), cmocka_unit_test_prestate(t, &dev_cl)

int tl_group_ops(void) {
  const struct CMUnitTest tests[] = {
      BOTH(test_weight_endpoints),   BOTH(test_weight_rotations),
      BOTH(test_weight_invert_stretch), BOTH(test_compose),
      BOTH(test_encode),             BOTH(test_deform_identity),
      BOTH(test_deform_equivariance), BOTH(test_deform_polar),
      BOTH(test_deform_special),     BOTH(test_bad_args),
      BOTH(test_weight_one_fast),
  };
  return cmocka_run_group_tests_name("levels_ops", tests, NULL, NULL);
}
