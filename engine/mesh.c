/* mesh.c — mesh containers, measures, and generated meshes for tests,
 * benchmarks and the embedded demo. */
#include "internal.h"

#include <math.h>

int lam_mesh_new(lam_ctx *ctx, lam_mesh **out, int32_t nv, int32_t nf) {
  *out = NULL;
  if (nv < 0 || nf < 0)
    return LAM_ERROR(ctx, LAM_EINVAL, "negative mesh size (%d vertices, %d faces)", nv, nf);
  lam_mesh *m = lam__calloc(ctx, 1, sizeof *m, "mesh");
  if (!m) return LAM_ENOMEM;
  m->nv = nv;
  m->nf = nf;
  m->V = lam__alloc(ctx, (size_t)nv * 3, sizeof(double), "vertices");
  m->F = m->V ? lam__alloc(ctx, (size_t)nf * 3, sizeof(int32_t), "faces") : NULL;
  if (!m->V || !m->F) {
    lam_mesh_free(m);
    return LAM_ENOMEM;
  }
  *out = m;
  return LAM_OK;
}

void lam_mesh_free(lam_mesh *m) {
  if (!m) return;
  free(m->V);
  free(m->F);
  free(m);
}

int lam_mesh_copy(lam_ctx *ctx, lam_mesh **out, const lam_mesh *m) {
  int st = lam_mesh_new(ctx, out, m->nv, m->nf);
  if (st) return st;
  memcpy((*out)->V, m->V, sizeof(double) * 3 * (size_t)m->nv);
  memcpy((*out)->F, m->F, sizeof(int32_t) * 3 * (size_t)m->nf);
  return LAM_OK;
}

double lam_mesh_bbox(const lam_mesh *m, double lo[3], double hi[3]) {
  for (int c = 0; c < 3; c++) { lo[c] = INFINITY; hi[c] = -INFINITY; }
  for (int32_t i = 0; i < m->nv; i++)
    for (int c = 0; c < 3; c++) {
      double x = m->V[3 * (size_t)i + c];
      if (x < lo[c]) lo[c] = x;
      if (x > hi[c]) hi[c] = x;
    }
  if (m->nv == 0) {
    for (int c = 0; c < 3; c++) lo[c] = hi[c] = 0;
    return 0;
  }
  /* hypot: the squares underflow for coordinates ~1e-160 and below */
  return hypot(hypot(hi[0] - lo[0], hi[1] - lo[1]), hi[2] - lo[2]);
}

double lam_mesh_mean_edge(const lam_mesh *m) {
  double sum = 0;
  for (int32_t f = 0; f < m->nf; f++)
    for (int c = 0; c < 3; c++) {
      const double *a = m->V + 3 * (size_t)m->F[3 * (size_t)f + c];
      const double *b = m->V + 3 * (size_t)m->F[3 * (size_t)f + (c + 1) % 3];
      sum += sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
                  (a[2] - b[2]) * (a[2] - b[2]));
    }
  return m->nf ? sum / (3.0 * m->nf) : 0;
}

/* ---- subdivision: shared midpoints found through a per-vertex edge list -- */

typedef struct { int32_t other, mid, next; } lam__half;

