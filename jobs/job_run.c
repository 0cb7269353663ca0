/* job_run.c — workers of a job and the steps of one task (jobs/FORMAT.md
 * "Steps"). A worker owns one lam_ctx and what its tasks share: the source
 * stack (read from the prepare phase's output at the first task that needs
 * it) with the factor it holds, and one lam_retarget per retarget step, so
 * domain `source` factorizes once per worker and every further target is
 * kernels + one 3-column solve. Every output is written atomically; when a
 * task fails, every output file of that task is removed. */
#include "job_priv.h"
#include "engine/internal.h" /* lam__oneline */

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

struct lam_job_worker {
  const lam_job *j;
  lam_ctx *ctx;
  lam_stack *src;        /* the source stack, at the first task that needs it */
  lam_retarget **rt;     /* per step: the retarget of a retarget step */
};

/* State of one task (or of the prepare phase) while it runs. */
typedef struct run {
  lam_job_worker *w;
  lam_task_result *res;
  const char *what;      /* the input named in error lines */
  char msg[800];         /* our own message, else the context's */
} run;

__attribute__((format(printf, 3, 4))) static int run_err(run *r, int st, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(r->msg, sizeof r->msg, fmt, ap);
  va_end(ap);
  return st;
}

static void add_stats(run *r, const lam_compose_stats *cs) {
  double *ms = r->res->stage_ms;
  ms[LAM_STAGE_KERNELS] += cs->compose_ms + cs->deform_ms + cs->divergence_ms;
  ms[LAM_STAGE_FACTOR] += cs->factor_ms;
  ms[LAM_STAGE_SOLVE] += cs->solve_ms;
  if (cs->residual > r->res->residual) r->res->residual = cs->residual;
  r->res->flipped += cs->flipped;
}

/* Keeps the first warning (st > 0) of a task, named by its input, while
 * the context still holds its message; returns st. */
static int noted(run *r, int st) {
  if (st > 0 && !r->res->warning[0]) {
    snprintf(r->res->warning, sizeof r->res->warning, "%s: %s", r->what,
             lam_errmsg(r->w->ctx));
    lam__oneline(r->res->warning);
  }
  return st;
}

/* mkdir -p (the output folder is made by the first task that writes). */
static int mkdirs(run *r, const char *dir) {
  char buf[4096];
  if (strlen(dir) >= sizeof buf) return run_err(r, LAM_EIO, "output folder name too long");
  strcpy(buf, dir);
  for (char *p = buf + 1;; p++) {
    if (*p && *p != '/') continue;
    char c = *p;
    *p = 0;
    if (mkdir(buf, 0777) && errno != EEXIST)
      return run_err(r, LAM_EIO, "cannot create folder '%s': %s", buf, strerror(errno));
    if (!c) break;
    *p = c;
  }
  return LAM_OK;
}

static int read_mesh(run *r, const char *path, lam_mesh **m) {
  double t0 = lam_cli_now_ms();
  int st = lam__is_builtin(path) ? lam__builtin_mesh(r->w->ctx, path, m)
                                 : lam_mesh_read(r->w->ctx, m, path, LAM_FMT_AUTO, NULL);
  r->res->stage_ms[LAM_STAGE_IO] += lam_cli_now_ms() - t0;
  return st;
}

static int write_mesh(run *r, const lam_mesh *m, const char *path) {
  double t0 = lam_cli_now_ms();
  int st = lam_cli_ends_with(path, ".hdf") ? lam_vtkhdf_write(r->w->ctx, m, path)
                                           : lam_mesh_write(r->w->ctx, m, path, LAM_FMT_AUTO);
  r->res->stage_ms[LAM_STAGE_IO] += lam_cli_now_ms() - t0;
  return st;
}

/* A stack file read: io, but for the rebuild of its domain, which counts
 * as kernels (per-triangle geometry) and other (topology and L). */
static int read_stack(run *r, const char *path, lam_stack **s) {
  double t0 = lam_cli_now_ms();
  int st = noted(r, lam_stack_read(r->w->ctx, s, path));
  double ms = lam_cli_now_ms() - t0, *stage = r->res->stage_ms;
  if (st >= 0) {
    lam_domain_info di;
    lam_domain_get_info(lam_stack_domain(*s), &di);
    ms = fmax(0, ms - di.geometry_ms - di.assemble_ms);
    stage[LAM_STAGE_KERNELS] += di.geometry_ms;
  }
  stage[LAM_STAGE_IO] += ms;
  return st;
}

