/*
 * geometry.cl — per-triangle geometry of the domain and Jacobians of vertex
 * fields (DESIGN.md §2). Twins: lam__ref_geometry, lam__ref_jacobian in
 * kernels/ref_geometry.c, whose operation order these kernels follow so the
 * two agree to rounding. Contract of every output: kernels/kernels.h.
 *
 * Defines expected: none (common.cl comes first). One work-item per
 * triangle; branch-free (selects, fmin/fmax, no early return), fixed trip
 * counts (on vectorization with PoCL 3.1 see common.cl).
 *
 * Per triangle (p0, p1, p2), e_c = p_{c+2} - p_{c+1} the edge opposite c:
 *   N = e1 x e2, 2A = |N|, kept iff 2A > eps * (longest edge)^2, n = N / 2A,
 *   grad(phi_c) = n x e_c / 2A, w_c = -(e_{c+2} . e_{c+1}) / 2A (cot at c),
 *   clamped to [0, cot_max] on all three if any |w_c| > cot_max,
 *   g_c = (w_{c+1} e_{c+1} - w_{c+2} e_{c+2}) / 2, Q = [t, n x t, n],
 *   t = e2 / |e2|. Only edge vectors enter: far-from-origin meshes lose
 *   nothing.
 */

__kernel void lam_geometry(__global const double *restrict V, __global const int *restrict F,
                           const double eps, const double cot_max, __global double *restrict area,
                           __global double *restrict normal, __global double *restrict grad,
                           __global double *restrict frame, __global double *restrict cot,
                           __global double *restrict g, __global uchar *restrict flags) {
  size_t t = get_global_id(0);
  lam_v3 p0 = lam_v3_load(V, (size_t)F[3 * t]);
  lam_v3 p1 = lam_v3_load(V, (size_t)F[3 * t + 1]);
  lam_v3 p2 = lam_v3_load(V, (size_t)F[3 * t + 2]);
  lam_v3 e0 = lam_v3_sub(p2, p1), e1 = lam_v3_sub(p0, p2), e2 = lam_v3_sub(p1, p0);

  lam_v3 N = lam_v3_cross(e1, e2);
  double twoA = sqrt(lam_v3_dot(N, N));
  double l0 = lam_v3_dot(e0, e0), l1 = lam_v3_dot(e1, e1), l2 = lam_v3_dot(e2, e2);
  double lmax = fmax(l0, fmax(l1, l2));
  /* NaN/Inf areas compare false: dropped. The ternaries pick between values
   * already computed: selects, not branches. */
  int kept = twoA > eps * lmax;
  double inv2A = kept ? 1.0 / twoA : 0.0;

  lam_v3 n = lam_v3_scale(N, inv2A);
  area[t] = kept ? 0.5 * twoA : 0.0;
  lam_v3_store(n, normal, t);
  lam_v3_store(lam_v3_scale(lam_v3_cross(n, e0), inv2A), grad, 3 * t);
  lam_v3_store(lam_v3_scale(lam_v3_cross(n, e1), inv2A), grad, 3 * t + 1);
  lam_v3_store(lam_v3_scale(lam_v3_cross(n, e2), inv2A), grad, 3 * t + 2);

  /* cot at corner c from the edges leaving it (-e_{c+2}, e_{c+1}) */
  double w0 = -lam_v3_dot(e2, e1) * inv2A;
  double w1 = -lam_v3_dot(e0, e2) * inv2A;
  double w2 = -lam_v3_dot(e1, e0) * inv2A;
  int big = (fabs(w0) > cot_max) | (fabs(w1) > cot_max) | (fabs(w2) > cot_max);
  /* [0, C], not [-C, C]: keeps the element matrix PSD (DESIGN.md §2) */
  w0 = big ? fmin(fmax(w0, 0.0), cot_max) : w0;
  w1 = big ? fmin(fmax(w1, 0.0), cot_max) : w1;
  w2 = big ? fmin(fmax(w2, 0.0), cot_max) : w2;
  lam_v3_store(lam_v3_make(w0, w1, w2), cot, t);
  flags[t] = (uchar)(kept ? (1 | (big ? 2 : 0)) : 0);

  /* g_c = sum_u L~[c][u] p_u from the (clamped) element matrix */
  lam_v3_store(lam_v3_scale(lam_v3_sub(lam_v3_scale(e1, w1), lam_v3_scale(e2, w2)), 0.5), g, 3 * t);
  lam_v3_store(lam_v3_scale(lam_v3_sub(lam_v3_scale(e2, w2), lam_v3_scale(e0, w0)), 0.5), g,
               3 * t + 1);
  lam_v3_store(lam_v3_scale(lam_v3_sub(lam_v3_scale(e0, w0), lam_v3_scale(e1, w1)), 0.5), g,
               3 * t + 2);

  /* Q = [t, n x t, n] as columns, row-major; identity when dropped */
  double invl = kept ? 1.0 / sqrt(l2) : 0.0;
  lam_v3 tv = lam_v3_scale(e2, invl);
  lam_v3 b = lam_v3_cross(n, tv);
  lam_v3_store(lam_v3_pick(kept, lam_v3_make(tv.x, b.x, n.x), lam_v3_make(1, 0, 0)), frame, 3 * t);
  lam_v3_store(lam_v3_pick(kept, lam_v3_make(tv.y, b.y, n.y), lam_v3_make(0, 1, 0)), frame,
               3 * t + 1);
  lam_v3_store(lam_v3_pick(kept, lam_v3_make(tv.z, b.z, n.z), lam_v3_make(0, 0, 1)), frame,
               3 * t + 2);
}

/* J_T(Y) = (y1 - y0) grad(phi_1)^T + (y2 - y0) grad(phi_2)^T: relative to
 * y0, the grad(phi_0) term drops out (the gradients sum to 0). Dropped
 * triangles have zero gradients, hence J = 0. */
__kernel void lam_jacobian(__global const double *restrict Y, __global const int *restrict F,
                           __global const double *restrict grad, __global double *restrict J) {
  size_t t = get_global_id(0);
  lam_v3 y0 = lam_v3_load(Y, (size_t)F[3 * t]);
  lam_v3 d1 = lam_v3_sub(lam_v3_load(Y, (size_t)F[3 * t + 1]), y0);
  lam_v3 d2 = lam_v3_sub(lam_v3_load(Y, (size_t)F[3 * t + 2]), y0);
  lam_v3 g1 = lam_m3_row(grad, t, 1), g2 = lam_m3_row(grad, t, 2);
  lam_v3_store(lam_v3_add(lam_v3_scale(g1, d1.x), lam_v3_scale(g2, d2.x)), J, 3 * t);
  lam_v3_store(lam_v3_add(lam_v3_scale(g1, d1.y), lam_v3_scale(g2, d2.y)), J, 3 * t + 1);
  lam_v3_store(lam_v3_add(lam_v3_scale(g1, d1.z), lam_v3_scale(g2, d2.z)), J, 3 * t + 2);
}
