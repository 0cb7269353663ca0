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
  /* compose workspace (the weighted levels, nlev x #F x 9 doubles), kept
   * between composes: re-faulting it in each time cost more than the
   * kernels that fill it */
  double *ws;
  size_t ws_len;
};

/* Frees the arrays of one level (not the struct). */
void lam__level_clear(lam__level *l);
/* Builds s->domain, pins and reference triangles from s->base and s->dopts
 * (used by lam_stack_new and by the file reader). */
int lam__stack_init_domain(lam_ctx *ctx, lam_stack *s);
/* Appends room for one more level; returns its index or a negative code. */
int lam__stack_grow(lam_ctx *ctx, lam_stack *s);

/* The first half of lam_stack_compose: the target field W (#F by 9, on the
 * stack's domain; DESIGN §5 when opts->base is a deformed base) and the
 * positions of the stack's pins (#pins by 3, DESIGN §3), without the solve.
 * Fills compose_ms, deform_ms and flipped of *cs (other fields untouched).
 * Shared with engine/retarget.c, which solves the same field elsewhere. */
int lam__stack_field(lam_ctx *ctx, lam_stack *s, const lam_compose_opts *opts, double *W,
                     double *pos, lam_compose_stats *cs);

#endif