static int write_stack(run *r, const lam_stack *s, const char *path, int f32) {
  lam_stack_write_opts wo = {f32, 4};
  double t0 = lam_cli_now_ms();
  int st = lam_stack_write(r->w->ctx, s, path, &wo);
  r->res->stage_ms[LAM_STAGE_IO] += lam_cli_now_ms() - t0;
  return st;
}

/* ---- compose attributes, for one rebuild ------------------------------------------ */

typedef struct attr_state {
  int nl;
  double *w;             /* saved scalar weights */
  int *inv, *masked;     /* saved inversion; levels whose mask we set */
  uint8_t *use, *zero;
} attr_state;

static void attrs_done(attr_state *a) {
  free(a->w);
  free(a->inv);
  free(a->masked);
  free(a->use);
  free(a->zero);
}

static int check_level(run *r, int j, int nl) {
  if (j >= nl)
    return run_err(r, LAM_EINVAL, "level %d out of range (the stack has %d level%s)", j, nl,
                   nl == 1 ? "" : "s");
  return LAM_OK;
}

/* Sets a variant's weights, inversions and masks on s (undone by
 * attrs_restore) and makes its `use` flags. The stack may be the worker's
 * source stack, shared by every task: what is set here is put back. */
static int attrs_apply(run *r, lam_stack *s, const job_attrs *a, attr_state *as) {
  lam_ctx *ctx = r->w->ctx;
  int nl = lam_stack_nlevels(s), st = LAM_OK;
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(s));
  memset(as, 0, sizeof *as);
  as->nl = nl;
  as->w = calloc((size_t)nl + 1, sizeof *as->w);
  as->inv = calloc((size_t)nl + 1, sizeof *as->inv);
  as->masked = calloc((size_t)nl + 1, sizeof *as->masked);
  if (!as->w || !as->inv || !as->masked) return run_err(r, LAM_ENOMEM, "out of memory");
  for (int k = 0; k < nl; k++) {
    lam_level_info li;
    lam_stack_level_info(s, k, &li);
    as->w[k] = li.weight;
    as->inv[k] = li.inverted;
  }
  for (int k = 0; k < a->nlevels; k++)
    if ((st = check_level(r, a->levels[k], nl))) return st;
  for (int k = 0; k < a->nw && st >= 0; k++)
    if (!(st = check_level(r, a->wj[k], nl))) st = lam_stack_set_weight(ctx, s, a->wj[k], a->wv[k]);
  for (int k = 0; k < a->ninv && st >= 0; k++)
    if (!(st = check_level(r, a->inv[k], nl)))
      st = lam_stack_set_inverted(ctx, s, a->inv[k], !as->inv[a->inv[k]]);
  for (int k = 0; k < a->nm && st >= 0; k++) {
    lam_level_info li;
    if ((st = check_level(r, a->mj[k], nl))) break;
    lam_stack_level_info(s, a->mj[k], &li);
    if (li.has_mask)
      return run_err(r, LAM_EINVAL, "level %d has its own mask; a variant cannot replace it",
                     a->mj[k]);
    if (!a->mv[k]) {
      if (!as->zero && !(as->zero = calloc((size_t)base->nf + 1, 1)))
        return run_err(r, LAM_ENOMEM, "out of memory");
      st = lam_stack_set_mask(ctx, s, a->mj[k], as->zero);
      as->masked[a->mj[k]] = 1;
    }
  }
  if (st >= 0 && a->nlevels >= 0) {
    if (!(as->use = calloc((size_t)nl + 1, 1))) return run_err(r, LAM_ENOMEM, "out of memory");
    for (int k = 0; k < a->nlevels; k++)
      as->use[a->levels[k]] = 1;
  }
  return st;
}

static void attrs_restore(run *r, lam_stack *s, attr_state *as) {
  lam_ctx *ctx = r->w->ctx;
  for (int k = 0; k < as->nl; k++) {
    lam_stack_set_weight(ctx, s, k, as->w[k]);
    lam_stack_set_inverted(ctx, s, k, as->inv[k]);
    if (as->masked[k]) lam_stack_set_mask(ctx, s, k, NULL);
  }
  attrs_done(as);
}

