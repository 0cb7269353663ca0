/*
 * retarget.c — compatible re-targeting of a source stack's levels onto
 * target bases of the same connectivity (DESIGN.md §7, paper §4.3 Eq. 12).
 *
 * A target Y is treated as a deformation of the source base P: the field W
 * is that of DESIGN §5 with P' = Y (rotation-aligned frames Q' = R Q0,
 * deforming factors), built by the stack's own compose path
 * (lam__stack_field). The two domains differ in where it is solved:
 *  - `source`: on the source domain, i.e. lam_stack_compose with the target
 *    as deformed base (lam__stack_field + lam__stack_solve). The stack's
 *    factor (made once) serves every target.
 *  - `target`: on the target's own domain (its cotan L and element
 *    matrices), with W pulled back to the target's tangent planes,
 *    W_dst = W J+ (kernels/retarget.h), one numeric factorization per
 *    target. The symbolic analysis is made for the first target and reused
 *    while the pattern of L_ff stays the same, i.e. while the target drops
 *    the same triangles and needs the same pins as the previous one; a
 *    target that differs gets a fresh analysis (counted in
 *    lam_retarget_stats.analyses). Clamped cotangents change values only,
 *    never the pattern.
 *
 * Pins on the target domain: the stack's pins, at their DESIGN §3 positions
 * (the target's position plus the levels' offsets in Q'_T D_T), plus what
 * the target's own dropped triangles require: for each component of the
 * target's domain without a stack pin, its lowest vertex; every vertex on
 * no kept triangle of the target; every vertex of a component the target's
 * domain pins whole (an island). Those extra pins sit at their target
 * positions (no recorded offset exists for them), so the detail of a part
 * cut off only on the target moves it by nothing at its pin.
 *
 * The composite transforms of the levels (the polar / weight / product
 * kernels, most of a compose) do not depend on the target: they are kept
 * and recomputed only when the stack's version or the set of levels taking
 * part changes, so a batch of targets pays for them once.
 *
 * Both domains are equivariant under rigid motion of the target (and under
 * uniform scale with `area`/`linear`): the field, the pull-back, the target
 * domain's operators and the pin offsets all transform with it.
 */
#include "stack_priv.h"
#include "kernels/retarget.h"

#include <math.h>

struct lam_retarget {
  lam_stack *src;             /* lent */
  lam_retarget_opts opts;
  lam_solver_opts so;         /* copied from opts.solver (or defaults) */
  int has_target;
  double *Y;                  /* #V by 3: the current target */
  /* domain `target` */
  lam_domain *dt;             /* the current target's domain */
  lam_solver *solver;         /* on dt with pins below */
  int32_t npins;
  int32_t *pins;              /* sorted vertex ids */
  int32_t *pin_src;           /* per pin: index among the stack's pins, -1 extra */
  /* composite transforms of the levels taking part (#F by 9): they do not
   * depend on the target, so they are kept while the stack's version and
   * the set of levels taking part stay the same */
  double *Kc;
  int kc_valid;
  uint64_t kc_version;
  uint8_t *kc_use;            /* #levels at the time: 1 = taking part */
  int kc_nlev, kc_cap;
  int32_t kc_flipped;
  /* solve workspace, kept between solves (re-faulting multi-MB arrays in
   * every solve costs about as much as the kernels that fill them) */
  double *W, *Wd;             /* #F by 9: field (domain `source`: its divergence
                                 terms), pulled back (domain `target`) */
  double *b;                  /* #V by 3: divergence */
  double *spos;               /* stack pins by 3: their positions */
  double *pos;                /* target pins by 3 (domain `target`) */
  lam_retarget_stats st;
};

void lam_retarget_opts_default(lam_retarget_opts *o) {
  o->domain = LAM_RETARGET_SOURCE;
  o->solver = NULL;
}

