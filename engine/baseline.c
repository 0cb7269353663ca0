/*
 * baseline.c — the displacement baseline of DESIGN.md §8: standard
 * multiresolution detail encoding (per-vertex offsets from base to detail in
 * the base's local vertex frame, re-applied on a deformed base with the
 * frames recomputed there), in full and normal-only variants. It exists to
 * measure, against the same deformed bases, what local transforms buy.
 *
 * Frames (lamina.h says which): area-weighted vertex normal, and a tangent
 * from a reference neighbour chosen once at encoding so that a deformation
 * moves the frame continuously. Both follow any rigid motion of the surface
 * exactly, so rigid motion of the base gives the rigidly moved detail.
 *
 * The work is per vertex over a vertex->corner incidence list (corners in
 * increasing face order): a gather, deterministic for any thread count.
 */
#include "metrics_priv.h"

/* a cross product keeps at least this fraction of the sum of the incident
 * ones (else the fan cancels: no normal) */
#define LAM__NORMAL_CANCEL 1e-12
/* a reference edge keeps at least this fraction of its length once projected
 * onto the tangent plane (chosen at encoding) */
#define LAM__TANGENT_MIN 1e-3
/* at apply, the encoded reference edge serves while its projection is at
 * least this fraction of its length (continuity over sharp choices) */
#define LAM__TANGENT_KEEP 1e-12

struct lam_displacement {
  lam_disp_kind kind;
  int32_t nv, nf;
  int32_t *F;        /* #F by 3 (copy) */
  int32_t *off, *vc; /* vertex -> corner CSR: vc[off[v]..off[v+1]) = 3f+c */
  int32_t *ref;      /* #V reference neighbours (-1: world frame) */
  double *c;         /* #V by 3 (FULL) or #V (NORMAL) */
};

/* Vertex->corner incidence by counting sort over faces (corners of one
 * vertex in increasing face order). */
static int build_csr(lam_ctx *ctx, int32_t nv, int32_t nf, const int32_t *F, int32_t **off,
                     int32_t **vc) {
  *off = lam__calloc(ctx, (size_t)nv + 1, sizeof **off, "vertex incidence offsets");
  *vc = lam__alloc(ctx, (size_t)nf * 3 + 1, sizeof **vc, "vertex incidence");
  int32_t *fill = lam__alloc(ctx, (size_t)nv + 1, sizeof *fill, "incidence cursor");
  if (!*off || !*vc || !fill) {
    free(fill);
    return LAM_ENOMEM;
  }
  for (size_t i = 0; i < 3 * (size_t)nf; i++)
    (*off)[F[i] + 1]++;
  for (int32_t v = 0; v < nv; v++)
    (*off)[v + 1] += (*off)[v];
  memcpy(fill, *off, (size_t)nv * sizeof *fill);
  for (size_t i = 0; i < 3 * (size_t)nf; i++)
    (*vc)[fill[F[i]]++] = (int32_t)i;
  free(fill);
  return LAM_OK;
}

/* Projection of the edge v->u onto the plane of n; returns |proj| / |e|
 * (0 for a zero edge). */
static double project_edge(const double *V, int32_t v, int32_t u, const double *n, double *t) {
  double e[3];
  lam__sub3(e, V + 3 * (size_t)u, V + 3 * (size_t)v);
  double el = sqrt(lam__dot3(e, e));
  double en = lam__dot3(e, n);
  for (int k = 0; k < 3; k++)
    t[k] = e[k] - en * n[k];
  double tl = sqrt(lam__dot3(t, t));
  if (!(el > 0) || !(tl > 0)) return 0;
  for (int k = 0; k < 3; k++)
    t[k] /= tl;
  return tl / el;
}

/* Frame of vertex v: columns t1, t2, n of fr (row-major 3x3). *ref: in, the
 * reference neighbour to keep if usable (-1 none); out, the one used (-1 =
 * world tangent). Returns 1 when the frame fell back to world axes. */
