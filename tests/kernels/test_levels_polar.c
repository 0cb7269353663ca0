/* test_levels_polar.c — polar decomposition K = R S (levels.h, DESIGN §4) on
 * over 10^6 random and adversarial matrices (among them the clusters at the
 * top of Horn's spectrum that the closed form must handle: near rank 1,
 * near -R, reflection ties, pi rotations), on the C twin and on OpenCL:
 * det R = 1, R^T R = I, nothing non-finite, R S = K, S symmetric and, for
 * det K > 0, positive semi-definite; known quaternions of rotations; the
 * w >= 0 canonical sign and its tie-break; flipped counts. */
#include "test_levels.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum {
  C_STRETCH,   /* random rotation x random SPD stretch (log-normal) */
  C_TINY_SV,   /* one singular value 1e-12 .. 1e-300 */
  C_RANK2,     /* singular value exactly 0 */
  C_RANK1,
  C_ZERO,
  C_NEAR_PI,   /* rotations with theta = pi - (1e-9 .. 1e-3) */
  C_ROT,       /* uniform random rotations */
  C_EXTRAP,    /* K^2.5 of near-pi rotations times stretch: det of both signs */
  C_REFLECT,   /* U diag(s0, s1, -s2) V^T */
  C_NEGATED,   /* -K of random stretches */
  C_GAUSS,     /* i.i.d. normal entries */
  /* clusters at the top of Horn's spectrum (the closed form's weak spots) */
  C_NEAR_RANK1, /* s2 = 1e-16 .. 1e-4, s3 = 0 or below s2, det of both signs */
  C_NEAR_NEG,   /* -R (I + e E), e = 1e-14 .. 1e-2: near-triple top eigenvalue */
  C_REFLECT_TIE, /* U diag(s0, s1, -s1 (1 + e)) V^T: top pair, gap 2 e s1 */
  C_PI_STRETCH, /* rotation by pi times a stretch near I (K ~ diag(1, -1, -1)) */
  C_PLANE_BIG,  /* U diag(s, s', 1) V^T, s ~ 1e20 .. 1e40: det > 0 far below rounding */
  C_COUNT
};
static const char *class_name[C_COUNT] = {"stretch", "tiny-sv", "rank2", "rank1", "zero",
                                          "near-pi", "rotation", "extrapolated",
                                          "reflection", "negated", "gaussian",
                                          "near-rank1", "near -R", "reflection tie",
                                          "pi stretch", "big in-plane"};
static const int class_n[C_COUNT] = {300000, 100000, 50000, 50000, 1000, 100000,
                                     100000, 100000, 50000, 50000, 100000,
                                     50000, 50000, 50000, 50000, 10000};

