/*
 * ref_levels.c — plain-C twins of the level kernels in levels.cl (DESIGN.md
 * §3-5; see levels.h for what each computes). The OpenCL kernels mirror this
 * file statement by statement: same formulas, same order, selects instead of
 * branches, fixed trip counts, and the same polynomial atan2/sincos (below).
 * Tests require agreement to 1e-12 relative; measured: bitwise equal.
 *
 * Polar decomposition: the rotation maximizing tr(R^T K) is the quaternion
 * of the largest eigenvalue of Horn's symmetric 4x4 matrix
 *   N = [ tr K      K21-K12       K02-K20       K10-K01     ]
 *       [ .         K00-K11-K22   K01+K10       K02+K20     ]
 *       [ .         .             K11-K00-K22   K12+K21     ]
 *       [ .         .             .             K22-K00-K11 ]
 * (B. K. P. Horn, JOSA A 4(4) 1987; I. Y. Bar-Itzhack, J. Guidance 23(6)
 * 2000). Its eigenvalues are s1 +- (s2 + d s3) and -s1 +- (s2 - d s3) (s_i
 * the singular values, d = sign det K), so the gap to the next one is
 * 2 (s2 + d s3): R is well determined except for rank <= 1 or a
 * reflection-like K, where any maximizer is as good. At any maximizer R^T K
 * is symmetric, so R S = K holds for det K <= 0 too (S then indefinite).
 * polar_closed finds the eigenvector in closed form (spectrum from the
 * invariants of K, then an adjugate or a projector onto the top pair); what
 * decides its accuracy is that the rounding noise of the chosen matrix stays
 * small against the gaps that matter, which fails only for a near-triple
 * top eigenvalue (K ~ -c R); those few take polar_jacobi, fixed cyclic
 * Jacobi sweeps (Golub & Van Loan §8.5) after a warm start (the former
 * method, 2.3x slower in OpenCL: bench/levels.c).
 */
#include "levels.h"

#include <float.h>
#include <math.h>
#include <string.h>

/* ---- small helpers ------------------------------------------------------ */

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
/* C = A B (3x3 row-major); C must not alias A or B */
static inline void mul33(double C[9], const double A[9], const double B[9]) {
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++)
      C[3 * r + c] = A[3 * r] * B[c] + A[3 * r + 1] * B[3 + c] + A[3 * r + 2] * B[6 + c];
}
/* C = A^T B */
static inline void mul33tn(double C[9], const double A[9], const double B[9]) {
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++)
      C[3 * r + c] = A[r] * B[c] + A[3 + r] * B[3 + c] + A[6 + r] * B[6 + c];
}
static inline void ident33(double M[9]) {
  for (int k = 0; k < 9; k++) M[k] = (k % 4 == 0) ? 1.0 : 0.0;
}

/* Branch-free atan2 and sincos with polynomial kernels (the coefficients of
 * fdlibm's atan, __kernel_sin, __kernel_cos), written out here and in
 * levels.cl because PoCL does not vectorize calls to its atan2/sin/cos: one
 * such call keeps a whole kernel scalar. Measured against glibc: atan2 <= 3
 * ulp, sin/cos <= 1 ulp (for |x| <= 1e8; beyond, x is clamped). */
static const double aT0 = 3.33333333333329318027e-01, aT1 = -1.99999999998764832476e-01,
                    aT2 = 1.42857142725034663711e-01, aT3 = -1.11111104054623557880e-01,
                    aT4 = 9.09088713343650656196e-02, aT5 = -7.69187620504482999495e-02,
                    aT6 = 6.66107313738753120669e-02, aT7 = -5.83357013379057348645e-02,
                    aT8 = 4.97687799461593236017e-02, aT9 = -3.65315727442169155270e-02,
                    aT10 = 1.62858201153657823623e-02;
static const double PIO4_HI = 7.85398163397448278999e-01, PIO4_LO = 3.06161699786838301793e-17,
                    PIO2_HI = 1.57079632679489655800e+00, PIO2_LO = 6.12323399573676603587e-17,
                    PI_HI = 3.14159265358979311600e+00, PI_LO = 1.22464679914735320717e-16;
static const double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                    S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                    S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
static const double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                    C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                    C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;
static const double TWO_OVER_PI = 6.36619772367581382433e-01,
                    PIO2_1 = 1.57079632673412561417e+00, PIO2_1T = 6.07710050650619224932e-11;

/* atan2(y, x) for y >= 0, in [0, pi] */
static inline double atan2p(double y, double x) {
  double ax = fabs(x), mx = fmax(y, ax), mn = fmin(y, ax);
  double r = mx > 0 ? mn / mx : 0.0;
  int big = r > 0.41421356237309503; /* tan(pi/8): atan(r) = pi/4 + atan(u) */
  double u = big ? (r - 1) / (r + 1) : r;
  double z = u * u, w = z * z;
  double s1 = z * (aT0 + w * (aT2 + w * (aT4 + w * (aT6 + w * (aT8 + w * aT10)))));
  double s2 = w * (aT1 + w * (aT3 + w * (aT5 + w * (aT7 + w * aT9))));
  double at = u - u * (s1 + s2);
  at = big ? PIO4_HI + (PIO4_LO + at) : at;
  at = y > ax ? PIO2_HI + (PIO2_LO - at) : at;
  return x < 0 ? PI_HI + (PI_LO - at) : at;
}

