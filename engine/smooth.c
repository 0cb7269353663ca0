/*
 * smooth.c — the smoothers of the decomposition (DESIGN.md §6; lamina.h
 * "Smoothers and decomposition recipes" states each operator).
 *
 * Every smoother works on the current surface Y with the vertex roles of
 * a set-up made once from the connectivity and the region:
 *   FREE  — every triangle of the vertex is in the region and the vertex is
 *           not on the mesh boundary: smoothed;
 *   CURVE — on the boundary of the region's triangle set (the mesh boundary
 *           without a region) with exactly two boundary edges, and bdy = 1:
 *           smoothed along the boundary curve by 1D lambda|mu steps, then
 *           held while the surface is smoothed;
 *   FIXED — everything else.
 * Solves (implicit, poisson, membrane, thinplate) are made on the current
 * surface's domain each pass, so L, M and the normals are those of Y.
 *
 *  - implicit: (M/t_c + L) Y' = (M/t_c) Y per component c (t_c = t h_c^2,
 *    h_c the component's mean edge), non-FREE vertices pinned (Desbrun et
 *    al. 1999). Islands (components the domain pins whole) stay.
 *  - poisson (Yu et al. 2004, "Mesh editing with Poisson-based gradient
 *    field manipulation", the smoothing of §5): face normals filtered with
 *    a Gaussian of sigma_c = sigma h_c over centroids within 2 sigma_c
 *    (kernels/smooth.cl, spatial hash of neighbors.c), optionally bilateral
 *    in normal space; each triangle's gradient I - n n^T rotated onto its
 *    filtered normal by the minimal rotation; Y' = P(W) with non-FREE
 *    vertices pinned. A component with no fixed vertex is pinned at the
 *    domain's gauge vertex and then translated back so its vertex mean
 *    stays (otherwise the gauge vertex, a noisy point, would stay put).
 *  - taubin (Taubin 1995): umbrella steps Y += lambda U(Y), Y += mu U(Y).
 *  - bilateral: bilateral filtering of the face normals (the poisson
 *    smoother's kernel with a normal-space Gaussian sigma_n, Zheng et al.
 *    2011), then vertex updates fitting each vertex to the planes of its
 *    triangles (Sun et al. 2007). A first version after Fleishman et al.
 *    2003 (vertices moved along their normal by a bilateral mean of the
 *    neighbours' heights) rounded Fandisk's feature edges by 55 deg on
 *    average (implicit: 45 deg): on a clean CAD part its height scale is
 *    set by the features themselves. Filtering normals keeps the two
 *    planes of a sharp edge apart (their normals differ by far more than
 *    sigma_n) and the plane fit then keeps the edge.
 *  - membrane: L Y = 0 on FREE vertices, the others fixed: one solve.
 *  - thinplate: L M^-1 L Y = 0 with M the mixed Voronoi mass (Meyer et al.
 *    2003: exact Voronoi cells on non-obtuse triangles, so a regular grid
 *    has equal masses and quadratics are reproduced); FREE vertices next to
 *    the mesh boundary are held too (a fourth-order problem needs positions
 *    and slopes: two rings). Solved with CHOLMOD directly (the system is
 *    not a domain's L).
 */
#include "smooth_priv.h"

#include <cholmod.h>
#include <math.h>
#include <stdio.h>

#include "domain_priv.h"
#include "kernels/smooth.h"

enum { SM_FIXED = 0, SM_FREE = 1, SM_CURVE = 2 };

#define SM_SUPPORT 2.0 /* Gaussian support, in sigmas */

typedef struct sm_setup {
  int32_t nv, nf;
  const int32_t *F;
  lam_topology *topo;  /* all faces of the mesh */
  int32_t *aoff, *adj; /* vertex adjacency */
  uint8_t *mode;       /* SM_* */
  uint8_t *mbdy;       /* on the mesh boundary */
  int32_t *curve;      /* #V by 2: curve neighbours of CURVE vertices */
} sm_setup;

static void setup_free(sm_setup *s) {
  lam_topology_free(s->topo);
  free(s->aoff);
  free(s->adj);
  free(s->mode);
  free(s->mbdy);
  free(s->curve);
}

static int setup_new(lam_ctx *ctx, sm_setup *s, const lam_mesh *m, const uint8_t *inside, int bdy) {
  memset(s, 0, sizeof *s);
  s->nv = m->nv;
  s->nf = m->nf;
  s->F = m->F;
  int st = lam_topology_new(ctx, &s->topo, m, NULL);
  if (st < 0) return st;
  const lam_topology *t = s->topo;
  int32_t nv = m->nv, nf = m->nf;
  int32_t *ecnt = lam__calloc(ctx, (size_t)t->ne + 1, sizeof *ecnt, "region edge counts");
  uint8_t *in_r = lam__calloc(ctx, (size_t)nv, 1, "region vertices");
  uint8_t *out_r = lam__calloc(ctx, (size_t)nv, 1, "region border vertices");
  int32_t *ncur = lam__calloc(ctx, (size_t)nv, sizeof *ncur, "curve counts");
  s->mode = lam__calloc(ctx, (size_t)nv, 1, "vertex roles");
  s->mbdy = lam__calloc(ctx, (size_t)nv, 1, "mesh boundary");
  s->curve = lam__alloc(ctx, (size_t)nv, 2 * sizeof *s->curve, "curve neighbours");
  if (!ecnt || !in_r || !out_r || !ncur || !s->mode || !s->mbdy || !s->curve) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  LAM_TRY(st = lam__vertex_adjacency(ctx, t, &s->aoff, &s->adj));
  for (int32_t e = 0; e < t->ne; e++)
    if (t->edge_faces[e] != 2) { /* boundary or non-manifold: held */
      s->mbdy[t->E[2 * (size_t)e]] = 1;
      s->mbdy[t->E[2 * (size_t)e + 1]] = 1;
    }
  for (int32_t f = 0; f < nf; f++) {
    int in = !inside || inside[f];
    for (int c = 0; c < 3; c++) {
      int32_t v = m->F[3 * (size_t)f + c];
      if (in) {
        in_r[v] = 1;
        int32_t e = t->FE[3 * (size_t)f + c];
        if (e >= 0) ecnt[e]++; /* a face with a repeated vertex has no edges */
      } else {
        out_r[v] = 1;
      }
    }
  }
  /* region border: edges with one region triangle; a vertex on an edge with
   * more than two is held */
  for (int32_t e = 0; e < t->ne; e++) {
    int32_t a = t->E[2 * (size_t)e], b = t->E[2 * (size_t)e + 1];
    if (ecnt[e] == 1) {
      if (ncur[a] >= 0 && ncur[a] < 2) s->curve[2 * (size_t)a + ncur[a]] = b;
      if (ncur[b] >= 0 && ncur[b] < 2) s->curve[2 * (size_t)b + ncur[b]] = a;
      ncur[a]++;
      ncur[b]++;
    } else if (ecnt[e] > 2) {
      ncur[a] = ncur[b] = INT32_MIN / 2; /* stays negative: never a curve */
    }
  }
  for (int32_t v = 0; v < nv; v++) {
    if (!in_r[v]) continue;
    if (!out_r[v] && ncur[v] == 0 && !s->mbdy[v])
      s->mode[v] = SM_FREE;
    else if (bdy && ncur[v] == 2)
      s->mode[v] = SM_CURVE;
  }
cleanup:
  free(ecnt);
  free(in_r);
  free(out_r);
  free(ncur);
  if (st < 0) setup_free(s);
  return st;
}

