/*
 * kernels.h — per-triangle and per-vertex work (internal).
 *
 * Each lam__k_* function runs its OpenCL kernel (kernels/<name>.cl) or, on a
 * LAM_DEVICE_C context, its plain-C twin lam__ref_* (kernels/ref_*.c,
 * OpenMP). Tests call both and compare. Arrays as in lamina.h: V #V by 3,
 * F #F by 3, per-triangle 3x3 matrices #F by 9 row-major.
 */
#ifndef LAM_KERNELS_H
#define LAM_KERNELS_H

#include "engine/internal.h"

/* Flags per triangle (uint8). */
#define LAM_TRI_KEPT    1u   /* area above the degeneracy threshold */
#define LAM_TRI_CLAMPED 2u   /* cotangents clamped to [0, cot_max] */

/* Output arrays of the geometry kernel; every pointer must be non-NULL. */
typedef struct lam__geom_out {
  double *area;    /* #F: A_T (0 when dropped) */
  double *normal;  /* #F by 3: unit normal (0 when dropped) */
  double *grad;    /* #F by 9: rows grad(phi_c), c = corner 0,1,2 (0 dropped) */
  double *frame;   /* #F by 9: Q = [t, n x t, n] columns (I when dropped) */
  double *cot;     /* #F by 3: w_c = cot of the angle at corner c, after the
                      clamp (0 when dropped); the element matrix has
                      L~[a][b] = -w_c/2 for the edge (a,b) opposite c */
  double *g;       /* #F by 9: rows g_{T,c} = sum_u L~_T[c][u] p_u
                      (= A_T grad(phi_c) when not clamped) */
  uint8_t *flags;  /* #F: LAM_TRI_* */
} lam__geom_out;

/* Triangle geometry (DESIGN.md §2). Dropped: 2A <= eps * longest_edge^2.
 * Clamped: any |cot| > cot_max => all three cotangents clamped to
 * [0, cot_max] (keeps the element matrix PSD). */
int lam__k_geometry(lam_ctx *ctx, int32_t nv, const double *V, int32_t nf,
                    const int32_t *F, double eps, double cot_max,
                    const lam__geom_out *out);
void lam__ref_geometry(int32_t nv, const double *V, int32_t nf,
                       const int32_t *F, double eps, double cot_max,
                       const lam__geom_out *out, int threads);

/* J_T(Y) = sum_c (y_c - y_0) grad(phi_c)^T, J #F by 9. */
int lam__k_jacobian(lam_ctx *ctx, int32_t nv, const double *Y, int32_t nf,
                    const int32_t *F, const double *grad, double *J);
void lam__ref_jacobian(int32_t nv, const double *Y, int32_t nf,
                       const int32_t *F, const double *grad, double *J,
                       int threads);

/* b_v = sum over incidence entries 3f+c of vertex v of W_f g_{f,c}.
 * vt_off #V+1, vt as in lam_topology; b #V by 3. */
int lam__k_divergence(lam_ctx *ctx, int32_t nv, int32_t nf,
                      const int32_t *vt_off, const int32_t *vt,
                      const double *g, const double *W, double *b);
void lam__ref_divergence(int32_t nv, int32_t nf, const int32_t *vt_off,
                         const int32_t *vt, const double *g, const double *W,
                         double *b, int threads);

/* The same divergence from its corner terms B[3f+c] = W_f g_{f,c} (#F by 9,
 * as lam__k_deform writes them): b_v = sum of B[e] over v's incidence
 * entries e in vt order, bitwise equal to lam__k_divergence of W. */
int lam__k_corner_sum(lam_ctx *ctx, int32_t nv, int32_t nf, const int32_t *vt_off,
                      const int32_t *vt, const double *B, double *b);
void lam__ref_corner_sum(int32_t nv, const int32_t *vt_off, const int32_t *vt,
                         const double *B, double *b, int threads);

#endif
