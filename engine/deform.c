/*
 * deform.c — deforming a base mesh (DESIGN.md §5 takes the result as P'):
 * global warps along an axis (taper, twist, bend), affine maps, and the
 * handle deformer.
 *
 * Warps (Barr 1984, "Global and local deformations of solid primitives"),
 * on the axis through the bounding-box centre c of X, t = (x_a - lo_a) / L,
 * L = hi_a - lo_a the box's extent along the axis a:
 *  - taper: the cross-section about the axis is scaled by a0 + (a1 - a0) t;
 *  - twist: rotated about the axis (right-handed) by a0 + (a1 - a0) t;
 *  - bend: the axis becomes a circular arc of radius R = L / a0 through c,
 *    tangent to the axis there, curving towards u = (a+1)%3: a point at
 *    offset s = x_a - c_a and height h = x_u - c_u goes to the angle
 *    phi = s / R on the circle of radius R - h about (c_a, c_u + R). Arc
 *    length is kept along the axis (h = 0), so the axis keeps its length L.
 */
#include "domain_priv.h"

#include <cholmod.h>
#include <inttypes.h>
#include <math.h>

/* ---- affine maps and warps --------------------------------------------- */

void lam_affine_apply(const double M[12], int32_t nv, const double *X, double *Y) {
  for (int32_t v = 0; v < nv; v++) {
    const double *x = X + 3 * (size_t)v;
    double p0 = x[0], p1 = x[1], p2 = x[2]; /* X and Y may alias */
    double *y = Y + 3 * (size_t)v;
    for (int r = 0; r < 3; r++)
      y[r] = M[4 * r] * p0 + M[4 * r + 1] * p1 + M[4 * r + 2] * p2 + M[4 * r + 3];
  }
}

int lam_warp_apply(lam_ctx *ctx, const lam_warp *w, int32_t nv, const double *X, double *Y) {
  static const char *const names[] = {"taper", "twist", "bend"};
  if (!w) return LAM_ERROR(ctx, LAM_EINVAL, "warp is NULL");
  if ((int)w->kind < LAM_WARP_TAPER || w->kind > LAM_WARP_BEND)
    return LAM_ERROR(ctx, LAM_EINVAL, "unknown warp kind %d", (int)w->kind);
  const char *name = names[w->kind];
  if (w->axis < 0 || w->axis > 2)
    return LAM_ERROR(ctx, LAM_EINVAL, "%s axis %d is not 0 (x), 1 (y) or 2 (z)", name, w->axis);
  if (!isfinite(w->a0) || !isfinite(w->a1))
    return LAM_ERROR(ctx, LAM_EINVAL, "%s parameters %g, %g are not finite", name, w->a0, w->a1);
  if (nv < 0) return LAM_ERROR(ctx, LAM_EINVAL, "vertex count %d is negative", (int)nv);
  if (nv == 0) return LAM_OK;

  const int a = w->axis, u = (a + 1) % 3, q = (a + 2) % 3;
  double lo[3], hi[3], c[3];
  lam_mesh view = {.nv = nv, .nf = 0, .V = (double *)X, .F = NULL};
  lam_mesh_bbox(&view, lo, hi);
  for (int k = 0; k < 3; k++) c[k] = 0.5 * (lo[k] + hi[k]);
  double L = hi[a] - lo[a];
  if (!(L > 0) || !isfinite(L))
    return LAM_ERROR(ctx, LAM_EINVAL, "%s along %c: the mesh's extent along that axis is %g",
                     name, "xyz"[a], L);
  const double R = w->a0 != 0 ? L / w->a0 : INFINITY;

  for (int32_t v = 0; v < nv; v++) {
    const double *x = X + 3 * (size_t)v;
    double p[3] = {x[0], x[1], x[2]};
    double t = (p[a] - lo[a]) / L, su = p[u] - c[u], sq = p[q] - c[q];
    switch (w->kind) {
    case LAM_WARP_TAPER: {
      double k = w->a0 + (w->a1 - w->a0) * t;
      p[u] = c[u] + k * su;
      p[q] = c[q] + k * sq;
      break;
    }
    case LAM_WARP_TWIST: {
      double th = w->a0 + (w->a1 - w->a0) * t, cs = cos(th), sn = sin(th);
      p[u] = c[u] + cs * su - sn * sq;
      p[q] = c[q] + sn * su + cs * sq;
      break;
    }
    case LAM_WARP_BEND: {
      if (w->a0 == 0) break;
      /* forms that stay accurate as a0 -> 0 (R -> inf): R sin(s/R) -> s,
       * R (1 - cos phi) = 2 R sin^2(phi/2) -> 0 */
      double s = p[a] - c[a], phi = s / R, sh = sin(0.5 * phi);
      p[a] = c[a] + R * sin(phi) - su * sin(phi);
      p[u] = c[u] + 2 * R * sh * sh + su * cos(phi);
      break;
    }
    }
    double *y = Y + 3 * (size_t)v;
    y[0] = p[0];
    y[1] = p[1];
    y[2] = p[2];
  }
  return LAM_OK;
}

