/*
 * domain.c — the domain of a mesh: per-triangle geometry (areas, normals,
 * hat gradients, frames, clamped cotangent element matrices), the
 * vertex->triangle incidence and components after dropping degenerate
 * triangles, the cotan stiffness L and the default gauge (DESIGN.md §2).
 *
 * L is assembled directly in compressed-column form (upper triangle, as
 * CHOLMOD's stype = 1 wants) from the per-triangle cotangents and the
 * incidence: per column (vertex) v, the rows are the vertices of v's kept
 * triangles. One counting pass per column, a prefix sum, one fill pass with
 * sorted rows and summed values. Columns are independent, so both passes run
 * in parallel and the result does not depend on the thread count.
 *   L_uv = -1/2 sum over kept triangles with edge uv of the cot opposite uv,
 *   L_vv = -sum_{u != v} L_uv  (rows sum to zero: constants are in the kernel).
 */
#include "domain_priv.h"
#include "kernels/kernels.h"
#include "kernels/levels.h"

#include <math.h>
#include <omp.h>
#include <stdio.h>

void lam_domain_opts_default(lam_domain_opts *o) {
  o->degenerate_eps = 1e-8;
  o->cot_max = 57.289961630759424687; /* cot(1 degree) */
}

void lam_domain_free(lam_domain *d) {
  if (!d) return;
  lam_mesh_free(d->mesh);
  lam_topology_free(d->topo);
  free(d->area);
  free(d->normal);
  free(d->grad);
  free(d->tgrad);
  free(d->tdiv);
  free(d->frame);
  free(d->cot);
  free(d->g);
  free(d->flags);
  free(d->kept);
  free(d->Lp);
  free(d->Li);
  free(d->Lx);
  free(d->pins);
  free(d);
}

static int validate(lam_ctx *ctx, const lam_mesh *m) {
  if (m->nv < 0 || m->nf < 0)
    return LAM_ERROR(ctx, LAM_EINVAL, "mesh has negative counts (%d vertices, %d faces)",
                     (int)m->nv, (int)m->nf);
  if (m->nv == 0 || m->nf == 0)
    return LAM_ERROR(ctx, LAM_EEMPTY, "mesh has no faces (%d vertices, %d faces)",
                     (int)m->nv, (int)m->nf);
  for (int32_t f = 0; f < m->nf; f++)
    for (int c = 0; c < 3; c++) {
      int32_t v = m->F[3 * (size_t)f + c];
      if (v < 0 || v >= m->nv)
        return LAM_ERROR(ctx, LAM_EINDEX, "face %d uses vertex %d of %d", (int)f,
                         (int)v, (int)m->nv);
    }
  double big = 0, lo[3], hi[3];
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = m->V + 3 * (size_t)v;
    if (!isfinite(p[0]) || !isfinite(p[1]) || !isfinite(p[2]))
      return LAM_ERROR(ctx, LAM_ENONFINITE, "vertex %d has a non-finite coordinate (%g, %g, %g)",
                       (int)v, p[0], p[1], p[2]);
    big = fmax(big, fmax(fabs(p[0]), fmax(fabs(p[1]), fabs(p[2]))));
  }
  /* Areas squared are products of four coordinates: past 1e+-77 they
   * overflow or underflow, and well before that the cotangents lose their
   * digits. The range below leaves every real unit system room. */
  double diag = lam_mesh_bbox(m, lo, hi);
  if (big > LAM__COORD_MAX || (diag > 0 && diag < 1 / LAM__COORD_MAX))
    return LAM_ERROR(ctx, LAM_ENONFINITE,
                     "the mesh is out of range (largest coordinate %g, %g across): lamina "
                     "computes with coordinates up to %g and meshes at least %g across; "
                     "rescale it", big, diag, LAM__COORD_MAX, 1 / LAM__COORD_MAX);
  return LAM_OK;
}

/* ---- stiffness assembly ------------------------------------------------- */

/* Gathers the off-diagonal couplings of column v: key = (row << 32) | seq,
 * val[seq] = contribution, in incidence (= face) order. Returns the count. */
static int32_t gather_col(const lam_domain *d, int32_t v, uint64_t *key, double *val) {
  const lam_topology *t = d->topo;
  const int32_t *F = d->mesh->F;
  int32_t k = 0;
  for (int32_t i = t->vt_off[v]; i < t->vt_off[v + 1]; i++) {
    size_t e = (size_t)t->vt[i], f = e / 3;
    int c = (int)(e % 3), c1 = (c + 1) % 3, c2 = (c + 2) % 3;
    if (!d->kept[f]) continue;
    const double *w = d->cot + 3 * f;
    /* edge (c, c+1) is opposite corner c+2, edge (c, c+2) opposite c+1 */
    key[k] = ((uint64_t)(uint32_t)F[3 * f + c1] << 32) | (uint32_t)k;
    val[k] = -0.5 * w[c2];
    k++;
    key[k] = ((uint64_t)(uint32_t)F[3 * f + c2] << 32) | (uint32_t)k;
    val[k] = -0.5 * w[c1];
    k++;
  }
  return k;
}