/* One 1D step along the boundary curves: y += lam (mean of the two curve
 * neighbours - y) for CURVE vertices (Jacobi, through scratch Z). */
static void curve_step(const sm_setup *s, double *Y, double *Z, double lam) {
  for (int32_t v = 0; v < s->nv; v++) {
    if (s->mode[v] != SM_CURVE) continue;
    const double *a = Y + 3 * (size_t)s->curve[2 * (size_t)v],
                 *b = Y + 3 * (size_t)s->curve[2 * (size_t)v + 1], *y = Y + 3 * (size_t)v;
    for (int k = 0; k < 3; k++)
      Z[3 * (size_t)v + k] = y[k] + lam * (0.5 * (a[k] + b[k]) - y[k]);
  }
  for (int32_t v = 0; v < s->nv; v++)
    if (s->mode[v] == SM_CURVE) memcpy(Y + 3 * (size_t)v, Z + 3 * (size_t)v, 3 * sizeof(double));
}

/* Per-component mean edge length on the surface Y over the faces with
 * keep[f] (nullable = all) into h (#comp), components from t. */
static int comp_mean_edge(lam_ctx *ctx, const lam_topology *t, const int32_t *F, int32_t nf,
                          const uint8_t *keep, const double *Y, double *h) {
  int32_t nc = t->ncomp;
  int64_t *cnt = lam__calloc(ctx, (size_t)nc + 1, sizeof *cnt, "component edge counts");
  if (!cnt) return LAM_ENOMEM;
  for (int32_t c = 0; c < nc; c++)
    h[c] = 0;
  for (int32_t f = 0; f < nf; f++) {
    if (keep && !keep[f]) continue;
    const int32_t *tri = F + 3 * (size_t)f;
    int32_t c = t->comp[tri[0]];
    if (c < 0) continue;
    for (int k = 0; k < 3; k++) {
      const double *p = Y + 3 * (size_t)tri[k], *q = Y + 3 * (size_t)tri[(k + 1) % 3];
      h[c] += sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                   (p[2] - q[2]) * (p[2] - q[2]));
    }
    cnt[c] += 3;
  }
  for (int32_t c = 0; c < nc; c++)
    h[c] = cnt[c] ? h[c] / (double)cnt[c] : 0;
  free(cnt);
  return LAM_OK;
}

/* Pins of a solve on domain d: the non-FREE vertices (and, with hold, the
 * vertices hold marks), plus the domain's default pins of components with
 * none of those. nofix (#comp of d, nullable) receives 1 for such
 * components. pins (#V) and pin_pos (#V by 3) are the caller's. */
static int32_t solve_pins(const sm_setup *s, const lam_domain *d, const uint8_t *hold,
                          const double *Y, int32_t *pins, double *pin_pos, uint8_t *nofix) {
  const lam_topology *t = lam_domain_topology(d);
  int32_t ndp, np = 0;
  const int32_t *dp = lam_domain_pins(d, &ndp);
  if (nofix)
    for (int32_t c = 0; c < t->ncomp; c++)
      nofix[c] = 1;
  for (int32_t v = 0; v < s->nv; v++)
    if ((s->mode[v] != SM_FREE || (hold && hold[v])) && t->comp[v] >= 0 && nofix)
      nofix[t->comp[v]] = 0;
  /* merge the two increasing sequences: fixed vertices, and default pins
   * of components without one */
  int32_t i = 0;
  for (int32_t v = 0; v < s->nv; v++) {
    int fixed = s->mode[v] != SM_FREE || (hold && hold[v]);
    while (i < ndp && dp[i] < v)
      i++;
    int gauge = i < ndp && dp[i] == v && (t->comp[v] < 0 || (nofix && nofix[t->comp[v]]));
    if (fixed || gauge) pins[np++] = v;
  }
  for (int32_t k = 0; k < np; k++)
    memcpy(pin_pos + 3 * (size_t)k, Y + 3 * (size_t)pins[k], 3 * sizeof(double));
  return np;
}

/* ---- implicit ------------------------------------------------------------ */

