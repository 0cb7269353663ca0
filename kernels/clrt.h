/*
 * clrt.h — the OpenCL runtime owned by a lam_ctx (internal).
 *
 * One device, one context, one in-order queue and one program per lam_ctx.
 * The program is every .cl file of kernels/ (common.cl first), embedded at
 * build time, built once at the first launch (PoCL caches the binary on disk
 * so a second process does not recompile). Kernels are looked up by name and
 * cached.
 */
#ifndef LAM_CLRT_H
#define LAM_CLRT_H

#include "engine/internal.h"

struct lam__cl;
void lam__cl_free(struct lam__cl *cl);

/* Opens the device and builds the program if not done yet. LAM_OK / LAM_ECL
 * (message lists the platforms and devices found, or the build log). */
int lam__cl_open(lam_ctx *ctx);

typedef enum lam__argkind {
  LAM__ARG_IN,      /* host array read by the kernel */
  LAM__ARG_OUT,     /* host array written by the kernel */
  LAM__ARG_INOUT,
  LAM__ARG_SCALAR   /* by value: ptr to the value, bytes = its size */
} lam__argkind;

typedef struct lam__clarg {
  lam__argkind kind;
  void *ptr;
  size_t bytes;
} lam__clarg;

#define LAM__IN(p, n)    ((lam__clarg){LAM__ARG_IN, (void *)(p), (n)})
#define LAM__OUT(p, n)   ((lam__clarg){LAM__ARG_OUT, (void *)(p), (n)})
#define LAM__INOUT(p, n) ((lam__clarg){LAM__ARG_INOUT, (void *)(p), (n)})
#define LAM__SCALAR(p)   ((lam__clarg){LAM__ARG_SCALAR, (void *)(p), sizeof *(p)})

/* Runs kernel `name` over `global` work-items with the given arguments, in
 * order, and waits until the OUT/INOUT arrays hold the results. Zero-sized
 * arrays are allowed. LAM_OK / LAM_ECL / LAM_ENOMEM. */
int lam__cl_launch(lam_ctx *ctx, const char *name, size_t global,
                   const lam__clarg *args, int nargs);

#endif
