/*
 * retarget.cl — W_dst = W J+ for re-targeting on the target's own domain
 * (DESIGN.md §7). What it computes and why J+ is a Jacobian: kernels/
 * retarget.h. C twin: lam__ref_pullback in kernels/ref_retarget.c, whose
 * operation order this follows (common.cl turns contraction off), so the two
 * agree to rounding.
 *
 * Defines expected: none (common.cl comes first; uses its lam_v3 / lam_m3
 * helpers). One work-item per triangle, branch-free (selects), memory-bound
 * like the Jacobian kernel.
 */

__kernel void lam_rt_pullback(__global const double *restrict P, __global const int *restrict F,
                              __global const double *restrict ns,
                              __global const double *restrict nt,
                              __global const double *restrict gt,
                              __global const double *restrict W, __global double *restrict Wd,
                              const int nf) {
  size_t t = get_global_id(0);
  if (t >= (size_t)nf) return;
  lam_v3 p0 = lam_v3_load(P, (size_t)F[3 * t]);
  lam_v3 d1 = lam_v3_sub(lam_v3_load(P, (size_t)F[3 * t + 1]), p0);
  lam_v3 d2 = lam_v3_sub(lam_v3_load(P, (size_t)F[3 * t + 2]), p0);
  lam_v3 g1 = lam_m3_row(gt, t, 1), g2 = lam_m3_row(gt, t, 2);
  /* J+ rows: d1[r] g1 + d2[r] g2 */
  lam_m3 Jp = {lam_v3_add(lam_v3_scale(g1, d1.x), lam_v3_scale(g2, d2.x)),
               lam_v3_add(lam_v3_scale(g1, d1.y), lam_v3_scale(g2, d2.y)),
               lam_v3_add(lam_v3_scale(g1, d1.z), lam_v3_scale(g2, d2.z))};
  lam_m3 Wp = lam_m3_mul(lam_m3_load(W, t), Jp);
  lam_v3 n = lam_v3_load(nt, t), m = lam_v3_load(ns, t);
  /* I - n' n'^T */
  lam_m3 T = {{1.0 - n.x * n.x, -(n.x * n.y), -(n.x * n.z)},
              {-(n.y * n.x), 1.0 - n.y * n.y, -(n.y * n.z)},
              {-(n.z * n.x), -(n.z * n.y), 1.0 - n.z * n.z}};
  int skept = lam_v3_dot(m, m) > 0.5, tkept = lam_v3_dot(n, n) > 0.5;
  lam_v3 z = lam_v3_make(0, 0, 0);
  lam_m3 R = {lam_v3_pick(tkept, lam_v3_pick(skept, Wp.r0, T.r0), z),
              lam_v3_pick(tkept, lam_v3_pick(skept, Wp.r1, T.r1), z),
              lam_v3_pick(tkept, lam_v3_pick(skept, Wp.r2, T.r2), z)};
  lam_m3_store(R, Wd, t);
}
