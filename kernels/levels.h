/*
 * levels.h — per-triangle kernels of detail levels (internal; DESIGN.md
 * §3-5): encode, polar decomposition, level attributes (weight, invert,
 * mask), composition and deforming factors.
 *
 * Each lam__k_* runs its OpenCL kernel (kernels/levels.cl) or, on a
 * LAM_DEVICE_C context, its plain-C twin lam__ref_* (kernels/ref_levels.c,
 * OpenMP). Both are branch-free with fixed trip counts (but for the polar's
 * rare fallback, levels.h below) and the same order of operations without
 * contraction, so they agree to rounding (measured: bitwise); tests compare
 * them.
 *
 * Arrays as in lamina.h: V #V by 3, F #F by 3, per-triangle 3x3 matrices
 * #F by 9 row-major (M[3*r+c]); quaternions #F by 4 as (w, x, y, z).
 * Frames Q0 are the domain's orthonormal frames [t, n x t, n] (columns).
 * Special cases are marked per triangle in an optional flags array (#F
 * bytes, LAM_LV_* bits; NULL = not wanted) and counted through an
 * out-parameter (nullable). Outputs must not overlap inputs (the kernels
 * declare their arrays restrict). Dispatchers return LAM_OK, LAM_EINVAL
 * (bad sizes, out-of-range level order, unknown mode), LAM_ENOMEM, LAM_ECL.
 */
#ifndef LAM_LEVELS_H
#define LAM_LEVELS_H

#include "engine/internal.h"

/* Per-triangle flags written by the level kernels. */
#define LAM_LV_DEGENERATE 1u /* encode: E_A singular or B not finite (K = I);
                                deform: zero-area deformed triangle (its
                                normal replaced by the domain's) */
#define LAM_LV_COLLAPSED  16u /* encode: degenerate in B only (encoded with
                                 n_B = n_A, K singular) */
#define LAM_LV_FLIPPED    2u /* polar: LAM_LV_FLIPS(det k); deform: det G <= 0 */
#define LAM_LV_NEAR3      4u /* internal to the polar dispatchers (never
                                returned): the CL kernel's closed form asks
                                for the Jacobi redo of this triangle */
#define LAM_LV_REDO       8u /* internal too: the CL kernel's common case
                                of the closed form (a simple top eigenvalue)
                                asks for the whole closed form; deform's B
                                kernels, for the C twin (a zero-area
                                deformed triangle) */

/* Polar decomposition (ref_levels.c says how): closed form, except where
 * the top eigenvalue of Horn's matrix is near triple (K ~ -c R: its two
 * gaps 2 (s2 + d s3) and 2 (s1 - s2), in units of max |K_ij|, sum below
 * 2 LAM_LV_NEAR3_GAP), which take the Jacobi method: a warm start, then
 * LAM_LV_SWEEPS cyclic sweeps (6 rotations each on Horn's 4x4 matrix). The
 * sweep count was chosen with tests/kernels/test_levels_polar.c: 4 sweeps
 * leave |RS - K| up to 3e-4 |K| on random stretches, 5 give <= 8e-14 on all
 * 10^6 random and adversarial matrices (a cold start needs 6). The gap
 * threshold: closed-form residuals on near-triple matrices grow like
 * eps/gap (1e-2 leaves <= 7e-14 on the tests' classes). */
#define LAM_LV_SWEEPS 5
#define LAM_LV_NEAR3_GAP 1e-2

/* The polar's flip test (LAM_LV_FLIPPED) on det k, k = K / max |K_ij|:
 * a det within rounding of 0 is no flip. Collapsed triangles have one
 * (det k ~ 1e-16 either sign: encode's singular K), and so has a detail
 * scaled 1e40 in the plane (k's normal column is 1e-40 under 1e-16 noise,
 * which made 183 of 1280 "flipped"). A NaN flips. */
#define LAM_LV_FLIPS(det) (!((det) >= -1e-13))

/* Triangles per OpenCL work-item (an explicit loop the vectorizer turns
 * into SIMD code across triangles; kernels/levels.cl says why). */
#define LAM_LV_CHUNK 16