static int vertex_frame(const double *V, const int32_t *F, const int32_t *off, const int32_t *vc,
                        int32_t v, int32_t *ref, double *fr) {
  const double *p = V + 3 * (size_t)v;
  double N[3] = {0, 0, 0}, mag = 0;
  for (int32_t i = off[v]; i < off[v + 1]; i++) {
    int32_t f = vc[i] / 3, c = vc[i] % 3;
    double e1[3], e2[3], x[3];
    lam__sub3(e1, V + 3 * (size_t)F[3 * f + (c + 1) % 3], p);
    lam__sub3(e2, V + 3 * (size_t)F[3 * f + (c + 2) % 3], p);
    lam__cross3(x, e1, e2);
    for (int k = 0; k < 3; k++)
      N[k] += x[k];
    mag += sqrt(lam__dot3(x, x));
  }
  double nl = sqrt(lam__dot3(N, N));
  double n[3], t[3];
  int fallback = 0;
  if (!(mag > 0) || !(nl > LAM__NORMAL_CANCEL * mag)) {
    /* no normal: the world frame */
    static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    memcpy(fr, I, sizeof I);
    *ref = -1;
    return 1;
  }
  for (int k = 0; k < 3; k++)
    n[k] = N[k] / nl;
  int32_t u = *ref;
  if (!(u >= 0 && project_edge(V, v, u, n, t) >= LAM__TANGENT_KEEP)) {
    u = -1;
    for (int32_t i = off[v]; i < off[v + 1] && u < 0; i++) {
      int32_t f = vc[i] / 3, c = vc[i] % 3;
      for (int s = 1; s <= 2 && u < 0; s++) {
        int32_t w = F[3 * f + (c + s) % 3];
        if (w != v && project_edge(V, v, w, n, t) >= LAM__TANGENT_MIN) u = w;
      }
    }
  }
  if (u < 0) {
    /* every edge along n: a world axis least aligned with n */
    int a = 0;
    for (int k = 1; k < 3; k++)
      if (fabs(n[k]) < fabs(n[a])) a = k;
    double e[3] = {0, 0, 0};
    e[a] = 1;
    double en = lam__dot3(e, n), tl;
    for (int k = 0; k < 3; k++)
      t[k] = e[k] - en * n[k];
    tl = sqrt(lam__dot3(t, t));
    for (int k = 0; k < 3; k++)
      t[k] /= tl;
    fallback = 1;
  }
  double b[3];
  lam__cross3(b, n, t);
  for (int r = 0; r < 3; r++) {
    fr[3 * r + 0] = t[r];
    fr[3 * r + 1] = b[r];
    fr[3 * r + 2] = n[r];
  }
  *ref = u;
  return fallback;
}

/* Frames of every vertex; ref_in (nullable) the neighbours to keep, ref_out
 * (nullable) the ones used. Returns the fallback count. */
static int32_t frames_all(int32_t nv, const double *V, const int32_t *F, const int32_t *off,
                          const int32_t *vc, const int32_t *ref_in, int32_t *ref_out,
                          double *frames, int threads) {
  int32_t nfb = 0;
#pragma omp parallel for reduction(+ : nfb) if (nv > 20000) num_threads(threads)
  for (int32_t v = 0; v < nv; v++) {
    int32_t r = ref_in ? ref_in[v] : -1;
    nfb += vertex_frame(V, F, off, vc, v, &r, frames + 9 * (size_t)v);
    if (ref_out) ref_out[v] = r;
  }
  return nfb;
}

int lam__check_faces(lam_ctx *ctx, int32_t nv, int32_t nf, const int32_t *F, const char *what) {
  for (size_t i = 0; i < 3 * (size_t)nf; i++)
    if (F[i] < 0 || F[i] >= nv)
      return LAM_ERROR(ctx, LAM_EINDEX, "%s: face %zu uses vertex %d of %d", what, i / 3, (int)F[i],
                       (int)nv);
  return LAM_OK;
}

int lam_vertex_frames(lam_ctx *ctx, int32_t nv, const double *V, int32_t nf, const int32_t *F,
                      double *frames, int32_t *nfallback) {
  int32_t *off = NULL, *vc = NULL;
  if (nv <= 0 || nf <= 0)
    return LAM_ERROR(ctx, LAM_EEMPTY, "mesh has no faces (%d vertices, %d faces)", (int)nv,
                     (int)nf);
  int st = lam__check_faces(ctx, nv, nf, F, "mesh");
  if (st) return st;
  if ((st = build_csr(ctx, nv, nf, F, &off, &vc)) == LAM_OK) {
    int32_t nfb = frames_all(nv, V, F, off, vc, NULL, NULL, frames, ctx->threads);
    if (nfallback) *nfallback = nfb;
  }
  free(off);
  free(vc);
  return st;
}

int lam__check_finite(lam_ctx *ctx, int32_t nv, const double *X, const char *what) {
  for (size_t i = 0; i < 3 * (size_t)nv; i++)
    if (!isfinite(X[i]))
      return LAM_ERROR(ctx, LAM_ENONFINITE, "vertex %zu of the %s is not finite", i / 3, what);
  return LAM_OK;
}

void lam_displacement_free(lam_displacement *d) {
  if (!d) return;
  free(d->F);
  free(d->off);
  free(d->vc);
  free(d->ref);
  free(d->c);
  free(d);
}