static void drop_target(lam_retarget *r) {
  lam_solver_free(r->solver);
  lam_domain_free(r->dt);
  free(r->pins);
  free(r->pin_src);
  free(r->pos);
  r->solver = NULL;
  r->dt = NULL;
  r->pins = r->pin_src = NULL;
  r->pos = NULL;
  r->npins = 0;
  r->has_target = 0;
}

void lam_retarget_free(lam_retarget *r) {
  if (!r) return;
  drop_target(r);
  free(r->Y);
  free(r->Kc);
  free(r->kc_use);
  free(r->W);
  free(r->Wd);
  free(r->b);
  free(r->spos);
  free(r);
}

int lam_retarget_new(lam_ctx *ctx, lam_retarget **out, lam_stack *src,
                     const lam_retarget_opts *opts) {
  *out = NULL;
  if (!src) return LAM_ERROR(ctx, LAM_EINVAL, "source stack is NULL");
  lam_retarget_opts o;
  lam_retarget_opts_default(&o);
  if (opts) o = *opts;
  if (o.domain != LAM_RETARGET_SOURCE && o.domain != LAM_RETARGET_TARGET)
    return LAM_ERROR(ctx, LAM_EINVAL, "unknown re-targeting domain %d (source 0, target 1)",
                     (int)o.domain);
  lam_retarget *r = lam__calloc(ctx, 1, sizeof *r, "re-targeting");
  if (!r) return LAM_ENOMEM;
  r->Y = lam__alloc(ctx, (size_t)src->base->nv, 3 * sizeof(double), "target positions");
  size_t nf = (size_t)src->base->nf;
  r->Kc = lam__alloc(ctx, nf, 9 * sizeof(double), "composite transforms");
  r->W = lam__alloc(ctx, nf, 9 * sizeof(double), "target field");
  if (o.domain == LAM_RETARGET_TARGET)
    r->Wd = lam__alloc(ctx, nf, 9 * sizeof(double), "pulled-back field");
  r->b = lam__alloc(ctx, (size_t)src->base->nv, 3 * sizeof(double), "divergence");
  r->spos = lam__alloc(ctx, (size_t)src->npins + 1, 3 * sizeof(double), "stack pin positions");
  if (!r->Y || !r->Kc || !r->W || (o.domain == LAM_RETARGET_TARGET && !r->Wd) || !r->b ||
      !r->spos) {
    lam_retarget_free(r);
    return LAM_ENOMEM;
  }
  r->src = src;
  r->opts = o;
  lam_solver_opts_default(&r->so);
  r->so.reuse = 1; /* the analysis serves every target */
  if (o.solver) r->so = *o.solver;
  r->opts.solver = NULL; /* not kept: the caller's pointer may not outlive r */
  *out = r;
  return LAM_OK;
}

void lam_retarget_get_stats(const lam_retarget *r, lam_retarget_stats *st) { *st = r->st; }

/* Pins of the target domain dt (banner): the stack's, plus the target's own
 * where its components lack one. *pins sorted; *pin_src as in the struct. */
