/* PLACEHOLDER: replaced by the real implementation before commit. */
#include "internal.h"
void lam_domain_opts_default(lam_domain_opts *o) {}
int lam_domain_new(lam_ctx *ctx, lam_domain **out, const lam_mesh *m, const lam_domain_opts *opts) { *out = NULL; return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
void lam_domain_free(lam_domain *d) {}
void lam_domain_get_info(const lam_domain *d, lam_domain_info *info) {}
const lam_mesh *lam_domain_mesh(const lam_domain *d) { return 0; }
const lam_topology *lam_domain_topology(const lam_domain *d) { return 0; }
const double *lam_domain_areas(const lam_domain *d) { return 0; }
const double *lam_domain_normals(const lam_domain *d) { return 0; }
const double *lam_domain_gradients(const lam_domain *d) { return 0; }
const double *lam_domain_frames(const lam_domain *d) { return 0; }
const uint8_t *lam_domain_kept(const lam_domain *d) { return 0; }
const int32_t *lam_domain_pins(const lam_domain *d, int32_t *npins) { return 0; }
int lam_domain_jacobian(lam_ctx *ctx, const lam_domain *d, const double *Y, double *J) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
int lam_domain_divergence(lam_ctx *ctx, const lam_domain *d, const double *W, double *b) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