/* ---- encode (DESIGN §3) -------------------------------------------------
 * K = Q0^T (E_B E_A^-1) Q0 per triangle, E_X = [x1-x0, x2-x0, n_X] (columns,
 * n_X the unit normal of X's triangle). A, B: #V by 3 (compatible surfaces,
 * one face array F). Q0: #F by 9. K: #F by 9 output. A triangle degenerate
 * in A (2 area <= eps * longest_edge^2, or not finite), or not finite in B,
 * gets K = I and LAM_LV_DEGENERATE; *ndegenerate counts them. One
 * degenerate only in B (collapsed by the detail) is encoded, with n_B = n_A,
 * and flagged LAM_LV_COLLAPSED: K is singular and maps A's edges onto B's
 * exactly. */
int lam__k_encode(lam_ctx *ctx, int32_t nv, const double *A, const double *B,
                  int32_t nf, const int32_t *F, const double *Q0, double eps,
                  double *K, uint8_t *flags, int32_t *ndegenerate);
int32_t lam__ref_encode(int32_t nv, const double *A, const double *B,
                        int32_t nf, const int32_t *F, const double *Q0,
                        double eps, double *K, uint8_t *flags, int threads);

/* ---- polar (DESIGN §4) --------------------------------------------------
 * K = R S with R the proper rotation maximizing tr(R^T K) (the polar factor
 * when det K > 0, the nearest rotation otherwise: det R = +1 always) and
 * S = sym(R^T K). R is returned as a unit quaternion q = (w, x, y, z) with
 * w >= 0; at w == 0 (theta = pi exactly) the sign makes the first nonzero of
 * (x, y, z) positive (this fixes the axis direction R^a rotates about).
 * Method: the dominant eigenvector of Horn's symmetric 4x4 matrix N(K)
 * (q^T N q = tr(R(q)^T K)) of K scaled by its largest entry, in closed
 * form: N's eigenvalues from the singular values of K, the eigenvector from
 * adj(N - l1 I), or for a close top pair from Rayleigh-Ritz on the range of
 * (N - l3 I)(N - l4 I) (ref_levels.c); a near-triple top eigenvalue (K ~ -c
 * R, rare) takes the former Jacobi method (warm start + LAM_LV_SWEEPS
 * sweeps; the CL dispatcher redoes those triangles with a second kernel).
 * R S = K to ~1e-13 |K| also for det K <= 0 and at ties. Zero /
 * rank-deficient K give some rotation, never NaN. det K < 0 beyond
 * rounding (LAM_LV_FLIPS) marks LAM_LV_FLIPPED, counted in *nflipped.
 * q: #F by 4, S: #F by 9 outputs. */
int lam__k_polar(lam_ctx *ctx, int32_t nf, const double *K, double *q,
                 double *S, uint8_t *flags, int32_t *nflipped);
int32_t lam__ref_polar(int32_t nf, const double *K, double *q, double *S,
                       uint8_t *flags, int threads);

/* ---- weight, invert, mask (DESIGN §4) -----------------------------------
 * From (q, S): invert => q -> conj(q) (R -> R^T), S unchanged; then
 * K^a = R^a ((1-a) I + a S), R^a the rotation by a*theta about R's axis
 * (quaternion power: q^a = (cos a phi, v sin(a phi) / |v|), phi = theta/2
 * = atan2(|v|, w), a at |v| = 0: exact at theta = 0, stable at theta = pi;
 * q with w < 0 is taken as -q); H = delta K^a + (1 - delta) I. atan2, sin,
 * cos are branch-free polynomials (fdlibm's coefficients; <= 3 ulp),
 * accurate for |a theta| <= 1e8. */
typedef struct lam__weight {
  double a;             /* weight of every triangle when a_t is NULL */
  const double *a_t;    /* #F per-triangle weights, nullable */
  int invert;           /* nonzero: R -> R^T */
  const uint8_t *mask;  /* #F delta (nonzero = 1), nullable = all 1 */
} lam__weight;

/* q #F by 4 (w >= 0 as from polar), S #F by 9 -> H #F by 9. */
int lam__k_weight(lam_ctx *ctx, int32_t nf, const double *q, const double *S,
                  const lam__weight *w, double *H);
void lam__ref_weight(int32_t nf, const double *q, const double *S,
                     const lam__weight *w, double *H, int threads);

/* Fused polar + weight (the rebuild path): K #F by 9 -> H #F by 9. flags and
 * *nflipped as in lam__k_polar (of K, before weighting). */
int lam__k_polar_weight(lam_ctx *ctx, int32_t nf, const double *K,
                        const lam__weight *w, double *H, uint8_t *flags,
                        int32_t *nflipped);