/* ---- handle deformer ---------------------------------------------------- */

/*
 * Displacements d (not positions) are solved for, so a mesh far from the
 * origin loses no digits and a translation of the handle is reproduced to
 * rounding (constants are in the kernel of L). With A = L (harmonic) or
 * A = L M^-1 L (bi-harmonic: lumped mass M_v = a third of the kept area
 * around v) and the constrained vertices c (handle, fixed, held):
 *     A_ff d_f = -A_fc d_c,   X = P + d.
 * The bi-harmonic system is the standard constrained form (Botsch & Sorkine
 * 2008, "On linear variational surface deformation methods"): the rows of
 * the free vertices of the full L M^-1 L, with the mesh boundary left free
 * (natural conditions), no extra ring fixed. A_ff = L_:f^T M^-1 L_:f is
 * positive definite as soon as every component with a free vertex holds a
 * constraint (L x = 0 with x = 0 on the constraints forces x = 0), which
 * the held set guarantees: a component with no handle or fixed vertex, and
 * any vertex on no kept triangle, is held where it is (d = 0).
 */

enum { ROLE_FREE = 0, ROLE_HANDLE, ROLE_FIXED, ROLE_HELD };

struct lam_handle_deformer {
  int32_t nv;
  double *P;                /* #V by 3 rest positions */
  uint8_t *role;            /* #V: ROLE_* */
  int64_t n_free, n_con;
  SuiteSparse_long *vfree;  /* n_free vertex ids */
  SuiteSparse_long *vcon;   /* n_con vertex ids (handle, fixed, held) */
  cholmod_common cm;
  int cm_started;
  cholmod_sparse *Aff;      /* upper (stype 1) */
  cholmod_sparse *Afc;      /* n_free by n_con, unsymmetric */
  cholmod_factor *L;
  double normA;             /* 1-norm of A_ff, for the backward error */
  lam_handle_deformer_info info;
};

/* Same acceptance rule as engine/solver.c: a backward-stable solve passes
 * even when cond(A_ff) makes its relative residual large. */
#define LAM__DEFORM_RESIDUAL_MAX 1e-6
#define LAM__DEFORM_BACKWARD_MAX 1e-10

static int cm_error(lam_ctx *ctx, lam_handle_deformer *h, const char *what) {
  int cs = h->cm.status;
  if (cs == CHOLMOD_OUT_OF_MEMORY)
    return LAM_ERROR_BACKEND(ctx, LAM_ENOMEM, cs, "CHOLMOD ran out of memory in %s (%" PRId64
                             " free vertices)", what, h->n_free);
  return LAM_ERROR_BACKEND(ctx, LAM_ESOLVER, cs, "CHOLMOD %s failed: %s (status %d)", what,
                           lam__cholmod_status(cs), cs);
}

void lam_handle_deformer_free(lam_handle_deformer *h) {
  if (!h) return;
  if (h->cm_started) {
    cholmod_l_free_sparse(&h->Aff, &h->cm);
    cholmod_l_free_sparse(&h->Afc, &h->cm);
    cholmod_l_free_factor(&h->L, &h->cm);
    cholmod_l_finish(&h->cm);
  }
  free(h->P);
  free(h->role);
  free(h->vfree);
  free(h->vcon);
  free(h);
}

/* Roles from the flags; components without a constraint and vertices on no
 * kept triangle are held. */