int lam_mesh_subdivide(lam_ctx *ctx, lam_mesh **out, const lam_mesh *m) {
  *out = NULL;
  if ((int64_t)m->nv + 3 * (int64_t)m->nf > INT32_MAX || 4 * (int64_t)m->nf > INT32_MAX)
    return LAM_ERROR(ctx, LAM_EINVAL, "subdivided mesh would exceed 2^31 elements");
  int st = LAM_OK;
  int32_t *head = lam__alloc(ctx, (size_t)m->nv, sizeof *head, "edge heads");
  lam__half *h = lam__alloc(ctx, 3 * (size_t)m->nf, sizeof *h, "edge list");
  int32_t *mid = lam__alloc(ctx, 3 * (size_t)m->nf, sizeof *mid, "midpoints");
  lam_mesh *r = NULL;
  if (!head || !h || !mid) { st = LAM_ENOMEM; goto cleanup; }
  for (int32_t i = 0; i < m->nv; i++) head[i] = -1;
  int32_t nh = 0, nv = m->nv;
  for (int32_t f = 0; f < m->nf; f++)
    for (int c = 0; c < 3; c++) {
      int32_t a = m->F[3 * f + c], b = m->F[3 * f + (c + 1) % 3];
      int32_t lo = a < b ? a : b, hi = a < b ? b : a, k = head[lo];
      while (k >= 0 && h[k].other != hi) k = h[k].next;
      if (k < 0) {
        h[nh] = (lam__half){hi, nv++, head[lo]};
        head[lo] = nh;
        k = nh++;
      }
      mid[3 * f + c] = h[k].mid;
    }
  if ((st = lam_mesh_new(ctx, &r, nv, 4 * m->nf))) goto cleanup;
  memcpy(r->V, m->V, sizeof(double) * 3 * (size_t)m->nv);
  for (int32_t f = 0; f < m->nf; f++) {
    const int32_t *t = m->F + 3 * f, *md = mid + 3 * f;
    for (int c = 0; c < 3; c++) {
      const double *a = m->V + 3 * (size_t)t[c], *b = m->V + 3 * (size_t)t[(c + 1) % 3];
      for (int k = 0; k < 3; k++) r->V[3 * (size_t)md[c] + k] = 0.5 * (a[k] + b[k]);
    }
    int32_t *o = r->F + 12 * (size_t)f;
    int32_t q[12] = {t[0], md[0], md[2], md[0], t[1], md[1],
                     md[2], md[1], t[2], md[0], md[1], md[2]};
    memcpy(o, q, sizeof q);
  }
  *out = r;
  r = NULL;
cleanup:
  free(head);
  free(h);
  free(mid);
  lam_mesh_free(r);
  return st;
}

int lam_mesh_concat(lam_ctx *ctx, lam_mesh **out, const lam_mesh *a, const lam_mesh *b) {
  if ((int64_t)a->nv + b->nv > INT32_MAX || (int64_t)a->nf + b->nf > INT32_MAX)
    return LAM_ERROR(ctx, LAM_EINVAL, "concatenated mesh would exceed 2^31 elements");
  int st = lam_mesh_new(ctx, out, a->nv + b->nv, a->nf + b->nf);
  if (st) return st;
  lam_mesh *r = *out;
  memcpy(r->V, a->V, sizeof(double) * 3 * (size_t)a->nv);
  memcpy(r->V + 3 * (size_t)a->nv, b->V, sizeof(double) * 3 * (size_t)b->nv);
  memcpy(r->F, a->F, sizeof(int32_t) * 3 * (size_t)a->nf);
  for (size_t i = 0; i < 3 * (size_t)b->nf; i++) r->F[3 * (size_t)a->nf + i] = b->F[i] + a->nv;
  return LAM_OK;
}

/* ---- generated shapes ---------------------------------------------------- */

int lam_mesh_sphere(lam_ctx *ctx, lam_mesh **out, int level, double r) {
  *out = NULL;
  if (level < 0 || level > 10)
    return LAM_ERROR(ctx, LAM_EINVAL, "sphere level %d outside [0,10]", level);
  const double p = (1 + sqrt(5.0)) / 2;
  static const int32_t ico[60] = {0, 11, 5, 0, 5, 1, 0, 1, 7, 0, 7, 10, 0, 10, 11,
                                  1, 5, 9, 5, 11, 4, 11, 10, 2, 10, 7, 6, 7, 1, 8,
                                  3, 9, 4, 3, 4, 2, 3, 2, 6, 3, 6, 8, 3, 8, 9,
                                  4, 9, 5, 2, 4, 11, 6, 2, 10, 8, 6, 7, 9, 8, 1};
  const double iv[36] = {-1, p, 0, 1, p, 0, -1, -p, 0, 1, -p, 0, 0, -1, p, 0, 1, p,
                         0, -1, -p, 0, 1, -p, p, 0, -1, p, 0, 1, -p, 0, -1, -p, 0, 1};
  lam_mesh *m;
  int st = lam_mesh_new(ctx, &m, 12, 20);
  if (st) return st;
  memcpy(m->V, iv, sizeof iv);
  memcpy(m->F, ico, sizeof ico);
  for (int l = 0; l < level; l++) {
    lam_mesh *s;
    st = lam_mesh_subdivide(ctx, &s, m);
    lam_mesh_free(m);
    if (st) return st;
    m = s;
  }
  for (int32_t i = 0; i < m->nv; i++) {
    double *v = m->V + 3 * (size_t)i;
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int k = 0; k < 3; k++) v[k] *= r / n;
  }
  *out = m;
  return LAM_OK;
}

/* Smooth bumps on the unit sphere: a sum of Gaussians around fixed,
 * irregularly spread directions (deterministic). */
