/*
 * solver.c — the Poisson solve of DESIGN.md §2 with CHOLMOD (cholmod_l_*,
 * 64-bit indices): L_ff X_f = b_f - L_fc X_c for the free vertices f (all
 * minus the pins c), three right-hand sides in one back-substitution.
 *
 * L_ff is cut out of the domain's upper-triangular L; the free vertices keep
 * their order, so its columns stay sorted. The couplings L_fc (a pin next to
 * a free vertex) are kept as a short list to move pins to the right-hand
 * side. Each solve is done relative to one pin per component (x - x_ref):
 * the rows of L sum to zero, so that changes nothing in exact arithmetic but
 * keeps a mesh far from the origin from losing digits to its offset.
 * Each solver owns its cholmod_common. The symbolic analysis is done
 * once; lam_solver_refactor reuses it for another domain of the same
 * connectivity.
 *
 * lam_solver_new_screened solves (diag(mass) + t L) instead (implicit
 * smoothing): same machinery, no origin shift (its rows do not sum to zero),
 * a positive mass gauges a component as a pin would; a refactor keeps the
 * solver's mass and t and takes L from the new domain.
 *
 * Safety: CHOLMOD reports "not positive definite" as a warning (LL') or not
 * at all (LDL' with a negative pivot): both are turned into LAM_ESOLVER, so
 * an indefinite L_ff (which would make the energy unbounded) never gives a
 * solution. Every solve is also checked by its residual.
 */
#define _GNU_SOURCE /* RTLD_DEFAULT */
#include "domain_priv.h"
#include "backsolve.h"

#include <cholmod.h>
#include <dlfcn.h>
#include <inttypes.h>
#include <math.h>
#include <omp.h>
#include <pthread.h>
#include <stdio.h>

/* AUTO rules, set by bench/solver.c on this kind of machine (2 cores,
 * OpenBLAS, analyze + factor + solve of 3 columns, median of 5, ms):
 *
 *   unknowns  simplicial AMD  supernodal AMD  supernodal METIS  Eigen LLT
 *     6.5k        23.6            27.6             63.4           17.1
 *    37.7k       157             151              262            104
 *    44.5k       282             320              628            216
 *     151k      1827             995             1610            945
 *     603k     12526            6118             7286          11616
 *    2.41M    114705           17754            29659
 *
 * Simplicial LDL' wins (or ties) below ~50k unknowns; supernodal wins
 * above, by 1.8x at 151k, 2x at 603k and 6x at 2.41M. (With cholmod_l_solve
 * simplicial also solved fastest; lamina's own back-substitution, used
 * since, solves either factor about equally fast: 17.1 vs 18.1 ms at 151k,
 * 94 vs 103 ms at 603k, supernodal vs simplicial.) METIS cuts the factor's fill by 25-35 % (factor 3.1 s vs 4.4 s at
 * 603k, 10.4 s vs 12.8 s at 2.41M) but its analysis costs 3-5x AMD's (18.5 s
 * vs 4.2 s at 2.41M), so one factorization is always cheaper with AMD. When
 * the analysis serves several factorizations (opts->reuse: lam_solver_
 * refactor over meshes of one connectivity) METIS pays back after ~2
 * refactorizations at 603k and ~6 at 2.41M, ~11 at 151k: METIS from 300k.
 * (LAM__SIMPLICIAL_MAX, in internal.h, is shared with the other factors.) */
#define LAM__METIS_MIN_REUSE 300000

/* A solve is rejected when its residual is not finite, or when it is above
 * LAM__RESIDUAL_MAX relative to the right-hand side and not explained by
 * rounding: a correct (backward-stable) solve has a normwise backward error
 * |r| / (|L_ff| |x| + |rhs|) near 1e-16, while its relative residual grows
 * with cond(L_ff) and can pass 1e-6 on fine meshes with smooth fields. */
#define LAM__RESIDUAL_MAX 1e-6
#define LAM__BACKWARD_MAX 1e-10

_Static_assert(sizeof(SuiteSparse_long) == sizeof(int64_t), "SuiteSparse_long is 64-bit");

struct lam_solver {
  const lam_domain *d;
  lam_solver_opts opts;
  cholmod_common cm;
  int cm_started;
  cholmod_sparse *A;        /* L_ff, upper (stype 1) */
  cholmod_factor *L;
  double normA;             /* 1-norm of L_ff */
  int factored;             /* the last factorization succeeded */
  int32_t *pins, npins;
  int64_t *map;             /* #V: free index >= 0, or -1 - pin index */
  int32_t *vfree;           /* n_free: vertex of each free index */
  int32_t *ref;             /* n_free: pin index of its component's first pin,
                               the origin of the unknowns (pure L only) */
  int shift;                /* solve relative to ref (rows of A sum to zero) */
  double *mass, t;          /* screened: A = diag(mass) + t L; mass NULL: A = L */
  int64_t n_free;
  /* couplings L_fc: free index, pin index, value */
  int64_t ncpl;
  int64_t *cpl_f;
  int32_t *cpl_p;
  double *cpl_x;
  void (*blas_threads)(int);/* openblas_set_num_threads when present */
  int (*blas_release)(void);/* blas_thread_shutdown_ with opts.blas_release */
  lam_backsolve backsolve;
  double *ws_R, *ws_Y, *ws_X;  /* solve work space (solve_workspace) */
  lam__bsplan *bsplan;        /* schedule of lam__backsolve3, for bsplan_threads */
  int bsplan_threads;
  lam_solver_stats st;
};

