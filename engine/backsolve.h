/*
 * backsolve.h — forward/backward substitution over a CHOLMOD factor for
 * three right-hand sides stored interleaved (n by 3, row-major), so that each
 * entry of the factor is read once for all three columns (engine/backsolve.c;
 * library-internal).
 */
#ifndef LAM_BACKSOLVE_H
#define LAM_BACKSOLVE_H

#include <cholmod.h>
#include <stdint.h>

/* 1 when lam__backsolve3 handles factor L: numeric real double factor with
 * 64-bit indices (cholmod_l_*), simplicial LDL' or LL', or supernodal LL'
 * (CHOLMOD has no supernodal LDL'). 0 otherwise: use cholmod_l_solve. */
int lam__backsolve3_handles(const cholmod_factor *L);

/* Doubles of work space lam__backsolve3 needs for L (handled): 3 x the
 * tallest supernode (0 for a simplicial factor). */
size_t lam__backsolve3_work(const cholmod_factor *L);

/* Y := (L L')^{-1} Y or (L D L')^{-1} Y in the factor's (permuted) order: Y is
 * L->n by 3 interleaved, work has lam__backsolve3_work(L) doubles. L must be
 * handled. */
void lam__backsolve3(const cholmod_factor *L, double *Y, double *work);

#endif
