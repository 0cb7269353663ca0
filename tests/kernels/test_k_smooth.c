/* test_k_smooth.c — the smoother kernels (kernels/smooth.cl) against their
 * C twins (1e-12 relative) on the kernel test meshes, and on their own
 * terms: the spatial-hash gather equals a brute-force O(n^2) sum over all
 * triangles within the radius (so the hash misses none and counts none
 * twice), filtered normals are unit, and the rotated gradient W = R (I - n
 * n^T) satisfies W n = 0, m^T W = 0 and W^T W = I - n n^T (R is a rotation
 * taking n to m), also for m = n, m = -n and dropped triangles. */
#include "kfix.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "engine/smooth_priv.h"
#include "kernels/smooth.h"

typedef struct fin {
  lam__nfilter_in in;
  lam__phash ph;
  double *cen, *sig;
  int32_t *comp;
} fin;

/* filter input from a geometry: components = 0 for kept triangles (-1
 * dropped), sigma = s * (1 + 0.5 * (f % 3)) (per-triangle sigmas differ) */
static fin *fin_new(const lam_mesh *m, const kf_geom *G, double s, double sigma_n) {
  fin *x = calloc(1, sizeof *x);
  size_t nf = (size_t)m->nf;
  x->cen = malloc(sizeof(double) * 3 * nf + 1);
  x->sig = malloc(sizeof(double) * nf + 1);
  x->comp = malloc(sizeof(int32_t) * nf + 1);
  double smax = 0;
  for (size_t f = 0; f < nf; f++) {
    for (int k = 0; k < 3; k++)
      x->cen[3 * f + k] = (m->V[3 * m->F[3 * f] + k] + m->V[3 * m->F[3 * f + 1] + k] +
                           m->V[3 * m->F[3 * f + 2] + k]) /
                          3;
    x->comp[f] = (G->o.flags[f] & LAM_TRI_KEPT) ? 0 : -1;
    x->sig[f] = s * (1 + 0.5 * (double)(f % 3));
    smax = fmax(smax, x->sig[f]);
  }
  lam_ctx *ctx = kf_ctx(LAM_DEVICE_C);
  assert_int_equal(lam__phash_build(ctx, &x->ph, m->nf, x->cen, 2 * smax), LAM_OK);
  lam__nfilter_in in = {.nf = m->nf,
                        .c = x->cen,
                        .n = G->o.normal,
                        .area = G->o.area,
                        .comp = x->comp,
                        .sigma = x->sig,
                        .sigma_n = sigma_n,
                        .support = 2.0,
                        .nbuckets = x->ph.nbuckets,
                        .off = x->ph.off,
                        .tri = x->ph.ids,
                        .cell = x->ph.cell,
                        .lo = {x->ph.lo[0], x->ph.lo[1], x->ph.lo[2]}};
  x->in = in;
  return x;
}

static void fin_free(fin *x) {
  lam__phash_free(&x->ph);
  free(x->cen);
  free(x->sig);
  free(x->comp);
  free(x);
}

static double *nfilter(lam_device dev, const fin *x) {
  double *out = malloc(sizeof(double) * 3 * (size_t)x->in.nf + 1);
  for (size_t i = 0; i < 3 * (size_t)x->in.nf; i++)
    out[i] = NAN;
  lam_ctx *ctx = kf_ctx(dev);
  if (lam__k_nfilter(ctx, &x->in, out) != LAM_OK) fail_msg("nfilter: %s", lam_errmsg(ctx));
  return out;
}

/* the same sum over every triangle (no hash) */
static void brute(const fin *x, double *out) {
  const lam__nfilter_in *in = &x->in;
  for (int32_t t = 0; t < in->nf; t++) {
    const double *ct = in->c + 3 * t, *nt = in->n + 3 * t;
    double s[3] = {0, 0, 0}, st = in->sigma[t];
    for (int32_t u = 0; u < in->nf && in->comp[t] >= 0; u++) {
      if (in->comp[u] != in->comp[t]) continue;
      const double *cu = in->c + 3 * u, *nu = in->n + 3 * u;
      double d2 = 0, dn = 0;
      for (int k = 0; k < 3; k++) {
        d2 += (cu[k] - ct[k]) * (cu[k] - ct[k]);
        dn += (nu[k] - nt[k]) * (nu[k] - nt[k]);
      }
      if (!(d2 < 4 * st * st)) continue;
      double w = in->area[u] * exp(-d2 / (2 * st * st) -
                                   (in->sigma_n > 0 ? dn / (2 * in->sigma_n * in->sigma_n) : 0));
      for (int k = 0; k < 3; k++)
        s[k] += w * nu[k];
    }
    double l = sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    for (int k = 0; k < 3; k++)
      out[3 * t + k] = l > 0 ? s[k] / l : nt[k];
  }
}