static int assign_roles(lam_ctx *ctx, lam_handle_deformer *h, const lam_domain *d,
                        const uint8_t *handle, const uint8_t *fixed) {
  const lam_topology *t = d->topo;
  int32_t nv = h->nv;
  uint8_t *held = lam__calloc(ctx, (size_t)t->ncomp + 1, 1, "component constraint flags");
  if (!held) return LAM_ENOMEM;
  for (int32_t v = 0; v < nv; v++) {
    h->role[v] = handle[v] ? ROLE_HANDLE : fixed && fixed[v] ? ROLE_FIXED : ROLE_FREE;
    if (h->role[v] != ROLE_FREE && t->comp[v] >= 0) held[t->comp[v]] = 1;
  }
  for (int32_t v = 0; v < nv; v++) {
    if (h->role[v] != ROLE_FREE) continue;
    if (t->comp[v] < 0 || !held[t->comp[v]]) {
      h->role[v] = ROLE_HELD;
      h->info.held++;
    }
  }
  free(held);
  for (int32_t v = 0; v < nv; v++) {
    if (h->role[v] == ROLE_FREE) h->vfree[h->n_free++] = v;
    else h->vcon[h->n_con++] = v;
  }
  return LAM_OK;
}

/* The full (both triangles) A of the method, from the domain's upper L. */
static cholmod_sparse *system_matrix(lam_handle_deformer *h, const lam_domain *d,
                                     lam_handle_method method) {
  int32_t nv = h->nv;
  cholmod_sparse view = {
      .nrow = (size_t)nv, .ncol = (size_t)nv, .nzmax = (size_t)d->Lp[nv],
      .p = d->Lp, .i = d->Li, .nz = NULL, .x = d->Lx, .z = NULL,
      .stype = 1, .itype = CHOLMOD_LONG, .xtype = CHOLMOD_REAL, .dtype = CHOLMOD_DOUBLE,
      .sorted = 1, .packed = 1};
  cholmod_sparse *Lf = cholmod_l_copy(&view, 0, 1, &h->cm);
  if (!Lf || method == LAM_HANDLE_HARMONIC) return Lf;
  cholmod_sparse *ML = cholmod_l_copy_sparse(Lf, &h->cm), *A = NULL;
  cholmod_dense *S = cholmod_l_allocate_dense((size_t)nv, 1, (size_t)nv, CHOLMOD_REAL, &h->cm);
  if (ML && S) {
    /* M^-1 (0 where the mass is 0: those rows of L are empty anyway) */
    double *s = S->x;
    memset(s, 0, sizeof *s * (size_t)nv);
    const double *area = d->area;
    for (int32_t f = 0; f < d->mesh->nf; f++)
      if (d->kept[f])
        for (int c = 0; c < 3; c++) s[d->mesh->F[3 * (size_t)f + c]] += area[f] / 3;
    for (int32_t v = 0; v < nv; v++) s[v] = s[v] > 0 ? 1 / s[v] : 0;
    if (cholmod_l_scale(S, CHOLMOD_ROW, ML, &h->cm)) A = cholmod_l_ssmult(Lf, ML, 0, 1, 1, &h->cm);
  }
  cholmod_l_free_dense(&S, &h->cm);
  cholmod_l_free_sparse(&ML, &h->cm);
  cholmod_l_free_sparse(&Lf, &h->cm);
  return A;
}

static int factor_system(lam_ctx *ctx, lam_handle_deformer *h, const lam_domain *d,
                         lam_handle_method method) {
  int st = LAM_OK;
  cholmod_sparse *A = NULL, *Aff = NULL;
  cholmod_l_start(&h->cm);
  h->cm_started = 1;
  h->cm.print = 0; /* failures are reported through the status, not stdout */
  if (h->n_free == 0) return LAM_OK; /* everything constrained */
  h->cm.supernodal = h->n_free < LAM__SIMPLICIAL_MAX ? CHOLMOD_SIMPLICIAL : CHOLMOD_SUPERNODAL;
  h->cm.final_ll = 0;
  h->cm.nmethods = 1;
  h->cm.method[0].ordering = CHOLMOD_AMD;

  if (!(A = system_matrix(h, d, method))) {
    st = cm_error(ctx, h, "assembly of the deformation system");
    goto cleanup;
  }
  Aff = cholmod_l_submatrix(A, h->vfree, h->n_free, h->vfree, h->n_free, 1, 1, &h->cm);
  if (Aff) h->Aff = cholmod_l_copy(Aff, 1, 1, &h->cm);
  if (h->Aff && h->n_con > 0)
    h->Afc = cholmod_l_submatrix(A, h->vfree, h->n_free, h->vcon, h->n_con, 1, 1, &h->cm);
  if (!h->Aff || (h->n_con > 0 && !h->Afc)) {
    st = cm_error(ctx, h, "extraction of the free block");
    goto cleanup;
  }
  h->info.nnz_A = (int64_t)cholmod_l_nnz(h->Aff, &h->cm);
  if (!(h->L = cholmod_l_analyze(h->Aff, &h->cm))) {
    st = cm_error(ctx, h, "analysis");
    goto cleanup;
  }
  cholmod_l_factorize(h->Aff, h->L, &h->cm);
  if (h->cm.status < 0) {
    st = cm_error(ctx, h, "factorization");
    goto cleanup;
  }
  int64_t bad = lam__cholmod_bad_pivot(h->L);
  if (bad >= 0) {
    const SuiteSparse_long *perm = h->L->Perm;
    st = LAM_ERROR_BACKEND(ctx, LAM_ESOLVER, CHOLMOD_NOT_POSDEF,
                           "%s deformation matrix not positive definite at column %" PRId64
                           " of %" PRId64 " (vertex %" PRId64 ")",
                           method == LAM_HANDLE_HARMONIC ? "harmonic" : "bi-harmonic", bad,
                           h->n_free, perm ? (int64_t)h->vfree[perm[bad]] : (int64_t)-1);
    goto cleanup;
  }
  h->normA = cholmod_l_norm_sparse(h->Aff, 1, &h->cm);
cleanup:
  cholmod_l_free_sparse(&Aff, &h->cm);
  cholmod_l_free_sparse(&A, &h->cm);
  return st;
}

