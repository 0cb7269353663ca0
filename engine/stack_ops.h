/*
 * stack_ops.h — stack operations shared by engine/stack.c and
 * engine/decompose.c (library-internal; not part of lamina.h).
 */
#ifndef LAM_STACK_OPS_H
#define LAM_STACK_OPS_H

#include "stack_priv.h"

/* lam_stack_insert_encoded without the per-level warning: *ndeg receives
 * the number of triangles degenerate in A (their K is I), so a caller
 * inserting several levels reports one summary. */
int lam__stack_insert_encoded_count(lam_ctx *ctx, lam_stack *s, int j, const char *name,
                                    const double *A, const double *B, int32_t *ndeg);

#endif
