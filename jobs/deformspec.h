/* deformspec.h — a deformation of a stack's base as the command line
 * (`lamina deform`) and job files ("deform" step) describe it: handle
 * region + transform + fixed region solved harmonically or bi-harmonically,
 * or a global affine / taper / twist / bend. Implemented in
 * jobs/deformspec.c on top of engine/deform.c. Errors are one line in err
 * naming the option (or JSON key). */
#ifndef LAM_DEFORMSPEC_H
#define LAM_DEFORMSPEC_H

#include <stddef.h>

#include "engine/lamina.h"

typedef struct lam_deformspec lam_deformspec;

int lam_deformspec_new(lam_deformspec **out);
void lam_deformspec_free(lam_deformspec *d);

/* Sets one option by its command-line name without "--" (e.g. "handle",
 * "fixed", "translate", "rotate", "scale", "matrix", "method", "affine",
 * "taper", "twist", "bend", "axis") and its text value ("0,0,0.2",
 * "sphere:0,0,1,0.3", ...). Returns 0, or -1 with err filled (unknown
 * option: err says so and names it). */
int lam_deformspec_set(lam_deformspec *d, const char *key, const char *value, char *err,
                       size_t errlen);

/* Checks that the options form a complete deformation (before any work). */
int lam_deformspec_check(const lam_deformspec *d, char *err, size_t errlen);

/* Deformed positions (#V by 3) of the base mesh m. Returns a lam_status
 * (message in ctx). */
int lam_deformspec_apply(lam_ctx *ctx, const lam_deformspec *d, const lam_mesh *m, double *X);

/* The options' --help text. */
extern const char lam_deformspec_help[];

#endif
