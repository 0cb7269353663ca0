/* PLACEHOLDER: replaced by the real implementation before commit. */
#include "kernels.h"
int lam__k_geometry(lam_ctx *ctx, int32_t nv, const double *V, int32_t nf, const int32_t *F, double eps, double cot_max, const lam__geom_out *out) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
int lam__k_jacobian(lam_ctx *ctx, int32_t nv, const double *Y, int32_t nf, const int32_t *F, const double *grad, double *J) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
int lam__k_divergence(lam_ctx *ctx, int32_t nv, int32_t nf, const int32_t *vt_off, const int32_t *vt, const double *g, const double *W, double *b) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
