/* PLACEHOLDER: replaced by the real implementation before commit. */
#include "clrt.h"
void lam__cl_free(struct lam__cl *cl) {}
int lam__cl_open(lam_ctx *ctx) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
int lam__cl_launch(lam_ctx *ctx, const char *name, size_t global, const lam__clarg *args, int nargs) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
int lam_ctx_cl_init(lam_ctx *ctx, double *build_ms) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
const char *lam_ctx_cl_device_name(const lam_ctx *ctx) { return ""; }
