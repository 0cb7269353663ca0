/* PLACEHOLDER: replaced by the real implementation before commit. */
#include "internal.h"
void lam_solver_opts_default(lam_solver_opts *o) {}
int lam_solver_new(lam_ctx *ctx, lam_solver **out, const lam_domain *d, const int32_t *pins, int32_t npins, const lam_solver_opts *opts) { *out = NULL; return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
void lam_solver_free(lam_solver *s) {}
int lam_solver_refactor(lam_ctx *ctx, lam_solver *s, const lam_domain *d2) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
int lam_solver_solve(lam_ctx *ctx, lam_solver *s, const double *b, const double *pin_pos, double *X, double *residual) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
const int32_t *lam_solver_pins(const lam_solver *s, int32_t *npins) { return 0; }
void lam_solver_get_stats(const lam_solver *s, lam_solver_stats *st) {}
int lam_poisson(lam_ctx *ctx, lam_solver *s, const double *W, const double *pin_pos, double *X, double *residual) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