int32_t lam__ref_polar_weight(int32_t nf, const double *K,
                              const lam__weight *w, double *H, uint8_t *flags,
                              int threads);

/* ---- weighted levels times a composite (rebuild path) -------------------
 * One step of compose fused with its weighting, in place on C (#F by 9):
 * bitwise equal to lam__k_weight then lam__k_compose of [C, H...], without
 * the #F by 9 H.
 * weight_mul: C <- H C, H the weighted level of (q, S) as lam__k_weight
 * gives it.
 * mask_mul: C <- H_{nk-1} ... H_0 C for up to LAM_LV_MASK_MAX levels with
 * the weighting a = 1, not inverted, no per-triangle weights, where K^1 =
 * R S = K: H_l = delta_l K_l + (1 - delta_l) I needs no polar. K[l]: #F by 9,
 * mask[l]: #F or NULL (all 1); first: C starts as I (output only). Several
 * levels per pass: the product is bound by memory traffic. */
#define LAM_LV_MASK_MAX 4
int lam__k_weight_mul(lam_ctx *ctx, int32_t nf, const double *q, const double *S,
                      const lam__weight *w, double *C);
void lam__ref_weight_mul(int32_t nf, const double *q, const double *S,
                         const lam__weight *w, double *C, int threads);
int lam__k_mask_mul(lam_ctx *ctx, int32_t nf, int nk, const double *const *K,
                    const uint8_t *const *mask, int first, double *C);
void lam__ref_mask_mul(int32_t nf, int nk, const double *const *K, const uint8_t *const *mask,
                       int first, double *C, int threads);
/* Number of K (#F by 9) the polar marks LAM_LV_FLIPPED (LAM_LV_FLIPS,
 * after the same scaling), without the polar: the count the a = 1 path reports. */
int32_t lam__polar_nflipped(int32_t nf, const double *K, int threads);

/* ---- compose (DESIGN §3-4) ----------------------------------------------
 * K_T = H_{l(m-1)} ... H_{l(1)} H_{l(0)} (later positions multiply on the
 * left). H: nlev levels packed, level l of triangle f at H[9*(l*nf + f)].
 * order (nullable, #F by nlev, row f = the levels of f in application
 * order, -1 = omitted): l(k) = order[f*nlev + k]; NULL = 0, 1, ..., nlev-1.
 * nlev = 0 gives I. Order entries must lie in [-1, nlev) (LAM_EINVAL);
 * nlev <= 127 when order is given. K: #F by 9 output. */
int lam__k_compose(lam_ctx *ctx, int32_t nf, int32_t nlev, const double *H,
                   const int8_t *order, double *K);
void lam__ref_compose(int32_t nf, int32_t nlev, const double *H,
                      const int8_t *order, double *K, int threads);

/* ---- deform (DESIGN §5) -------------------------------------------------
 * Deformed base P' (#V by 3, the connectivity F of the domain). Per kept
 * triangle: J = J_T(P'), G = J + n' n^T, polar G = R U computed in closed
 * form: R n = n', and in the frames Q0 (domain) and T' = [t', n' x t', n']
 * (t' along p'1 - p'0) G is blockdiag(A, 1) with A 2x2, so R = T'
 * blockdiag(R2, 1) Q0^T with R2 the 2x2 rotation maximizing tr(R2^T A),
 * U2 = sym(R2^T A), r = det G = det A, s = sqrt|r| (area ratio; flipped
 * triangles keep their magnitude). Then with the composite K (base frame)
 *   M[:,0:2] = [K_tt U2 ; row], row = s k_nt (area), k_nt (none),
 *   k_nt U2 (linear); M[:,2] = 0;  W = Q' M Q0^T,  Q' = R Q0.
 * P' = P gives W = Q0 K Q0^T (I - n n^T).
 * Pin offsets (DESIGN §3) of level i at T are Q'_T D_T d_i times the
 * level's weight, mask and sign: D = s I (area), I (none), diag(U2, s)
 * (linear), output as a 3x3.
 * Triangles dropped on the domain (kept = 0) get W = 0, no flags.
 * n' being the deformed triangle's own normal, det G = A'/A > 0 for every
 * deformed triangle of nonzero area, also one whose orientation flipped in
 * P' (R then turns n by about pi): a flip is not visible per triangle.
 * A zero-area deformed triangle is marked LAM_LV_DEGENERATE (n' := Q0's n,
 * t' := Q0's t, s = 0), and det A <= 0 from rounding on a near-zero area
 * LAM_LV_FLIPPED; *nflagged counts triangles with any flag.
 * The rebuild asks for the divergence's corner terms B instead of W:
 * B[3f+c] = W_f g_{f,c} (3-vectors, g the domain's divergence rows), which
 * lam__k_corner_sum (kernels.h) adds per vertex into the divergence of W.
 * W never goes to memory then: the per-vertex pass reads 24 bytes per
 * corner instead of a whole W and g row (measured: divergence 27-57 ns per
 * triangle, corner sum 7-19, on icospheres of 82 k - 1.3 M triangles).
 * Nor is W formed: with W = M0 u0^T + M1 u1^T (the frame's tangents u_j),
 * W g_c = M0 (g_c.u0) + M1 (g_c.u1), from g's tangent coordinates (gt,
 * 32 bytes a triangle instead of g's 72) and g0 = -(g1 + g2), which the
 * rows satisfy up to rounding. So B equals W g_c to rounding, not bitwise
 * (82 k triangles, 1 thread: deform 21 -> 19 ns a triangle, 1.3 M: 27 -> 26). */