static int target_pins(lam_ctx *ctx, const lam_stack *s, const lam_domain *dt, int32_t **pins,
                       int32_t **pin_src, int32_t *npins) {
  int st = LAM_OK;
  const lam_topology *t = lam_domain_topology(dt);
  int32_t nv = s->base->nv, nc = t->ncomp, ndp;
  const int32_t *dp = lam_domain_pins(dt, &ndp);
  int32_t *held = lam__calloc(ctx, (size_t)nc + 1, sizeof *held, "component pins");
  int32_t *cnt = lam__calloc(ctx, (size_t)nc + 1, sizeof *cnt, "component pin counts");
  int32_t *src_of = lam__alloc(ctx, (size_t)nv, sizeof *src_of, "pin marks");
  *pins = *pin_src = NULL;
  *npins = 0;
  if (!held || !cnt || !src_of) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t v = 0; v < nv; v++) src_of[v] = -2; /* not a pin */
  for (int32_t k = 0; k < s->npins; k++) {
    src_of[s->pins[k]] = k;
    if (t->comp[s->pins[k]] >= 0) held[t->comp[s->pins[k]]] = 1;
  }
  for (int32_t k = 0; k < ndp; k++)
    if (t->comp[dp[k]] >= 0) cnt[t->comp[dp[k]]]++;
  /* a default pin is needed unless it only gauges a component that already
   * holds a stack pin (islands have every vertex pinned: cnt > 1) */
  for (int32_t k = 0; k < ndp; k++) {
    int32_t v = dp[k], c = t->comp[v];
    if (src_of[v] == -2 && (c < 0 || !held[c] || cnt[c] > 1)) src_of[v] = -1;
  }
  int32_t n = 0;
  for (int32_t v = 0; v < nv; v++) n += src_of[v] != -2;
  *pins = lam__alloc(ctx, (size_t)n, sizeof **pins, "target pins");
  *pin_src = lam__alloc(ctx, (size_t)n, sizeof **pin_src, "target pin sources");
  if (!*pins || !*pin_src) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t v = 0; v < nv; v++)
    if (src_of[v] != -2) {
      (*pins)[*npins] = v;
      (*pin_src)[(*npins)++] = src_of[v];
    }
cleanup:
  if (st < 0) {
    free(*pins);
    free(*pin_src);
    *pins = *pin_src = NULL;
    *npins = 0;
  }
  free(held);
  free(cnt);
  free(src_of);
  return st;
}

/* Domain `target`: the target's domain, its pins and its factorization
 * (numeric only when the pattern is the previous target's). On an error
 * the retarget holds no target. */
static int set_target_domain(lam_ctx *ctx, lam_retarget *r) {
  int st = LAM_OK, wst;
  lam_stack *s = r->src;
  lam_domain *dt = NULL;
  int32_t *pins = NULL, *pin_src = NULL, npins = 0;
  double *pos = NULL;
  lam_mesh tm = {s->base->nv, s->base->nf, r->Y, s->base->F};
  double t0 = lam__now_ms();
  LAM_TRY(st = wst = lam_domain_new(ctx, &dt, &tm, &s->dopts));
  lam_domain_info info;
  lam_domain_get_info(dt, &info);
  r->st.domain_ms = lam__now_ms() - t0;
  r->st.dropped = info.dropped;
  LAM_TRY(st = target_pins(ctx, s, dt, &pins, &pin_src, &npins));
  pos = lam__alloc(ctx, (size_t)npins, 3 * sizeof(double), "pin positions");
  if (!pos) {
    st = LAM_ENOMEM;
    goto cleanup;
  }

  t0 = lam__now_ms();
  int same = r->solver && npins == r->npins &&
             !memcmp(pins, r->pins, (size_t)npins * sizeof *pins) &&
             !memcmp(lam_domain_kept(dt), lam_domain_kept(r->dt), (size_t)s->base->nf);
  if (same) {
    st = lam_solver_refactor(ctx, r->solver, dt);
    /* the solver refers to dt now, whatever the outcome */
    lam_domain_free(r->dt);
    r->dt = dt;
    dt = NULL;
    if (st < 0) goto cleanup;
  } else {
    lam_solver *sv = NULL;
    LAM_TRY(st = lam_solver_new(ctx, &sv, dt, pins, npins, &r->so));
    lam_solver_free(r->solver);
    lam_domain_free(r->dt);
    r->solver = sv;
    r->dt = dt;
    dt = NULL;
    r->st.analyses++;
  }
  r->st.factorizations++;
  r->st.factor_ms = lam__now_ms() - t0;
  free(r->pins);
  free(r->pin_src);
  free(r->pos);
  r->pins = pins;
  r->pin_src = pin_src;
  r->pos = pos;
  r->npins = npins;
  r->st.extra_pins = 0;
  for (int32_t k = 0; k < npins; k++) r->st.extra_pins += pin_src[k] < 0;
  return wst;

cleanup:
  lam_domain_free(dt);
  free(pins);
  free(pin_src);
  free(pos);
  drop_target(r);
  return st;
}

