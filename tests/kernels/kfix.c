/* kfix.c — see kfix.h. */
#include "kfix.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static double *kf_nan(size_t n) {
  double *p = malloc(sizeof(double) * (n ? n : 1));
  assert_non_null(p);
  for (size_t i = 0; i < n; i++)
    p[i] = NAN;
  return p;
}

kf_geom *kf_geom_new(int32_t nf) {
  kf_geom *g = calloc(1, sizeof *g);
  assert_non_null(g);
  size_t n = (size_t)nf;
  g->nf = nf;
  g->o.area = kf_nan(n);
  g->o.normal = kf_nan(3 * n);
  g->o.grad = kf_nan(9 * n);
  g->o.frame = kf_nan(9 * n);
  g->o.cot = kf_nan(3 * n);
  g->o.g = kf_nan(9 * n);
  g->o.flags = malloc(n ? n : 1);
  assert_non_null(g->o.flags);
  memset(g->o.flags, 0xff, n);
  return g;
}

void kf_geom_free(kf_geom *g) {
  if (!g) return;
  free(g->o.area);
  free(g->o.normal);
  free(g->o.grad);
  free(g->o.frame);
  free(g->o.cot);
  free(g->o.g);
  free(g->o.flags);
  free(g);
}

static lam_ctx *kf_ctxs[2];

lam_ctx *kf_ctx(lam_device dev) {
  int i = dev == LAM_DEVICE_CL ? 0 : 1;
  if (!kf_ctxs[i]) kf_ctxs[i] = fx_ctx(dev);
  return kf_ctxs[i];
}

int kf_ctx_teardown(void **state) {
  (void)state;
  for (int i = 0; i < 2; i++) {
    lam_ctx_free(kf_ctxs[i]);
    kf_ctxs[i] = NULL;
  }
  return 0;
}

kf_geom *kf_geometry(lam_device dev, const lam_mesh *m, double eps, double cot_max) {
  lam_ctx *ctx = kf_ctx(dev);
  kf_geom *g = kf_geom_new(m->nf);
  int st = lam__k_geometry(ctx, m->nv, m->V, m->nf, m->F, eps, cot_max, &g->o);
  if (st != LAM_OK) fail_msg("geometry on device %d: %s", (int)dev, lam_errmsg(ctx));
  return g;
}

void kf_incidence(const lam_mesh *m, int32_t **vt_off, int32_t **vt) {
  int32_t *off = calloc((size_t)m->nv + 1, sizeof *off);
  int32_t *e = malloc(sizeof *e * (3 * (size_t)m->nf + 1));
  int32_t *fill = calloc((size_t)m->nv + 1, sizeof *fill);
  assert_true(off && e && fill);
  for (size_t i = 0; i < 3 * (size_t)m->nf; i++)
    off[m->F[i] + 1]++;
  for (int32_t v = 0; v < m->nv; v++)
    off[v + 1] += off[v];
  /* faces in increasing order, so each list is increasing in f */
  for (size_t i = 0; i < 3 * (size_t)m->nf; i++) {
    int32_t v = m->F[i];
    e[off[v] + fill[v]++] = (int32_t)i;
  }
  free(fill);
  *vt_off = off;
  *vt = e;
}

double kf_rand(uint64_t *s) {
  *s = *s * 6364136223846793005ull + 1442695040888963407ull;
  return (double)(*s >> 11) * (2.0 / 9007199254740992.0) - 1.0;
}

double *kf_rand_array(size_t n, uint64_t seed) {
  double *p = malloc(sizeof(double) * (n ? n : 1));
  assert_non_null(p);
  for (size_t i = 0; i < n; i++)
    p[i] = kf_rand(&seed);
  return p;
}

lam_mesh *kf_translated(const lam_mesh *m, double dx, double dy, double dz) {
  lam_mesh *t = fx_from_arrays(m->nv, m->V, m->nf, m->F);
  for (int32_t i = 0; i < m->nv; i++) {
    t->V[3 * (size_t)i] += dx;
    t->V[3 * (size_t)i + 1] += dy;
    t->V[3 * (size_t)i + 2] += dz;
  }
  return t;
}

double kf_geom_maxrel(const kf_geom *a, const kf_geom *b) {
  size_t n = (size_t)a->nf;
  assert_int_equal(a->nf, b->nf);
  double r = 0, x;
#define KF_CMP(field, k)                                                                           \
  x = fx_maxrel(a->o.field, b->o.field, (k)*n);                                                    \
  if (!(x <= r)) r = x;
  KF_CMP(area, 1)
  KF_CMP(normal, 3) KF_CMP(grad, 9) KF_CMP(frame, 9) KF_CMP(cot, 3) KF_CMP(g, 9)
#undef KF_CMP
      if (n && memcmp(a->o.flags, b->o.flags, n) != 0) r = 1;
  return r;
}

double kf_rowsum_rel(const double *M, int32_t nf) {
  double worst = 0, scale = 1;
  for (size_t i = 0; i < 9 * (size_t)nf; i++)
    if (fabs(M[i]) > scale) scale = fabs(M[i]);
  for (size_t f = 0; f < (size_t)nf; f++)
    for (int k = 0; k < 3; k++) {
      double s = fabs(M[9 * f + k] + M[9 * f + 3 + k] + M[9 * f + 6 + k]);
      if (!(s <= worst)) worst = s;
    }
  return worst / scale;
}

lam_mesh *kf_mesh(int which, const char **name) {
  lam_mesh *m = NULL, *b = NULL;
  const char *nm = "?";
  switch (which) {
  case 0:
    nm = "sphere";
    assert_int_equal(lam_mesh_sphere(NULL, &m, 3, 1.0), LAM_OK);
    break;
  case 1:
    nm = "bumpy grid";
    assert_int_equal(lam_mesh_grid(NULL, &m, 40, 0.3), LAM_OK);
    break;
  case 2:
    nm = "slivers";
    m = fx_slivers();
    break;
  case 3:
    nm = "far bumpy sphere";
    assert_int_equal(lam_mesh_bumpy_sphere(NULL, &b, 3, 0.2), LAM_OK);
    m = kf_translated(b, KF_FAR_X, KF_FAR_Y, KF_FAR_Z);
    lam_mesh_free(b);
    break;
  case 4:
    nm = "two tetrahedra";
    m = fx_two_comp();
    break;
  case 5:
    nm = "cone";
    m = fx_cone();
    break;
  case 6:
    nm = "fandisk.off";
    m = fx_cgal(nm);
    break;
  case 7:
    nm = "bunny00.off";
    m = fx_cgal(nm);
    break;
  default:
    fail_msg("no test mesh %d", which);
  }
  if (name) *name = nm;
  return m;
}