static int implicit_pass(lam_ctx *ctx, const sm_setup *s, const lam_domain *d, double t_rel,
                         double *Y, double *Z) {
  int st = LAM_OK;
  int32_t nv = s->nv, nf = s->nf;
  const lam_topology *t = lam_domain_topology(d);
  const uint8_t *kept = lam_domain_kept(d);
  const double *area = lam_domain_areas(d);
  int32_t nc = t->ncomp;
  lam_solver *sv = NULL;
  double *mass = lam__calloc(ctx, (size_t)nv, sizeof *mass, "lumped mass");
  double *b = lam__alloc(ctx, (size_t)nv, 3 * sizeof *b, "smoothing right-hand side");
  double *h = lam__alloc(ctx, (size_t)nc + 1, sizeof *h, "component edge lengths");
  int32_t *npin_c = lam__calloc(ctx, (size_t)nc + 1, sizeof *npin_c, "component pin counts");
  int32_t *nv_c = lam__calloc(ctx, (size_t)nc + 1, sizeof *nv_c, "component sizes");
  int32_t *pins = lam__alloc(ctx, (size_t)nv, sizeof *pins, "fixed vertices");
  double *pin_pos = lam__alloc(ctx, (size_t)nv, 3 * sizeof *pin_pos, "fixed positions");
  if (!mass || !b || !h || !npin_c || !nv_c || !pins || !pin_pos) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  LAM_TRY(st = comp_mean_edge(ctx, t, s->F, nf, kept, Y, h));
  for (int32_t f = 0; f < nf; f++) {
    if (!kept[f]) continue;
    for (int k = 0; k < 3; k++)
      mass[s->F[3 * (size_t)f + k]] += area[f] / 3;
  }
  /* islands (components the domain pins whole) stay where they are: every
   * one of their vertices is a default pin, a normal component has one */
  int32_t ndp;
  const int32_t *dp = lam_domain_pins(d, &ndp);
  for (int32_t v = 0; v < nv; v++)
    if (t->comp[v] >= 0) nv_c[t->comp[v]]++;
  for (int32_t i = 0; i < ndp; i++)
    if (t->comp[dp[i]] >= 0) npin_c[t->comp[dp[i]]]++;
  int32_t np = 0;
  for (int32_t v = 0; v < nv; v++) {
    int32_t c = t->comp[v];
    int fix = c < 0 || s->mode[v] != SM_FREE || (nv_c[c] > 1 && npin_c[c] == nv_c[c]);
    if (fix) {
      pins[np] = v;
      memcpy(pin_pos + 3 * (size_t)np, Y + 3 * (size_t)v, 3 * sizeof(double));
      np++;
      mass[v] = 1; /* pinned rows are not solved; keep the mass positive */
    } else {
      mass[v] /= t_rel * h[c] * h[c];
    }
    for (int k = 0; k < 3; k++)
      b[3 * (size_t)v + k] = mass[v] * Y[3 * (size_t)v + k];
  }
  lam_solver_opts so;
  lam_solver_opts_default(&so);
  so.reuse = 1; /* same connectivity every pass */
  LAM_TRY(st = lam_solver_new_screened(ctx, &sv, d, mass, 1.0, pins, np, &so));
  LAM_TRY(st = lam_solver_solve(ctx, sv, b, pin_pos, Z, NULL));
  memcpy(Y, Z, 3 * sizeof(double) * (size_t)nv);
  st = LAM_OK;
cleanup:
  lam_solver_free(sv);
  free(mass);
  free(b);
  free(h);
  free(npin_c);
  free(nv_c);
  free(pins);
  free(pin_pos);
  return st;
}

/* ---- normal filtering (poisson, bilateral) ---------------------------------- */

/* Filtered normals out (#F by 3) of the kept triangles of domain d (surface
 * Y), sigma_c = sigma h_c per component, normal-space sigma_n (0 = off);
 * triangles outside the region (inside[f] == 0) keep their normal. */
static int filter_normals(lam_ctx *ctx, const sm_setup *s, const lam_domain *d, double sigma,
                          double sigma_n, const uint8_t *inside, const double *Y, double *out) {
  int st = LAM_OK;
  int32_t nf = s->nf;
  const lam_topology *t = lam_domain_topology(d);
  const uint8_t *kept = lam_domain_kept(d);
  const double *nrm = lam_domain_normals(d);
  lam__phash ph = {0, NULL, NULL, 0, {0, 0, 0}};
  double *h = lam__alloc(ctx, (size_t)t->ncomp + 1, sizeof *h, "component edge lengths");
  double *cen = lam__alloc(ctx, (size_t)nf + 1, 3 * sizeof *cen, "centroids");
  double *sig = lam__alloc(ctx, (size_t)nf + 1, sizeof *sig, "filter sigmas");
  int32_t *comp = lam__alloc(ctx, (size_t)nf + 1, sizeof *comp, "triangle components");
  if (!h || !cen || !sig || !comp) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  LAM_TRY(st = comp_mean_edge(ctx, t, s->F, nf, kept, Y, h));
  double smax = 0;
  for (int32_t f = 0; f < nf; f++) {
    const int32_t *tri = s->F + 3 * (size_t)f;
    for (int k = 0; k < 3; k++)
      cen[3 * (size_t)f + k] =
          (Y[3 * (size_t)tri[0] + k] + Y[3 * (size_t)tri[1] + k] + Y[3 * (size_t)tri[2] + k]) / 3;
    int32_t c = kept[f] ? t->comp[tri[0]] : -1;
    comp[f] = c >= 0 && h[c] > 0 ? c : -1;
    sig[f] = comp[f] >= 0 ? sigma * h[c] : 1;
    if (comp[f] >= 0) smax = fmax(smax, sig[f]);
  }
  if (!(smax > 0)) smax = 1;
  LAM_TRY(st = lam__phash_build(ctx, &ph, nf, cen, SM_SUPPORT * smax));
  lam__nfilter_in fi = {.nf = nf,
                        .c = cen,
                        .n = nrm,
                        .area = lam_domain_areas(d),
                        .comp = comp,
                        .sigma = sig,
                        .sigma_n = sigma_n,
                        .support = SM_SUPPORT,
                        .nbuckets = ph.nbuckets,
                        .off = ph.off,
                        .tri = ph.ids,
                        .cell = ph.cell,
                        .lo = {ph.lo[0], ph.lo[1], ph.lo[2]}};
  LAM_TRY(st = lam__k_nfilter(ctx, &fi, out));
  if (inside)
    for (int32_t f = 0; f < nf; f++)
      if (!inside[f]) memcpy(out + 3 * (size_t)f, nrm + 3 * (size_t)f, 3 * sizeof(double));
cleanup:
  lam__phash_free(&ph);
  free(h);
  free(cen);
  free(sig);
  free(comp);
  return st;
}