/* sin x and cos x: Cody-Waite reduction by pi/2, quadrant by selects */
static inline void sincos_p(double x, double *s, double *c) {
  x = fmin(fmax(x, -1e8), 1e8); /* also maps NaN to a number: no UB below */
  double fn = rint(x * TWO_OVER_PI);
  double r = (x - fn * PIO2_1) - fn * PIO2_1T;
  long q = (long)fn & 3;
  double z = r * r;
  double sn = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
  double cs = 1 - (0.5 * z - z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6))))));
  double s0 = (q & 1) ? cs : sn, c0 = (q & 1) ? sn : cs;
  *s = (q & 2) ? -s0 : s0;
  *c = ((q + 1) & 2) ? -c0 : c0;
}

/* Rotation matrix of a unit quaternion (w, x, y, z). */
static inline void quat_to_rot(double R[9], const double q[4]) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  R[0] = 1 - 2 * (y * y + z * z);
  R[1] = 2 * (x * y - w * z);
  R[2] = 2 * (x * z + w * y);
  R[3] = 2 * (x * y + w * z);
  R[4] = 1 - 2 * (x * x + z * z);
  R[5] = 2 * (y * z - w * x);
  R[6] = 2 * (x * z - w * y);
  R[7] = 2 * (y * z + w * x);
  R[8] = 1 - 2 * (x * x + y * y);
}

/* ---- encode ------------------------------------------------------------- */

static void encode_one(const double *A, const double *B, const int32_t *t,
                       const double *Q0, double eps, double *K, uint8_t *flag) {
  const double *a0 = A + 3 * (size_t)t[0], *a1 = A + 3 * (size_t)t[1],
               *a2 = A + 3 * (size_t)t[2];
  const double *b0 = B + 3 * (size_t)t[0], *b1 = B + 3 * (size_t)t[1],
               *b2 = B + 3 * (size_t)t[2];
  double ea1[3], ea2[3], ea3[3], eb1[3], eb2[3], eb3[3], NA[3], NB[3];
  sub3(ea1, a1, a0);
  sub3(ea2, a2, a0);
  sub3(ea3, a2, a1);
  sub3(eb1, b1, b0);
  sub3(eb2, b2, b0);
  sub3(eb3, b2, b1);
  cross3(NA, ea1, ea2);
  cross3(NB, eb1, eb2);
  double tA = sqrt(dot3(NA, NA)), tB = sqrt(dot3(NB, NB));
  double lA = fmax(dot3(ea1, ea1), fmax(dot3(ea2, ea2), dot3(ea3, ea3)));
  double lB = fmax(dot3(eb1, eb1), fmax(dot3(eb2, eb2), dot3(eb3, eb3)));
  /* Only A's triangle must be proper (E_A inverted). A collapsed B keeps
   * its edges, which is all a rebuild reads (H maps A's edges onto B's),
   * and takes A's normal for the third column: K stays finite, singular,
   * and the round trip exact. NaN compares false: a non-finite triangle
   * counts as degenerate, K = I. */
  int okB = tB > eps * lB;
  int ok = (tA > eps * lA) & (okB | (tB + lB < INFINITY));
  double iA = ok ? 1.0 / tA : 0.0, iB = okB ? 1.0 / tB : 0.0;
  double nA[3] = {NA[0] * iA, NA[1] * iA, NA[2] * iA};
  double nB[3] = {NB[0] * iB, NB[1] * iB, NB[2] * iB};
  if (!okB) memcpy(nB, nA, sizeof nB);
  /* rows of E_A^-1: (ea2 x nA)/2A, (nA x ea1)/2A, nA */
  double r1[3], r2[3];
  cross3(r1, ea2, nA);
  cross3(r2, nA, ea1);
  double H[9], T[9], Kt[9];
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++)
      H[3 * r + c] = eb1[r] * (r1[c] * iA) + eb2[r] * (r2[c] * iA) + nB[r] * nA[c];
  mul33tn(T, Q0, H);
  mul33(Kt, T, Q0);
  for (int k = 0; k < 9; k++) K[k] = ok ? Kt[k] : ((k % 4 == 0) ? 1.0 : 0.0);
  *flag = (uint8_t)(ok ? (okB ? 0u : LAM_LV_COLLAPSED) : LAM_LV_DEGENERATE);
}

int32_t lam__ref_encode(int32_t nv, const double *A, const double *B,
                        int32_t nf, const int32_t *F, const double *Q0,
                        double eps, double *K, uint8_t *flags, int threads) {
  (void)nv;
  int32_t count = 0;
#pragma omp parallel for schedule(static) reduction(+ : count) \
    num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    uint8_t fl;
    size_t i = (size_t)f;
    encode_one(A, B, F + 3 * i, Q0 + 9 * i, eps, K + 9 * i, &fl);
    if (flags) flags[i] = fl;
    count += (fl & LAM_LV_DEGENERATE) != 0;
  }
  return count;
}

/* ---- polar -------------------------------------------------------------- */

/* One Jacobi rotation in the (p, q) plane of the symmetric 4x4 A (full
 * storage, kept symmetric), accumulated into V: A <- J^T A J, V <- V J.
 * t = o / (d + sign(d) sqrt(d^2 + o^2)) is tan of the angle (|t| <= 1)
 * without a branch; d = o = 0 gives t = 0. p, q are constants after
 * inlining, so the k loops unroll to straight code. */