/* ---- CHOLMOD error capture ------------------------------------------------ */

/* CHOLMOD's error handler has no user pointer: route it through a
 * thread-local pointer set around each call (contexts are per thread). */
typedef struct cm_capture {
  int status;
  char msg[256];
} cm_capture;
static _Thread_local cm_capture *tl_cap;

static void cm_handler(int status, const char *file, int line, const char *message) {
  (void)file;
  (void)line;
  if (!tl_cap || tl_cap->status < 0) return; /* keep the first error */
  tl_cap->status = status;
  snprintf(tl_cap->msg, sizeof tl_cap->msg, "%s", message ? message : "");
}

#define CM_CALL(cap, expr) \
  ((cap)->status = 0, (cap)->msg[0] = 0, tl_cap = (cap), (expr))
#define CM_DONE() (tl_cap = NULL)

static const char *cm_status_name(int s) {
  switch (s) {
  case CHOLMOD_OK: return "ok";
  case CHOLMOD_NOT_INSTALLED: return "method not installed";
  case CHOLMOD_OUT_OF_MEMORY: return "out of memory";
  case CHOLMOD_TOO_LARGE: return "integer overflow";
  case CHOLMOD_INVALID: return "invalid input";
  case CHOLMOD_GPU_PROBLEM: return "GPU failure";
  case CHOLMOD_NOT_POSDEF: return "not positive definite";
  case CHOLMOD_DSMALL: return "tiny pivot";
  default: return "unknown status";
  }
}

const char *lam__cholmod_status(int s) { return cm_status_name(s); }

/* Translates a failed CHOLMOD call. what names the step. */
static int cm_fail(lam_ctx *ctx, const lam_solver *s, const cm_capture *cap, const char *what) {
  int cs = s->cm.status;
  if (cs == CHOLMOD_OUT_OF_MEMORY)
    return LAM_ERROR_BACKEND(ctx, LAM_ENOMEM, cs, "CHOLMOD ran out of memory in %s (%" PRId64
                             " unknowns)", what, s->n_free);
  return LAM_ERROR_BACKEND(ctx, LAM_ESOLVER, cs, "CHOLMOD %s failed: %s (status %d%s%s)", what,
                           cm_status_name(cs), cs, cap->msg[0] ? ": " : "", cap->msg);
}

/* Threads. SuiteSparse 5.12 (CHOLMOD 3.0.x) has no Common field for them
 * (Common->nthreads_max arrived with CHOLMOD 4): its OpenMP loops (clearing
 * and copying supernodes, once per supernode) carry a compile-time
 * num_threads(CHOLMOD_OMP_NUM_THREADS) = 4, whatever OMP_NUM_THREADS says.
 * The heavy work is in the BLAS, set through openblas_set_num_threads when
 * OpenBLAS is the BLAS in use. For a one-thread context (batch workers) the
 * CHOLMOD loops are serialized around the call with max-active-levels 0;
 * with more threads they keep CHOLMOD's fixed 4. */
typedef struct thr_save {
  int levels;
  int changed;
  int (*release)(void); /* OpenBLAS's threads stopped at the end */
} thr_save;

static thr_save threads_begin(lam_ctx *ctx, lam_solver *s) {
  int n = lam_ctx_threads(ctx);
  /* OpenBLAS starts its threads again at its next multi-threaded call */
  thr_save t = {0, 0, n > 1 ? s->blas_release : NULL};
#if CHOLMOD_MAIN_VERSION >= 4
  s->cm.nthreads_max = n;
#endif
  if (s->blas_threads) s->blas_threads(n);
  if (n <= 1) {
    t.levels = omp_get_max_active_levels();
    t.changed = 1;
    omp_set_max_active_levels(0);
  }
  return t;
}

static void threads_end(thr_save t) {
  if (t.changed) omp_set_max_active_levels(t.levels);
  if (t.release) t.release();
}

/* Memory. On these VMs a factorization spends a large share of its time in
 * the kernel faulting in and zeroing fresh 4 KiB pages of the factor
 * (measured: bunny00 simplicial factor 111 -> 62 ms, 127 -> 92 ms with
 * 2 MiB pages). SuiteSparse takes its allocator from the process-wide
 * SuiteSparse_config, so large blocks are given transparent huge pages
 * there (lam__huge_malloc), once per process; small ones stay with malloc.
 * Blocks stay free()-able, so CHOLMOD's realloc/free keep working
 * unchanged. LAMINA_NO_HUGEPAGES=1 in the environment turns this off. */