/* ---- poisson (two-step) --------------------------------------------------- */

static int poisson_pass(lam_ctx *ctx, const sm_setup *s, const lam_domain *d,
                        const lam_smooth_opts *o, const uint8_t *inside, double *Y, double *Z) {
  int st = LAM_OK;
  int32_t nv = s->nv, nf = s->nf;
  const lam_topology *t = lam_domain_topology(d);
  int32_t nc = t->ncomp;
  lam_solver *sv = NULL;
  double *nf3 = lam__alloc(ctx, (size_t)nf + 1, 3 * sizeof *nf3, "filtered normals");
  double *W = lam__alloc(ctx, (size_t)nf + 1, 9 * sizeof *W, "rotated gradients");
  double *b = lam__alloc(ctx, (size_t)nv, 3 * sizeof *b, "divergence");
  int32_t *pins = lam__alloc(ctx, (size_t)nv, sizeof *pins, "fixed vertices");
  double *pin_pos = lam__alloc(ctx, (size_t)nv, 3 * sizeof *pin_pos, "fixed positions");
  uint8_t *nofix = lam__alloc(ctx, (size_t)nc + 1, 1, "components without fixed vertices");
  double *mean = lam__calloc(ctx, (size_t)nc + 1, 6 * sizeof *mean, "component means");
  int32_t *cnt = lam__calloc(ctx, (size_t)nc + 1, sizeof *cnt, "component counts");
  if (!nf3 || !W || !b || !pins || !pin_pos || !nofix || !mean || !cnt) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  LAM_TRY(st = filter_normals(ctx, s, d, o->sigma, o->sigma_n, inside, Y, nf3));
  LAM_TRY(st = lam__k_rotate(ctx, nf, lam_domain_normals(d), nf3, W));
  LAM_TRY(st = lam_domain_divergence(ctx, d, W, b));
  int32_t np = solve_pins(s, d, NULL, Y, pins, pin_pos, nofix);
  lam_solver_opts so;
  lam_solver_opts_default(&so);
  LAM_TRY(st = lam_solver_new(ctx, &sv, d, pins, np, &so));
  LAM_TRY(st = lam_solver_solve(ctx, sv, b, pin_pos, Z, NULL));
  /* components held only by their gauge pin: keep their vertex mean */
  for (int32_t v = 0; v < nv; v++) {
    int32_t c = t->comp[v];
    if (c < 0 || !nofix[c]) continue;
    cnt[c]++;
    for (int k = 0; k < 3; k++) {
      mean[6 * (size_t)c + k] += Y[3 * (size_t)v + k];
      mean[6 * (size_t)c + 3 + k] += Z[3 * (size_t)v + k];
    }
  }
  for (int32_t v = 0; v < nv; v++) {
    int32_t c = t->comp[v];
    for (int k = 0; k < 3; k++) {
      double sh =
          c >= 0 && nofix[c] ? (mean[6 * (size_t)c + k] - mean[6 * (size_t)c + 3 + k]) / cnt[c] : 0;
      Y[3 * (size_t)v + k] = Z[3 * (size_t)v + k] + sh;
    }
  }
  st = LAM_OK;
cleanup:
  lam_solver_free(sv);
  free(nf3);
  free(W);
  free(b);
  free(pins);
  free(pin_pos);
  free(nofix);
  free(mean);
  free(cnt);
  return st;
}

/* ---- taubin ---------------------------------------------------------------- */

static void umbrella_step(const sm_setup *s, double *Y, double *Z, double lam) {
  int64_t nv = s->nv;
#pragma omp parallel for schedule(static)
  for (int64_t v = 0; v < nv; v++) {
    double *z = Z + 3 * v;
    const double *y = Y + 3 * v;
    int32_t a = s->aoff[v], e = s->aoff[v + 1];
    if (s->mode[v] != SM_FREE || e == a) {
      memcpy(z, y, 3 * sizeof(double));
      continue;
    }
    double m[3] = {0, 0, 0};
    for (int32_t i = a; i < e; i++)
      for (int k = 0; k < 3; k++)
        m[k] += Y[3 * (size_t)s->adj[i] + k];
    for (int k = 0; k < 3; k++)
      z[k] = y[k] + lam * (m[k] / (e - a) - y[k]);
  }
  memcpy(Y, Z, 3 * sizeof(double) * (size_t)nv);
}

/* ---- bilateral ------------------------------------------------------------- */

#define SM_VERTEX_STEPS 10 /* vertex updates per filtered normal field */

/* Bilateral normal filtering, then SM_VERTEX_STEPS vertex updates that fit
 * each FREE vertex to the planes of its triangles (filtered normal through
 * the current centroid): x += sum_f n'_f (n'_f . (c_f - x)) / #f. */
static int bilateral_pass(lam_ctx *ctx, const sm_setup *s, const lam_domain *d,
                          const lam_smooth_opts *o, const uint8_t *inside, double *Y, double *Z) {
  int32_t nv = s->nv;
  const lam_topology *t = lam_domain_topology(d);
  const uint8_t *kept = lam_domain_kept(d);
  double *nf3 = lam__alloc(ctx, (size_t)s->nf + 1, 3 * sizeof *nf3, "filtered normals");
  if (!nf3) return LAM_ENOMEM;
  int st = filter_normals(ctx, s, d, o->sigma, o->sigma_n, inside, Y, nf3);
  for (int step = 0; st == LAM_OK && step < SM_VERTEX_STEPS; step++) {
#pragma omp parallel for schedule(static)
    for (int64_t v = 0; v < nv; v++) {
      double *z = Z + 3 * v;
      const double *y = Y + 3 * v;
      double acc[3] = {0, 0, 0};
      int cnt = 0;
      for (int32_t i = t->vt_off[v]; s->mode[v] == SM_FREE && i < t->vt_off[v + 1]; i++) {
        int32_t f = t->vt[i] / 3;
        if (!kept[f]) continue;
        const int32_t *tri = s->F + 3 * (size_t)f;
        const double *n = nf3 + 3 * (size_t)f;
        double dd = 0;
        for (int k = 0; k < 3; k++)
          dd +=
              n[k] *
              ((Y[3 * (size_t)tri[0] + k] + Y[3 * (size_t)tri[1] + k] + Y[3 * (size_t)tri[2] + k]) /
                   3 -
               y[k]);
        for (int k = 0; k < 3; k++)
          acc[k] += n[k] * dd;
        cnt++;
      }
      for (int k = 0; k < 3; k++)
        z[k] = y[k] + (cnt ? acc[k] / cnt : 0);
    }
    memcpy(Y, Z, 3 * sizeof(double) * (size_t)nv);
  }
  free(nf3);
  return st;
}