static inline void jacobi_rot(double A[16], double V[16], int p, int q) {
  double apq = A[4 * p + q];
  double d = A[4 * q + q] - A[4 * p + p];
  double o = 2 * apq;
  double den = fabs(d) + sqrt(d * d + o * o);
  double t = copysign(1.0, d) * o / fmax(den, DBL_MIN);
  double c = 1 / sqrt(1 + t * t);
  double s = t * c;
  for (int k = 0; k < 4; k++) {
    if (k == p || k == q) continue;
    double akp = A[4 * k + p], akq = A[4 * k + q];
    double np = c * akp - s * akq, nq = s * akp + c * akq;
    A[4 * k + p] = np;
    A[4 * p + k] = np;
    A[4 * k + q] = nq;
    A[4 * q + k] = nq;
  }
  A[4 * p + p] -= t * apq;
  A[4 * q + q] += t * apq;
  A[4 * p + q] = 0;
  A[4 * q + p] = 0;
  for (int k = 0; k < 4; k++) {
    double vkp = V[4 * k + p], vkq = V[4 * k + q];
    V[4 * k + p] = c * vkp - s * vkq;
    V[4 * k + q] = s * vkp + c * vkq;
  }
}

/* Horn's matrix N(k): q^T N q = tr(R(q)^T k). */
static inline void horn(double A[16], const double k[9]) {
  A[0] = k[0] + k[4] + k[8];
  A[5] = k[0] - k[4] - k[8];
  A[10] = k[4] - k[0] - k[8];
  A[15] = k[8] - k[0] - k[4];
  A[1] = A[4] = k[7] - k[5];
  A[2] = A[8] = k[2] - k[6];
  A[3] = A[12] = k[3] - k[1];
  A[6] = A[9] = k[1] + k[3];
  A[7] = A[13] = k[2] + k[6];
  A[11] = A[14] = k[5] + k[7];
}