/* The surface of stack s with attributes a on base X (NULL: its own base). */
static int compose(run *r, lam_stack *s, const job_attrs *a, const double *X,
                   lam_deform_mode mode, lam_mesh **res) {
  attr_state as;
  int st = attrs_apply(r, s, a, &as);
  if (st >= 0) st = lam_mesh_copy(r->w->ctx, res, lam_domain_mesh(lam_stack_domain(s)));
  if (st >= 0) {
    lam_compose_opts co = {as.use, X, mode, NULL};
    lam_compose_stats cs;
    st = lam_stack_compose(r->w->ctx, s, &co, (*res)->V, &cs);
    if (st >= 0) add_stats(r, &cs);
  }
  attrs_restore(r, s, &as);
  return st;
}

/* Deformed base of s by d, then the rebuild with deforming factors. */
static int deform_and_compose(run *r, lam_stack *s, const lam_deformspec *d, const job_attrs *a,
                              lam_deform_mode mode, lam_mesh **res) {
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(s));
  double *X = malloc(sizeof(double) * 3 * ((size_t)base->nv + 1));
  if (!X) return run_err(r, LAM_ENOMEM, "out of memory");
  int st = lam_deformspec_apply(r->w->ctx, d, base, X); /* timed as "other" */
  if (st >= 0) st = compose(r, s, a, X, mode, res);
  free(X);
  return st;
}

/* ---- source stack ------------------------------------------------------------------ */

static int apply_edit(run *r, lam_stack *s, const job_edit *e) {
  lam_ctx *ctx = r->w->ctx;
  int nl = lam_stack_nlevels(s), st;
  int lim = e->op == EDIT_INSERT ? nl + 1 : e->op == EDIT_COLLAPSE ? nl - 1 : nl;
  if (e->level >= lim)
    return run_err(r, LAM_EINVAL, "edit %s: level %d out of range (the stack has %d levels)",
                   lam__job_edit_names[e->op], e->level, nl);
  lam_level_info li;
  switch (e->op) {
  case EDIT_WEIGHT:
    return lam_stack_set_weight(ctx, s, e->level, e->value);
  case EDIT_INVERT:
    lam_stack_level_info(s, e->level, &li);
    return lam_stack_set_inverted(ctx, s, e->level, !li.inverted);
  case EDIT_ENABLE: return lam_stack_set_enabled(ctx, s, e->level, 1);
  case EDIT_DISABLE: return lam_stack_set_enabled(ctx, s, e->level, 0);
  case EDIT_REMOVE: return lam_stack_remove(ctx, s, e->level);
  case EDIT_COLLAPSE: return lam_stack_collapse(ctx, s, e->level);
  case EDIT_INSERT: return lam_stack_insert_identity(ctx, s, e->level, e->name);
  case EDIT_RENAME: return lam_stack_set_name(ctx, s, e->level, e->name);
  default: break;
  }
  lam_region reg = e->region;
  int32_t *ids = NULL, n = 0;
  if (e->ids_path) {
    if ((st = lam_idlist_read(ctx, e->ids_path, &ids, &n)) < 0) return st;
    reg.ids = ids;
    reg.nids = n;
    reg.ids_source = e->ids_path;
  }
  st = lam_stack_extract(ctx, s, e->level, &reg, e->at >= 0 ? e->at : e->level + 1, e->name);
  free(ids);
  return st;
}

static int get_source(run *r, lam_stack **out) {
  lam_job_worker *w = r->w;
  if (!w->src) {
    const char *p = w->j->src.out_stack ? w->j->src.out_stack : w->j->src.stack;
    int st = read_stack(r, p, &w->src);
    if (st < 0) {
      char m[700];
      snprintf(m, sizeof m, "%s", lam_errmsg(w->ctx));
      return run_err(r, st, "source stack: %s", *m ? m : lam_strerror(st));
    }
  }
  *out = w->src;
  return LAM_OK;
}

/* ---- workers ----------------------------------------------------------------------- */

int lam_job_worker_new(const lam_job *j, int threads, lam_job_worker **out, char *err,
                       size_t errlen) {
  *out = NULL;
  lam_job_worker *w = calloc(1, sizeof *w);
  if (w) w->rt = calloc((size_t)j->nsteps + 1, sizeof *w->rt);
  if (!w || !w->rt) {
    free(w);
    snprintf(err, errlen, "out of memory");
    return LAM_ENOMEM;
  }
  w->j = j;
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.threads = threads;
  o.blas_release = 1; /* a worker process: one thread of control */
  int st = lam_ctx_new(&w->ctx, &o);
  /* the OpenCL program is built here, not in the first task's timings */
  if (st >= 0 && lam_ctx_device(w->ctx) == LAM_DEVICE_CL) st = lam_ctx_cl_init(w->ctx, NULL);
  if (st < 0) {
    snprintf(err, errlen, "%s", w->ctx ? lam_errmsg(w->ctx) : lam_strerror(st));
    lam_job_worker_free(w);
    return st;
  }
  *out = w;
  return LAM_OK;
}