/* One matrix of class c; returns 1 and the quaternion when K is a rotation. */
static int gen(tl_rng *r, int c, double K[9], double qk[4]) {
  double u[3], R[9], S[9], T[9];
  switch (c) {
  case C_STRETCH:
    tl_svd_mat(r, K, exp(tl_nrand(r)), exp(tl_nrand(r)), exp(tl_nrand(r)));
    return 0;
  case C_TINY_SV:
    tl_svd_mat(r, K, 1 + tl_urand(r), 0.01 + tl_urand(r), pow(10, -12 - 288 * tl_urand(r)));
    return 0;
  case C_RANK2:
    tl_svd_mat(r, K, 1 + tl_urand(r), 0.01 + tl_urand(r), 0);
    return 0;
  case C_RANK1:
    tl_svd_mat(r, K, 0.5 + tl_urand(r), 0, 0);
    return 0;
  case C_ZERO:
    memset(K, 0, sizeof(double) * 9);
    return 0;
  case C_NEAR_PI:
    tl_unit3(r, u);
    tl_axis_angle(K, qk, u, TL_PI - pow(10, -9 + 6 * tl_urand(r)));
    return 1;
  case C_ROT:
    tl_rand_rot(r, K, qk);
    return 1;
  case C_EXTRAP: {
    /* K^a = R^a ((1-a) I + a S), a = 2.5, written out independently:
     * eigenvalues of S below 0.6 make det K^a <= 0 */
    double a = 2.5, th = TL_PI - pow(10, -9 + 6 * tl_urand(r));
    tl_unit3(r, u);
    tl_axis_angle(R, NULL, u, a * th);
    double V[9], D[9] = {0.1 + 1.4 * tl_urand(r), 0, 0, 0, 0.1 + 1.4 * tl_urand(r), 0,
                         0, 0, 0.1 + 1.4 * tl_urand(r)};
    tl_rand_rot(r, V, NULL);
    tl_mul(T, V, D);
    tl_mul_nt(S, T, V);
    for (int k = 0; k < 9; k++) S[k] = a * S[k] + (k % 4 == 0 ? 1 - a : 0);
    tl_mul(K, R, S);
    return 0;
  }
  case C_REFLECT:
    tl_svd_mat(r, K, exp(0.5 * tl_nrand(r)), exp(0.5 * tl_nrand(r)), -exp(0.5 * tl_nrand(r)));
    return 0;
  case C_NEGATED:
    tl_svd_mat(r, K, exp(0.5 * tl_nrand(r)), exp(0.5 * tl_nrand(r)), exp(0.5 * tl_nrand(r)));
    for (int k = 0; k < 9; k++) K[k] = -K[k];
    return 0;
  case C_NEAR_RANK1: {
    double s1 = pow(10, -16 + 12 * tl_urand(r)), s2 = s1 * pow(10, -4 * tl_urand(r));
    tl_svd_mat(r, K, 1, s1, tl_urand(r) < 0.3 ? 0 : (tl_urand(r) < 0.5 ? s2 : -s2));
    return 0;
  }
  case C_NEAR_NEG: {
    double e = pow(10, -14 + 12 * tl_urand(r));
    tl_svd_mat(r, K, -(1 + e * tl_nrand(r)), -(1 + e * tl_nrand(r)), -(1 + e * tl_nrand(r)));
    return 0;
  }
  case C_REFLECT_TIE: {
    double s1 = 0.1 + tl_urand(r), e = pow(10, -15 + 13 * tl_urand(r));
    tl_svd_mat(r, K, 1 + tl_urand(r), s1, -s1 * (1 + e * tl_nrand(r)));
    return 0;
  }
  case C_PLANE_BIG: {
    double s = pow(10, 20 + 20 * tl_urand(r));
    tl_svd_mat(r, K, s, s * (1 + tl_urand(r)), 1);
    return 0;
  }
  case C_PI_STRETCH: {
    double e = pow(10, -14 + 12 * tl_urand(r));
    tl_unit3(r, u);
    tl_axis_angle(R, NULL, u, TL_PI);
    tl_svd_mat(r, S, 1 + e * tl_nrand(r), 1 + e * tl_nrand(r), 1 + e * tl_nrand(r));
    tl_mul(K, R, S);
    return 0;
  }
  default:
    for (int k = 0; k < 9; k++) K[k] = tl_nrand(r);
    return 0;
  }
}

/* Smallest eigenvalue of a symmetric 3x3 by Jacobi iterated to convergence
 * (deliberately not the kernels' fixed-sweep scheme). */
static double sym3_min_eig(const double S[9]) {
  double a[3][3];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) a[i][j] = S[3 * i + j];
  for (int it = 0; it < 100; it++) {
    double off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    double dg = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2];
    if (off <= 1e-36 * dg || off == 0) break;
    for (int p = 0; p < 2; p++)
      for (int q = p + 1; q < 3; q++) {
        if (a[p][q] == 0) continue;
        double th = 0.5 * atan2(2 * a[p][q], a[q][q] - a[p][p]);
        double c = cos(th), s = sin(th);
        for (int k = 0; k < 3; k++) { /* columns */
          double kp = a[k][p], kq = a[k][q];
          a[k][p] = c * kp - s * kq;
          a[k][q] = s * kp + c * kq;
        }
        for (int k = 0; k < 3; k++) { /* rows */
          double pk = a[p][k], qk = a[q][k];
          a[p][k] = c * pk - s * qk;
          a[q][k] = s * pk + c * qk;
        }
      }
  }
  return fmin(a[0][0], fmin(a[1][1], a[2][2]));
}