int lam_retarget_set_target(lam_ctx *ctx, lam_retarget *r, const double *Y) {
  if (!r) return LAM_ERROR(ctx, LAM_EINVAL, "re-targeting object is NULL");
  if (!Y) {
    drop_target(r);
    return LAM_ERROR(ctx, LAM_EINVAL, "target positions are NULL");
  }
  const lam_mesh *m = r->src->base;
  for (size_t i = 0; i < 3 * (size_t)m->nv; i++)
    if (!isfinite(Y[i])) {
      drop_target(r);
      return LAM_ERROR(ctx, LAM_ENONFINITE, "target vertex %zu has a coordinate that is not "
                       "finite (%g)", i / 3, Y[i]);
    }
  memcpy(r->Y, Y, 3 * sizeof(double) * (size_t)m->nv);
  int st = LAM_OK;
  r->st.domain_ms = r->st.factor_ms = 0;
  if (r->opts.domain == LAM_RETARGET_TARGET && (st = set_target_domain(ctx, r)) < 0) return st;
  r->has_target = 1;
  r->st.targets++;
  return st;
}

int lam_retarget_set_target_mesh(lam_ctx *ctx, lam_retarget *r, const lam_mesh *t) {
  if (!r) return LAM_ERROR(ctx, LAM_EINVAL, "re-targeting object is NULL");
  if (!t) return LAM_ERROR(ctx, LAM_EINVAL, "target mesh is NULL");
  const lam_mesh *m = r->src->base;
  if (t->nv != m->nv || t->nf != m->nf) {
    drop_target(r);
    return LAM_ERROR(ctx, LAM_EMISMATCH,
                     "target has %d vertices / %d faces, the source base %d / %d: not compatible",
                     (int)t->nv, (int)t->nf, (int)m->nv, (int)m->nf);
  }
  for (int32_t f = 0; f < m->nf; f++)
    if (memcmp(t->F + 3 * (size_t)f, m->F + 3 * (size_t)f, 3 * sizeof(int32_t))) {
      drop_target(r);
      return LAM_ERROR(ctx, LAM_EMISMATCH,
                       "face %d of the target is (%d %d %d), the source base's (%d %d %d): not "
                       "compatible", (int)f, (int)t->F[3 * f], (int)t->F[3 * f + 1],
                       (int)t->F[3 * f + 2], (int)m->F[3 * f], (int)m->F[3 * f + 1],
                       (int)m->F[3 * f + 2]);
    }
  return lam_retarget_set_target(ctx, r, t->V);
}

/* The composite transforms for the levels taking part under o, from the
 * cache when neither the stack nor the selection changed since. */
static int composite(lam_ctx *ctx, lam_retarget *r, const lam_compose_opts *o,
                     lam_compose_stats *cs) {
  lam_stack *s = r->src;
  int same = r->kc_valid && r->kc_version == s->version && r->kc_nlev == s->nlev;
  for (int j = 0; same && j < s->nlev; j++)
    same = r->kc_use[j] == (o->use ? o->use[j] != 0 : s->lev[j].enabled != 0);
  if (same) {
    cs->flipped += r->kc_flipped;
    return LAM_OK;
  }
  r->kc_valid = 0;
  if (s->nlev >= r->kc_cap) {
    free(r->kc_use);
    r->kc_cap = 0;
    r->kc_use = lam__alloc(ctx, (size_t)s->nlev + 1, 1, "level selection");
    if (!r->kc_use) return LAM_ENOMEM;
    r->kc_cap = s->nlev + 1;
  }
  r->kc_nlev = s->nlev;
  for (int j = 0; j < s->nlev; j++)
    r->kc_use[j] = o->use ? o->use[j] != 0 : s->lev[j].enabled != 0;
  double t0 = lam__now_ms();
  int st = lam__stack_composite(ctx, s, o, r->Kc, &r->kc_flipped);
  if (st < 0) return st;
  cs->compose_ms = lam__now_ms() - t0;
  cs->flipped += r->kc_flipped;
  r->kc_version = s->version;
  r->kc_valid = 1;
  r->st.composes++;
  return LAM_OK;
}