/* Quaternion product r = a b (R(r) = R(a) R(b)). */
static inline void quat_mul(double r[4], const double a[4], const double b[4]) {
  r[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
  r[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
  r[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
  r[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

/* q = p / d with the polar's sign (w > 0, else the first nonzero of x, y, z
 * positive; + 0.0 turns -0 into +0), S = sym(R^T K) */
static inline void polar_finish(const double p[4], double d, const double *K, double q[4],
                                double S[9]) {
  double key = p[0] != 0 ? p[0] : (p[1] != 0 ? p[1] : (p[2] != 0 ? p[2] : p[3]));
  double g = copysign(1.0, key) / d;
  q[0] = p[0] * g + 0.0;
  q[1] = p[1] * g;
  q[2] = p[2] * g;
  q[3] = p[3] * g;
  double R[9], T[9];
  quat_to_rot(R, q);
  mul33tn(T, R, K);
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) S[3 * r + c] = 0.5 * (T[3 * r + c] + T[3 * c + r]);
}

/* The Jacobi polar (the fallback of polar_one for a top eigenvalue of N
 * near triple): q (w >= 0, tie-break at w == 0), S = sym(R^T K); returns
 * LAM_LV_FLIPS(det k).
 * Warm start: v0 = the column of N + cI (c = |K|_F / sqrt 3) at N's largest
 * diagonal entry, exact for K = scaled rotation (N + cI = 4c q q^T) and
 * close for moderate stretch; then Jacobi on N(R(v0)^T K) and q = v0 p.
 * The warm start saves one sweep for the same worst-case accuracy. */
static int polar_jacobi(const double *K, double q[4], double S[9]) {
  double m = 0;
  for (int i = 0; i < 9; i++) m = fmax(m, fabs(K[i]));
  /* scale to the largest entry: no overflow in N, same R */
  double sc = m > 1e-300 ? 1.0 / m : 1.0;
  double k[9], fro = 0;
  for (int i = 0; i < 9; i++) {
    k[i] = K[i] * sc;
    fro += k[i] * k[i];
  }
  double A[16];
  horn(A, k);
  double cs = sqrt(fro * (1.0 / 3.0));
  double v0[4] = {A[0] + cs, A[4], A[8], A[12]};
  double best = A[0];
  for (int j = 1; j < 4; j++) {
    int take = A[5 * j] > best;
    best = take ? A[5 * j] : best;
    for (int r = 0; r < 4; r++) v0[r] = take ? A[4 * r + j] + (r == j ? cs : 0.0) : v0[r];
  }
  double n0 = sqrt(v0[0] * v0[0] + v0[1] * v0[1] + v0[2] * v0[2] + v0[3] * v0[3]);
  int z0 = !(n0 > 1e-150); /* K = 0 (or rank 1 in a bad way): start at I */
  double i0 = z0 ? 0.0 : 1.0 / n0;
  for (int r = 0; r < 4; r++) v0[r] = z0 ? (r == 0 ? 1.0 : 0.0) : v0[r] * i0;
  double R0[9], k1[9];
  quat_to_rot(R0, v0);
  mul33tn(k1, R0, k);
  horn(A, k1);
  double V[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  for (int sw = 0; sw < LAM_LV_SWEEPS; sw++) {
    jacobi_rot(A, V, 0, 1);
    jacobi_rot(A, V, 0, 2);
    jacobi_rot(A, V, 0, 3);
    jacobi_rot(A, V, 1, 2);
    jacobi_rot(A, V, 1, 3);
    jacobi_rot(A, V, 2, 3);
  }
  /* column of the largest diagonal entry (first one on ties) */
  best = A[0];
  double v[4] = {V[0], V[4], V[8], V[12]};
  for (int j = 1; j < 4; j++) {
    int take = A[5 * j] > best;
    best = take ? A[5 * j] : best;
    for (int r = 0; r < 4; r++) v[r] = take ? V[4 * r + j] : v[r];
  }
  double p[4];
  quat_mul(p, v0, v);
  polar_finish(p, sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + p[3] * p[3]), K, q, S);
  double det = k[0] * (k[4] * k[8] - k[5] * k[7]) - k[1] * (k[3] * k[8] - k[5] * k[6]) +
               k[2] * (k[3] * k[7] - k[4] * k[6]);
  return LAM_LV_FLIPS(det);
}

/* Spectrum of Horn's N(k) in closed form: its eigenvalues are s1 +- rt and
 * -s1 +- ru with s_i the singular values of k, d = sgn det k, rt = s2 + d s3,
 * ru = s2 - d s3 (both >= 0). s1^2 is the largest eigenvalue of k^T k, from
 * the trigonometric solution of its characteristic cubic (accurate for the
 * largest root); rt^2 and ru^2 = s2^2 + s3^2 +- 2 det/s1 come from the
 * invariants |cof k|_F^2 = s1^2 (s2^2 + s3^2) + (s2 s3)^2 and s2 s3 =
 * |det|/s1, which stay accurate for small s2, s3 (the root of the cubic's
 * small eigenvalue would lose half the digits). */
static inline void horn_spectrum(const double k[9], const double cof[9], double det,
                                 double *s1, double *rt, double *ru) {
  double c00 = k[0] * k[0] + k[3] * k[3] + k[6] * k[6];
  double c11 = k[1] * k[1] + k[4] * k[4] + k[7] * k[7];
  double c22 = k[2] * k[2] + k[5] * k[5] + k[8] * k[8];
  double c01 = k[0] * k[1] + k[3] * k[4] + k[6] * k[7];
  double c02 = k[0] * k[2] + k[3] * k[5] + k[6] * k[8];
  double c12 = k[1] * k[2] + k[4] * k[5] + k[7] * k[8];
  double m = (c00 + c11 + c22) * (1.0 / 3.0);
  double b00 = c00 - m, b11 = c11 - m, b22 = c22 - m;
  double p2 = (b00 * b00 + b11 * b11 + b22 * b22 + 2 * (c01 * c01 + c02 * c02 + c12 * c12)) *
              (1.0 / 6.0);
  double p = sqrt(p2);
  double db = b00 * (b11 * b22 - c12 * c12) - c01 * (c01 * b22 - c12 * c02) +
              c02 * (c01 * c12 - b11 * c02);
  /* equal eigenvalues (p ~ 0): any angle gives e1 = m */
  double ip = p > 1e-30 ? 1.0 / p : 0.0;
  double r = fmin(fmax(0.5 * db * (ip * ip * ip), -1.0), 1.0);
  double ph = atan2p(sqrt((1 - r) * (1 + r)), r) * (1.0 / 3.0);
  double sp, cp;
  sincos_p(ph, &sp, &cp);
  double e1 = m + 2 * p * cp;
  double f2 = 0;
  for (int i = 0; i < 9; i++) f2 += cof[i] * cof[i];
  int z = !(e1 > 1e-300);
  double ie1 = z ? 0.0 : 1.0 / e1;
  *s1 = sqrt(e1);
  double is1 = z ? 0.0 : 1.0 / *s1;
  double sq = (f2 - det * det * ie1) * ie1, pr = 2 * det * is1;
  *rt = sqrt(fmax(sq + pr, 0.0));
  *ru = sqrt(fmax(sq - pr, 0.0));
}

/* adj(B) of a symmetric 4x4 B (full storage), from the 2x2 minors of rows
 * (0, 1) and (2, 3); row-major (adj B is symmetric). */
static inline void adj4(double J[16], const double a[16]) {
  double s0 = a[0] * a[5] - a[4] * a[1], s1 = a[0] * a[6] - a[4] * a[2];
  double s2 = a[0] * a[7] - a[4] * a[3], s3 = a[1] * a[6] - a[5] * a[2];
  double s4 = a[1] * a[7] - a[5] * a[3], s5 = a[2] * a[7] - a[6] * a[3];
  double c5 = a[10] * a[15] - a[14] * a[11], c4 = a[9] * a[15] - a[13] * a[11];
  double c3 = a[9] * a[14] - a[13] * a[10], c2 = a[8] * a[15] - a[12] * a[11];
  double c1 = a[8] * a[14] - a[12] * a[10], c0 = a[8] * a[13] - a[12] * a[9];
  J[0] = a[5] * c5 - a[6] * c4 + a[7] * c3;
  J[1] = -a[1] * c5 + a[2] * c4 - a[3] * c3;
  J[2] = a[13] * s5 - a[14] * s4 + a[15] * s3;
  J[3] = -a[9] * s5 + a[10] * s4 - a[11] * s3;
  J[4] = -a[4] * c5 + a[6] * c2 - a[7] * c1;
  J[5] = a[0] * c5 - a[2] * c2 + a[3] * c1;
  J[6] = -a[12] * s5 + a[14] * s2 - a[15] * s1;
  J[7] = a[8] * s5 - a[10] * s2 + a[11] * s1;
  J[8] = a[4] * c4 - a[5] * c2 + a[7] * c0;
  J[9] = -a[0] * c4 + a[1] * c2 - a[3] * c0;
  J[10] = a[12] * s4 - a[13] * s2 + a[15] * s0;
  J[11] = -a[8] * s4 + a[9] * s2 - a[11] * s0;
  J[12] = -a[4] * c3 + a[5] * c1 - a[6] * c0;
  J[13] = a[0] * c3 - a[1] * c1 + a[2] * c0;
  J[14] = -a[12] * s3 + a[13] * s1 - a[14] * s0;
  J[15] = a[8] * s3 - a[9] * s1 + a[10] * s0;
}

/* k = K / max |K_ij| (no overflow in N, same R), its cofactor matrix, and
 * det k (the sign the polar's LAM_LV_FLIPPED reports). */
static inline double polar_scale(const double *K, double k[9], double cof[9]) {
  double m = 0;
  for (int i = 0; i < 9; i++) m = fmax(m, fabs(K[i]));
  double sc = m > 1e-300 ? 1.0 / m : 1.0;
  for (int i = 0; i < 9; i++) k[i] = K[i] * sc;
  cof[0] = k[4] * k[8] - k[5] * k[7];
  cof[1] = k[5] * k[6] - k[3] * k[8];
  cof[2] = k[3] * k[7] - k[4] * k[6];
  cof[3] = k[2] * k[7] - k[1] * k[8];
  cof[4] = k[0] * k[8] - k[2] * k[6];
  cof[5] = k[1] * k[6] - k[0] * k[7];
  cof[6] = k[1] * k[5] - k[2] * k[4];
  cof[7] = k[2] * k[3] - k[0] * k[5];
  cof[8] = k[0] * k[4] - k[1] * k[3];
  return k[0] * cof[0] + k[1] * cof[1] + k[2] * cof[2];
}

/* q (w >= 0, tie-break at w == 0), S = sym(R^T K); returns LAM_LV_FLIPS(det k).
 * Closed form: from the spectrum (horn_spectrum), a matrix whose columns
 * lie in N's top invariant subspace:
 *   adj(N - l1 I)            when l1 is simple (gap 2 rt to l2) and rt >= s1 - s2;
 *   (N - l3 I)(N - l4 I)     otherwise (the top pair l1, l2, gap 2 (s1 - s2) to l3),
 *                            then Rayleigh-Ritz on its two strongest columns, exact
 *                            for the top pair whatever their gap (rank 1, s2 ~ s3
 *                            with det < 0).
 * Both gaps small (rt + s1 - s2 < LAM_LV_NEAR3_GAP: K ~ -c R, a near-triple
 * top eigenvalue) sets *near3, and the caller takes polar_jacobi instead:
 * there the columns of either matrix are rounding noise in the directions
 * that matter. */
static int polar_closed(const double *K, double q[4], double S[9], int *near3) {
  double k[9], cof[9];
  double det = polar_scale(K, k, cof);
  double s1, rt, ru;
  horn_spectrum(k, cof, det, &s1, &rt, &ru);
  double gp = s1 - 0.5 * (rt + ru); /* s1 - s2 */
  int pair = gp > rt;
  *near3 = rt + gp < LAM_LV_NEAR3_GAP;
  double N[16], B[16], J[16], P[16];
  horn(N, k);
  for (int i = 0; i < 16; i++) B[i] = N[i] - ((i % 5 == 0) ? s1 + rt : 0.0);
  adj4(J, B);
  for (int i = 0; i < 16; i++) B[i] = N[i] + ((i % 5 == 0) ? s1 : 0.0);
  for (int r = 0; r < 4; r++)
    for (int c = 0; c < 4; c++)
      P[4 * r + c] = B[4 * r] * B[c] + B[4 * r + 1] * B[4 + c] + B[4 * r + 2] * B[8 + c] +
                     B[4 * r + 3] * B[12 + c] - ((r == c) ? ru * ru : 0.0);
  for (int i = 0; i < 16; i++) J[i] = pair ? P[i] : J[i];
  /* e: the column of largest norm; f: the column of largest norm after
   * removing e's direction (in the top subspace too). Rayleigh-Ritz on
   * span(e, f) is exact for the top pair, whatever their gap. */
  double e[4] = {J[0], J[1], J[2], J[3]};
  double best = e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3];
  for (int j = 1; j < 4; j++) {
    double n = J[4 * j] * J[4 * j] + J[4 * j + 1] * J[4 * j + 1] + J[4 * j + 2] * J[4 * j + 2] +
               J[4 * j + 3] * J[4 * j + 3];
    int take = n > best;
    best = take ? n : best;
    for (int r = 0; r < 4; r++) e[r] = take ? J[4 * j + r] : e[r];
  }
  int z0 = !(best > 1e-300); /* K = 0: start at I */
  double i0 = z0 ? 0.0 : 1.0 / sqrt(best);
  for (int r = 0; r < 4; r++) e[r] = z0 ? (r == 0 ? 1.0 : 0.0) : e[r] * i0;
  double f[4] = {0, 0, 0, 0};
  double bf = 0;
  for (int j = 0; j < 4; j++) {
    const double *c = J + 4 * j;
    double pe = c[0] * e[0] + c[1] * e[1] + c[2] * e[2] + c[3] * e[3];
    double o[4] = {c[0] - pe * e[0], c[1] - pe * e[1], c[2] - pe * e[2], c[3] - pe * e[3]};
    double n = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] + o[3] * o[3];
    int take = n > bf;
    bf = take ? n : bf;
    for (int r = 0; r < 4; r++) f[r] = take ? o[r] : f[r];
  }
  /* a second direction only where the start matrix has rank >= 2 */
  int two = pair & (bf > 1e-24 * best);
  double jf = two ? 1.0 / sqrt(bf) : 0.0;
  for (int r = 0; r < 4; r++) f[r] *= jf;
  double Ne[4], Nf[4];
  for (int r = 0; r < 4; r++) {
    Ne[r] = N[4 * r] * e[0] + N[4 * r + 1] * e[1] + N[4 * r + 2] * e[2] + N[4 * r + 3] * e[3];
    Nf[r] = N[4 * r] * f[0] + N[4 * r + 1] * f[1] + N[4 * r + 2] * f[2] + N[4 * r + 3] * f[3];
  }
  double ra = e[0] * Ne[0] + e[1] * Ne[1] + e[2] * Ne[2] + e[3] * Ne[3];
  double rb = f[0] * Ne[0] + f[1] * Ne[1] + f[2] * Ne[2] + f[3] * Ne[3];
  double rc = f[0] * Nf[0] + f[1] * Nf[1] + f[2] * Nf[2] + f[3] * Nf[3];
  double rd = 0.5 * (ra - rc), rh = sqrt(rd * rd + rb * rb);
  int up = rd >= 0;
  double x = up ? rh + rd : rb, y = up ? rb : rh - rd;
  /* x = y = 0: e and f are eigenvectors of one eigenvalue; keep e */
  two &= (x != 0) | (y != 0);
  double v0[4];
  for (int r = 0; r < 4; r++) v0[r] = two ? x * e[r] + y * f[r] : e[r];
  double n0 = 1.0 / sqrt(v0[0] * v0[0] + v0[1] * v0[1] + v0[2] * v0[2] + v0[3] * v0[3]);
  for (int r = 0; r < 4; r++) v0[r] *= n0;
  polar_finish(v0, 1.0, K, q, S);
  return LAM_LV_FLIPS(det);
}

static int polar_one(const double *K, double q[4], double S[9]) {
  int near3;
  int fl = polar_closed(K, q, S, &near3);
  return near3 ? polar_jacobi(K, q, S) : fl;
}

int32_t lam__ref_polar(int32_t nf, const double *K, double *q, double *S,
                       uint8_t *flags, int threads) {
  int32_t count = 0;
#pragma omp parallel for schedule(static) reduction(+ : count) \
    num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    size_t i = (size_t)f;
    int fl = polar_one(K + 9 * i, q + 4 * i, S + 9 * i);
    if (flags) flags[i] = (uint8_t)(fl ? LAM_LV_FLIPPED : 0u);
    count += fl;
  }
  return count;
}

/* ---- weight ------------------------------------------------------------- */

/* H = delta R^a ((1-a) I + a S) + (1 - delta) I, R = R(q) or R(q)^T. */
static void weight_one(const double q[4], const double S[9], double a, int invert,
                       int delta, double H[9]) {
  /* w >= 0 (q and -q are one rotation) keeps phi in [0, pi/2] */
  double sw = q[0] < 0 ? -1.0 : 1.0, sg = invert ? -sw : sw;
  double w = q[0] * sw, x = q[1] * sg, y = q[2] * sg, z = q[3] * sg;
  double vn = sqrt(x * x + y * y + z * z);
  double phi = atan2p(vn, w); /* theta / 2, in [0, pi/2] for w >= 0 */
  double ap = a * phi, sa, ca;
  sincos_p(ap, &sa, &ca);
  /* sin(a phi) / sin(phi), sin(phi) = |v| (q is a unit quaternion): a at
   * phi = 0; no cancellation at small phi (sin(a phi) ~ a |v|) */
  double f = vn > 0 ? sa / (vn > 0 ? vn : 1.0) : a;
  double qa[4] = {ca, f * x, f * y, f * z};
  double Ra[9], B[9], Ka[9];
  quat_to_rot(Ra, qa);
  for (int k = 0; k < 9; k++) B[k] = a * S[k] + ((k % 4 == 0) ? 1 - a : 0.0);
  mul33(Ka, Ra, B);
  for (int k = 0; k < 9; k++) H[k] = delta ? Ka[k] : ((k % 4 == 0) ? 1.0 : 0.0);
}

void lam__ref_weight(int32_t nf, const double *q, const double *S,
                     const lam__weight *w, double *H, int threads) {
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    size_t i = (size_t)f;
    double a = w->a_t ? w->a_t[i] : w->a;
    int delta = w->mask ? w->mask[i] != 0 : 1;
    weight_one(q + 4 * i, S + 9 * i, a, w->invert != 0, delta, H + 9 * i);
  }
}