int lam_displacement_encode(lam_ctx *ctx, lam_displacement **out, const lam_mesh *base,
                            const double *detail, lam_disp_kind kind, int32_t *nfallback) {
  int st = LAM_OK;
  double *fr = NULL;
  lam_displacement *d = NULL;
  if (!out) return LAM_ERROR(ctx, LAM_EINVAL, "output pointer is NULL");
  *out = NULL;
  if (!base || !detail) return LAM_ERROR(ctx, LAM_EINVAL, "base or detail is NULL");
  if (kind != LAM_DISP_FULL && kind != LAM_DISP_NORMAL)
    return LAM_ERROR(ctx, LAM_EINVAL, "unknown displacement kind %d", (int)kind);
  int32_t nv = base->nv, nf = base->nf;
  if (nv <= 0 || nf <= 0)
    return LAM_ERROR(ctx, LAM_EEMPTY, "base has no faces (%d vertices, %d faces)", (int)nv,
                     (int)nf);
  if ((st = lam__check_faces(ctx, nv, nf, base->F, "base"))) return st;
  if ((st = lam__check_finite(ctx, nv, base->V, "base")) ||
      (st = lam__check_finite(ctx, nv, detail, "detail")))
    return st;

  d = lam__calloc(ctx, 1, sizeof *d, "displacement");
  if (!d) return LAM_ENOMEM;
  d->kind = kind;
  d->nv = nv;
  d->nf = nf;
  d->F = lam__alloc(ctx, (size_t)nf, 3 * sizeof *d->F, "displacement faces");
  d->ref = lam__alloc(ctx, (size_t)nv, sizeof *d->ref, "reference neighbours");
  d->c = lam__alloc(ctx, (size_t)nv, (kind == LAM_DISP_FULL ? 3 : 1) * sizeof *d->c,
                    "displacement coefficients");
  fr = lam__alloc(ctx, (size_t)nv, 9 * sizeof *fr, "vertex frames");
  if (!d->F || !d->ref || !d->c || !fr) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  memcpy(d->F, base->F, (size_t)nf * 3 * sizeof *d->F);
  LAM_TRY(st = build_csr(ctx, nv, nf, d->F, &d->off, &d->vc));
  int32_t nfb = frames_all(nv, base->V, d->F, d->off, d->vc, NULL, d->ref, fr, ctx->threads);
  if (nfallback) *nfallback = nfb;
#pragma omp parallel for if (nv > 20000) num_threads(ctx->threads)
  for (int32_t v = 0; v < nv; v++) {
    const double *q = fr + 9 * (size_t)v;
    double e[3];
    lam__sub3(e, detail + 3 * (size_t)v, base->V + 3 * (size_t)v);
    if (kind == LAM_DISP_FULL)
      for (int k = 0; k < 3; k++) /* F^T e: column k of the frame */
        d->c[3 * (size_t)v + k] = q[k] * e[0] + q[3 + k] * e[1] + q[6 + k] * e[2];
    else
      d->c[v] = q[2] * e[0] + q[5] * e[1] + q[8] * e[2];
  }
  *out = d;
  d = NULL;
cleanup:
  free(fr);
  lam_displacement_free(d);
  return st;
}

int lam_displacement_apply(lam_ctx *ctx, const lam_displacement *d, const double *P, double *X,
                           int32_t *nfallback) {
  if (!d || !P || !X) return LAM_ERROR(ctx, LAM_EINVAL, "displacement, base or output is NULL");
  int st = lam__check_finite(ctx, d->nv, P, "deformed base");
  if (st) return st;
  int32_t nv = d->nv;
  double *fr = lam__alloc(ctx, (size_t)nv, 9 * sizeof *fr, "vertex frames");
  if (!fr) return LAM_ENOMEM;
  int32_t nfb = frames_all(nv, P, d->F, d->off, d->vc, d->ref, NULL, fr, ctx->threads);
  if (nfallback) *nfallback = nfb;
    /* X may alias P: each vertex reads only its own P after the frames */
#pragma omp parallel for if (nv > 20000) num_threads(ctx->threads)
  for (int32_t v = 0; v < nv; v++) {
    const double *q = fr + 9 * (size_t)v;
    double c[3] = {0, 0, 0};
    if (d->kind == LAM_DISP_FULL)
      memcpy(c, d->c + 3 * (size_t)v, sizeof c);
    else
      c[2] = d->c[v];
    for (int r = 0; r < 3; r++)
      X[3 * (size_t)v + r] =
          P[3 * (size_t)v + r] + q[3 * r] * c[0] + q[3 * r + 1] * c[1] + q[3 * r + 2] * c[2];
  }
  free(fr);
  return LAM_OK;
}

int32_t lam_displacement_nv(const lam_displacement *d) {
  return d->nv;
}
lam_disp_kind lam_displacement_kind(const lam_displacement *d) {
  return d->kind;
}
const double *lam_displacement_coeffs(const lam_displacement *d) {
  return d->c;
}