static void install_allocator(void) {
  if (getenv("LAMINA_NO_HUGEPAGES")) return; /* for A/B measurements */
  SuiteSparse_config.malloc_func = lam__huge_malloc;
  SuiteSparse_config.calloc_func = lam__huge_calloc;
}

static pthread_once_t lam__alloc_once = PTHREAD_ONCE_INIT;

/* ---- construction ----------------------------------------------------------- */

void lam_solver_opts_default(lam_solver_opts *o) {
  o->kind = LAM_FACTOR_AUTO;
  o->ordering = LAM_ORDER_AUTO;
  o->reuse = 0;
}

void lam_solver_free(lam_solver *s) {
  if (!s) return;
  if (s->cm_started) {
    cholmod_l_free_factor(&s->L, &s->cm);
    cholmod_l_free_sparse(&s->A, &s->cm);
    cholmod_l_finish(&s->cm);
  }
  free(s->pins);
  free(s->map);
  free(s->vfree);
  free(s->ref);
  free(s->mass);
  free(s->cpl_f);
  free(s->cpl_p);
  free(s->cpl_x);
  free(s->ws_R);
  free(s->ws_Y);
  free(s->ws_X);
  lam__backsolve3_plan_free(s->bsplan);
  free(s);
}

static int check_pins(lam_ctx *ctx, const lam_domain *d, const int32_t *pins, int32_t npins) {
  int32_t nv = d->mesh->nv;
  if (npins < 0) return LAM_ERROR(ctx, LAM_EINVAL, "pin count %d is negative", (int)npins);
  if (npins > 0 && !pins) return LAM_ERROR(ctx, LAM_EINVAL, "%d pins but no pin array", (int)npins);
  for (int32_t i = 0; i < npins; i++) {
    if (pins[i] < 0 || pins[i] >= nv)
      return LAM_ERROR(ctx, LAM_EINVAL, "pin %d is vertex %d, out of range [0, %d)", (int)i,
                       (int)pins[i], (int)nv);
    if (i > 0 && pins[i] <= pins[i - 1])
      return LAM_ERROR(ctx, LAM_EINVAL,
                       "pins must be sorted increasing and unique: pin %d is vertex %d after %d",
                       (int)i, (int)pins[i], (int)pins[i - 1]);
  }
  return LAM_OK;
}

/* Every component needs a pin (else L_ff is singular), and so does every
 * vertex on no kept triangle (its row of L is empty). In a screened system a
 * positive mass does the same job as a pin. */
static int check_gauge(lam_ctx *ctx, lam_solver *s) {
  int st = LAM_OK;
  const lam_topology *t = s->d->topo;
  const double *mass = s->mass;
  int32_t nv = s->d->mesh->nv, nc = t->ncomp;
  int32_t *first = lam__alloc(ctx, (size_t)nc + 1, sizeof *first, "component pins");
  uint8_t *held = lam__calloc(ctx, (size_t)nc + 1, 1, "component gauge flags");
  if (!first || !held) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t c = 0; c < nc; c++) first[c] = -1;
  for (int32_t v = 0; v < nv; v++) {
    int32_t c = t->comp[v];
    int heavy = mass && mass[v] > 0;
    if (s->map[v] >= 0) {
      if (c < 0 && !heavy) {
        st = LAM_ERROR(ctx, LAM_EINVAL, "vertex %d is on no kept triangle and is not pinned%s",
                       (int)v, mass ? " (and has no mass)" : "");
        goto cleanup;
      }
      if (c >= 0 && heavy) held[c] = 1;
    } else if (c >= 0) {
      held[c] = 1;
      if (first[c] < 0) first[c] = (int32_t)(-1 - s->map[v]);
    }
  }
  for (int32_t v = 0; v < nv; v++) {
    int32_t c = t->comp[v];
    if (c >= 0 && !held[c]) {
      st = LAM_ERROR(ctx, LAM_EINVAL, "component %d (lowest vertex %d) has no pin%s", (int)c,
                     (int)v, mass ? " and no mass" : "");
      goto cleanup;
    }
  }
  if (s->shift)
    for (int64_t i = 0; i < s->n_free; i++) s->ref[i] = first[t->comp[s->vfree[i]]];
cleanup:
  free(first);
  free(held);
  return st;
}

/* Fills A_ff = (diag(mass) + t L)_ff (or L_ff) values (and, when pattern,
 * its pattern) and the couplings A_fc from domain d. With pattern = 0 the
 * pattern must already be d's (refactor). */