static double lam__bumps(const double d[3]) {
  static const double c[8][3] = {{0.0, 0.0, 1.0},   {0.94, 0.0, -0.33}, {-0.47, 0.82, -0.33},
                                 {-0.47, -0.82, -0.33}, {0.58, 0.58, 0.58}, {-0.58, 0.58, 0.58},
                                 {0.58, -0.58, 0.58}, {0.0, -0.6, 0.8}};
  double s = 0;
  for (int k = 0; k < 8; k++) {
    double n = sqrt(c[k][0] * c[k][0] + c[k][1] * c[k][1] + c[k][2] * c[k][2]);
    double dot = (d[0] * c[k][0] + d[1] * c[k][1] + d[2] * c[k][2]) / n;
    s += exp(-(1 - dot) / 0.02);
  }
  return s;
}

int lam_mesh_bumpy_sphere(lam_ctx *ctx, lam_mesh **out, int level, double amp) {
  int st = lam_mesh_sphere(ctx, out, level, 1.0);
  if (st) return st;
  lam_mesh *m = *out;
  for (int32_t i = 0; i < m->nv; i++) {
    double *v = m->V + 3 * (size_t)i;
    double s = 1 + amp * lam__bumps(v);
    for (int k = 0; k < 3; k++) v[k] *= s;
  }
  return LAM_OK;
}

int lam_mesh_torus(lam_ctx *ctx, lam_mesh **out, int nu, int nv, double R, double r) {
  *out = NULL;
  if (nu < 3 || nv < 3 || (int64_t)nu * nv * 2 > INT32_MAX)
    return LAM_ERROR(ctx, LAM_EINVAL, "torus needs 3 <= nu, nv (got %d x %d)", nu, nv);
  lam_mesh *m;
  int st = lam_mesh_new(ctx, &m, nu * nv, 2 * nu * nv);
  if (st) return st;
  const double tau = 6.283185307179586;
  for (int i = 0; i < nu; i++)
    for (int j = 0; j < nv; j++) {
      double u = tau * i / nu, w = tau * j / nv;
      double *p = m->V + 3 * (size_t)(i * nv + j);
      p[0] = (R + r * cos(w)) * cos(u);
      p[1] = (R + r * cos(w)) * sin(u);
      p[2] = r * sin(w);
      int32_t a = i * nv + j, b = ((i + 1) % nu) * nv + j;
      int32_t c = ((i + 1) % nu) * nv + (j + 1) % nv, d = i * nv + (j + 1) % nv;
      int32_t *f = m->F + 6 * (size_t)(i * nv + j);
      f[0] = a; f[1] = b; f[2] = c;
      f[3] = a; f[4] = c; f[5] = d;
    }
  *out = m;
  return LAM_OK;
}

int lam_mesh_grid(lam_ctx *ctx, lam_mesh **out, int n, double amp) {
  *out = NULL;
  if (n < 2 || (int64_t)n * n * 2 > INT32_MAX)
    return LAM_ERROR(ctx, LAM_EINVAL, "grid needs n >= 2 (got %d)", n);
  lam_mesh *m;
  int st = lam_mesh_new(ctx, &m, n * n, 2 * (n - 1) * (n - 1));
  if (st) return st;
  static const double bump[4][3] = {{0.3, 0.3, 0.08}, {0.7, 0.35, 0.12}, {0.45, 0.72, 0.1},
                                    {0.8, 0.8, 0.05}};
  for (int i = 0; i < n; i++)
    for (int j = 0; j < n; j++) {
      double x = (double)j / (n - 1), y = (double)i / (n - 1), z = 0;
      for (int k = 0; k < 4; k++) {
        double dx = x - bump[k][0], dy = y - bump[k][1], s = bump[k][2];
        z += exp(-(dx * dx + dy * dy) / (2 * s * s));
      }
      double *p = m->V + 3 * (size_t)(i * n + j);
      p[0] = x; p[1] = y; p[2] = amp * z;
    }
  int32_t *f = m->F;
  for (int i = 0; i + 1 < n; i++)
    for (int j = 0; j + 1 < n; j++) {
      int32_t a = i * n + j, b = a + 1, c = a + n + 1, d = a + n;
      /* alternate the diagonal so the grid has no preferred direction */
      if ((i + j) % 2) {
        f[0] = a; f[1] = b; f[2] = c; f[3] = a; f[4] = c; f[5] = d;
      } else {
        f[0] = a; f[1] = b; f[2] = d; f[3] = b; f[4] = c; f[5] = d;
      }
      f += 6;
    }
  *out = m;
  return LAM_OK;
}
