/*
 * retarget.cl — W_dst = W J+ for re-targeting on the target's own domain
 * (DESIGN.md §7). What it computes and why J+ is a Jacobian: kernels/
 * retarget.h. C twin: lam__ref_pullback in kernels/ref_retarget.c, whose
 * operation order this follows (common.cl turns contraction off), so the two
 * agree to rounding.
 *
 * Defines expected: none (common.cl comes first; uses its lam_v3 / lam_m3
 * helpers). One work-item per triangle, global size rounded up to 256.
 * The choice between W J+, I - n'n'^T and 0 is a blend with 0/1 weights, not
 * a select: measured on 1.3 M triangles (PoCL 3.1), selects of whole
 * matrices ran 3x slower than the C twin, 8-triangle chunks per work-item
 * (as in levels.cl) 2x slower; the blend runs at the twin's speed.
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
  double sk = lam_v3_dot(m, m) > 0.5 ? 1.0 : 0.0, tk = lam_v3_dot(n, n) > 0.5 ? 1.0 : 0.0;
  double a = tk * sk, c = tk - a; /* weights of W J+ and of I - n'n'^T */
  lam_m3 R = {{a * Wp.r0.x + c * (1.0 - n.x * n.x), a * Wp.r0.y - c * (n.x * n.y),
               a * Wp.r0.z - c * (n.x * n.z)},
              {a * Wp.r1.x - c * (n.y * n.x), a * Wp.r1.y + c * (1.0 - n.y * n.y),
               a * Wp.r1.z - c * (n.y * n.z)},
              {a * Wp.r2.x - c * (n.z * n.x), a * Wp.r2.y - c * (n.z * n.y),
               a * Wp.r2.z + c * (1.0 - n.z * n.z)}};
  lam_m3_store(R, Wd, t);
}
