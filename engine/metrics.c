/*
 * metrics.c — quality metrics for comparing rebuilds of a detailed surface
 * on a deformed base (lamina.h documents each precisely): (1) distance to a
 * known reference, raw and after the best rigid motion (Horn 1987, unit
 * quaternions); (2) the Frobenius residual of the per-triangle Jacobians
 * against the detail's target field, and that field itself; (3) normal
 * deviation; (4) locally inverted triangles. Self-intersections (5) are in
 * engine/bvh.c.
 */
#include "domain_priv.h"
#include "metrics_priv.h"
#include "kernels/levels.h"

static const double lam__pi = 3.14159265358979323846;

static void tri_cross(const double *X, const int32_t *t, double *n) {
  const double *a = X + 3 * (size_t)t[0], *b = X + 3 * (size_t)t[1], *c = X + 3 * (size_t)t[2];
  double u[3], v[3];
  lam__sub3(u, b, a);
  lam__sub3(v, c, a);
  lam__cross3(n, u, v);
}

static double norm3(const double *a) {
  return sqrt(lam__dot3(a, a));
}

/* Eigenvector of the largest eigenvalue of a symmetric 4x4 matrix (cyclic
 * Jacobi; converges quadratically, 4x4 needs a handful of sweeps). */
static void sym4_top_eigvec(double A[4][4], double q[4]) {
  double Vm[4][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};
  for (int sweep = 0; sweep < 64; sweep++) {
    double off = 0, tot = 0;
    for (int i = 0; i < 4; i++)
      for (int j = 0; j < 4; j++) {
        tot += A[i][j] * A[i][j];
        if (i != j) off += A[i][j] * A[i][j];
      }
    if (!(off > 1e-30 * tot)) break;
    for (int p = 0; p < 3; p++)
      for (int r = p + 1; r < 4; r++) {
        if (A[p][r] == 0) continue;
        double theta = (A[r][r] - A[p][p]) / (2 * A[p][r]);
        double t = (theta >= 0 ? 1 : -1) / (fabs(theta) + sqrt(theta * theta + 1));
        double c = 1 / sqrt(t * t + 1), s = t * c;
        for (int k = 0; k < 4; k++) { /* A <- A G (columns p, r) */
          double akp = A[k][p], akr = A[k][r];
          A[k][p] = c * akp - s * akr;
          A[k][r] = s * akp + c * akr;
        }
        for (int k = 0; k < 4; k++) { /* A <- G^T A (rows p, r) */
          double apk = A[p][k], ark = A[r][k];
          A[p][k] = c * apk - s * ark;
          A[r][k] = s * apk + c * ark;
        }
        for (int k = 0; k < 4; k++) {
          double vkp = Vm[k][p], vkr = Vm[k][r];
          Vm[k][p] = c * vkp - s * vkr;
          Vm[k][r] = s * vkp + c * vkr;
        }
      }
  }
  int b = 0;
  for (int i = 1; i < 4; i++)
    if (A[i][i] > A[b][b]) b = i;
  for (int k = 0; k < 4; k++)
    q[k] = Vm[k][b];
}

