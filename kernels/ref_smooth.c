/*
 * ref_smooth.c — plain-C twins of the smoother kernels (kernels/smooth.cl,
 * contracts in kernels/smooth.h), in the same order of operations.
 */
#include "smooth.h"

#include <math.h>

static void nfilter_one(const lam__nfilter_in *in, double *out, size_t t) {
  const double *ct = in->c + 3 * t, *nt = in->n + 3 * t;
  int32_t ci = in->comp[t];
  double st = in->sigma[t];
  double r2 = (in->support * st) * (in->support * st);
  double inv2s = 1.0 / (2.0 * st * st);
  double inv2n = in->sigma_n > 0.0 ? 1.0 / (2.0 * in->sigma_n * in->sigma_n) : 0.0;
  int32_t ix = (int32_t)floor((ct[0] - in->lo[0]) / in->cell),
          iy = (int32_t)floor((ct[1] - in->lo[1]) / in->cell),
          iz = (int32_t)floor((ct[2] - in->lo[2]) / in->cell);
  double sx = 0.0, sy = 0.0, sz = 0.0;
  uint32_t seen[27];
  int nseen = 0;
  for (int dz = -1; dz <= 1 && ci >= 0; dz++)
    for (int dy = -1; dy <= 1; dy++)
      for (int dx = -1; dx <= 1; dx++) {
        uint32_t b = lam__cell_hash(ix + dx, iy + dy, iz + dz, in->nbuckets);
        int dup = 0;
        for (int k = 0; k < nseen; k++)
          dup |= seen[k] == b;
        if (dup) continue;
        seen[nseen++] = b;
        int32_t end = in->off[b + 1];
        for (int32_t i = in->off[b]; i < end; i++) {
          int32_t s = in->tri[i];
          const double *cs = in->c + 3 * (size_t)s, *ns = in->n + 3 * (size_t)s;
          double d[3] = {cs[0] - ct[0], cs[1] - ct[1], cs[2] - ct[2]};
          double d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
          if (in->comp[s] != ci || !(d2 < r2)) continue;
          double dn[3] = {ns[0] - nt[0], ns[1] - nt[1], ns[2] - nt[2]};
          double e = d2 * inv2s + (dn[0] * dn[0] + dn[1] * dn[1] + dn[2] * dn[2]) * inv2n;
          double w = in->area[s] * exp(-e);
          sx += w * ns[0];
          sy += w * ns[1];
          sz += w * ns[2];
        }
      }
  double len = sqrt(sx * sx + sy * sy + sz * sz);
  int keep = !(len > 0.0);
  double inv = keep ? 0.0 : 1.0 / len;
  out[3 * t] = keep ? nt[0] : sx * inv;
  out[3 * t + 1] = keep ? nt[1] : sy * inv;
  out[3 * t + 2] = keep ? nt[2] : sz * inv;
}

void lam__ref_nfilter(const lam__nfilter_in *in, double *out, int threads) {
  int64_t nf = in->nf;
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads > 0 ? threads : 1)
  for (int64_t t = 0; t < nf; t++)
    nfilter_one(in, out, (size_t)t);
}

static void rotate_one(const double *n, const double *m, double *W, size_t t) {
  const double *a = n + 3 * t, *b = m + 3 * t;
  double k[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
  double cs = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  int anti = !(1.0 + cs >= 1e-12);
  double q = anti ? 0.0 : 1.0 / (1.0 + cs);
  double ax = fabs(a[0]), ay = fabs(a[1]), az = fabs(a[2]);
  int jx = ax <= ay && ax <= az, jy = !jx && ay <= az;
  double e[3] = {jx ? 1.0 : 0.0, jy ? 1.0 : 0.0, (jx || jy) ? 0.0 : 1.0};
  double u[3] = {a[1] * e[2] - a[2] * e[1], a[2] * e[0] - a[0] * e[2], a[0] * e[1] - a[1] * e[0]};
  double ul = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
  double us = ul > 0.0 ? 1.0 / ul : 0.0;
  u[0] = u[0] * us;
  u[1] = u[1] * us;
  u[2] = u[2] * us;
  double R[9] = {cs + q * k[0] * k[0],    -k[2] + q * k[0] * k[1], k[1] + q * k[0] * k[2],
                 k[2] + q * k[1] * k[0],  cs + q * k[1] * k[1],    -k[0] + q * k[1] * k[2],
                 -k[1] + q * k[2] * k[0], k[0] + q * k[2] * k[1],  cs + q * k[2] * k[2]};
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) {
      double h = 2.0 * u[r] * u[c] - (r == c ? 1.0 : 0.0);
      if (anti) R[3 * r + c] = h;
    }
  double P[9];
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++)
      P[3 * r + c] = (r == c ? 1.0 : 0.0) - a[r] * a[c];
  int dropped = !(a[0] * a[0] + a[1] * a[1] + a[2] * a[2] > 0.0);
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) {
      double w = R[3 * r] * P[c] + R[3 * r + 1] * P[3 + c] + R[3 * r + 2] * P[6 + c];
      W[9 * t + 3 * r + c] = dropped ? 0.0 : w;
    }
}

void lam__ref_rotate(int32_t nf, const double *n, const double *m, double *W, int threads) {
#pragma omp parallel for schedule(static) num_threads(threads > 0 ? threads : 1)
  for (int64_t t = 0; t < nf; t++)
    rotate_one(n, m, W, (size_t)t);
}
