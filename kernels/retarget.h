/*
 * retarget.h — per-triangle kernel of re-targeting on the target's own
 * domain (internal; DESIGN.md §7, paper Eq. 12).
 *
 * The field W of DESIGN §5 multiplies tangent vectors of the SOURCE base P;
 * to solve on the target base P' it is pulled back by the pseudo-inverse of
 * J = J_T(P'): W_dst = W J+, J+ = G^-1 (I - n'n'^T), G = J + n' n^T. J+ maps
 * P''s edges onto P's and n' to 0, so it is the Jacobian of the map P' -> P
 * taken on the target's domain:
 *   J+ = sum_c (p_c - p_0) grad'(phi_c)^T
 * (grad' the target's hat gradients) — no inverse, and exact for a target
 * equal to the source (J+ = I - n n^T, and W n = 0). Triangles dropped on
 * the source (zero source normal) get W_dst = I - n'n'^T, the target's own
 * gradient field; triangles dropped on the target (zero target normal) get
 * W_dst = 0 (they are not in the target's L).
 *
 * lam__k_pullback runs the OpenCL kernel (kernels/retarget.cl) or, on a
 * LAM_DEVICE_C context, its C twin lam__ref_pullback (ref_retarget.c), with
 * the same operation order (no contraction): they agree to rounding.
 */
#ifndef LAM_RETARGET_K_H
#define LAM_RETARGET_K_H

#include "engine/internal.h"

typedef struct lam__pullback_in {
  int32_t nv;
  const double *P;      /* #V by 3: source base */
  int32_t nf;
  const int32_t *F;     /* #F by 3 */
  const double *ns;     /* #F by 3: source unit normals (0 = dropped) */
  const double *nt;     /* #F by 3: target unit normals (0 = dropped) */
  const double *gt;     /* #F by 9: target hat gradients (rows) */
  const double *W;      /* #F by 9: source-domain field (DESIGN §5) */
} lam__pullback_in;

/* Wd: #F by 9 output (must not overlap the inputs). LAM_OK, LAM_EINVAL,
 * LAM_ECL, LAM_ENOMEM. */
int lam__k_pullback(lam_ctx *ctx, const lam__pullback_in *in, double *Wd);
void lam__ref_pullback(const lam__pullback_in *in, double *Wd, int threads);

#endif