/* A weighted level fused into deform (the rebuild's last level): the
 * kernel's composite is then K = H C, H the weighting w of (q, S) as
 * lam__k_weight_mul applies it and C = lam__deform_in.K (NULL: I), bitwise
 * lam__k_weight_mul then lam__k_deform; C never goes to memory. Only with
 * out->B. */
typedef struct lam__deform_level {
  const double *q, *S;  /* #F by 4, #F by 9: the level's polar */
  lam__weight w;
} lam__deform_level;

typedef struct lam__deform_in {
  int32_t nv;
  const double *P;      /* #V by 3: deformed base P' */
  int32_t nf;
  const int32_t *F;     /* #F by 3 */
  const uint8_t *kept;  /* #F: nonzero where the domain keeps the triangle
                           (its 0/1 kept mask or LAM_TRI_* flags) */
  const double *Q0;     /* #F by 9: domain frames (with B, the CL kernels
                           leave it to the C twin's redo of zero-area
                           deformed triangles, the only ones needing it) */
  const double *tg;     /* #F by 4: lam__deform_tgrad of the domain's hat
                           gradients */
  const double *K;      /* #F by 9: composite detail, base frame
                           (with lev: the other levels', nullable) */
  int mode;             /* lam_deform_mode: LAM_DEFORM_AREA (0, s =
                           sqrt|det G|), _NONE (1, s = 1), _LINEAR (2) */
  const double *gt;     /* #F by 4: lam__deform_tgrad of its divergence rows;
                           only with B */
  const lam__deform_level *lev; /* nullable */
} lam__deform_in;

typedef struct lam__deform_out {
  double *W;            /* #F by 9; exactly one of W and B */
  double *Qp;           /* #F by 9: Q' = R Q0, nullable */
  double *D;            /* #F by 9: pin-offset factor D, nullable */
  uint8_t *flags;       /* #F, nullable */
  double *B;            /* #F by 9: corner terms W_f g_{f,c} (needs in->gt;
                           not with Qp or D) */
} lam__deform_out;

/* Corners 1 and 2 of a per-corner vector field (the domain's hat gradients
 * for lam__deform_in.tg, its divergence rows for .gt) on the frame's
 * tangents u_j = Q0[:, j]: tg[4f..] = (g1.u0, g2.u0, g1.u1, g2.u1), the
 * only part deform reads (32 bytes a triangle instead of 72; computed once
 * per domain, in deform's order of operations). */
void lam__deform_tgrad(int32_t nf, const double *grad, const double *Q0, double *tg,
                       int threads);

int lam__k_deform(lam_ctx *ctx, const lam__deform_in *in,
                  const lam__deform_out *out, int32_t *nflagged);
int32_t lam__ref_deform(const lam__deform_in *in, const lam__deform_out *out,
                        int threads);
/* Triangle i alone (its outputs and flags written in place); returns its
 * flags. The CL B kernels' redo of zero-area deformed triangles. */
uint8_t lam__ref_deform_tri(const lam__deform_in *in, const lam__deform_out *out, size_t i);

#endif
