/* stack_util.h — helpers shared by the stack tests (tests/engine). */
#ifndef LAM_TEST_STACK_UTIL_H
#define LAM_TEST_STACK_UTIL_H

#include "fixtures.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static inline double lam__test_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

/* Devices the tests run on; passed as cmocka prestate. */
static lam_device su_dev_c __attribute__((unused)) = LAM_DEVICE_C;
static lam_device su_dev_cl __attribute__((unused)) = LAM_DEVICE_CL;
#define SU_BOTH(f) cmocka_unit_test_prestate(f, &su_dev_c), cmocka_unit_test_prestate(f, &su_dev_cl)
#define SU_DEV(state) (*(lam_device *)*(state))

/* One context per device for the whole group: the OpenCL program build and
 * the first launch of each kernel size are paid once, not per test. */
static lam_ctx *su_ctxs[2];

static inline lam_ctx *su_ctx(void **state) {
  lam_device dev = SU_DEV(state);
  int k = dev == LAM_DEVICE_CL;
  if (!su_ctxs[k]) {
    su_ctxs[k] = fx_ctx(dev);
    if (dev == LAM_DEVICE_CL) {
      int st = lam_ctx_cl_init(su_ctxs[k], NULL);
      if (st != LAM_OK) fail_msg("OpenCL device unavailable: %s", lam_errmsg(su_ctxs[k]));
    }
  }
  lam_errclear(su_ctxs[k]);
  return su_ctxs[k];
}

static inline int su_teardown(void **state) {
  (void)state;
  for (int k = 0; k < 2; k++) {
    lam_ctx_free(su_ctxs[k]);
    su_ctxs[k] = NULL;
  }
  return 0;
}

static inline double su_diag(const lam_mesh *m) {
  double lo[3], hi[3];
  return lam_mesh_bbox(m, lo, hi);
}

/* max over vertices of |a_v - b_v| (Euclidean) */
static inline double su_maxdist(const double *a, const double *b, int32_t nv) {
  double e = 0;
  for (int32_t v = 0; v < nv; v++) {
    double x = a[3 * v] - b[3 * v], y = a[3 * v + 1] - b[3 * v + 1],
           z = a[3 * v + 2] - b[3 * v + 2];
    double d = sqrt(x * x + y * y + z * z);
    if (!(d <= e)) e = d;
  }
  return e;
}

static inline double *su_compose(lam_ctx *ctx, lam_stack *s, const lam_compose_opts *o) {
  const lam_mesh *m = lam_domain_mesh(lam_stack_domain(s));
  double *X = malloc(sizeof(double) * 3 * (size_t)m->nv);
  assert_non_null(X);
  lam_compose_stats cs;
  int st = lam_stack_compose(ctx, s, o, X, &cs);
  if (st < 0) fail_msg("compose: %s", lam_errmsg(ctx));
  return X;
}

static inline void su_ok(lam_ctx *ctx, int st) {
  if (st < 0) fail_msg("status %d: %s", st, lam_errmsg(ctx));
}

#endif