static void fill_system(lam_solver *s, const lam_domain *d, int pattern) {
  const int64_t *Lp = d->Lp, *Li = d->Li;
  const double *Lx = d->Lx, *mass = s->mass;
  double t = mass ? s->t : 1;
  SuiteSparse_long *Ap = s->A->p, *Ai = s->A->i;
  double *Ax = s->A->x;
  int64_t p = 0, q = 0;
  for (int64_t j = 0; j < s->n_free; j++) {
    int32_t v = s->vfree[j];
    if (pattern) Ap[j] = p;
    for (int64_t k = Lp[v]; k < Lp[v + 1]; k++) {
      int64_t u = Li[k], mu = s->map[u];
      if (mu >= 0) {
        if (pattern) Ai[p] = mu;
        Ax[p++] = mass ? t * Lx[k] + (u == v ? mass[v] : 0) : Lx[k];
      }
    }
  }
  if (pattern) Ap[s->n_free] = p;
  /* couplings: entry (u, v) of the upper triangle with exactly one pinned */
  int32_t nv = d->mesh->nv;
  for (int32_t v = 0; v < nv; v++)
    for (int64_t k = Lp[v]; k < Lp[v + 1]; k++) {
      int64_t u = Li[k], mu = s->map[u], mv = s->map[v];
      if ((mu >= 0) == (mv >= 0)) continue;
      if (pattern) {
        s->cpl_f[q] = mu >= 0 ? mu : mv;
        s->cpl_p[q] = (int32_t)(mu >= 0 ? -1 - mv : -1 - mu);
      }
      s->cpl_x[q++] = t * Lx[k]; /* never a diagonal: no mass term */
    }
}

int64_t lam__cholmod_bad_pivot(const cholmod_factor *L) {
  if (L->minor < L->n) return (int64_t)L->minor;
  if (L->is_super || L->is_ll || L->xtype != CHOLMOD_REAL) return -1;
  const SuiteSparse_long *Lp = L->p;
  const double *Lx = L->x;
  for (size_t j = 0; j < L->n; j++)
    if (!(Lx[Lp[j]] > 0)) return (int64_t)j;
  return -1;
}

static int factorize(lam_ctx *ctx, lam_solver *s) {
  cm_capture cap;
  s->factored = 0;
  thr_save ts = threads_begin(ctx, s);
  double t0 = lam__now_ms();
  CM_CALL(&cap, cholmod_l_factorize(s->A, s->L, &s->cm));
  CM_DONE();
  threads_end(ts);
  s->st.factor_ms = lam__now_ms() - t0;
  if (s->cm.status < 0 && s->L->minor >= s->L->n) return cm_fail(ctx, s, &cap, "factorization");
  int64_t bad = lam__cholmod_bad_pivot(s->L);
  if (bad >= 0) {
    int64_t col = bad;
    /* the minor is in the permuted order; name the vertex too */
    const SuiteSparse_long *perm = s->L->Perm;
    int32_t v = perm && col < s->n_free ? s->vfree[perm[col]] : -1;
    return LAM_ERROR_BACKEND(ctx, LAM_ESOLVER, CHOLMOD_NOT_POSDEF,
                             "stiffness matrix not positive definite at column %" PRId64
                             " of %" PRId64 " (vertex %d; %s factor%s%s)",
                             col, s->n_free, (int)v,
                             s->L->is_super ? "supernodal LL'" : s->L->is_ll ? "LL'" : "LDL'",
                             cap.msg[0] ? ": " : "", cap.msg);
  }
  s->normA = cholmod_l_norm_sparse(s->A, 1, &s->cm);
  s->factored = 1;
  return LAM_OK;
}