int lam_metric_distance(lam_ctx *ctx, int32_t nv, const double *X, const double *Y,
                        const uint8_t *vsel, lam_metric_dist *out) {
  lam_metric_dist r = {0, 0, 0, 0, 0};
  if (!X || !Y || !out || nv <= 0) return LAM_ERROR(ctx, LAM_EINVAL, "distance: no vertices");
  double lo[3], hi[3];
  lam_mesh ym = {nv, 0, (double *)Y, NULL};
  double diag = lam_mesh_bbox(&ym, lo, hi);
  if (!(diag > 0)) diag = 1;
  double cx[3] = {0, 0, 0}, cy[3] = {0, 0, 0}, s2 = 0;
  for (int32_t v = 0; v < nv; v++) {
    if (vsel && !vsel[v]) continue;
    const double *x = X + 3 * (size_t)v, *y = Y + 3 * (size_t)v;
    double e[3] = {x[0] - y[0], x[1] - y[1], x[2] - y[2]}, d = norm3(e);
    if (!isfinite(d))
      return LAM_ERROR(ctx, LAM_ENONFINITE, "distance: vertex %d is not finite", (int)v);
    s2 += d * d;
    if (d > r.max) r.max = d;
    for (int k = 0; k < 3; k++) {
      cx[k] += x[k];
      cy[k] += y[k];
    }
    r.n++;
  }
  if (r.n == 0) return LAM_ERROR(ctx, LAM_EINVAL, "distance: no vertex selected");
  r.rms = sqrt(s2 / r.n) / diag;
  r.max /= diag;
  for (int k = 0; k < 3; k++) {
    cx[k] /= r.n;
    cy[k] /= r.n;
  }
  /* Horn: R maximizing sum (y - cy) . R (x - cx) is the top eigenvector of N(S) */
  double S[3][3] = {{0}};
  for (int32_t v = 0; v < nv; v++) {
    if (vsel && !vsel[v]) continue;
    const double *x = X + 3 * (size_t)v, *y = Y + 3 * (size_t)v;
    for (int a = 0; a < 3; a++)
      for (int b = 0; b < 3; b++)
        S[a][b] += (x[a] - cx[a]) * (y[b] - cy[b]);
  }
  double N[4][4] = {
      {S[0][0] + S[1][1] + S[2][2], S[1][2] - S[2][1], S[2][0] - S[0][2], S[0][1] - S[1][0]},
      {S[1][2] - S[2][1], S[0][0] - S[1][1] - S[2][2], S[0][1] + S[1][0], S[2][0] + S[0][2]},
      {S[2][0] - S[0][2], S[0][1] + S[1][0], -S[0][0] + S[1][1] - S[2][2], S[1][2] + S[2][1]},
      {S[0][1] - S[1][0], S[2][0] + S[0][2], S[1][2] + S[2][1], -S[0][0] - S[1][1] + S[2][2]}};
  double q[4];
  sym4_top_eigvec(N, q);
  double w = q[0], a = q[1], b = q[2], c = q[3];
  double R[3][3] = {{w * w + a * a - b * b - c * c, 2 * (a * b - w * c), 2 * (a * c + w * b)},
                    {2 * (a * b + w * c), w * w - a * a + b * b - c * c, 2 * (b * c - w * a)},
                    {2 * (a * c - w * b), 2 * (b * c + w * a), w * w - a * a - b * b + c * c}};
  s2 = 0;
  for (int32_t v = 0; v < nv; v++) {
    if (vsel && !vsel[v]) continue;
    const double *x = X + 3 * (size_t)v, *y = Y + 3 * (size_t)v;
    double e[3];
    for (int k = 0; k < 3; k++)
      e[k] = R[k][0] * (x[0] - cx[0]) + R[k][1] * (x[1] - cx[1]) + R[k][2] * (x[2] - cx[2]) -
             (y[k] - cy[k]);
    double d = norm3(e);
    s2 += d * d;
    if (d > r.max_rigid) r.max_rigid = d;
  }
  r.rms_rigid = sqrt(s2 / r.n) / diag;
  r.max_rigid /= diag;
  *out = r;
  return LAM_OK;
}

int lam_metric_fit_residual(lam_ctx *ctx, const lam_domain *d, const double *W, const double *X,
                            const uint8_t *fsel, lam_metric_fit *out, double *r) {
  if (!d || !W || !X || !out) return LAM_ERROR(ctx, LAM_EINVAL, "fit residual: NULL argument");
  int32_t nf = d->mesh->nf;
  lam_metric_fit res = {0, 0, 0};
  double *J = lam__alloc(ctx, (size_t)nf, 9 * sizeof *J, "Jacobians");
  if (!J) return LAM_ENOMEM;
  int st = lam_domain_jacobian(ctx, d, X, J);
  if (st < 0) {
    free(J);
    return st;
  }
  double asum = 0, wsum = 0;
  for (int32_t f = 0; f < nf; f++) {
    double rf = 0;
    const double *w = W + 9 * (size_t)f, *j = J + 9 * (size_t)f;
    double ww = 0, dd = 0;
    for (int k = 0; k < 9; k++) {
      ww += w[k] * w[k];
      dd += (j[k] - w[k]) * (j[k] - w[k]);
    }
    if (d->kept[f] && ww > 0 && (!fsel || fsel[f])) {
      rf = sqrt(dd / ww);
      asum += d->area[f] * rf;
      wsum += d->area[f];
      if (!(rf <= res.max)) res.max = rf; /* a NaN shows */
      res.n++;
    }
    if (r) r[f] = rf;
  }
  res.mean = wsum > 0 ? asum / wsum : 0;
  free(J);
  *out = res;
  return LAM_OK;
}