int32_t lam__ref_polar_weight(int32_t nf, const double *K,
                              const lam__weight *w, double *H, uint8_t *flags,
                              int threads) {
  int32_t count = 0;
#pragma omp parallel for schedule(static) reduction(+ : count) \
    num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    size_t i = (size_t)f;
    double q[4], S[9];
    int fl = polar_one(K + 9 * i, q, S);
    double a = w->a_t ? w->a_t[i] : w->a;
    int delta = w->mask ? w->mask[i] != 0 : 1;
    weight_one(q, S, a, w->invert != 0, delta, H + 9 * i);
    if (flags) flags[i] = (uint8_t)(fl ? LAM_LV_FLIPPED : 0u);
    count += fl;
  }
  return count;
}

/* C <- H C (C #F by 9, in place), H = the weighted level of (q, S): the
 * weight kernel and one step of compose in one pass. */
void lam__ref_weight_mul(int32_t nf, const double *q, const double *S,
                         const lam__weight *w, double *C, int threads) {
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    size_t i = (size_t)f;
    double a = w->a_t ? w->a_t[i] : w->a;
    int delta = w->mask ? w->mask[i] != 0 : 1;
    double H[9], P[9];
    weight_one(q + 4 * i, S + 9 * i, a, w->invert != 0, delta, H);
    mul33(P, H, C + 9 * i);
    for (int e = 0; e < 9; e++) C[9 * i + e] = P[e];
  }
}