/* mass NULL: the Poisson system L; else the screened diag(mass) + t L. */
static int solver_build(lam_ctx *ctx, lam_solver **out, const lam_domain *d, const double *mass,
                        double t, const int32_t *pins, int32_t npins,
                        const lam_solver_opts *opts) {
  int st = LAM_OK;
  lam_solver *s = NULL;
  cm_capture cap;
  static const int32_t none[1] = {0};
  *out = NULL;
  if (!d) return LAM_ERROR(ctx, LAM_EINVAL, "domain is NULL");
  if (!pins && !mass) pins = lam_domain_pins(d, &npins);
  if (!pins && !npins) pins = none;
  if ((st = check_pins(ctx, d, pins, npins)) < 0) return st;

  s = calloc(1, sizeof *s);
  if (!s) return LAM_ERROR(ctx, LAM_ENOMEM, "out of memory allocating a solver");
  s->d = d;
  s->shift = !mass;
  s->t = t;
  if (mass) {
    s->mass = lam__alloc(ctx, (size_t)d->mesh->nv, sizeof *s->mass, "screening mass");
    if (!s->mass) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
    memcpy(s->mass, mass, sizeof *mass * (size_t)d->mesh->nv);
  }
  if (opts) s->opts = *opts;
  else lam_solver_opts_default(&s->opts);
  int32_t nv = d->mesh->nv;
  s->npins = npins;
  s->pins = lam__alloc(ctx, (size_t)npins, sizeof *s->pins, "solver pins");
  s->map = lam__alloc(ctx, (size_t)nv, sizeof *s->map, "free vertex map");
  s->vfree = lam__alloc(ctx, (size_t)nv - (size_t)npins, sizeof *s->vfree, "free vertices");
  s->ref = lam__alloc(ctx, (size_t)nv - (size_t)npins, sizeof *s->ref, "reference pins");
  if (!s->pins || !s->map || !s->vfree || !s->ref) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  memcpy(s->pins, pins, sizeof *pins * (size_t)npins);
  for (int32_t v = 0, i = 0; v < nv; v++) {
    if (i < npins && pins[i] == v) s->map[v] = -1 - (int64_t)i++;
    else {
      s->map[v] = s->n_free;
      s->vfree[s->n_free++] = v;
    }
  }
  LAM_TRY(st = check_gauge(ctx, s));

  /* sizes of L_ff and of the coupling list */
  int64_t nnz = 0;
  for (int32_t v = 0; v < nv; v++)
    for (int64_t k = d->Lp[v]; k < d->Lp[v + 1]; k++) {
      int in_u = s->map[d->Li[k]] >= 0, in_v = s->map[v] >= 0;
      nnz += in_u && in_v;
      s->ncpl += in_u != in_v;
    }
  s->cpl_f = lam__alloc(ctx, (size_t)s->ncpl, sizeof *s->cpl_f, "pin couplings");
  s->cpl_p = lam__alloc(ctx, (size_t)s->ncpl, sizeof *s->cpl_p, "pin couplings");
  s->cpl_x = lam__alloc(ctx, (size_t)s->ncpl, sizeof *s->cpl_x, "pin couplings");
  if (!s->cpl_f || !s->cpl_p || !s->cpl_x) {
    st = LAM_ENOMEM;
    goto cleanup;
  }

  /* look the BLAS thread setter up at run time: present only with OpenBLAS */
  *(void **)&s->blas_threads = dlsym(RTLD_DEFAULT, "openblas_set_num_threads");
  if (ctx->opts.blas_release && !getenv("LAMINA_NO_BLAS_RELEASE")) /* for A/B runs */
    *(void **)&s->blas_release = dlsym(RTLD_DEFAULT, "blas_thread_shutdown_");

  pthread_once(&lam__alloc_once, install_allocator);
  cholmod_l_start(&s->cm);
  s->cm_started = 1;
  s->cm.error_handler = cm_handler;
  s->cm.print = 0; /* messages reach us through the handler, not stdout */

  lam_factor_kind kind = s->opts.kind;
  if (kind == LAM_FACTOR_AUTO)
    kind = s->n_free < LAM__SIMPLICIAL_MAX ? LAM_FACTOR_SIMPLICIAL : LAM_FACTOR_SUPERNODAL;
  lam_ordering ord = s->opts.ordering;
  if (ord == LAM_ORDER_AUTO)
    ord = s->opts.reuse && s->n_free >= LAM__METIS_MIN_REUSE ? LAM_ORDER_METIS : LAM_ORDER_AMD;
  if (kind != LAM_FACTOR_SIMPLICIAL && kind != LAM_FACTOR_SUPERNODAL) {
    st = LAM_ERROR(ctx, LAM_EINVAL, "unknown factor kind %d", (int)s->opts.kind);
    goto cleanup;
  }
  if (ord != LAM_ORDER_AMD && ord != LAM_ORDER_METIS && ord != LAM_ORDER_NESDIS) {
    st = LAM_ERROR(ctx, LAM_EINVAL, "unknown ordering %d", (int)s->opts.ordering);
    goto cleanup;
  }
  s->cm.supernodal = kind == LAM_FACTOR_SIMPLICIAL ? CHOLMOD_SIMPLICIAL : CHOLMOD_SUPERNODAL;
  s->cm.final_ll = 0; /* simplicial stays LDL' (no square roots); supernodal is LL' */
  s->cm.nmethods = 1;
  s->cm.method[0].ordering = ord == LAM_ORDER_AMD     ? CHOLMOD_AMD
                             : ord == LAM_ORDER_METIS ? CHOLMOD_METIS
                                                      : CHOLMOD_NESDIS;
  s->cm.postorder = 1;
  s->st.kind = kind;
  s->st.ordering = ord;
  s->st.n_free = s->n_free;
  s->st.nnz_A = nnz;
  s->st.assemble_ms = d->info.assemble_ms;
  if (s->n_free == 0) goto done; /* everything pinned: nothing to factor */

  CM_CALL(&cap, s->A = cholmod_l_allocate_sparse((size_t)s->n_free, (size_t)s->n_free,
                                                 (size_t)nnz, 1, 1, 1, CHOLMOD_REAL, &s->cm));
  CM_DONE();
  if (!s->A) {
    st = cm_fail(ctx, s, &cap, "allocation of L_ff");
    goto cleanup;
  }
  fill_system(s, d, 1);

  thr_save ts = threads_begin(ctx, s);
  double t0 = lam__now_ms();
  CM_CALL(&cap, s->L = cholmod_l_analyze(s->A, &s->cm));
  CM_DONE();
  threads_end(ts);
  s->st.analyze_ms = lam__now_ms() - t0;
  if (!s->L || s->cm.status < 0) {
    st = cm_fail(ctx, s, &cap, "analysis");
    goto cleanup;
  }
  s->st.nnz_factor = s->cm.lnz;
  s->st.flops = s->cm.fl;
  LAM_TRY(st = factorize(ctx, s));
  s->st.kind = s->L->is_super ? LAM_FACTOR_SUPERNODAL : LAM_FACTOR_SIMPLICIAL;

done:
  *out = s;
  return LAM_OK;

cleanup:
  lam_solver_free(s);
  return st;
}