/* ---- membrane and thin plate ------------------------------------------------ */

/* The components a membrane / thin plate cannot solve: no fixed vertex and
 * not pinned whole by the domain. */
static int check_fixed(lam_ctx *ctx, const lam_domain *d, const uint8_t *nofix,
                       const lam_smooth_opts *o) {
  const lam_topology *t = lam_domain_topology(d);
  lam_domain_info di;
  lam_domain_get_info(d, &di);
  int32_t ndp;
  const int32_t *dp = lam_domain_pins(d, &ndp);
  for (int32_t c = 0; c < t->ncomp; c++) {
    if (!nofix[c]) continue;
    int32_t pinned = 0, size = 0;
    for (int32_t i = 0; i < ndp; i++)
      pinned += t->comp[dp[i]] == c;
    for (int32_t v = 0; v < t->nv; v++)
      size += t->comp[v] == c;
    int region = o->region && o->region->kind != LAM_REGION_ALL;
    if (pinned < size)
      return LAM_ERROR(ctx, LAM_EINVAL,
                       "%s: connected component %d (%d vertices) has no fixed vertex (%s): its "
                       "%s surface would collapse to a point; give %s, or a mesh with a boundary",
                       lam_smoother_name(o->kind), (int)c, (int)size,
                       region ? "a closed surface the region covers whole"
                              : "a closed surface and no region",
                       o->kind == LAM_SMOOTH_MEMBRANE ? "harmonic" : "thin-plate",
                       region ? "a region that leaves part of it out" : "a region");
  }
  return LAM_OK;
}

static int membrane_solve(lam_ctx *ctx, const sm_setup *s, const lam_domain *d,
                          const lam_smooth_opts *o, double *Y, double *Z) {
  int st = LAM_OK;
  int32_t nv = s->nv, nc = lam_domain_topology(d)->ncomp;
  lam_solver *sv = NULL;
  int32_t *pins = lam__alloc(ctx, (size_t)nv, sizeof *pins, "fixed vertices");
  double *pin_pos = lam__alloc(ctx, (size_t)nv, 3 * sizeof *pin_pos, "fixed positions");
  double *b = lam__calloc(ctx, (size_t)nv, 3 * sizeof *b, "zero right-hand side");
  uint8_t *nofix = lam__alloc(ctx, (size_t)nc + 1, 1, "components without fixed vertices");
  if (!pins || !pin_pos || !b || !nofix) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  int32_t np = solve_pins(s, d, NULL, Y, pins, pin_pos, nofix);
  LAM_TRY(st = check_fixed(ctx, d, nofix, o));
  lam_solver_opts so;
  lam_solver_opts_default(&so);
  LAM_TRY(st = lam_solver_new(ctx, &sv, d, pins, np, &so));
  LAM_TRY(st = lam_solver_solve(ctx, sv, b, pin_pos, Z, NULL));
  memcpy(Y, Z, 3 * sizeof(double) * (size_t)nv);
  st = LAM_OK;
cleanup:
  lam_solver_free(sv);
  free(pins);
  free(pin_pos);
  free(b);
  free(nofix);
  return st;
}

/* Mixed Voronoi area of each vertex (Meyer et al. 2003) on surface Y, kept
 * triangles of d only. */
static void mixed_mass(const sm_setup *s, const lam_domain *d, const double *Y, double *mass) {
  const uint8_t *kept = lam_domain_kept(d);
  const double *area = lam_domain_areas(d);
  for (int32_t v = 0; v < s->nv; v++)
    mass[v] = 0;
  for (int32_t f = 0; f < s->nf; f++) {
    if (!kept[f]) continue;
    const int32_t *tri = s->F + 3 * (size_t)f;
    double e[3][3], l2[3], dt[3]; /* e[c] = edge opposite corner c; dt[c] = dot at corner c */
    for (int c = 0; c < 3; c++) {
      const double *a = Y + 3 * (size_t)tri[(c + 1) % 3], *b = Y + 3 * (size_t)tri[(c + 2) % 3];
      for (int k = 0; k < 3; k++)
        e[c][k] = b[k] - a[k];
      l2[c] = e[c][0] * e[c][0] + e[c][1] * e[c][1] + e[c][2] * e[c][2];
    }
    for (int c = 0; c < 3; c++) { /* angle at c between edges e[c+2] (c->c+1) and -e[c+1] */
      const double *u = e[(c + 2) % 3], *w = e[(c + 1) % 3];
      dt[c] = -(u[0] * w[0] + u[1] * w[1] + u[2] * w[2]);
    }
    int obtuse = -1;
    for (int c = 0; c < 3; c++)
      if (dt[c] < 0) obtuse = c;
    double A = area[f];
    for (int c = 0; c < 3; c++) {
      double add;
      if (obtuse >= 0) {
        add = obtuse == c ? A / 2 : A / 4;
      } else {
        /* (|e_{c,c+1}|^2 cot(c+2) + |e_{c,c+2}|^2 cot(c+1)) / 8, cot = dot / 2A */
        int c1 = (c + 1) % 3, c2 = (c + 2) % 3;
        add = (l2[c2] * dt[c2] + l2[c1] * dt[c1]) / (2 * A) / 8;
      }
      mass[tri[c]] += add;
    }
  }
}

