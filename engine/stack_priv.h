/*
 * stack_priv.h — the in-memory layout of a lam_stack, shared by
 * engine/stack.c (operations, compose) and io/stack_h5.c (HDF5 files).
 * Library-internal.
 */
#ifndef LAM_STACK_PRIV_H
#define LAM_STACK_PRIV_H

#include "internal.h"

#define LAM__NAME_MAX 128

typedef struct lam__level {
  char name[LAM__NAME_MAX];
  double weight;          /* scalar a */
  double *weights;        /* #F per-triangle a, or NULL (then `weight`) */
  int inverted;
  int enabled;
  uint8_t *mask;          /* #F 0/1, or NULL (all 1) */
  int32_t *rank;          /* #F logical order key (<0 omitted), or NULL (the
                             level's position) */
  /* storage of K (base-frame transforms, row-major 3x3) */
  int sparse;
  int64_t nstored;        /* #F when dense */
  int32_t *idx;           /* sparse: nstored increasing triangle ids; NULL dense */
  double *K;              /* 9 * nstored */
  double *pin_offset;     /* npins by 3: d_i in the base frame Q0 of each pin's
                             reference triangle (DESIGN §3) */
  /* cache of the polar decomposition of K, which no attribute changes (so
   * batch variants, re-targeting and repeated composes reuse it): nstored
   * x 13 doubles, q (nstored x 4) then S (nstored x 9), made by the first
   * compose that weights this level (a != 1, inverted or per-triangle
   * weights), or NULL; nflip (valid when nflip_ok): its LAM_LV_FLIPPED
   * count. Dropped by lam__level_drop_polar whenever K changes; never
   * copied or written to files. The rebuild, whose last level it may be,
   * makes it at the level's second weighted rebuild (weighted_once): a
   * stack rebuilt once never needs it (lam__stack_field). */
  double *polar;
  int32_t nflip;
  int nflip_ok;
  int weighted_once;
} lam__level;

struct lam_stack {
  lam_mesh *base;         /* own copy; the domain's geometry */
  lam_domain_opts dopts;
  lam_domain *domain;
  lam_solver *solver;     /* Poisson factor on the domain, made lazily */
  int32_t npins;
  int32_t *pins;          /* sorted vertex ids (the domain's default gauge) */
  int32_t *pin_tri;       /* reference triangle of each pin (DESIGN §3) */
  int nlev, cap;
  lam__level *lev;
  /* compose workspace (the weighted levels, nlev x #F x 9 doubles) of the
   * per-triangle-order compose, kept between composes: re-faulting it in
   * each time cost more than the kernels that fill it (stack order
   * multiplies in place and needs none) */
  double *ws;
  size_t ws_len;
  /* bumped by every operation that changes what compose computes from the
   * levels (insert, remove, reorder, collapse, extract, attributes, storage):
   * caches of composite transforms (engine/retarget.c) compare it */
  uint64_t version;
  int read_f32;           /* read from a file storing K / weights as float32 */
};

/* Frees the arrays of one level (not the struct). */
void lam__level_clear(lam__level *l);
/* Forgets the polar cache of a level (call on every change of its K). */
void lam__level_drop_polar(lam__level *l);
/* Builds s->domain, pins and reference triangles from s->base and s->dopts
 * (used by lam_stack_new and by the file reader). */
int lam__stack_init_domain(lam_ctx *ctx, lam_stack *s);
/* Appends room for one more level; returns its index or a negative code. */
int lam__stack_grow(lam_ctx *ctx, lam_stack *s);

/* The first half of lam_stack_compose: the target field (DESIGN §5 when
 * opts->base is a deformed base) on the stack's domain and the positions of
 * the stack's pins (#pins by 3, DESIGN §3), without the solve. The field
 * goes to exactly one of W (#F by 9) and B, its divergence's corner terms
 * (#F by 9, lam__deform_out), which is what lam__stack_solve takes.
 * Kc (#F by 9, nullable): the composite transforms of the levels taking
 * part, as lam__stack_composite gives them; NULL = composed here (then
 * compose_ms and the polar flips are added to *cs). Fills deform_ms and adds
 * the deform flips. Shared with engine/retarget.c, which keeps Kc between
 * targets and, on the target's domain, pulls W back. */
int lam__stack_field(lam_ctx *ctx, lam_stack *s, const lam_compose_opts *opts,
                     const double *Kc, double *W, double *B, double *pos,
                     lam_compose_stats *cs);
/* The second half of lam_stack_compose: the divergence b (#V by 3, scratch)
 * summed from the corner terms B, the stack's factor made if it has none
 * (sopts, NULL: defaults with reuse on), one 3-column solve into X with the
 * pins at pos. Fills divergence_ms, factor_ms (when made), solve_ms and
 * residual of *cs. */
/* LAM_ENONFINITE when a composed surface X (n3 values) is past the
 * domain's range: it could be written, not read back (a level stretched
 * 1e150, a weight extrapolating far). */
int lam__check_composed(lam_ctx *ctx, size_t n3, const double *X);
int lam__stack_solve(lam_ctx *ctx, lam_stack *s, const lam_solver_opts *sopts, const double *B,
                     const double *pos, double *b, double *X, lam_compose_stats *cs);
/* Kc (#F by 9) = the composite transforms of the levels taking part
 * (opts->use, else the enabled levels); *nflipped = polar flips met. */
int lam__stack_composite(lam_ctx *ctx, lam_stack *s, const lam_compose_opts *opts, double *Kc,
                         int32_t *nflipped);

#endif