int lam_solver_new(lam_ctx *ctx, lam_solver **out, const lam_domain *d, const int32_t *pins,
                   int32_t npins, const lam_solver_opts *opts) {
  return solver_build(ctx, out, d, NULL, 1, pins, npins, opts);
}

/* pins NULL means no pins here (the screened system needs no gauge). */
int lam_solver_new_screened(lam_ctx *ctx, lam_solver **out, const lam_domain *d,
                            const double *mass, double t, const int32_t *pins,
                            int32_t npins, const lam_solver_opts *opts) {
  *out = NULL;
  if (!d) return LAM_ERROR(ctx, LAM_EINVAL, "domain is NULL");
  if (!mass) return LAM_ERROR(ctx, LAM_EINVAL, "screened system without a mass array");
  if (!(t > 0) || !isfinite(t))
    return LAM_ERROR(ctx, LAM_EINVAL, "screening time step %g must be finite and > 0", t);
  for (int32_t v = 0; v < d->mesh->nv; v++)
    if (!(mass[v] >= 0) || !isfinite(mass[v]))
      return LAM_ERROR(ctx, LAM_EINVAL, "mass of vertex %d is %g (must be finite and >= 0)",
                       (int)v, mass[v]);
  return solver_build(ctx, out, d, mass, t, pins, npins, opts);
}

int lam_solver_refactor(lam_ctx *ctx, lam_solver *s, const lam_domain *d2) {
  const lam_domain *d = s->d;
  if (!d2) return LAM_ERROR(ctx, LAM_EINVAL, "domain is NULL");
  const lam_mesh *a = d->mesh, *b = d2->mesh;
  if (a->nv != b->nv || a->nf != b->nf)
    return LAM_ERROR(ctx, LAM_EMISMATCH,
                     "domain has %d vertices / %d faces, the solver's has %d / %d", (int)b->nv,
                     (int)b->nf, (int)a->nv, (int)a->nf);
  for (int32_t f = 0; f < a->nf; f++) {
    if (memcmp(a->F + 3 * (size_t)f, b->F + 3 * (size_t)f, 3 * sizeof(int32_t)))
      return LAM_ERROR(ctx, LAM_EMISMATCH, "face %d differs from the solver's domain", (int)f);
    if (d->kept[f] != d2->kept[f])
      return LAM_ERROR(ctx, LAM_EMISMATCH,
                       "triangle %d is dropped as degenerate in only one of the two domains",
                       (int)f);
  }
  /* same faces and same kept set give the same L pattern; check anyway */
  if (memcmp(d->Lp, d2->Lp, sizeof *d->Lp * ((size_t)a->nv + 1)) ||
      memcmp(d->Li, d2->Li, sizeof *d->Li * (size_t)d->Lp[a->nv]))
    return LAM_ERROR(ctx, LAM_EINTERNAL, "stiffness patterns differ for identical connectivity");
  s->d = d2;
  s->st.assemble_ms = d2->info.assemble_ms;
  if (s->n_free == 0) return LAM_OK;
  fill_system(s, d2, 0);
  return factorize(ctx, s);
}

/* ---- solve ------------------------------------------------------------------ */

/* |v|_2 without overflow or underflow on the way: the plain sum unless it
 * left the normal range (coordinates near 1e+-154 and beyond), then scaled
 * by the largest entry. */
static double norm2(const double *v, size_t n) {
  double ss = 0, big = 0;
  for (size_t i = 0; i < n; i++) ss += v[i] * v[i];
  if (isfinite(ss) && ss > 1e-280) return sqrt(ss);
  for (size_t i = 0; i < n; i++) big = fmax(big, fabs(v[i]));
  if (!(big > 0) || !isfinite(big)) return big; /* 0, inf or NaN */
  ss = 0;
  for (size_t i = 0; i < n; i++) ss += (v[i] / big) * (v[i] / big);
  return big * sqrt(ss);
}