/* S + tau I positive definite, by Cholesky (backward stable: its rounding is
 * ~1e-15 |S|, far below tau): the cheap form of lambda_min(S) > -tau. */
static int psd_within(const double S[9], double tau) {
  double a = S[0] + tau;
  if (!(a > 0)) return 0;
  double l00 = sqrt(a), l10 = S[3] / l00, l20 = S[6] / l00;
  double b = S[4] + tau - l10 * l10;
  if (!(b > 0)) return 0;
  double l11 = sqrt(b), l21 = (S[7] - l20 * l10) / l11;
  double c = S[8] + tau - l20 * l20 - l21 * l21;
  return c > 0;
}

/* rotation matrix of a unit quaternion, independent of the kernels' code */
static void quat_matrix(double R[9], const double q[4]) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  double M[9] = {w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y),
                 2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x),
                 2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z};
  memcpy(R, M, sizeof M);
}

typedef struct worst {
  double det, orth, rs, psd, quat, sym, norm;
} worst;

static void polar_class(lam_ctx *ctx, int c, uint64_t seed, worst *w, int64_t *nflip_total) {
  int n = class_n[c];
  double *K = malloc(sizeof(double) * 9 * (size_t)n), *q = malloc(sizeof(double) * 4 * (size_t)n);
  double *S = malloc(sizeof(double) * 9 * (size_t)n), *qk = malloc(sizeof(double) * 4 * (size_t)n);
  uint8_t *fl = malloc((size_t)n), *known = malloc((size_t)n);
  assert_true(K && q && S && qk && fl && known);
  tl_rng r = {seed};
  for (int i = 0; i < n; i++) known[i] = (uint8_t)gen(&r, c, K + 9 * i, qk + 4 * i);
  int32_t nflip = -1;
  assert_int_equal(lam__k_polar(ctx, n, K, q, S, fl, &nflip), LAM_OK);
  int32_t counted = 0;
  for (int i = 0; i < n; i++) {
    const double *Ki = K + 9 * i, *qi = q + 4 * i, *Si = S + 9 * i;
    counted += fl[i] != 0;
    if (!tl_finite(qi, 4) || !tl_finite(Si, 9))
      fail_msg("%s #%d: non-finite result", class_name[c], i);
    double qn = sqrt(qi[0] * qi[0] + qi[1] * qi[1] + qi[2] * qi[2] + qi[3] * qi[3]);
    w->norm = fmax(w->norm, fabs(qn - 1));
    /* canonical sign: w >= 0, at w == 0 the first nonzero of x, y, z > 0 */
    if (!(qi[0] >= 0)) fail_msg("%s #%d: w = %g < 0", class_name[c], i, qi[0]);
    if (qi[0] == 0) {
      double key = qi[1] != 0 ? qi[1] : (qi[2] != 0 ? qi[2] : qi[3]);
      if (!(key > 0)) fail_msg("%s #%d: tie-break at w = 0 violated", class_name[c], i);
    }
    double R[9], RtR[9], I[9], RS[9];
    quat_matrix(R, qi);
    tl_ident(I);
    tl_mul_tn(RtR, R, R);
    w->orth = fmax(w->orth, tl_diff9(RtR, I));
    w->det = fmax(w->det, fabs(tl_det(R) - 1));
    for (int a = 0; a < 3; a++)
      for (int b = 0; b < 3; b++) w->sym = fmax(w->sym, fabs(Si[3 * a + b] - Si[3 * b + a]));
    double m = tl_maxabs9(Ki);
    tl_mul(RS, R, Si);
    double e = tl_diff9(RS, Ki) / (m > 0 ? m : 1);
    if (!(e <= 1e-12))
      fail_msg("%s #%d: |R S - K| / |K| = %.3g", class_name[c], i, e);
    w->rs = fmax(w->rs, e);
    double det = tl_det(Ki);
    int sure = fabs(det) > 1e-9 * m * m * m; /* sign of det beyond rounding */
    if (sure && (fl[i] != 0) != (det <= 0))
      fail_msg("%s #%d: flipped flag %d for det K = %.3g", class_name[c], i, fl[i], det);
    int positive = (c == C_STRETCH || c == C_TINY_SV || c == C_NEAR_PI || c == C_ROT ||
                    c == C_PI_STRETCH || (c == C_EXTRAP && sure && det > 0));
    if (positive) {
      if (!psd_within(Si, 1e-12 * m))
        fail_msg("%s #%d: S not PSD (lambda_min/|K| = %.3g)", class_name[c], i,
                 sym3_min_eig(Si) / m);
      if (i % 64 == 0) /* the deficit itself, on a sample (slow to compute) */
        w->psd = fmax(w->psd, fmax(-sym3_min_eig(Si) / m, 0));
    }
    if (known[i]) {
      double dq = 0;
      for (int k = 0; k < 4; k++) dq = fmax(dq, fabs(qi[k] - qk[4 * i + k]));
      if (!(dq <= 1e-12)) fail_msg("%s #%d: quaternion off by %.3g", class_name[c], i, dq);
      w->quat = fmax(w->quat, dq);
      double Ie[9];
      tl_ident(Ie);
      if (!(tl_diff9(Si, Ie) <= 1e-12)) fail_msg("%s #%d: S of a rotation != I", class_name[c], i);
    }
  }
  assert_int_equal(nflip, counted);
  *nflip_total += nflip;
  /* classes whose sign is known throughout */
  if (c == C_STRETCH || c == C_ROT || c == C_NEAR_PI || c == C_PI_STRETCH || c == C_ZERO ||
      c == C_PLANE_BIG)
    assert_int_equal(nflip, 0); /* K = 0 is collapsed, not reversed; a det within rounding
                                   of 0 is no flip */
  if (c == C_REFLECT || c == C_NEGATED || c == C_NEAR_NEG || c == C_REFLECT_TIE)
    assert_int_equal(nflip, n);
  free(K); free(q); free(S); free(qk); free(fl); free(known);
}