static void test_nfilter(void **state) {
  (void)state;
  for (int i = 0; i < KF_NMESHES; i++) {
    const char *name;
    lam_mesh *m = kf_mesh(i, &name);
    if (!m) continue;
    size_t nf = (size_t)m->nf;
    kf_geom *G = kf_geometry(LAM_DEVICE_C, m, KF_EPS, KF_COT_MAX);
    double h = lam_mesh_mean_edge(m);
    for (int bil = 0; bil < 2; bil++) {
      fin *x = fin_new(m, G, 1.5 * h, bil ? 0.3 : 0.0);
      double *a = nfilter(LAM_DEVICE_CL, x), *b = nfilter(LAM_DEVICE_C, x);
      double *r = malloc(sizeof(double) * 3 * nf + 1);
      double rel = fx_maxrel(a, b, 3 * nf), rb = 0;
      if (nf <= 20000) { /* O(n^2) */
        brute(x, r);
        rb = fx_maxabs(b, r, 3 * nf);
      }
      printf("  %-18s %7d faces %s CL vs C %.3g, hash vs brute force %.3g\n", name, m->nf,
             bil ? "bilateral" : "gaussian ", rel, rb);
      assert_true(rel <= 1e-12);
      assert_true(rb <= 1e-12);
      for (size_t f = 0; f < nf; f++) {
        double l =
            sqrt(a[3 * f] * a[3 * f] + a[3 * f + 1] * a[3 * f + 1] + a[3 * f + 2] * a[3 * f + 2]);
        if (G->o.flags[f] & LAM_TRI_KEPT) assert_true(fabs(l - 1) < 1e-12);
      }
      free(a);
      free(b);
      free(r);
      fin_free(x);
    }
    kf_geom_free(G);
    lam_mesh_free(m);
  }
}

static void unit(double *v) {
  double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  for (int k = 0; k < 3; k++)
    v[k] /= l;
}

static void test_rotate(void **state) {
  (void)state;
  int32_t nf = 4000;
  double *n = kf_rand_array(3 * (size_t)nf, 11), *m = kf_rand_array(3 * (size_t)nf, 12);
  for (int32_t f = 0; f < nf; f++) {
    unit(n + 3 * f);
    unit(m + 3 * f);
    int c = f % 10;
    for (int k = 0; k < 3; k++) {
      if (c == 1) m[3 * f + k] = n[3 * f + k];            /* no rotation */
      if (c == 2) m[3 * f + k] = -n[3 * f + k];           /* half turn */
      if (c == 3) m[3 * f + k] = n[3 * f + k] + 1e-9 * k; /* nearly none */
      if (c == 4) n[3 * f + k] = 0;                       /* dropped */
    }
    if (c == 3) unit(m + 3 * f);
    if (c == 5) { /* axis-aligned half turn (a zero component) */
      n[3 * f] = 1, n[3 * f + 1] = n[3 * f + 2] = 0;
      m[3 * f] = -1, m[3 * f + 1] = m[3 * f + 2] = 0;
    }
  }
  double *W[2];
  for (int d = 0; d < 2; d++) {
    W[d] = malloc(sizeof(double) * 9 * (size_t)nf);
    lam_ctx *ctx = kf_ctx(d ? LAM_DEVICE_C : LAM_DEVICE_CL);
    assert_int_equal(lam__k_rotate(ctx, nf, n, m, W[d]), LAM_OK);
  }
  double rel = fx_maxrel(W[0], W[1], 9 * (size_t)nf), worst = 0;
  for (int32_t f = 0; f < nf; f++) {
    const double *w = W[0] + 9 * f, *a = n + 3 * f, *b = m + 3 * f;
    if (f % 10 == 4) {
      for (int k = 0; k < 9; k++)
        assert_true(w[k] == 0);
      continue;
    }
    /* Rodrigues' 1 / (1 + c) amplifies rounding near a half turn (until
     * the half-turn branch takes over at 1 + c < 1e-12) */
    double cs = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    double tol = 1e-15 / fmax(1 + cs, 1e-3);
    if (1 + cs < 1e-12) tol = 1e-15;
    for (int r = 0; r < 3; r++) {
      double wn = w[3 * r] * a[0] + w[3 * r + 1] * a[1] + w[3 * r + 2] * a[2];
      double mw = b[0] * w[r] + b[1] * w[3 + r] + b[2] * w[6 + r];
      worst = fmax(worst, fmax(fabs(wn), fabs(mw)) / tol);
      for (int c = 0; c < 3; c++) {
        double wtw = w[r] * w[c] + w[3 + r] * w[3 + c] + w[6 + r] * w[6 + c];
        worst = fmax(worst, fabs(wtw - ((r == c) - a[r] * a[c])) / tol);
      }
    }
  }
  printf("  rotate: CL vs C %.3g, worst |W n|, |m^T W|, |W^T W - P| %.3g x 1e-15 / (1 + c)\n", rel,
         worst);
  assert_true(rel <= 1e-12);
  assert_true(worst < 1000); /* 1e-12 / (1 + c) */
  free(W[0]);
  free(W[1]);
  free(n);
  free(m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_nfilter),
      cmocka_unit_test(test_rotate),
  };
  return cmocka_run_group_tests(tests, NULL, kf_ctx_teardown);
}