/* Work space of the solve, allocated at the first solve and kept (a solve
 * allocates nothing): rhs / residual, the permuted columns, the solution in
 * free order (each n by 3 interleaved), and the back-substitution's plan for
 * the context's thread count (made again only when that count changes). */
static int solve_workspace(lam_ctx *ctx, lam_solver *s) {
  size_t n = (size_t)s->n_free;
  int T = lam_ctx_threads(ctx);
  if (!s->ws_R) {
    s->ws_R = lam__alloc(ctx, n, 3 * sizeof(double), "solve right-hand side");
    s->ws_Y = lam__alloc(ctx, n, 3 * sizeof(double), "solve columns");
    s->ws_X = lam__alloc(ctx, n, 3 * sizeof(double), "solve solution");
    if (!s->ws_R || !s->ws_Y || !s->ws_X) {
      free(s->ws_R), free(s->ws_Y), free(s->ws_X);
      s->ws_R = s->ws_Y = s->ws_X = NULL;
      return LAM_ENOMEM;
    }
  }
  if (lam__backsolve3_handles(s->L) && (!s->bsplan || s->bsplan_threads != T)) {
    lam__backsolve3_plan_free(s->bsplan);
    s->bsplan = lam__backsolve3_plan(s->L, T);
    s->bsplan_threads = T;
    if (!s->bsplan) return LAM_ERROR(ctx, LAM_ENOMEM, "out of memory for the solve's schedule");
  }
  return LAM_OK;
}

/* Y (n by 3 interleaved, factor order) := A^{-1} Y with cholmod_l_solve:
 * the fallback for factor forms lam__backsolve3 does not handle, and the
 * reference it is compared with. Uses X as column-major scratch. */
static int cholmod_solve3(lam_ctx *ctx, lam_solver *s, double *Y, double *X) {
  cm_capture cap;
  size_t n = (size_t)s->n_free;
  /* cholmod_l_solve applies the permutation itself: hand it free order */
  const SuiteSparse_long *perm = s->L->Perm;
  for (size_t k = 0; k < n; k++)
    for (int c = 0; c < 3; c++) X[(size_t)(perm ? perm[k] : (SuiteSparse_long)k) + c * n] = Y[3 * k + c];
  cholmod_dense B = {.nrow = n, .ncol = 3, .nzmax = 3 * n, .d = n, .x = X,
                     .xtype = CHOLMOD_REAL, .dtype = CHOLMOD_DOUBLE};
  cholmod_dense *Z;
  CM_CALL(&cap, Z = cholmod_l_solve(CHOLMOD_A, s->L, &B, &s->cm));
  CM_DONE();
  if (!Z) return cm_fail(ctx, s, &cap, "solve");
  const double *Zx = Z->x;
  for (size_t k = 0; k < n; k++)
    for (int c = 0; c < 3; c++) Y[3 * k + c] = Zx[(size_t)(perm ? perm[k] : (SuiteSparse_long)k) + c * n];
  cholmod_l_free_dense(&Z, &s->cm);
  return LAM_OK;
}

int lam_solver_set_backsolve(lam_solver *s, lam_backsolve which) {
  if (which != LAM_BACKSOLVE_AUTO && which != LAM_BACKSOLVE_CHOLMOD) return LAM_EINVAL;
  s->backsolve = which;
  return LAM_OK;
}