static int cm_status(lam_ctx *ctx, cholmod_common *cm, const char *what) {
  if (cm->status == CHOLMOD_OK) return LAM_OK;
  return LAM_ERROR_BACKEND(ctx, cm->status == CHOLMOD_OUT_OF_MEMORY ? LAM_ENOMEM : LAM_ESOLVER,
                           cm->status, "thin plate: CHOLMOD %s failed (status %d%s)", what,
                           cm->status,
                           cm->status == CHOLMOD_NOT_POSDEF ? ", not positive definite" : "");
}

/* A FREE vertex next to the mesh boundary: the thin plate holds that first
 * ring (positions and slopes at the boundary). */
static int plate_ring(const sm_setup *s, int32_t v) {
  if (s->mode[v] != SM_FREE) return 0;
  for (int32_t i = s->aoff[v]; i < s->aoff[v + 1]; i++)
    if (s->mbdy[s->adj[i]]) return 1;
  return 0;
}

static int thinplate_solve(lam_ctx *ctx, const sm_setup *s, const lam_domain *d,
                           const lam_smooth_opts *o, double *Y) {
  int st = LAM_OK;
  int32_t nv = s->nv, nc = lam_domain_topology(d)->ncomp;
  cholmod_common cm;
  cholmod_l_start(&cm);
  cm.print = 0;
  cholmod_sparse *A = NULL;
  cholmod_factor *Lf = NULL;
  cholmod_dense *B = NULL, *X = NULL;
  uint8_t *hold = lam__calloc(ctx, (size_t)nv, 1, "held ring");
  uint8_t *nofix = lam__alloc(ctx, (size_t)nc + 1, 1, "components without fixed vertices");
  int32_t *pins = lam__alloc(ctx, (size_t)nv, sizeof *pins, "fixed vertices");
  double *pin_pos = lam__alloc(ctx, (size_t)nv, 3 * sizeof *pin_pos, "fixed positions");
  double *mass = lam__alloc(ctx, (size_t)nv, sizeof *mass, "mixed mass");
  int64_t *roff = lam__calloc(ctx, (size_t)nv + 1, sizeof *roff, "stiffness rows");
  int64_t *rcur = lam__alloc(ctx, (size_t)nv + 1, sizeof *rcur, "stiffness cursors");
  int64_t *fid = lam__alloc(ctx, (size_t)nv, sizeof *fid, "free ids");
  double *acc = lam__calloc(ctx, (size_t)nv, sizeof *acc, "column accumulator");
  int32_t *mark = lam__alloc(ctx, (size_t)nv, sizeof *mark, "column marks");
  int32_t *list = lam__alloc(ctx, (size_t)nv, sizeof *list, "column rows");
  int64_t *ri = NULL, *cp = NULL, *ci = NULL;
  double *rx = NULL, *cx = NULL;
  if (!hold || !nofix || !pins || !pin_pos || !mass || !roff || !rcur || !fid || !acc || !mark ||
      !list) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t v = 0; v < nv; v++)
    hold[v] = (uint8_t)plate_ring(s, v);
  int32_t np = solve_pins(s, d, hold, Y, pins, pin_pos, nofix);
  LAM_TRY(st = check_fixed(ctx, d, nofix, o));
  mixed_mass(s, d, Y, mass);
  /* full symmetric L by rows from the domain's upper triangle */
  const int64_t *Lp = d->Lp, *Li = d->Li;
  const double *Lx = d->Lx;
  for (int32_t j = 0; j < nv; j++)
    for (int64_t k = Lp[j]; k < Lp[j + 1]; k++) {
      roff[Li[k] + 1]++;
      if (Li[k] != j) roff[j + 1]++;
    }
  for (int32_t v = 0; v < nv; v++)
    roff[v + 1] += roff[v];
  ri = lam__alloc(ctx, (size_t)roff[nv] + 1, sizeof *ri, "stiffness columns");
  rx = lam__alloc(ctx, (size_t)roff[nv] + 1, sizeof *rx, "stiffness values");
  if (!ri || !rx) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  memcpy(rcur, roff, sizeof *rcur * ((size_t)nv + 1));
  for (int32_t j = 0; j < nv; j++)
    for (int64_t k = Lp[j]; k < Lp[j + 1]; k++) {
      int64_t i = Li[k];
      ri[rcur[i]] = j;
      rx[rcur[i]++] = Lx[k];
      if (i != j) {
        ri[rcur[j]] = i;
        rx[rcur[j]++] = Lx[k];
      }
    }
  int64_t nfree = 0;
  int32_t pi = 0;
  for (int32_t v = 0; v < nv; v++) {
    if (pi < np && pins[pi] == v) {
      fid[v] = -1;
      pi++;
    } else {
      fid[v] = nfree++;
    }
    mark[v] = -1;
    if (!(mass[v] > 0)) mass[v] = 1; /* only on pinned vertices without kept triangles */
  }
  if (nfree == 0) goto cleanup;
  /* columns of B = L M^-1 L: column j = sum_k L[:,k] L[k,j] / m_k; the free
   * columns give the upper triangle of B_ff, the fixed ones the right-hand
   * side -B_fc Y_c */
  size_t cap = 0, used = 0;
  cp = lam__alloc(ctx, (size_t)nfree + 1, sizeof *cp, "thin-plate columns");
  B = cholmod_l_zeros((size_t)nfree, 3, CHOLMOD_REAL, &cm);
  if (!cp || !B) {
    st = cp ? cm_status(ctx, &cm, "allocation") : LAM_ENOMEM;
    goto cleanup;
  }
  double *bx = B->x;
  for (int32_t j = 0; j < nv; j++) {
    int32_t nl = 0;
    for (int64_t a = roff[j]; a < roff[j + 1]; a++) {
      int64_t k = ri[a];
      double lkj = rx[a] / mass[k];
      for (int64_t q = roff[k]; q < roff[k + 1]; q++) {
        int64_t i = ri[q];
        if (fid[i] < 0) continue;
        if (mark[i] != j) {
          mark[i] = j;
          acc[i] = 0;
          list[nl++] = (int32_t)i;
        }
        acc[i] += rx[q] * lkj;
      }
    }
    if (fid[j] < 0) {
      for (int32_t l = 0; l < nl; l++)
        for (int c = 0; c < 3; c++)
          bx[fid[list[l]] + c * nfree] -= acc[list[l]] * Y[3 * (size_t)j + c];
      continue;
    }
    cp[fid[j]] = (int64_t)used;
    if (used + (size_t)nl > cap) {
      size_t nc2 = (cap + (size_t)nl) * 2 + 64;
      int64_t *ci2 = realloc(ci, nc2 * sizeof *ci2);
      if (!ci2) {
        st = LAM_ERROR(ctx, LAM_ENOMEM, "out of memory for the thin-plate matrix");
        goto cleanup;
      }
      ci = ci2;
      double *cx2 = realloc(cx, nc2 * sizeof *cx2);
      if (!cx2) {
        st = LAM_ERROR(ctx, LAM_ENOMEM, "out of memory for the thin-plate matrix");
        goto cleanup;
      }
      cx = cx2;
      cap = nc2;
    }
    /* rows in increasing free id (CHOLMOD wants sorted columns) */
    for (int32_t l = 1; l < nl; l++) {
      int32_t x = list[l], m = l;
      while (m > 0 && list[m - 1] > x) {
        list[m] = list[m - 1];
        m--;
      }
      list[m] = x;
    }
    for (int32_t l = 0; l < nl; l++)
      if (fid[list[l]] <= fid[j]) {
        ci[used] = fid[list[l]];
        cx[used++] = acc[list[l]];
      }
  }
  cp[nfree] = (int64_t)used;
  A = cholmod_l_allocate_sparse((size_t)nfree, (size_t)nfree, used, 1, 1, 1, CHOLMOD_REAL, &cm);
  if (!A) {
    st = cm_status(ctx, &cm, "allocation");
    goto cleanup;
  }
  memcpy(A->p, cp, sizeof *cp * ((size_t)nfree + 1));
  memcpy(A->i, ci, sizeof *ci * used);
  memcpy(A->x, cx, sizeof *cx * used);
  Lf = cholmod_l_analyze(A, &cm);
  if (!Lf) {
    st = cm_status(ctx, &cm, "analysis");
    goto cleanup;
  }
  cholmod_l_factorize(A, Lf, &cm);
  if (cm.status != CHOLMOD_OK || lam__cholmod_bad_pivot(Lf) >= 0) {
    if (cm.status == CHOLMOD_OK) cm.status = CHOLMOD_NOT_POSDEF;
    st = cm_status(ctx, &cm, "factorization");
    goto cleanup;
  }
  X = cholmod_l_solve(CHOLMOD_A, Lf, B, &cm);
  if (!X) {
    st = cm_status(ctx, &cm, "solve");
    goto cleanup;
  }
  const double *xx = X->x;
  for (int32_t v = 0; v < nv; v++)
    if (fid[v] >= 0)
      for (int c = 0; c < 3; c++)
        Y[3 * (size_t)v + c] = xx[fid[v] + c * nfree];