int lam_handle_deformer_new(lam_ctx *ctx, lam_handle_deformer **out, const lam_mesh *m,
                            const uint8_t *handle, const uint8_t *fixed,
                            lam_handle_method method) {
  lam_domain *d = NULL;
  *out = NULL;
  if (!m || !handle) return LAM_ERROR(ctx, LAM_EINVAL, "handle deformer needs a mesh and handle flags");
  int dst = lam_domain_new(ctx, &d, m, NULL);
  if (dst < 0) return dst;
  int st = lam_handle_deformer_new_on(ctx, out, d, handle, fixed, method);
  lam_domain_free(d);
  return st < 0 ? st : dst;
}

int lam_handle_deformer_new_on(lam_ctx *ctx, lam_handle_deformer **out, const lam_domain *d,
                               const uint8_t *handle, const uint8_t *fixed,
                               lam_handle_method method) {
  int st = LAM_OK;
  lam_handle_deformer *h = NULL;
  double t0 = lam__now_ms();
  *out = NULL;
  if (!d || !handle) return LAM_ERROR(ctx, LAM_EINVAL, "handle deformer needs a domain and handle flags");
  const lam_mesh *m = lam_domain_mesh(d);
  if (method != LAM_HANDLE_HARMONIC && method != LAM_HANDLE_BIHARMONIC)
    return LAM_ERROR(ctx, LAM_EINVAL, "unknown handle method %d", (int)method);
  int32_t nh = 0, nfix = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    if (handle[v] && fixed && fixed[v])
      return LAM_ERROR(ctx, LAM_EINVAL, "vertex %d is in both the handle and the fixed set",
                       (int)v);
    nh += handle[v] != 0;
    nfix += fixed && fixed[v];
  }
  if (nh == 0) return LAM_ERROR(ctx, LAM_EINVAL, "the handle selects no vertex");

  if (!(h = calloc(1, sizeof *h))) {
    st = LAM_ERROR(ctx, LAM_ENOMEM, "out of memory allocating a handle deformer");
    goto cleanup;
  }
  h->nv = m->nv;
  h->info.method = method;
  h->info.handle = nh;
  h->info.fixed = nfix;
  h->P = lam__alloc(ctx, (size_t)m->nv, 3 * sizeof *h->P, "rest positions");
  h->role = lam__alloc(ctx, (size_t)m->nv, 1, "vertex roles");
  h->vfree = lam__alloc(ctx, (size_t)m->nv, sizeof *h->vfree, "free vertices");
  h->vcon = lam__alloc(ctx, (size_t)m->nv, sizeof *h->vcon, "constrained vertices");
  if (!h->P || !h->role || !h->vfree || !h->vcon) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  memcpy(h->P, m->V, sizeof *h->P * 3 * (size_t)m->nv);
  LAM_TRY(st = assign_roles(ctx, h, d, handle, fixed));
  h->info.n_free = h->n_free;
  LAM_TRY(st = factor_system(ctx, h, d, method));
  h->info.factor_ms = lam__now_ms() - t0;
  *out = h;
  h = NULL;
cleanup:
  lam_handle_deformer_free(h);
  return st;
}

void lam_handle_deformer_get_info(const lam_handle_deformer *h, lam_handle_deformer_info *info) {
  *info = h->info;
}