/* C <- H_{nk-1} ... H_0 C with H_l = delta_l K_l + (1 - delta_l) I: the
 * weighting a = 1, not inverted, no per-triangle weights (K^1 = R S = K);
 * first: C starts as I (it is output only). */
void lam__ref_mask_mul(int32_t nf, int nk, const double *const *K, const uint8_t *const *mask,
                       int first, double *C, int threads) {
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    size_t i = (size_t)f;
    double Ci[9], P[9];
    if (first)
      ident33(Ci);
    else
      for (int e = 0; e < 9; e++) Ci[e] = C[9 * i + e];
    for (int l = 0; l < nk; l++) {
      int delta = mask[l] ? mask[l][i] != 0 : 1;
      mul33(P, K[l] + 9 * i, Ci);
      for (int e = 0; e < 9; e++) Ci[e] = delta ? P[e] : Ci[e];
    }
    for (int e = 0; e < 9; e++) C[9 * i + e] = Ci[e];
  }
}

int32_t lam__polar_nflipped(int32_t nf, const double *K, int threads) {
  int32_t count = 0;
#pragma omp parallel for schedule(static) reduction(+ : count) \
    num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    double k[9], cof[9];
    count += LAM_LV_FLIPS(polar_scale(K + 9 * (size_t)f, k, cof));
  }
  return count;
}