int lam_solver_solve(lam_ctx *ctx, lam_solver *s, const double *b, const double *pin_pos,
                     double *X, double *residual) {
  int st = LAM_OK;
  int64_t n = s->n_free;
  double t0 = lam__now_ms();
  if (residual) *residual = 0;
  if (n > 0 && !s->factored)
    return LAM_ERROR(ctx, LAM_ESOLVER, "the last factorization failed: refactor before solving");
  if (n > 0) {
    if ((st = solve_workspace(ctx, s)) < 0) return st;
    double *R = s->ws_R, *Y = s->ws_Y, *Xf = s->ws_X;
    /* rhs of the unknowns x - x_ref, x_ref = the component's first pin */
    for (int64_t i = 0; i < n; i++) memcpy(R + 3 * i, b + 3 * (size_t)s->vfree[i], 3 * sizeof *R);
    static const double origin[3] = {0, 0, 0};
    for (int64_t q = 0; q < s->ncpl; q++) {
      const double *xp = pin_pos + 3 * (size_t)s->cpl_p[q];
      const double *xr = s->shift ? pin_pos + 3 * (size_t)s->ref[s->cpl_f[q]] : origin;
      for (int k = 0; k < 3; k++) R[3 * s->cpl_f[q] + k] -= s->cpl_x[q] * (xp[k] - xr[k]);
    }
    /* the permutation, once on the way in and once on the way out */
    const SuiteSparse_long *perm = s->L->Perm;
    for (int64_t k = 0; k < n; k++) memcpy(Y + 3 * k, R + 3 * (perm ? perm[k] : k), 3 * sizeof *Y);
    if (s->backsolve == LAM_BACKSOLVE_AUTO && s->bsplan) {
      lam__backsolve3(s->L, s->bsplan, Y);
      s->st.solve_threads = lam__backsolve3_plan_threads(s->bsplan);
    } else {
      thr_save ts = threads_begin(ctx, s);
      st = cholmod_solve3(ctx, s, Y, Xf);
      threads_end(ts);
      if (st < 0) return st;
      s->st.solve_threads = 0;
    }
    for (int64_t k = 0; k < n; k++) memcpy(Xf + 3 * (perm ? perm[k] : k), Y + 3 * k, 3 * sizeof *Xf);

    /* residual R := rhs - A Xf in one pass over A's upper triangle, each
     * entry used for both triangles */
    const SuiteSparse_long *Ap = s->A->p, *Ai = s->A->i;
    const double *Ax = s->A->x;
    double nb = norm2(R, 3 * (size_t)n), nx = norm2(Xf, 3 * (size_t)n);
    for (int64_t j = 0; j < n; j++) {
      const double *xj = Xf + 3 * j;
      double a0 = 0, a1 = 0, a2 = 0;
      for (int64_t p = Ap[j]; p < Ap[j + 1]; p++) {
        int64_t i = Ai[p];
        double a = Ax[p];
        double *ri = R + 3 * i;
        ri[0] -= a * xj[0], ri[1] -= a * xj[1], ri[2] -= a * xj[2];
        if (i != j) {
          const double *xi = Xf + 3 * i;
          a0 += a * xi[0], a1 += a * xi[1], a2 += a * xi[2];
        }
      }
      double *rj = R + 3 * j;
      rj[0] -= a0, rj[1] -= a1, rj[2] -= a2;
    }
    double nr = norm2(R, 3 * (size_t)n);
    double res = nb > 0 ? nr / nb : nr;
    double berr = nr / (s->normA * nx + nb);
    if (residual) *residual = res;
    if (!isfinite(res) || !(berr <= LAM__BACKWARD_MAX || res <= LAM__RESIDUAL_MAX))
      return LAM_ERROR(ctx, LAM_ESOLVER,
                       "solution rejected: relative residual %g (backward error %g) over %" PRId64
                       " unknowns", res, berr, n);
    for (int64_t i = 0; i < n; i++)
      for (int k = 0; k < 3; k++)
        X[3 * (size_t)s->vfree[i] + k] =
            Xf[3 * i + k] + (s->shift ? pin_pos[3 * (size_t)s->ref[i] + k] : 0);
  }
  for (int32_t i = 0; i < s->npins; i++)
    for (int k = 0; k < 3; k++) X[3 * (size_t)s->pins[i] + k] = pin_pos[3 * (size_t)i + k];
  s->st.solve_ms = lam__now_ms() - t0;
  return st;
}

const int32_t *lam_solver_pins(const lam_solver *s, int32_t *npins) {
  if (npins) *npins = s->npins;
  return s->pins;
}

void lam_solver_get_stats(const lam_solver *s, lam_solver_stats *st) { *st = s->st; }

void lam_solver_matrix(const lam_solver *s, int64_t *n, const int64_t **Ap, const int64_t **Ai,
                       const double **Ax, const int32_t **free_to_vertex) {
  static const int64_t empty[1] = {0};
  if (n) *n = s->n_free;
  if (Ap) *Ap = s->A ? (const int64_t *)s->A->p : empty;
  if (Ai) *Ai = s->A ? (const int64_t *)s->A->i : NULL;
  if (Ax) *Ax = s->A ? (const double *)s->A->x : NULL;
  if (free_to_vertex) *free_to_vertex = s->vfree;
}

int lam_poisson(lam_ctx *ctx, lam_solver *s, const double *W, const double *pin_pos, double *X,
                double *residual) {
  int st = LAM_OK;
  const lam_domain *d = s->d;
  double *b = lam__alloc(ctx, (size_t)d->mesh->nv, 3 * sizeof(double), "divergence");
  double *pp = NULL;
  if (!b) return LAM_ENOMEM;
  if (!pin_pos) {
    pp = lam__alloc(ctx, (size_t)s->npins, 3 * sizeof(double), "pin positions");
    if (!pp) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
    for (int32_t i = 0; i < s->npins; i++)
      memcpy(pp + 3 * (size_t)i, d->mesh->V + 3 * (size_t)s->pins[i], 3 * sizeof(double));
    pin_pos = pp;
  }
  LAM_TRY(st = lam_domain_divergence(ctx, d, W, b));
  LAM_TRY(st = lam_solver_solve(ctx, s, b, pin_pos, X, residual));
cleanup:
  free(b);
  free(pp);
  return st;
}