static int cmp_u64(const void *a, const void *b) {
  uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
  return (x > y) - (x < y);
}

/* Keys are unique (seq in the low bits), so both sorts give one order. */
static void sort_keys(uint64_t *key, int32_t k) {
  if (k > 32) {
    qsort(key, (size_t)k, sizeof *key, cmp_u64);
    return;
  }
  for (int32_t i = 1; i < k; i++) {
    uint64_t x = key[i];
    int32_t j = i - 1;
    while (j >= 0 && key[j] > x) {
      key[j + 1] = key[j];
      j--;
    }
    key[j + 1] = x;
  }
}

static int assemble_L(lam_ctx *ctx, lam_domain *d) {
  int st = LAM_OK;
  const lam_topology *t = d->topo;
  int32_t nv = d->mesh->nv;
  int nthr = ctx->threads > 0 ? ctx->threads : 1;
  uint64_t *keys = NULL;
  double *vals = NULL;
  int32_t maxdeg = 0;
  for (int32_t v = 0; v < nv; v++)
    if (t->vt_off[v + 1] - t->vt_off[v] > maxdeg) maxdeg = t->vt_off[v + 1] - t->vt_off[v];
  size_t per = 2 * (size_t)maxdeg + 1, tot;
  if (lam__mul(per, (size_t)nthr, &tot))
    return LAM_ERROR(ctx, LAM_ENOMEM, "assembly scratch of %d threads x %zu overflows", nthr, per);
  keys = lam__alloc(ctx, tot, sizeof *keys, "stiffness assembly keys");
  vals = lam__alloc(ctx, tot, sizeof *vals, "stiffness assembly values");
  d->Lp = lam__alloc(ctx, (size_t)nv + 1, sizeof *d->Lp, "stiffness column pointers");
  if (!keys || !vals || !d->Lp) {
    st = LAM_ENOMEM;
    goto cleanup;
  }

  /* pass 1: entries per column = distinct rows u < v, plus the diagonal */
  d->Lp[0] = 0;
#pragma omp parallel num_threads(nthr)
  {
    uint64_t *key = keys + per * (size_t)omp_get_thread_num();
    double *val = vals + per * (size_t)omp_get_thread_num();
#pragma omp for schedule(dynamic, 512)
    for (int32_t v = 0; v < nv; v++) {
      int32_t k = gather_col(d, v, key, val), n = 1;
      sort_keys(key, k);
      for (int32_t i = 0; i < k; i++) {
        uint32_t u = (uint32_t)(key[i] >> 32);
        if ((int32_t)u < v && (i == 0 || (key[i - 1] >> 32) != u)) n++;
      }
      d->Lp[v + 1] = n;
    }
  }
  for (int32_t v = 0; v < nv; v++) d->Lp[v + 1] += d->Lp[v];

  size_t nnz = (size_t)d->Lp[nv];
  d->Li = lam__alloc(ctx, nnz, sizeof *d->Li, "stiffness row indices");
  d->Lx = lam__alloc(ctx, nnz, sizeof *d->Lx, "stiffness values");
  if (!d->Li || !d->Lx) {
    st = LAM_ENOMEM;
    goto cleanup;
  }

  /* pass 2: sorted rows, duplicates summed in face order; the diagonal is
   * minus the sum of the whole column's off-diagonals (u < v and u > v) */
#pragma omp parallel num_threads(nthr)
  {
    uint64_t *key = keys + per * (size_t)omp_get_thread_num();
    double *val = vals + per * (size_t)omp_get_thread_num();
#pragma omp for schedule(dynamic, 512)
    for (int32_t v = 0; v < nv; v++) {
      int32_t k = gather_col(d, v, key, val);
      sort_keys(key, k);
      int64_t p = d->Lp[v];
      double off = 0;
      for (int32_t i = 0; i < k;) {
        uint32_t u = (uint32_t)(key[i] >> 32);
        double s = 0;
        for (; i < k && (uint32_t)(key[i] >> 32) == u; i++) s += val[key[i] & 0xffffffffu];
        off += s;
        if ((int32_t)u < v) {
          d->Li[p] = u;
          d->Lx[p] = s;
          p++;
        }
      }
      d->Li[p] = v;
      d->Lx[p] = -off;
    }
  }
  d->info.nnz_L = (int64_t)nnz;

cleanup:
  free(keys);
  free(vals);
  return st;
}