/* Field on the source domain (W, the stack's pin positions spos), then the
 * solve on the source domain (the stack's factor) or, pulled back, on the
 * target's. */
static int solve(lam_ctx *ctx, lam_retarget *r, const lam_compose_opts *o, double *X,
                 lam_compose_stats *cs) {
  int st = LAM_OK;
  lam_stack *s = r->src;
  const lam_domain *ds = s->domain, *dt = r->dt;
  int tdom = r->opts.domain == LAM_RETARGET_TARGET;
  double *W = r->W, *Wd = r->Wd, *b = r->b, *spos = r->spos, *pos = r->pos;
  LAM_TRY(st = composite(ctx, r, o, cs));
  /* the source domain's solve takes the field as divergence terms (W is
   * needed only to be pulled back) */
  LAM_TRY(st = lam__stack_field(ctx, s, o, r->Kc, tdom ? W : NULL, tdom ? NULL : W, spos, cs));
  if (!tdom) {
    int had = s->solver != NULL;
    LAM_TRY(st = lam__stack_solve(ctx, s, &r->so, W, spos, b, X, cs));
    if (!had) {
      r->st.analyses++;
      r->st.factorizations++;
      r->st.factor_ms = cs->factor_ms;
    }
    return LAM_OK;
  }

  double t0 = lam__now_ms();
  lam__pullback_in in = {s->base->nv,          s->base->V,          s->base->nf,
                         s->base->F,           lam_domain_normals(ds), lam_domain_normals(dt),
                         lam_domain_gradients(dt), W};
  LAM_TRY(st = lam__k_pullback(ctx, &in, Wd));
  r->st.pullback_ms = lam__now_ms() - t0;
  cs->deform_ms += r->st.pullback_ms;

  t0 = lam__now_ms();
  LAM_TRY(st = lam_domain_divergence(ctx, dt, Wd, b));
  cs->divergence_ms = lam__now_ms() - t0;

  for (int32_t k = 0; k < r->npins; k++) {
    int32_t q = r->pin_src[k];
    const double *p = q >= 0 ? spos + 3 * (size_t)q : r->Y + 3 * (size_t)r->pins[k];
    memcpy(pos + 3 * (size_t)k, p, 3 * sizeof(double));
  }
  t0 = lam__now_ms();
  LAM_TRY(st = lam_solver_solve(ctx, r->solver, b, pos, X, &cs->residual));
  cs->solve_ms = lam__now_ms() - t0;
  st = lam__check_composed(ctx, 3 * (size_t)s->base->nv, X);
cleanup:
  return st;
}

int lam_retarget_solve(lam_ctx *ctx, lam_retarget *r, const lam_compose_opts *opts, double *X,
                       lam_compose_stats *stats) {
  if (!r) return LAM_ERROR(ctx, LAM_EINVAL, "re-targeting object is NULL");
  if (!X) return LAM_ERROR(ctx, LAM_EINVAL, "output array is NULL");
  if (!r->has_target)
    return LAM_ERROR(ctx, LAM_EINVAL, "no target is set (set_target first, or it failed)");
  lam_compose_opts o = {NULL, NULL, LAM_DEFORM_AREA, NULL};
  if (opts) o = *opts;
  o.base = r->Y;
  o.solver = &r->so;
  lam_compose_stats cs = {0};
  r->st.pullback_ms = 0;
  int st = solve(ctx, r, &o, X, &cs);
  if (stats) *stats = cs;
  if (st < 0) return st;
  r->st.solves++;
  return LAM_OK;
}