int lam_handle_deformer_apply(lam_ctx *ctx, lam_handle_deformer *h, const double M[12],
                              double *X) {
  int st = LAM_OK;
  cholmod_dense *Dc = NULL, *B = NULL, *Xf = NULL, *R = NULL;
  double t0 = lam__now_ms();
  for (int i = 0; i < 12; i++)
    if (!isfinite(M[i]))
      return LAM_ERROR(ctx, LAM_EINVAL, "handle transform entry %d is %g", i, M[i]);
  int64_t nf = h->n_free, nc = h->n_con;
  h->info.residual = 0;
  if (nf > 0) {
    /* displacements of the constrained vertices, column-major */
    Dc = cholmod_l_zeros((size_t)nc, 3, CHOLMOD_REAL, &h->cm);
    B = cholmod_l_zeros((size_t)nf, 3, CHOLMOD_REAL, &h->cm);
    if (!Dc || !B) {
      st = cm_error(ctx, h, "allocation of the right-hand side");
      goto cleanup;
    }
    double *dc = Dc->x;
    for (int64_t i = 0; i < nc; i++) {
      SuiteSparse_long v = h->vcon[i];
      if (h->role[v] != ROLE_HANDLE) continue;
      double y[3];
      lam_affine_apply(M, 1, h->P + 3 * (size_t)v, y);
      for (int k = 0; k < 3; k++) {
        if (!(fabs(y[k]) <= LAM__COORD_MAX)) { /* the domain's range (domain_priv.h) */
          st = LAM_ERROR(ctx, LAM_EINVAL, "the handle transform moves vertex %lld to %g, out of "
                         "the range lamina computes in (coordinates up to %g)", (long long)v,
                         y[k], LAM__COORD_MAX);
          goto cleanup;
        }
        dc[i + k * nc] = y[k] - h->P[3 * (size_t)v + k];
      }
    }
    double mone[2] = {-1, 0}, one[2] = {1, 0}, zero[2] = {0, 0};
    if (nc > 0 && !cholmod_l_sdmult(h->Afc, 0, mone, zero, Dc, B, &h->cm)) {
      st = cm_error(ctx, h, "right-hand side product");
      goto cleanup;
    }
    if (!(Xf = cholmod_l_solve(CHOLMOD_A, h->L, B, &h->cm))) {
      st = cm_error(ctx, h, "solve");
      goto cleanup;
    }
    if (!(R = cholmod_l_copy_dense(B, &h->cm)) ||
        !cholmod_l_sdmult(h->Aff, 0, one, mone, Xf, R, &h->cm)) {
      st = cm_error(ctx, h, "residual product");
      goto cleanup;
    }
    double rr = 0, bb = 0, xx = 0;
    const double *r = R->x, *b = B->x, *x = Xf->x;
    for (int64_t i = 0; i < 3 * nf; i++) {
      rr += r[i] * r[i];
      bb += b[i] * b[i];
      xx += x[i] * x[i];
    }
    double res = bb > 0 ? sqrt(rr / bb) : sqrt(rr);
    double berr = rr > 0 ? sqrt(rr) / (h->normA * sqrt(xx) + sqrt(bb)) : 0;
    h->info.residual = res;
    if (!isfinite(res) ||
        !(berr <= LAM__DEFORM_BACKWARD_MAX || res <= LAM__DEFORM_RESIDUAL_MAX)) {
      st = LAM_ERROR(ctx, LAM_ESOLVER,
                     "deformation rejected: relative residual %g (backward error %g) over %"
                     PRId64 " free vertices", res, berr, nf);
      goto cleanup;
    }
    for (int64_t i = 0; i < nf; i++)
      for (int k = 0; k < 3; k++) {
        size_t j = 3 * (size_t)h->vfree[i] + (size_t)k;
        X[j] = h->P[j] + x[i + k * nf];
      }
  }
  /* constraints exactly: the handle's image, everything else at rest */
  for (int64_t i = 0; i < nc; i++) {
    size_t v = (size_t)h->vcon[i];
    if (h->role[v] == ROLE_HANDLE) lam_affine_apply(M, 1, h->P + 3 * v, X + 3 * v);
    else memcpy(X + 3 * v, h->P + 3 * v, 3 * sizeof(double));
  }
  h->info.solve_ms = lam__now_ms() - t0;
cleanup:
  cholmod_l_free_dense(&Dc, &h->cm);
  cholmod_l_free_dense(&B, &h->cm);
  cholmod_l_free_dense(&Xf, &h->cm);
  cholmod_l_free_dense(&R, &h->cm);
  return st;
}