lam_ctx *lam_job_worker_ctx(lam_job_worker *w) { return w->ctx; }

void lam_job_worker_free(lam_job_worker *w) {
  if (!w) return;
  for (int s = 0; w->rt && s < w->j->nsteps; s++)
    lam_retarget_free(w->rt[s]);
  free(w->rt);
  lam_stack_free(w->src);
  lam_ctx_free(w->ctx);
  free(w);
}

/* ---- tasks ------------------------------------------------------------------------- */

static void result_init(lam_task_result *res) { memset(res, 0, sizeof *res); }

/* Fills res->error and status, removes the listed outputs. */
static int finish(run *r, int st, const char *const *outs, int nouts, double t_start) {
  lam_task_result *res = r->res;
  res->status = st;
  if (st < 0) {
    const char *m = *r->msg ? r->msg : lam_errmsg(r->w->ctx);
    if (!*m) m = lam_strerror(st);
    /* readers' messages start with the file already */
    if (!strncmp(m, r->what, strlen(r->what)))
      snprintf(res->error, sizeof res->error, "%s", m);
    else
      snprintf(res->error, sizeof res->error, "%s: %s", r->what, m);
    lam__oneline(res->error);
    for (int k = 0; k < nouts; k++)
      unlink(outs[k]);
  }
  double sum = 0, total = lam_cli_now_ms() - t_start;
  for (int k = 0; k < LAM_STAGE_OTHER; k++)
    sum += res->stage_ms[k];
  res->stage_ms[LAM_STAGE_OTHER] = fmax(0, total - sum);
  return st;
}

static int step_rebuild(run *r, const lam_mesh *m, const char *out) {
  lam_ctx *ctx = r->w->ctx;
  lam_domain *d = NULL;
  lam_solver *s = NULL;
  lam_mesh *x = NULL;
  double *J = NULL, *b = NULL, *pinpos = NULL, *ms = r->res->stage_ms;
  int st = noted(r, lam_domain_new(ctx, &d, m, NULL)), warn = st;
  if (st < 0) goto cleanup;
  lam_domain_info di;
  lam_domain_get_info(d, &di);
  ms[LAM_STAGE_KERNELS] += di.geometry_ms;
  if ((st = lam_solver_new(ctx, &s, d, NULL, 0, NULL)) < 0) goto cleanup;
  lam_solver_stats ss;
  lam_solver_get_stats(s, &ss);
  ms[LAM_STAGE_FACTOR] += ss.analyze_ms + ss.factor_ms;
  int32_t npins;
  const int32_t *pins = lam_solver_pins(s, &npins);
  J = malloc(sizeof(double) * 9 * ((size_t)m->nf + 1));
  b = malloc(sizeof(double) * 3 * ((size_t)m->nv + 1));
  pinpos = malloc(sizeof(double) * 3 * ((size_t)npins + 1));
  if (!J || !b || !pinpos) {
    st = run_err(r, LAM_ENOMEM, "out of memory");
    goto cleanup;
  }
  for (int32_t k = 0; k < npins; k++)
    memcpy(pinpos + 3 * (size_t)k, m->V + 3 * (size_t)pins[k], 3 * sizeof(double));
  if ((st = lam_mesh_copy(ctx, &x, m)) < 0) goto cleanup;
  double t0 = lam_cli_now_ms(), res = 0;
  if ((st = lam_domain_jacobian(ctx, d, m->V, J)) < 0 || (st = lam_domain_divergence(ctx, d, J, b)) < 0)
    goto cleanup;
  ms[LAM_STAGE_KERNELS] += lam_cli_now_ms() - t0;
  if ((st = lam_solver_solve(ctx, s, b, pinpos, x->V, &res)) < 0) goto cleanup;
  lam_solver_get_stats(s, &ss);
  ms[LAM_STAGE_SOLVE] += ss.solve_ms;
  if (res > r->res->residual) r->res->residual = res;
  if ((st = write_mesh(r, x, out)) >= 0) st = warn; /* the domain's, kept in the report */
cleanup:
  free(J);
  free(b);
  free(pinpos);
  lam_mesh_free(x);
  lam_solver_free(s);
  lam_domain_free(d);
  return st;
}

