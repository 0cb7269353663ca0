/*
 * decompose.c — decomposition of a mesh into a detail stack by a list of
 * steps (DESIGN.md §6; the paper's §3.3, Table 1):
 *
 *   Y_0 = input,   Y_p = step_p(Y_{p-1}),   p = 1..k,
 *
 * a step being a smoother of engine/smooth.c (optionally limited to a
 * region) or a given compatible mesh (base-first as a step). The base is
 * S_0 = Y_k; level i maps S_i = Y_{k-i} to S_{i+1} = Y_{k-i-1} (level 0 is
 * the coarsest detail, from the last step), encoded in the base's frames
 * with the pin offsets of DESIGN §3, so a full composition gives back the
 * input. A region step's level gets per-triangle weights: the region's (1
 * inside, 0 outside, its falloff band), raised to 1 on every triangle that
 * touches a vertex the step may move (with bdy = 1 the region's boundary
 * moves, and so do the triangles just outside it): outside them the level
 * is the identity, so the weights leave the round trip exact, and the level
 * is stored sparse (only triangles with max|K - I| > 1e-13). Triangles
 * degenerate on the smoother surface of a level get K = I (counted,
 * LAM_WDEGENERATE): the round trip is exact up to them. Those degenerate
 * only on the finer one (a collinear triangle of the input) are encoded
 * and reproduced.
 */
#include "smooth_priv.h"
#include "stack_ops.h"

#include <math.h>
#include <stdio.h>

#define LAM__MAX_STEPS 64
#define LAM__IDENTITY_NOISE 1e-13

static int check_base(lam_ctx *ctx, const lam_mesh *m, const lam_mesh *b, int p) {
  if (b->nv != m->nv || b->nf != m->nf)
    return LAM_ERROR(ctx, LAM_EMISMATCH,
                     "step %d: base has %d vertices / %d faces, the mesh %d / %d: not compatible",
                     p, (int)b->nv, (int)b->nf, (int)m->nv, (int)m->nf);
  for (int32_t f = 0; f < m->nf; f++)
    if (memcmp(b->F + 3 * (size_t)f, m->F + 3 * (size_t)f, 3 * sizeof(int32_t)))
      return LAM_ERROR(ctx, LAM_EMISMATCH, "step %d: face %d of the base differs from the mesh's",
                       p, (int)f);
  for (size_t k = 0; k < 3 * (size_t)m->nv; k++)
    if (!isfinite(b->V[k]))
      return LAM_ERROR(ctx, LAM_ENONFINITE, "step %d: base vertex %zu is not finite", p, k / 3);
  return LAM_OK;
}

