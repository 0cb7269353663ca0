/*
 * backsolve.h — forward/backward substitution over a CHOLMOD factor for
 * three right-hand sides stored interleaved (n by 3, row-major), so that each
 * entry of the factor is read once for all three columns, on one or several
 * threads over independent subtrees of the elimination tree
 * (engine/backsolve.c; library-internal).
 */
#ifndef LAM_BACKSOLVE_H
#define LAM_BACKSOLVE_H

#include <cholmod.h>
#include <stdint.h>

/* 1 when lam__backsolve3 handles factor L: numeric real double factor with
 * 64-bit indices (cholmod_l_*), simplicial LDL' or LL', or supernodal LL'
 * (CHOLMOD has no supernodal LDL'). 0 otherwise: use cholmod_l_solve. */
int lam__backsolve3_handles(const cholmod_factor *L);

/* The schedule and work space of the solve for L's symbolic structure and a
 * thread count: which subtrees each thread takes, and the per-thread
 * buffers. It depends on the pattern only, so it survives numeric
 * refactorizations. NULL when out of memory. */
typedef struct lam__bsplan lam__bsplan;
lam__bsplan *lam__backsolve3_plan(const cholmod_factor *L, int threads);
void lam__backsolve3_plan_free(lam__bsplan *p);
/* The number of threads the plan actually uses (1 when the tree or the
 * factor is too small to split). */
int lam__backsolve3_plan_threads(const lam__bsplan *p);

/* Y := (L L')^{-1} Y or (L D L')^{-1} Y in the factor's (permuted) order: Y is
 * L->n by 3 interleaved. L must be handled and p made for it. The result does
 * not depend on the run, only on the plan's thread count (fixed summation
 * order). */
void lam__backsolve3(const cholmod_factor *L, lam__bsplan *p, double *Y);

#endif
