/* job_fallback.c — stand-ins for the parts of lamina that a job's steps
 * use but that this build may not contain yet (jobs/CMakeLists.txt defines
 * LAM_NO_RECIPE / LAM_NO_DEFORMSPEC / LAM_NO_RETARGET when jobs/recipe.c,
 * jobs/deformspec.c or engine/retarget.c is missing). They do no work: a job
 * naming such a step fails validation with "not available in this build". */
#include "job_priv.h"

#include <stdio.h>
#include <stdlib.h>

#define UNAVAILABLE(what, file) \
  "%s are not available in this build (" file " is missing)", what

#ifdef LAM_NO_RECIPE
struct lam_recipe { int n; };
int lam_recipe_new(lam_recipe **out) { return (*out = calloc(1, sizeof **out)) ? 0 : -1; }
void lam_recipe_free(lam_recipe *r) { free(r); }
int lam_recipe_nsteps(const lam_recipe *r) { return r->n; }
int lam_recipe_add_spec(lam_recipe *r, const char *spec, char *err, size_t errlen) {
  (void)r, (void)spec;
  snprintf(err, errlen, UNAVAILABLE("decomposition recipes", "jobs/recipe.c"));
  return -1;
}
int lam_recipe_add_json(lam_recipe *r, const json_t *step, const char *where,
                        const char *base_dir, char *err, size_t errlen) {
  (void)step, (void)base_dir;
  char e[256];
  lam_recipe_add_spec(r, "", e, sizeof e);
  snprintf(err, errlen, "%s: %s", where, e);
  return -1;
}
int lam_recipe_load(lam_recipe *r, const char *path, char *err, size_t errlen) {
  (void)path;
  return lam_recipe_add_spec(r, "", err, errlen);
}
int lam_recipe_run(lam_ctx *ctx, const lam_recipe *r, const lam_mesh *m, lam_stack **out) {
  (void)ctx, (void)r, (void)m;
  *out = NULL;
  return LAM_EUNSUPPORTED;
}
const char lam_recipe_help[] = "decomposition recipes are not available in this build\n";
#endif

#ifdef LAM_NO_DEFORMSPEC
struct lam_deformspec { int unused; };
int lam_deformspec_new(lam_deformspec **out) { return (*out = calloc(1, sizeof **out)) ? 0 : -1; }
void lam_deformspec_free(lam_deformspec *d) { free(d); }
int lam_deformspec_set(lam_deformspec *d, const char *key, const char *value, char *err,
                       size_t errlen) {
  (void)d, (void)key, (void)value;
  snprintf(err, errlen, UNAVAILABLE("deformation specs", "jobs/deformspec.c"));
  return -1;
}
int lam_deformspec_check(const lam_deformspec *d, char *err, size_t errlen) {
  return lam_deformspec_set((lam_deformspec *)d, "", "", err, errlen);
}
int lam_deformspec_apply(lam_ctx *ctx, const lam_deformspec *d, const lam_mesh *m, double *X) {
  (void)ctx, (void)d, (void)m, (void)X;
  return LAM_EUNSUPPORTED;
}
const char lam_deformspec_help[] = "deformation specs are not available in this build\n";
#endif

#ifdef LAM_NO_RETARGET
void lam_retarget_opts_default(lam_retarget_opts *o) {
  o->domain = LAM_RETARGET_SOURCE;
  o->solver = NULL;
}
int lam_retarget_new(lam_ctx *ctx, lam_retarget **out, lam_stack *src,
                     const lam_retarget_opts *opts) {
  (void)ctx, (void)src, (void)opts;
  *out = NULL;
  return LAM_EUNSUPPORTED;
}
void lam_retarget_free(lam_retarget *r) { (void)r; }
int lam_retarget_set_target(lam_ctx *ctx, lam_retarget *r, const double *Y) {
  (void)ctx, (void)r, (void)Y;
  return LAM_EUNSUPPORTED;
}
int lam_retarget_solve(lam_ctx *ctx, lam_retarget *r, const lam_compose_opts *opts, double *X,
                       lam_compose_stats *stats) {
  (void)ctx, (void)r, (void)opts, (void)X, (void)stats;
  return LAM_EUNSUPPORTED;
}
#endif
