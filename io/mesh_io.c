/* PLACEHOLDER: replaced by the real implementation before commit. */
#include "engine/internal.h"
int lam_mesh_read(lam_ctx *ctx, lam_mesh **out, const char *path, lam_mesh_format fmt, lam_read_info *info) { *out = NULL; return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
int lam_mesh_write(lam_ctx *ctx, const lam_mesh *m, const char *path, lam_mesh_format fmt) { return LAM_ERROR(ctx, LAM_EINTERNAL, "not yet"); }
