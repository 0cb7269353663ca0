/*
 * divergence.cl — divergence of a per-triangle matrix field through the
 * element matrices of L (DESIGN.md §2): b_v = sum over the incidence entries
 * 3f+c of vertex v of W_f g_{f,c}. Twin: lam__ref_divergence in
 * kernels/ref_geometry.c (same order: entries in vt order, each row dot
 * left to right, then added), so the two agree to rounding.
 *
 * Defines expected: none (common.cl comes first). One work-item per vertex;
 * a gather over the vertex's incidence list: deterministic, no atomics. The
 * loop length is the vertex's valence, the one data-dependent loop allowed.
 */

__kernel void lam_divergence(__global const int *restrict vt_off, __global const int *restrict vt,
                             __global const double *restrict g, __global const double *restrict W,
                             __global double *restrict b) {
  size_t v = get_global_id(0);
  double sx = 0.0, sy = 0.0, sz = 0.0;
  int end = vt_off[v + 1];
  for (int i = vt_off[v]; i < end; i++) {
    uint e = (uint)vt[i], f = e / 3u;
    lam_v3 gc = lam_v3_load(g, e); /* row c of g_f: 3-vector number 3f+c */
    sx += lam_v3_dot(lam_m3_row(W, f, 0), gc);
    sy += lam_v3_dot(lam_m3_row(W, f, 1), gc);
    sz += lam_v3_dot(lam_m3_row(W, f, 2), gc);
  }
  lam_v3_store(lam_v3_make(sx, sy, sz), b, v);
}

/* The same sum from the corner terms B[e] = W_f g_{f,c} (3-vectors, e =
 * 3f+c; levels.cl's lam_lv_deform_div), added in the same order.
 * pf = the number of incidence entries when B is larger than the caches,
 * else 0: then each work-item prefetches the first LAM_CS_ROWS rows of
 * vertex v + LAM_CS_AHEAD, whose rows lie anywhere in B (1.3 M triangles,
 * 1 thread: 10.9 -> 9.1 ns a triangle; in cache it costs 0.7). */
#define LAM_CS_AHEAD 96
#define LAM_CS_ROWS 6
__kernel void lam_corner_sum(__global const int *restrict vt_off, __global const int *restrict vt,
                             __global const double *restrict B, const int pf,
                             __global double *restrict b) {
  size_t v = get_global_id(0);
  double sx = 0.0, sy = 0.0, sz = 0.0;
  int end = vt_off[v + 1];
  if (pf >= LAM_CS_ROWS && v + LAM_CS_AHEAD < get_global_size(0)) {
    int pa = min(vt_off[v + LAM_CS_AHEAD], pf - LAM_CS_ROWS);
    for (int k = 0; k < LAM_CS_ROWS; k++) __builtin_prefetch(B + 3 * (size_t)vt[pa + k]);
  }
  for (int i = vt_off[v]; i < end; i++) {
    lam_v3 t = lam_v3_load(B, (uint)vt[i]);
    sx += t.x;
    sy += t.y;
    sz += t.z;
  }
  lam_v3_store(lam_v3_make(sx, sy, sz), b, v);
}