/* ---- gauge ---------------------------------------------------------------- */

static int default_pins(lam_ctx *ctx, lam_domain *d) {
  int st = LAM_OK;
  const lam_topology *t = d->topo;
  const lam_mesh *m = d->mesh;
  int32_t nc = t->ncomp > 0 ? t->ncomp : 0;
  int32_t *lowest = lam__alloc(ctx, (size_t)nc + 1, sizeof *lowest, "component lowest vertices");
  double *carea = lam__calloc(ctx, (size_t)nc + 1, sizeof *carea, "component areas");
  uint8_t *island = lam__calloc(ctx, (size_t)nc + 1, 1, "island flags");
  uint8_t *pin = lam__calloc(ctx, (size_t)m->nv, 1, "pin marks");
  if (!lowest || !carea || !island || !pin) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t c = 0; c < nc; c++) lowest[c] = -1;

  double lo[3], hi[3], scale = lam_mesh_bbox(m, lo, hi);
  d->info.bbox_diag = scale;
  for (int k = 0; k < 3; k++) scale = fmax(scale, fmax(fabs(lo[k]), fabs(hi[k])));

  for (int32_t f = 0; f < m->nf; f++)
    if (d->kept[f]) carea[t->comp[m->F[3 * (size_t)f]]] += d->area[f];
  d->islands = 0;
  for (int32_t c = 0; c < nc; c++) {
    island[c] = carea[c] <= LAM__ISLAND_AREA_REL * scale * scale;
    d->islands += island[c];
  }

  int32_t np = 0, unref = 0, isl_v = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    int32_t c = t->comp[v];
    if (c < 0) {
      pin[v] = 1;
      unref++;
    } else if (island[c]) {
      pin[v] = 1;
      isl_v++;
    } else if (lowest[c] < 0) {
      lowest[c] = v; /* v ascending: the first seen is the lowest */
      pin[v] = 1;
    }
    np += pin[v];
  }
  d->pins = lam__alloc(ctx, (size_t)np, sizeof *d->pins, "default pins");
  if (!d->pins) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  d->npins = 0;
  for (int32_t v = 0; v < m->nv; v++)
    if (pin[v]) d->pins[d->npins++] = v;
  d->info.npins = np;
  d->info.islands = d->islands;
  d->info.unreferenced = unref;
  d->island_vertices = isl_v;

cleanup:
  free(lowest);
  free(carea);
  free(island);
  free(pin);
  return st;
}

/* ---- construction ------------------------------------------------------- */