static int same_connectivity(const lam_mesh *a, const lam_mesh *b) {
  return a->nv == b->nv && a->nf == b->nf &&
         !memcmp(a->F, b->F, sizeof(int32_t) * 3 * (size_t)a->nf);
}

static int step_retarget(run *r, int sidx, const lam_mesh *m, const char *const *outs) {
  lam_job_worker *w = r->w;
  const job_step *s = &w->j->steps[sidx];
  lam_stack *src;
  int st = get_source(r, &src);
  if (st < 0) return st;
  const lam_mesh *base = lam_domain_mesh(lam_stack_domain(src));
  if (!same_connectivity(m, base)) {
    if (m->nv != base->nv || m->nf != base->nf)
      return run_err(r, LAM_EMISMATCH,
                     "not compatible with the source stack (%d vertices / %d faces, the source "
                     "has %d / %d)", m->nv, m->nf, base->nv, base->nf);
    int32_t f = 0;
    while (!memcmp(m->F + 3 * (size_t)f, base->F + 3 * (size_t)f, 3 * sizeof(int32_t)))
      f++;
    const int32_t *a = m->F + 3 * (size_t)f, *b = base->F + 3 * (size_t)f;
    return run_err(r, LAM_EMISMATCH,
                   "not compatible with the source stack: face %d is (%d %d %d), the source's "
                   "(%d %d %d) (faces must match, corner order included)",
                   (int)f, (int)a[0], (int)a[1], (int)a[2], (int)b[0], (int)b[1], (int)b[2]);
  }
  if (!w->rt[sidx]) {
    lam_retarget_opts o;
    lam_retarget_opts_default(&o);
    o.domain = s->domain;
    if ((st = lam_retarget_new(w->ctx, &w->rt[sidx], src, &o)) < 0) return st;
  }
  double t0 = lam_cli_now_ms();
  if ((st = lam_retarget_set_target(w->ctx, w->rt[sidx], m->V)) < 0) return st;
  /* domain target: the numeric factorization on the target (domain source
     factorizes once, inside the first solve) */
  if (s->domain == LAM_RETARGET_TARGET) r->res->stage_ms[LAM_STAGE_FACTOR] += lam_cli_now_ms() - t0;
  /* the outputs share the target's faces: only positions are new */
  double *X = malloc(sizeof(double) * 3 * ((size_t)m->nv + 1));
  if (!X) return run_err(r, LAM_ENOMEM, "out of memory (%d output vertices)", m->nv);
  memcpy(X, m->V, sizeof(double) * 3 * (size_t)m->nv);
  lam_mesh xv = {m->nv, m->nf, X, m->F}, *x = &xv;
  for (int q = 0; q < s->nvars && st >= 0; q++) {
    attr_state as;
    st = attrs_apply(r, src, &s->vars[q], &as);
    if (st >= 0) {
      lam_compose_opts co = {as.use, NULL, s->factor, NULL};
      lam_compose_stats cs;
      st = lam_retarget_solve(w->ctx, w->rt[sidx], &co, x->V, &cs);
      if (st >= 0) add_stats(r, &cs);
    }
    attrs_restore(r, src, &as);
    if (st >= 0) st = write_mesh(r, x, outs[q]);
  }
  free(X);
  return st;
}