int lam_detail_field(lam_ctx *ctx, const lam_domain *d, const double *detail, const double *P,
                     lam_deform_mode mode, double *W, int32_t *ndegenerate) {
  if (!d || !detail || !W) return LAM_ERROR(ctx, LAM_EINVAL, "detail field: NULL argument");
  const lam_mesh *m = d->mesh;
  int st = lam__check_finite(ctx, m->nv, detail, "detail");
  if (!st && P) st = lam__check_finite(ctx, m->nv, P, "deformed base");
  if (st) return st;
  double *K = lam__alloc(ctx, (size_t)m->nf, 9 * sizeof *K, "detail transforms");
  if (!K) return LAM_ENOMEM;
  int32_t ndeg = 0;
  st = lam__k_encode(ctx, m->nv, m->V, detail, m->nf, m->F, d->frame, d->opts.degenerate_eps, K,
                     NULL, &ndeg);
  if (st >= 0) {
    lam__deform_in in = {m->nv,    P ? P : m->V, m->nf, m->F,     d->kept,
                         d->frame, d->tgrad,     K,     (int)mode, NULL, NULL};
    lam__deform_out o = {W, NULL, NULL, NULL, NULL};
    st = lam__k_deform(ctx, &in, &o, NULL);
  }
  if (ndegenerate) *ndegenerate = ndeg;
  free(K);
  return st < 0 ? st : LAM_OK;
}

int lam_metric_normal_deviation(lam_ctx *ctx, int32_t nv, const double *X, const double *Y,
                                int32_t nf, const int32_t *F, const uint8_t *fsel,
                                lam_metric_normals *out) {
  if (!X || !Y || !F || !out) return LAM_ERROR(ctx, LAM_EINVAL, "normal deviation: NULL argument");
  int st = lam__check_faces(ctx, nv, nf, F, "normal deviation");
  if (st) return st;
  lam_metric_normals r = {0, 0, 0};
  double asum = 0, wsum = 0;
  for (int32_t f = 0; f < nf; f++) {
    if (fsel && !fsel[f]) continue;
    double a[3], b[3], c[3];
    tri_cross(X, F + 3 * (size_t)f, a);
    tri_cross(Y, F + 3 * (size_t)f, b);
    double la = norm3(a), lb = norm3(b);
    if (!(la > 0) || !(lb > 0)) continue;
    /* atan2(|a x b|, a . b): accurate at small and near-pi angles */
    lam__cross3(c, a, b);
    double ang = atan2(norm3(c), lam__dot3(a, b)) * 180 / lam__pi;
    asum += lb * ang;
    wsum += lb;
    if (!(ang <= r.max_deg)) r.max_deg = ang;
    r.n++;
  }
  r.mean_deg = wsum > 0 ? asum / wsum : 0;
  *out = r;
  return LAM_OK;
}

int32_t lam_metric_inverted(lam_ctx *ctx, int32_t nv, const double *X, const double *B, int32_t nf,
                            const int32_t *F, uint8_t *flip) {
  int st = lam__check_faces(ctx, nv, nf, F, "inverted triangles");
  if (st) return st;
  int32_t n = 0;
  for (int32_t f = 0; f < nf; f++) {
    double a[3], b[3];
    tri_cross(X, F + 3 * (size_t)f, a);
    tri_cross(B, F + 3 * (size_t)f, b);
    int inv = lam__dot3(a, b) < 0;
    n += inv;
    if (flip) flip[f] = (uint8_t)inv;
  }
  return n;
}
