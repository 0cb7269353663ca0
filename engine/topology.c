/* PLACEHOLDER: replaced by the real implementation before commit. */
#include "internal.h"
int lam_topology_new(lam_ctx *ctx, lam_topology **out, const lam_mesh *m, const uint8_t *keep) { *out = NULL; return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
void lam_topology_free(lam_topology *t) {}
int lam_topology_boundary_loops(lam_ctx *ctx, const lam_topology *t, const lam_mesh *m, int32_t *nloops, int32_t **loop_off, int32_t **loop_v) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
int lam_mesh_check(lam_ctx *ctx, const lam_mesh *m, lam_mesh_report *rep) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
void lam_mesh_report_print(const lam_mesh_report *rep, void *f) {}