/* ---- compose ------------------------------------------------------------ */

void lam__ref_compose(int32_t nf, int32_t nlev, const double *H,
                      const int8_t *order, double *K, int threads) {
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    size_t i = (size_t)f;
    double C[9], P[9];
    ident33(C);
    for (int32_t k = 0; k < nlev; k++) {
      int32_t l = order ? order[i * (size_t)nlev + (size_t)k] : k;
      int use = (l >= 0) & (l < nlev);
      /* clamped index: an invalid entry reads a valid level and is skipped */
      int32_t lc = l < 0 ? 0 : (l >= nlev ? nlev - 1 : l);
      const double *Hl = H + 9 * ((size_t)lc * (size_t)nf + i);
      mul33(P, Hl, C); /* later levels multiply on the left */
      for (int e = 0; e < 9; e++) C[e] = use ? P[e] : C[e];
    }
    for (int e = 0; e < 9; e++) K[9 * i + e] = C[e];
  }
}

/* ---- deform ------------------------------------------------------------- */

static uint8_t deform_one(const lam__deform_in *in, size_t i, const double *K, double W[9],
                          double M[6], double Qp[9], double D[9]) {
  const int32_t *t = in->F + 3 * i;
  const double *p0 = in->P + 3 * (size_t)t[0], *p1 = in->P + 3 * (size_t)t[1],
               *p2 = in->P + 3 * (size_t)t[2];
  const double *Q0 = in->Q0 + 9 * i, *tg = in->tg + 4 * i;
  double d1[3], d2[3], N[3];
  sub3(d1, p1, p0);
  sub3(d2, p2, p0);
  cross3(N, d1, d2);
  double tA = sqrt(dot3(N, N));
  int kept = in->kept[i] != 0;
  int degen = !(tA > 0);
  double iA = degen ? 0.0 : 1.0 / tA;
  double il = degen ? 0.0 : 1.0 / sqrt(dot3(d1, d1));
  /* T' = [t', n' x t', n']; the domain frame stands in on a zero-area P' */
  double np[3], tp[3], bp[3];
  for (int r = 0; r < 3; r++) {
    np[r] = degen ? Q0[3 * r + 2] : N[r] * iA;
    tp[r] = degen ? Q0[3 * r] : d1[r] * il;
  }
  cross3(bp, np, tp);
  /* J u_j for the domain tangents u_j = Q0[:, j]: J = d1 g1^T + d2 g2^T */
  double Ju[2][3];
  for (int j = 0; j < 2; j++)
    for (int r = 0; r < 3; r++) Ju[j][r] = d1[r] * tg[2 * j] + d2[r] * tg[2 * j + 1];
  double a00 = dot3(tp, Ju[0]), a01 = dot3(tp, Ju[1]);
  double a10 = dot3(bp, Ju[0]), a11 = dot3(bp, Ju[1]);
  /* 2x2 polar: the rotation (c, s) maximizing tr(R2^T A) */
  double al = a00 + a11, be = a10 - a01;
  double h = sqrt(al * al + be * be);
  double ih = h > 0 ? 1.0 / h : 0.0;
  double c = h > 0 ? al * ih : 1.0, s = be * ih;
  double u00 = c * a00 + s * a10, u11 = -s * a01 + c * a11;
  double u01 = 0.5 * ((c * a01 + s * a11) + (-s * a00 + c * a10));
  double det = a00 * a11 - a01 * a10;
  double sd = sqrt(fabs(det));
  /* Q' = T' blockdiag(R2, 1) */
  double Q[9];
  for (int r = 0; r < 3; r++) {
    Q[3 * r] = c * tp[r] + s * bp[r];
    Q[3 * r + 1] = -s * tp[r] + c * bp[r];
    Q[3 * r + 2] = np[r];
  }
  /* M (3x2): [K_tt U2 ; normal row] */
  int mode = in->mode;
  double m00 = K[0] * u00 + K[1] * u01, m01 = K[0] * u01 + K[1] * u11;
  double m10 = K[3] * u00 + K[4] * u01, m11 = K[3] * u01 + K[4] * u11;
  double l0 = K[6] * u00 + K[7] * u01, l1 = K[6] * u01 + K[7] * u11;
  double sk = mode == LAM_DEFORM_NONE ? 1.0 : sd;
  double m20 = mode == LAM_DEFORM_LINEAR ? l0 : sk * K[6];
  double m21 = mode == LAM_DEFORM_LINEAR ? l1 : sk * K[7];
  for (int r = 0; r < 3; r++) {
    double qm0 = Q[3 * r] * m00 + Q[3 * r + 1] * m10 + Q[3 * r + 2] * m20;
    double qm1 = Q[3 * r] * m01 + Q[3 * r + 1] * m11 + Q[3 * r + 2] * m21;
    M[2 * r] = kept ? qm0 : 0.0;
    M[2 * r + 1] = kept ? qm1 : 0.0;
    for (int k = 0; k < 3; k++) {
      double v = qm0 * Q0[3 * k] + qm1 * Q0[3 * k + 1];
      W[3 * r + k] = kept ? v : 0.0;
    }
  }
  for (int e = 0; e < 9; e++) Qp[e] = Q[e];
  double dd = mode == LAM_DEFORM_NONE ? 1.0 : sd;
  int lin = mode == LAM_DEFORM_LINEAR;
  D[0] = lin ? u00 : dd;
  D[1] = lin ? u01 : 0.0;
  D[2] = 0.0;
  D[3] = lin ? u01 : 0.0;
  D[4] = lin ? u11 : dd;
  D[5] = 0.0;
  D[6] = 0.0;
  D[7] = 0.0;
  D[8] = dd;
  unsigned fl = (det > 0 ? 0u : LAM_LV_FLIPPED) | (degen ? LAM_LV_DEGENERATE : 0u);
  return (uint8_t)(kept ? fl : 0u);
}