static void test_polar_million(void **state) {
  lam_ctx *ctx = tl_ctx(*(lam_device *)*state);
  if (!ctx) skip();
  worst w = {0};
  int64_t nflip = 0, total = 0;
  for (int c = 0; c < C_COUNT; c++) {
    polar_class(ctx, c, 1000 + (uint64_t)c, &w, &nflip);
    total += class_n[c];
  }
  assert_true(total >= 1000000);
  assert_true(w.det <= 1e-12 && w.orth <= 1e-12 && w.norm <= 1e-13 && w.sym == 0);
  printf("polar (%s): %lld matrices, %lld flipped; worst |det R - 1| %.2g, |R^T R - I| %.2g, "
         "|RS - K|/|K| %.2g, PSD deficit (sampled) %.2g, quaternion %.2g\n",
         *(lam_device *)*state == LAM_DEVICE_C ? "C" : "CL", (long long)total,
         (long long)nflip, w.det, w.orth, w.rs, w.psd, w.quat);
  lam_ctx_free(ctx);
}

/* theta = pi exactly: w == 0 and the documented tie-break picks the axis
 * direction whose first nonzero component is positive. (w comes out exactly
 * 0 for these exactly symmetric K: the warm start is then exact.) */
static void test_polar_tie_break(void **state) {
  lam_ctx *ctx = tl_ctx(*(lam_device *)*state);
  if (!ctx) skip();
  /* K = 2 u u^T - I (exactly symmetric): pi about u */
  enum { N = 8 };
  const double u[N][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0.70710678118654752, -0.70710678118654752, 0},
                          {1 / 2.2360679774997897, -2 / 2.2360679774997897, 0},
                          {0, 1 / 2.2360679774997897, -2 / 2.2360679774997897},
                          {-2 / 2.2360679774997897, 0, 1 / 2.2360679774997897}, {-0.6, 0, 0.8}};
  double K[9 * N], q[4 * N], S[9 * N];
  for (int i = 0; i < N; i++)
    for (int a = 0; a < 3; a++)
      for (int b = 0; b < 3; b++) K[9 * i + 3 * a + b] = 2 * u[i][a] * u[i][b] - (a == b);
  assert_int_equal(lam__k_polar(ctx, N, K, q, S, NULL, NULL), LAM_OK);
  for (int i = 0; i < N; i++) {
    /* want +-u with the first nonzero component positive */
    double sg = u[i][0] != 0 ? u[i][0] : (u[i][1] != 0 ? u[i][1] : u[i][2]);
    sg = sg > 0 ? 1 : -1;
    if (q[4 * i] != 0) fail_msg("pi rotation %d: w = %g, not 0", i, q[4 * i]);
    for (int k = 0; k < 3; k++)
      if (!(fabs(q[4 * i + 1 + k] - sg * u[i][k]) <= 1e-15))
        fail_msg("pi rotation %d: q = (%g, %g, %g, %g)", i, q[4 * i], q[4 * i + 1], q[4 * i + 2],
                 q[4 * i + 3]);
    assert_false(signbit(q[4 * i])); /* +0, not -0 */
  }
  lam_ctx_free(ctx);
}

