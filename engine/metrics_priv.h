/*
 * metrics_priv.h — small helpers shared by engine/baseline.c,
 * engine/metrics.c and engine/bvh.c (library-internal).
 */
#ifndef LAM_METRICS_PRIV_H
#define LAM_METRICS_PRIV_H

#include "internal.h"

#include <math.h>

static inline void lam__sub3(double *r, const double *a, const double *b) {
  for (int k = 0; k < 3; k++)
    r[k] = a[k] - b[k];
}
static inline double lam__dot3(const double *a, const double *b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static inline void lam__cross3(double *r, const double *a, const double *b) {
  r[0] = a[1] * b[2] - a[2] * b[1];
  r[1] = a[2] * b[0] - a[0] * b[2];
  r[2] = a[0] * b[1] - a[1] * b[0];
}

/* LAM_ENONFINITE naming `what` and the vertex when X (#V by 3) has a NaN or
 * Inf; else LAM_OK. */
int lam__check_finite(lam_ctx *ctx, int32_t nv, const double *X, const char *what);
/* LAM_EINDEX naming `what` and the face when F (#F by 3) leaves [0, nv). */
int lam__check_faces(lam_ctx *ctx, int32_t nv, int32_t nf, const int32_t *F, const char *what);

#endif
