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

/* An empty spec (every option unset). Returns LAM_OK or LAM_ENOMEM. */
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
/* Calls fn for every file applying d reads (the regions' id lists). */
void lam_deformspec_files(const lam_deformspec *d, void (*fn)(void *, const char *), void *arg);

/* Deformed positions (#V by 3) of the base mesh m. Returns a lam_status
 * (message in ctx). */
int lam_deformspec_apply(lam_ctx *ctx, const lam_deformspec *d, const lam_mesh *m, double *X);

/* What lam_deformspec_apply_report did, for reports and the CLI. */
typedef struct lam_deformspec_report {
  lam_handle_deformer_info handle; /* the handle edit (all 0 without one) */
  double centroid[3];              /* the handle's centroid at rest */
  double transform[12];            /* the handle transform used (3x4) */
  int warp_axis[3];                /* axis used by taper, twist, bend (indexed
                                      by lam_warp_kind); -1 when not given */
} lam_deformspec_report;

/* lam_deformspec_apply that also fills *rep (nullable). On an error X is
 * undefined. */
int lam_deformspec_apply_report(lam_ctx *ctx, const lam_deformspec *d, const lam_mesh *m,
                                double *X, lam_deformspec_report *rep);

/* The options' --help text. */
extern const char lam_deformspec_help[];

#endif