int lam_domain_new(lam_ctx *ctx, lam_domain **out, const lam_mesh *m,
                   const lam_domain_opts *opts) {
  int st = LAM_OK;
  lam_domain *d = NULL;
  *out = NULL;
  if (!m) return LAM_ERROR(ctx, LAM_EINVAL, "mesh is NULL");
  lam_domain_opts o;
  if (opts) o = *opts;
  else lam_domain_opts_default(&o);
  if (!(o.degenerate_eps >= 0) || !isfinite(o.degenerate_eps))
    return LAM_ERROR(ctx, LAM_EINVAL, "degenerate_eps %g must be finite and >= 0",
                     o.degenerate_eps);
  /* cot_max = INFINITY is accepted: it disables the clamp */
  if (!(o.cot_max > 0))
    return LAM_ERROR(ctx, LAM_EINVAL, "cot_max %g must be > 0", o.cot_max);
  if ((st = validate(ctx, m)) < 0) return st;

  d = calloc(1, sizeof *d);
  if (!d) return LAM_ERROR(ctx, LAM_ENOMEM, "out of memory allocating a domain");
  d->opts = o;
  LAM_TRY(st = lam_mesh_copy(ctx, &d->mesh, m));
  size_t nf = (size_t)m->nf;
  d->area = lam__alloc(ctx, nf, sizeof(double), "triangle areas");
  d->normal = lam__alloc(ctx, nf, 3 * sizeof(double), "triangle normals");
  d->grad = lam__alloc(ctx, nf, 9 * sizeof(double), "hat gradients");
  d->frame = lam__alloc(ctx, nf, 9 * sizeof(double), "triangle frames");
  d->tgrad = lam__alloc(ctx, nf, 4 * sizeof(double), "tangent gradients");
  d->tdiv = lam__alloc(ctx, nf, 4 * sizeof(double), "tangent divergence rows");
  d->cot = lam__alloc(ctx, nf, 3 * sizeof(double), "cotangents");
  d->g = lam__alloc(ctx, nf, 9 * sizeof(double), "element divergence rows");
  d->flags = lam__alloc(ctx, nf, 1, "triangle flags");
  d->kept = lam__alloc(ctx, nf, 1, "kept mask");
  if (!d->area || !d->normal || !d->grad || !d->frame || !d->tgrad || !d->tdiv || !d->cot || !d->g ||
      !d->flags || !d->kept) {
    st = LAM_ENOMEM;
    goto cleanup;
  }

  double t0 = lam__now_ms();
  lam__geom_out go = {d->area, d->normal, d->grad, d->frame, d->cot, d->g, d->flags};
  LAM_TRY(st = lam__k_geometry(ctx, m->nv, d->mesh->V, m->nf, d->mesh->F, o.degenerate_eps,
                               o.cot_max, &go));
  lam__deform_tgrad(m->nf, d->grad, d->frame, d->tgrad, ctx->threads);
  lam__deform_tgrad(m->nf, d->g, d->frame, d->tdiv, ctx->threads);
  d->info.geometry_ms = lam__now_ms() - t0;

  int32_t dropped = 0, clamped = 0;
  for (size_t f = 0; f < nf; f++) {
    d->kept[f] = (d->flags[f] & LAM_TRI_KEPT) != 0;
    dropped += !d->kept[f];
    clamped += (d->flags[f] & LAM_TRI_CLAMPED) != 0;
  }
  d->info.nv = m->nv;
  d->info.nf = m->nf;
  d->info.dropped = dropped;
  d->info.clamped = clamped;
  if (dropped == m->nf) {
    st = LAM_ERROR(ctx, LAM_EEMPTY,
                   "all %d triangles are degenerate (2A <= %g * longest edge^2)", (int)m->nf,
                   o.degenerate_eps);
    goto cleanup;
  }

  t0 = lam__now_ms();
  LAM_TRY(st = lam_topology_new(ctx, &d->topo, d->mesh, d->kept));
  d->info.components = d->topo->ncomp;
  LAM_TRY(st = assemble_L(ctx, d));
  d->info.assemble_ms = lam__now_ms() - t0;
  LAM_TRY(st = default_pins(ctx, d));

  st = LAM_OK;
  if (dropped || clamped || d->islands) {
    /* one line naming only the treatments that happened */
    char msg[512];
    int n = 0;
    if (dropped)
      n += snprintf(msg + n, sizeof msg - n, "%d of %d triangles dropped (2A <= %g * longest edge^2)",
                    (int)dropped, (int)m->nf, o.degenerate_eps);
    if (clamped && n < (int)sizeof msg)
      n += snprintf(msg + n, sizeof msg - n, "%s%d of %d triangles clamped (|cot| > %g)",
                    n ? ", " : "", (int)clamped, (int)m->nf, o.cot_max);
    if (d->islands && n < (int)sizeof msg)
      /* "tiny" alone misled: a whole mesh far from the origin is one too */
      snprintf(msg + n, sizeof msg - n, "%s%d component%s (%d vertices) pinned whole, too small "
               "for double precision at their distance from the origin (translate the mesh "
               "near the origin if they are more than specks)",
               n ? ", " : "", (int)d->islands, d->islands > 1 ? "s" : "", (int)d->island_vertices);
    st = LAM_ERROR(ctx, LAM_WDEGENERATE, "%s", msg);
  }
  *out = d;
  return st;

cleanup:
  lam_domain_free(d);
  return st;
}

/* ---- getters and operators ---------------------------------------------- */

void lam_domain_get_info(const lam_domain *d, lam_domain_info *info) { *info = d->info; }
const lam_mesh *lam_domain_mesh(const lam_domain *d) { return d->mesh; }
const lam_topology *lam_domain_topology(const lam_domain *d) { return d->topo; }
const double *lam_domain_areas(const lam_domain *d) { return d->area; }
const double *lam_domain_normals(const lam_domain *d) { return d->normal; }
const double *lam_domain_gradients(const lam_domain *d) { return d->grad; }
const double *lam_domain_frames(const lam_domain *d) { return d->frame; }
const uint8_t *lam_domain_kept(const lam_domain *d) { return d->kept; }

const int32_t *lam_domain_pins(const lam_domain *d, int32_t *npins) {
  if (npins) *npins = d->npins;
  return d->pins;
}

int lam_domain_jacobian(lam_ctx *ctx, const lam_domain *d, const double *Y, double *J) {
  return lam__k_jacobian(ctx, d->mesh->nv, Y, d->mesh->nf, d->mesh->F, d->grad, J);
}

int lam_domain_divergence(lam_ctx *ctx, const lam_domain *d, const double *W, double *b) {
  return lam__k_divergence(ctx, d->mesh->nv, d->mesh->nf, d->topo->vt_off, d->topo->vt, d->g,
                           W, b);
}