cleanup:
  cholmod_l_free_dense(&X, &cm);
  cholmod_l_free_dense(&B, &cm);
  cholmod_l_free_factor(&Lf, &cm);
  cholmod_l_free_sparse(&A, &cm);
  cholmod_l_finish(&cm);
  free(hold);
  free(nofix);
  free(pins);
  free(pin_pos);
  free(mass);
  free(roff);
  free(rcur);
  free(fid);
  free(acc);
  free(mark);
  free(list);
  free(ri);
  free(rx);
  free(cp);
  free(ci);
  free(cx);
  return st;
}

/* ---- the public entry ---------------------------------------------------- */

const char *lam_smoother_name(lam_smoother kind) {
  switch (kind) {
  case LAM_SMOOTH_IMPLICIT:
    return "implicit";
  case LAM_SMOOTH_POISSON:
    return "poisson";
  case LAM_SMOOTH_TAUBIN:
    return "taubin";
  case LAM_SMOOTH_BILATERAL:
    return "bilateral";
  case LAM_SMOOTH_MEMBRANE:
    return "membrane";
  case LAM_SMOOTH_THINPLATE:
    return "thinplate";
  }
  return "?";
}

void lam_smooth_opts_default(lam_smooth_opts *o, lam_smoother kind) {
  memset(o, 0, sizeof *o);
  o->kind = kind;
  o->iterations = kind == LAM_SMOOTH_TAUBIN ? 10 : kind == LAM_SMOOTH_BILATERAL ? 3 : 1;
  o->t = 1.0;
  o->sigma = 1.0;
  o->sigma_n = kind == LAM_SMOOTH_BILATERAL ? 0.35 : 0.0;
  o->lambda = 0.5;
  o->mu = -0.51;
  o->bdy = 0;
  o->region = NULL;
}

#define LAM__MAX_ITER 1000