void lam__deform_tgrad(int32_t nf, const double *grad, const double *Q0, double *tg,
                       int threads) {
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < nf; f++) {
    const double *g = grad + 9 * (size_t)f, *Q = Q0 + 9 * (size_t)f;
    for (int j = 0; j < 2; j++) {
      tg[4 * (size_t)f + 2 * j] = g[3] * Q[j] + g[4] * Q[3 + j] + g[5] * Q[6 + j];
      tg[4 * (size_t)f + 2 * j + 1] = g[6] * Q[j] + g[7] * Q[3 + j] + g[8] * Q[6 + j];
    }
  }
}

uint8_t lam__ref_deform_tri(const lam__deform_in *in, const lam__deform_out *out, size_t i) {
  double Qp[9], D[9], Wl[9], Kl[9], M[6];
  double *W = out->W ? out->W + 9 * i : Wl;
  const double *K = in->K ? in->K + 9 * i : NULL;
  if (in->lev) { /* lam__ref_weight_mul's product, onto I without a composite */
    const lam__weight *w = &in->lev->w;
    double H[9], C[9];
    if (K)
      for (int e = 0; e < 9; e++) C[e] = K[e];
    else
      ident33(C);
    weight_one(in->lev->q + 4 * i, in->lev->S + 9 * i, w->a_t ? w->a_t[i] : w->a,
               w->invert != 0, w->mask ? w->mask[i] != 0 : 1, H);
    mul33(Kl, H, C);
    K = Kl;
  }
  uint8_t fl = deform_one(in, i, K, W, M, Qp, D);
  if (out->B) { /* W g_c = M0 (g_c.u0) + M1 (g_c.u1), g0 = -(g1 + g2) */
    const double *gt = in->gt + 4 * i;
    double a[3] = {-(gt[0] + gt[1]), gt[0], gt[1]}, b[3] = {-(gt[2] + gt[3]), gt[2], gt[3]};
    for (int c = 0; c < 3; c++)
      for (int r = 0; r < 3; r++) out->B[9 * i + 3 * c + r] = M[2 * r] * a[c] + M[2 * r + 1] * b[c];
  }
  if (out->Qp)
    for (int e = 0; e < 9; e++) out->Qp[9 * i + e] = Qp[e];
  if (out->D)
    for (int e = 0; e < 9; e++) out->D[9 * i + e] = D[e];
  if (out->flags) out->flags[i] = fl;
  return fl;
}

int32_t lam__ref_deform(const lam__deform_in *in, const lam__deform_out *out,
                        int threads) {
  int32_t count = 0;
#pragma omp parallel for schedule(static) reduction(+ : count) \
    num_threads(threads > 0 ? threads : 1)
  for (int32_t f = 0; f < in->nf; f++) count += lam__ref_deform_tri(in, out, (size_t)f) != 0;
  return count;
}