int lam_job_task_run(lam_job_worker *w, int64_t t, lam_task_result *res) {
  const lam_job *j = w->j;
  result_init(res);
  run r = {w, res, t >= 0 && t < j->ntasks ? j->tasks[t].input : "?", ""};
  double t_start = lam_cli_now_ms();
  if (t < 0 || t >= j->ntasks) {
    run_err(&r, LAM_EINVAL, "task %lld out of range (%lld tasks)", (long long)t,
            (long long)j->ntasks);
    return finish(&r, LAM_EINVAL, NULL, 0, t_start);
  }
  const job_task *tk = &j->tasks[t];
  lam_ctx *ctx = w->ctx;
  lam_errclear(ctx);
  lam_mesh *in = NULL, *x = NULL;
  lam_stack *own = NULL;
  int st = mkdirs(&r, j->outdir), o = 0, warn = 0;
  if (st < 0) goto done;
  if (tk->is_stack) {
    st = read_stack(&r, tk->input, &own);
    if (st >= 0) res->triangles = lam_domain_mesh(lam_stack_domain(own))->nf;
  } else {
    st = read_mesh(&r, tk->input, &in);
    if (st >= 0) res->triangles = in->nf;
  }
  for (int s = 0; s < j->nsteps && st >= 0; s++) {
    const job_step *sp = &j->steps[s];
    lam_stack *stk = own, *made = NULL;
    if (!stk && (sp->kind == JOB_COMPOSE || sp->kind == JOB_DEFORM) && (st = get_source(&r, &stk)) < 0)
      break;
    switch (sp->kind) {
    case JOB_REBUILD: st = step_rebuild(&r, in, tk->outs[o]); break;
    case JOB_DECOMPOSE: st = lam_recipe_run(ctx, sp->recipe, in, &made); break; /* "other" */
    case JOB_ENCODE: {
      char *bp = lam__job_expand(j, sp->base, t, sp->name, sp->name);
      lam_mesh *b = NULL;
      if ((st = read_mesh(&r, bp, &b)) >= 0) {
        if (!same_connectivity(b, in))
          st = run_err(&r, LAM_EMISMATCH, "base '%s' has another connectivity (%d / %d vs %d / %d "
                       "vertices / faces)", bp, b->nv, b->nf, in->nv, in->nf);
        else
          st = lam_encode_base_first(ctx, &made, b, in);
      }
      lam_mesh_free(b);
      free(bp);
      break;
    }
    case JOB_COMPOSE:
      st = compose(&r, stk, &sp->vars[0], NULL, LAM_DEFORM_AREA, &x);
      break;
    case JOB_DEFORM:
      st = deform_and_compose(&r, stk, sp->def, &sp->vars[0], sp->factor, &x);
      break;
    case JOB_RETARGET: st = step_retarget(&r, s, in, (const char *const *)tk->outs + o); break;
    default: st = LAM_EINTERNAL; break;
    }
    if (noted(&r, st) > 0) warn = st;
    if (st >= 0 && made) {
      lam_stack_free(own);
      own = made;
      made = NULL;
      st = write_stack(&r, own, tk->outs[o], sp->f32);
    }
    lam_stack_free(made);
    if (st >= 0 && x) st = write_mesh(&r, x, tk->outs[o]);
    lam_mesh_free(x);
    x = NULL;
    o += sp->kind == JOB_RETARGET ? sp->nvars : 1;
  }
done:
  lam_mesh_free(in);
  lam_stack_free(own);
  if (st >= 0 && warn) st = warn;
  return finish(&r, st, (const char *const *)tk->outs, tk->nouts, t_start);
}

/* ---- prepare phase ------------------------------------------------------------------ */

int lam_job_prepare_run(lam_job_worker *w, lam_task_result *res) {
  const lam_job *j = w->j;
  const job_source *src = &j->src;
  result_init(res);
  run r = {w, res, src->mesh ? src->mesh : src->stack ? src->stack : "source", ""};
  double t_start = lam_cli_now_ms();
  if (!j->nprep) return finish(&r, LAM_OK, NULL, 0, t_start);
  lam_ctx *ctx = w->ctx;
  lam_errclear(ctx);
  lam_mesh *m = NULL, *x = NULL;
  lam_stack *s = NULL;
  int st = mkdirs(&r, j->outdir);
  if (st < 0) goto done;
  if (src->mesh) {
    if ((st = read_mesh(&r, src->mesh, &m)) < 0) goto done;
    res->triangles = m->nf;
    st = lam_recipe_run(ctx, src->recipe, m, &s);
  } else {
    st = read_stack(&r, src->stack, &s);
  }
  for (int k = 0; k < src->nedits && st >= 0; k++)
    if ((st = apply_edit(&r, s, &src->edits[k])) < 0) {
      char m2[700];
      snprintf(m2, sizeof m2, "%s", *r.msg ? r.msg : lam_errmsg(ctx));
      run_err(&r, st, "source.edits[%d]: %s", k, m2);
    }
  if (st >= 0) st = write_stack(&r, s, src->out_stack, 0);
  if (st >= 0 && src->def) {
    job_attrs all = {0};
    all.nlevels = -1;
    st = deform_and_compose(&r, s, src->def, &all, src->factor, &x);
    if (st >= 0) st = write_mesh(&r, x, src->out_deformed);
  }
done:
  /* the tasks read the written stack, as a worker that did not prepare does */
  lam_stack_free(s);
  lam_mesh_free(m);
  lam_mesh_free(x);
  return finish(&r, st, j->prep_outs, j->nprep, t_start);
}