static int check_opts(lam_ctx *ctx, const lam_smooth_opts *o) {
  const char *n = lam_smoother_name(o->kind);
  if (!strcmp(n, "?")) return LAM_ERROR(ctx, LAM_EINVAL, "unknown smoother %d", (int)o->kind);
  int one = o->kind == LAM_SMOOTH_MEMBRANE || o->kind == LAM_SMOOTH_THINPLATE;
  if (o->iterations < 1 || o->iterations > (one ? 1 : LAM__MAX_ITER))
    return LAM_ERROR(ctx, LAM_EINVAL, "%s: iterations %d outside [1, %d]", n, o->iterations,
                     one ? 1 : LAM__MAX_ITER);
  if (o->kind == LAM_SMOOTH_IMPLICIT && (!(o->t >= LAM_SMOOTH_T_MIN) || !isfinite(o->t)))
    return LAM_ERROR(ctx, LAM_EINVAL, "time step %g (mean-edge^2 units) must be finite and >= %g",
                     o->t, LAM_SMOOTH_T_MIN);
  if ((o->kind == LAM_SMOOTH_POISSON || o->kind == LAM_SMOOTH_BILATERAL) &&
      (!(o->sigma >= LAM_SMOOTH_T_MIN) || o->sigma > LAM_SMOOTH_T_MAX))
    return LAM_ERROR(ctx, LAM_EINVAL, "%s: sigma %g must be in [%g, %g] (mean-edge units)", n,
                     o->sigma, LAM_SMOOTH_T_MIN, LAM_SMOOTH_T_MAX);
  if (!(o->sigma_n >= 0) || !isfinite(o->sigma_n))
    return LAM_ERROR(ctx, LAM_EINVAL, "%s: sigma_n %g must be finite and >= 0", n, o->sigma_n);
  if (o->kind == LAM_SMOOTH_TAUBIN &&
      (!(o->lambda > 0) || !(o->lambda < 1) || !(o->mu < -o->lambda) || !(o->mu > -1)))
    return LAM_ERROR(ctx, LAM_EINVAL,
                     "taubin: need 0 < lambda < 1 and -1 < mu < -lambda (got lambda %g, mu %g)",
                     o->lambda, o->mu);
  if (o->bdy != 0 && o->bdy != 1)
    return LAM_ERROR(ctx, LAM_EINVAL, "%s: bdy %d must be 0 or 1", n, o->bdy);
  return LAM_OK;
}

int lam__smooth(lam_ctx *ctx, const lam_mesh *m, const lam_smooth_opts *o, const uint8_t *inside,
                double *Y, uint8_t *moved) {
  int st = check_opts(ctx, o);
  if (st) return st;
  for (size_t k = 0; k < 3 * (size_t)m->nv; k++)
    if (!isfinite(Y[k]))
      return LAM_ERROR(ctx, LAM_ENONFINITE, "vertex %zu has a coordinate that is not finite",
                       k / 3);
  sm_setup s;
  if ((st = setup_new(ctx, &s, m, inside, o->bdy)) < 0) return st;
  int32_t nv = m->nv, dropped_max = 0;
  int wst = LAM_OK;
  lam_domain *d = NULL;
  double *Z = lam__alloc(ctx, (size_t)nv + 1, 3 * sizeof *Z, "smoothing scratch");
  if (!Z) {
    st = LAM_ENOMEM;
    goto done;
  }
  for (int it = 0; it < o->iterations; it++) {
    if (o->bdy) {
      curve_step(&s, Y, Z, 0.5);
      curve_step(&s, Y, Z, -0.51);
    }
    if (o->kind == LAM_SMOOTH_TAUBIN) {
      umbrella_step(&s, Y, Z, o->lambda);
      umbrella_step(&s, Y, Z, o->mu);
      continue;
    }
    lam_mesh cur = {nv, m->nf, Y, m->F};
    if ((st = lam_domain_new(ctx, &d, &cur, NULL)) < 0) goto done;
    lam_domain_info di;
    lam_domain_get_info(d, &di);
    if (di.dropped > dropped_max) dropped_max = di.dropped;
    switch (o->kind) {
    case LAM_SMOOTH_IMPLICIT:
      st = implicit_pass(ctx, &s, d, o->t, Y, Z);
      break;
    case LAM_SMOOTH_POISSON:
      st = poisson_pass(ctx, &s, d, o, inside, Y, Z);
      break;
    case LAM_SMOOTH_BILATERAL:
      st = bilateral_pass(ctx, &s, d, o, inside, Y, Z);
      break;
    case LAM_SMOOTH_MEMBRANE:
      st = membrane_solve(ctx, &s, d, o, Y, Z);
      break;
    default:
      st = thinplate_solve(ctx, &s, d, o, Y);
      break;
    }
    lam_domain_free(d);
    d = NULL;
    if (st < 0) goto done;
  }
  if (moved) {
    for (int32_t v = 0; v < nv; v++)
      moved[v] = s.mode[v] != SM_FIXED;
    if (o->kind == LAM_SMOOTH_THINPLATE)
      for (int32_t v = 0; v < nv; v++)
        if (plate_ring(&s, v)) moved[v] = 0;
  }
  st = LAM_OK;
  if (dropped_max)
    wst = LAM_ERROR(ctx, LAM_WDEGENERATE,
                    "%s: up to %d of %d triangles were degenerate on an intermediate surface and "
                    "left out of a pass",
                    lam_smoother_name(o->kind), (int)dropped_max, (int)m->nf);
done:
  lam_domain_free(d);
  free(Z);
  setup_free(&s);
  return st < 0 ? st : wst;
}

int lam_smooth(lam_ctx *ctx, const lam_mesh *m, const lam_smooth_opts *o, double *Y,
               uint8_t *moved) {
  if (!m || !o || !Y) return LAM_ERROR(ctx, LAM_EINVAL, "smoothing needs a mesh, options and Y");
  int st = LAM_OK;
  uint8_t *inside = NULL;
  double *w = NULL;
  lam_domain *d = NULL;
  if (o->region && o->region->kind != LAM_REGION_ALL) {
    lam_region hard = *o->region;
    hard.falloff = 0;
    inside = lam__alloc(ctx, (size_t)m->nf + 1, 1, "region triangles");
    w = lam__alloc(ctx, (size_t)m->nf + 1, sizeof *w, "region weights");
    if (!inside || !w) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
    LAM_TRY(st = lam_domain_new(ctx, &d, m, NULL));
    LAM_TRY(st = lam_region_weights(ctx, d, &hard, w));
    for (int32_t f = 0; f < m->nf; f++)
      inside[f] = w[f] >= 1;
  }
  if (Y != m->V) memcpy(Y, m->V, 3 * sizeof(double) * (size_t)m->nv);
  st = lam__smooth(ctx, m, o, inside, Y, moved);
cleanup:
  lam_domain_free(d);
  free(inside);
  free(w);
  return st;
}