int lam_decompose(lam_ctx *ctx, lam_stack **out, const lam_mesh *m, const lam_decompose_step *steps,
                  int nsteps) {
  *out = NULL;
  if (!m || !steps) return LAM_ERROR(ctx, LAM_EINVAL, "decomposition needs a mesh and steps");
  if (nsteps < 1 || nsteps > LAM__MAX_STEPS)
    return LAM_ERROR(ctx, LAM_EINVAL, "%d steps outside [1, %d]", nsteps, LAM__MAX_STEPS);
  int st = LAM_OK, wst = LAM_OK, smooth_warn = 0;
  int32_t nv = m->nv, nf = m->nf;
  size_t n3 = 3 * (size_t)nv;
  lam_stack *s = NULL;
  lam_domain *d0 = NULL;
  double *Y = NULL, *w = NULL, *lw = NULL;
  uint8_t *inside = NULL, *moved = NULL;
  int32_t ndeg_total = 0;
  char smooth_msg[sizeof ctx->err_msg] = "";

  for (int p = 0; p < nsteps; p++)
    if (steps[p].base) LAM_TRY(st = check_base(ctx, m, steps[p].base, p + 1));
  Y = lam__alloc(ctx, (size_t)nsteps + 1, n3 * sizeof(double), "smoothed surfaces");
  moved = lam__alloc(ctx, (size_t)nv + 1, 1, "moved vertices");
  if (!Y || !moved) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int p = 0; p < nsteps; p++)
    if (!steps[p].base && steps[p].smooth.region &&
        steps[p].smooth.region->kind != LAM_REGION_ALL && !lw) {
      /* regions are evaluated on the input */
      LAM_TRY(st = lam_domain_new(ctx, &d0, m, NULL));
      inside = lam__alloc(ctx, (size_t)nf + 1, 1, "region triangles");
      w = lam__alloc(ctx, (size_t)nf + 1, sizeof *w, "region weights");
      lw = lam__alloc(ctx, (size_t)nsteps, ((size_t)nf + 1) * sizeof *lw, "level weights");
      if (!inside || !w || !lw) {
        st = LAM_ENOMEM;
        goto cleanup;
      }
    }
  memcpy(Y, m->V, n3 * sizeof(double));
  for (int p = 1; p <= nsteps; p++) {
    const lam_decompose_step *sp = &steps[p - 1];
    double *Yp = Y + (size_t)p * n3;
    if (sp->base) {
      memcpy(Yp, sp->base->V, n3 * sizeof(double));
      continue;
    }
    const lam_region *r = sp->smooth.region;
    int regional = r && r->kind != LAM_REGION_ALL;
    if (regional) {
      lam_region hard = *r;
      hard.falloff = 0;
      LAM_TRY(st = lam_region_weights(ctx, d0, &hard, w));
      for (int32_t f = 0; f < nf; f++)
        inside[f] = w[f] >= 1;
    }
    memcpy(Yp, Yp - n3, n3 * sizeof(double));
    if ((st = lam__smooth(ctx, m, &sp->smooth, regional ? inside : NULL, Yp, moved)) < 0) {
      char msg[sizeof ctx->err_msg];
      snprintf(msg, sizeof msg, "%s", lam_errmsg(ctx));
      st = LAM_ERROR(ctx, st, "step %d (%s): %s", p, lam_smoother_name(sp->smooth.kind), msg);
      goto cleanup;
    }
    if (st > 0 && !smooth_warn) {
      smooth_warn = 1;
      snprintf(smooth_msg, sizeof smooth_msg, "step %d: %s", p, lam_errmsg(ctx));
    }
    if (regional) {
      int32_t nmoved = 0, nin = 0;
      for (int32_t v = 0; v < nv; v++)
        nmoved += moved[v];
      for (int32_t f = 0; f < nf; f++)
        nin += inside[f];
      if (!nmoved) {
        st = LAM_ERROR(ctx, LAM_EINVAL,
                       "step %d (%s): its region holds %d of %d triangles and no vertex that "
                       "can move (one whose triangles are all inside, off the mesh boundary): "
                       "is the region on the mesh?",
                       p, lam_smoother_name(sp->smooth.kind), (int)nin, (int)nf);
        goto cleanup;
      }
      double *wl = lw + (size_t)(p - 1) * ((size_t)nf + 1);
      LAM_TRY(st = lam_region_weights(ctx, d0, r, wl));
      for (int32_t f = 0; f < nf; f++) {
        const int32_t *t = m->F + 3 * (size_t)f;
        if (moved[t[0]] || moved[t[1]] || moved[t[2]]) wl[f] = 1;
      }
    }
  }

  lam_mesh base = {nv, nf, Y + (size_t)nsteps * n3, m->F};
  if ((wst = st = lam_stack_new(ctx, &s, &base, NULL)) < 0) {
    /* the input's domain was fine: the steps made this surface */
    char msg[sizeof ctx->err_msg];
    snprintf(msg, sizeof msg, "%s", lam_errmsg(ctx));
    const char *why = st != LAM_EEMPTY ? ""
                      : steps[nsteps - 1].base ? "; the given base has no area"
                                               : "; the smoothing collapsed the surface: a "
                                                 "smaller t or fewer steps";
    st = LAM_ERROR(ctx, st, "the base (the surface after step %d): %s%s", nsteps, msg, why);
    goto cleanup;
  }
  for (int i = 0; i < nsteps; i++) {
    int p = nsteps - i; /* the step whose surface this level undoes */
    const lam_decompose_step *sp = &steps[p - 1];
    char name[128];
    int32_t ndeg = 0;
    if (sp->name)
      snprintf(name, sizeof name, "%s", sp->name);
    else
      snprintf(name, sizeof name, "%s %d", sp->base ? "base" : lam_smoother_name(sp->smooth.kind),
               p);
    LAM_TRY(st = lam__stack_insert_encoded_count(ctx, s, i, name, Y + (size_t)p * n3,
                                                 Y + (size_t)(p - 1) * n3, &ndeg));
    ndeg_total += ndeg;
    if (!sp->base && sp->smooth.region && sp->smooth.region->kind != LAM_REGION_ALL) {
      LAM_TRY(st = lam_stack_set_weights(ctx, s, i, lw + (size_t)(p - 1) * ((size_t)nf + 1)));
      /* the level is the identity away from the region (to rounding: the
       * encode of two identical triangles gives I + O(1e-16)): store it
       * sparse, dropping that rounding noise */
      LAM_TRY(st = lam_stack_set_sparse(ctx, s, i, 1, LAM__IDENTITY_NOISE));
    }
  }
  *out = s;
  s = NULL;
  /* the base domain's own warning (dropped or clamped triangles of S_0)
   * stands unless transforms were lost or a step warned, which matter more */
  st = wst;
  if (ndeg_total)
    st = LAM_ERROR(ctx, LAM_WDEGENERATE,
                   "%d triangle transforms set to the identity (degenerate on a smoothed "
                   "surface; the round trip is exact up to them)%s%s",
                   (int)ndeg_total, smooth_warn ? "; " : "", smooth_msg);
  else if (smooth_warn)
    st = LAM_ERROR(ctx, LAM_WDEGENERATE, "%s", smooth_msg);
cleanup:
  lam_stack_free(s);
  lam_domain_free(d0);
  free(Y);
  free(w);
  free(lw);
  free(inside);
  free(moved);
  return st;
}

int lam_decompose_implicit(lam_ctx *ctx, lam_stack **out, const lam_mesh *m, int passes,
                           double t_rel) {
  *out = NULL;
  if (passes < 1 || passes > LAM__MAX_STEPS)
    return LAM_ERROR(ctx, LAM_EINVAL, "passes %d outside [1, %d]", passes, LAM__MAX_STEPS);
  lam_decompose_step steps[LAM__MAX_STEPS];
  for (int p = 0; p < passes; p++) {
    memset(&steps[p], 0, sizeof steps[p]);
    lam_smooth_opts_default(&steps[p].smooth, LAM_SMOOTH_IMPLICIT);
    steps[p].smooth.t = t_rel;
  }
  return lam_decompose(ctx, out, m, steps, passes);
}