/* det R = 1 also for a reflection: the result is the nearest rotation, which
 * for diag(1, 1, -1) keeps two axes and flips the third by a pi rotation
 * about an axis in the plane of the kept ones; R S = K with S indefinite. */
static void test_polar_reflection(void **state) {
  lam_ctx *ctx = tl_ctx(*(lam_device *)*state);
  if (!ctx) skip();
  const double K[2][9] = {{2, 0, 0, 0, 1.5, 0, 0, 0, -0.5}, {-1, 0, 0, 0, -1, 0, 0, 0, -1}};
  double q[8], S[18];
  uint8_t fl[2];
  int32_t nflip = 0;
  assert_int_equal(lam__k_polar(ctx, 2, &K[0][0], q, S, fl, &nflip), LAM_OK);
  assert_int_equal(nflip, 2);
  assert_int_equal(fl[0], LAM_LV_FLIPPED);
  for (int i = 0; i < 2; i++) {
    double R[9], RS[9];
    quat_matrix(R, q + 4 * i);
    assert_true(fabs(tl_det(R) - 1) <= 1e-14);
    tl_mul(RS, R, S + 9 * i);
    assert_true(tl_diff9(RS, K[i]) <= 1e-14);
  }
  /* diag(2, 1.5, -0.5): the maximizer of tr(R^T K) is the identity (the
   * smallest singular value takes the sign), so S = K */
  assert_true(fabs(q[0] - 1) <= 1e-14);
  assert_true(tl_diff9(S, K[0]) <= 1e-14);
  lam_ctx_free(ctx);
}

static lam_device dev_c = LAM_DEVICE_C, dev_cl = LAM_DEVICE_CL;

int tl_group_polar(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_prestate(test_polar_tie_break, &dev_c),
      cmocka_unit_test_prestate(test_polar_reflection, &dev_c),
      cmocka_unit_test_prestate(test_polar_million, &dev_c),
      cmocka_unit_test_prestate(test_polar_tie_break, &dev_cl),
      cmocka_unit_test_prestate(test_polar_reflection, &dev_cl),
      cmocka_unit_test_prestate(test_polar_million, &dev_cl),
  };
  return cmocka_run_group_tests_name("levels_polar", tests, NULL, NULL);
}
