/*
 * smooth.cl — per-triangle kernels of the "poisson" smoother (DESIGN.md §6,
 * Yu et al. 2004): Gaussian filtering of face normals over a spatial hash of
 * the centroids, and the minimal rotation of each triangle's gradient onto
 * its filtered normal. Twins: kernels/ref_smooth.c (same order of
 * operations; kernels/smooth.h states the contracts).
 *
 * Defines expected: none (common.cl comes first). One work-item per
 * triangle; the gather loops over the 27 cells around the triangle's (the
 * one data-dependent loop, as in divergence.cl).
 */

static inline uint lam_sm_hash(int ix, int iy, int iz, uint nb) {
  uint h = ((uint)ix * 73856093u) ^ ((uint)iy * 19349663u) ^ ((uint)iz * 83492791u);
  return h & (nb - 1u);
}

__kernel void lam_sm_nfilter(__global const double *restrict c, __global const double *restrict n,
                             __global const double *restrict area,
                             __global const int *restrict comp,
                             __global const double *restrict sigma, double sigma_n,
                             double support, uint nb, __global const int *restrict off,
                             __global const int *restrict tri, double cell, double lox,
                             double loy, double loz, __global double *restrict out, int nf) {
  size_t t = get_global_id(0);
  if (t >= (size_t)nf) return;
  lam_v3 ct = lam_v3_load(c, t), nt = lam_v3_load(n, t);
  int ci = comp[t];
  double st = sigma[t];
  double r2 = (support * st) * (support * st);
  double inv2s = 1.0 / (2.0 * st * st);
  double inv2n = sigma_n > 0.0 ? 1.0 / (2.0 * sigma_n * sigma_n) : 0.0;
  int ix = (int)floor((ct.x - lox) / cell), iy = (int)floor((ct.y - loy) / cell),
      iz = (int)floor((ct.z - loz) / cell);
  double sx = 0.0, sy = 0.0, sz = 0.0;
  uint seen[27];
  int nseen = 0;
  for (int dz = -1; dz <= 1 && ci >= 0; dz++)
    for (int dy = -1; dy <= 1; dy++)
      for (int dx = -1; dx <= 1; dx++) {
        uint b = lam_sm_hash(ix + dx, iy + dy, iz + dz, nb);
        int dup = 0;
        for (int k = 0; k < nseen; k++) dup |= seen[k] == b;
        if (dup) continue;
        seen[nseen++] = b;
        int end = off[b + 1];
        for (int i = off[b]; i < end; i++) {
          int s = tri[i];
          lam_v3 d = lam_v3_sub(lam_v3_load(c, (size_t)s), ct);
          double d2 = lam_v3_dot(d, d);
          if (comp[s] != ci || !(d2 < r2)) continue;
          lam_v3 ns = lam_v3_load(n, (size_t)s);
          lam_v3 dn = lam_v3_sub(ns, nt);
          double e = d2 * inv2s + lam_v3_dot(dn, dn) * inv2n;
          double w = area[s] * exp(-e);
          sx += w * ns.x;
          sy += w * ns.y;
          sz += w * ns.z;
        }
      }
  double len = sqrt(sx * sx + sy * sy + sz * sz);
  int keep = !(len > 0.0);
  double inv = keep ? 0.0 : 1.0 / len;
  lam_v3 r = lam_v3_pick(keep, nt, lam_v3_make(sx * inv, sy * inv, sz * inv));
  lam_v3_store(r, out, t);
}

__kernel void lam_sm_rotate(__global const double *restrict n, __global const double *restrict m,
                            __global double *restrict W, int nf) {
  size_t t = get_global_id(0);
  if (t >= (size_t)nf) return;
  lam_v3 a = lam_v3_load(n, t), b = lam_v3_load(m, t);
  lam_v3 k = lam_v3_cross(a, b);
  double cs = lam_v3_dot(a, b);
  int anti = !(1.0 + cs >= 1e-12);
  double q = anti ? 0.0 : 1.0 / (1.0 + cs);
  /* half turn about u orthogonal to a: u = normalize(a x e_j), e_j the axis
   * of a's smallest component */
  double ax = fabs(a.x), ay = fabs(a.y), az = fabs(a.z);
  int jx = ax <= ay && ax <= az, jy = !jx && ay <= az;
  lam_v3 e = lam_v3_make(jx ? 1.0 : 0.0, jy ? 1.0 : 0.0, (jx || jy) ? 0.0 : 1.0);
  lam_v3 u = lam_v3_cross(a, e);
  double ul = sqrt(lam_v3_dot(u, u));
  u = lam_v3_scale(u, ul > 0.0 ? 1.0 / ul : 0.0);
  lam_m3 R;
  R.r0 = lam_v3_make(cs + q * k.x * k.x, -k.z + q * k.x * k.y, k.y + q * k.x * k.z);
  R.r1 = lam_v3_make(k.z + q * k.y * k.x, cs + q * k.y * k.y, -k.x + q * k.y * k.z);
  R.r2 = lam_v3_make(-k.y + q * k.z * k.x, k.x + q * k.z * k.y, cs + q * k.z * k.z);
  lam_m3 H;
  H.r0 = lam_v3_make(2.0 * u.x * u.x - 1.0, 2.0 * u.x * u.y, 2.0 * u.x * u.z);
  H.r1 = lam_v3_make(2.0 * u.y * u.x, 2.0 * u.y * u.y - 1.0, 2.0 * u.y * u.z);
  H.r2 = lam_v3_make(2.0 * u.z * u.x, 2.0 * u.z * u.y, 2.0 * u.z * u.z - 1.0);
  R.r0 = lam_v3_pick(anti, H.r0, R.r0);
  R.r1 = lam_v3_pick(anti, H.r1, R.r1);
  R.r2 = lam_v3_pick(anti, H.r2, R.r2);
  lam_m3 P;
  P.r0 = lam_v3_make(1.0 - a.x * a.x, -a.x * a.y, -a.x * a.z);
  P.r1 = lam_v3_make(-a.y * a.x, 1.0 - a.y * a.y, -a.y * a.z);
  P.r2 = lam_v3_make(-a.z * a.x, -a.z * a.y, 1.0 - a.z * a.z);
  lam_m3 Wt = lam_m3_mul(R, P);
  int dropped = !(lam_v3_dot(a, a) > 0.0);
  lam_v3 z = lam_v3_make(0.0, 0.0, 0.0);
  Wt.r0 = lam_v3_pick(dropped, z, Wt.r0);
  Wt.r1 = lam_v3_pick(dropped, z, Wt.r1);
  Wt.r2 = lam_v3_pick(dropped, z, Wt.r2);
  lam_m3_store(Wt, W, t);
}
