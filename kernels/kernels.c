/* kernels.c — dispatch of per-triangle / per-vertex work to the OpenCL
 * kernels or their plain-C twins, by the context's device. */
#include "kernels.h"
#include "clrt.h"

int lam__k_geometry(lam_ctx *ctx, int32_t nv, const double *V, int32_t nf,
                    const int32_t *F, double eps, double cot_max,
                    const lam__geom_out *o) {
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_geometry(nv, V, nf, F, eps, cot_max, o, ctx->threads);
    return LAM_OK;
  }
  size_t n = (size_t)nf;
  lam__clarg a[] = {
      LAM__IN(V, sizeof(double) * 3 * (size_t)nv), LAM__IN(F, sizeof(int32_t) * 3 * n),
      LAM__SCALAR(&eps), LAM__SCALAR(&cot_max),
      LAM__OUT(o->area, sizeof(double) * n), LAM__OUT(o->normal, sizeof(double) * 3 * n),
      LAM__OUT(o->grad, sizeof(double) * 9 * n), LAM__OUT(o->frame, sizeof(double) * 9 * n),
      LAM__OUT(o->cot, sizeof(double) * 3 * n), LAM__OUT(o->g, sizeof(double) * 9 * n),
      LAM__OUT(o->flags, n)};
  return lam__cl_launch(ctx, "lam_geometry", n, a, (int)(sizeof a / sizeof a[0]));
}

int lam__k_jacobian(lam_ctx *ctx, int32_t nv, const double *Y, int32_t nf,
                    const int32_t *F, const double *grad, double *J) {
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_jacobian(nv, Y, nf, F, grad, J, ctx->threads);
    return LAM_OK;
  }
  size_t n = (size_t)nf;
  lam__clarg a[] = {LAM__IN(Y, sizeof(double) * 3 * (size_t)nv),
                    LAM__IN(F, sizeof(int32_t) * 3 * n),
                    LAM__IN(grad, sizeof(double) * 9 * n), LAM__OUT(J, sizeof(double) * 9 * n)};
  return lam__cl_launch(ctx, "lam_jacobian", n, a, (int)(sizeof a / sizeof a[0]));
}

int lam__k_divergence(lam_ctx *ctx, int32_t nv, int32_t nf, const int32_t *vt_off,
                      const int32_t *vt, const double *g, const double *W, double *b) {
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_divergence(nv, nf, vt_off, vt, g, W, b, ctx->threads);
    return LAM_OK;
  }
  size_t n = (size_t)nf;
  lam__clarg a[] = {LAM__IN(vt_off, sizeof(int32_t) * ((size_t)nv + 1)),
                    LAM__IN(vt, sizeof(int32_t) * (size_t)vt_off[nv]),
                    LAM__IN(g, sizeof(double) * 9 * n), LAM__IN(W, sizeof(double) * 9 * n),
                    LAM__OUT(b, sizeof(double) * 3 * (size_t)nv)};
  return lam__cl_launch(ctx, "lam_divergence", (size_t)nv, a, (int)(sizeof a / sizeof a[0]));
}

int lam__k_corner_sum(lam_ctx *ctx, int32_t nv, int32_t nf, const int32_t *vt_off,
                      const int32_t *vt, const double *B, double *b) {
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_corner_sum(nv, vt_off, vt, B, b, ctx->threads);
    return LAM_OK;
  }
  int32_t nvt = vt_off[nv];
  /* prefetch when B (#F by 9) is well past a core's share of the caches */
  int32_t pf = (size_t)nf * 72 > ((size_t)8 << 20) ? nvt : 0;
  lam__clarg a[] = {LAM__IN(vt_off, sizeof(int32_t) * ((size_t)nv + 1)),
                    LAM__IN(vt, sizeof(int32_t) * (size_t)nvt),
                    LAM__IN(B, sizeof(double) * 9 * (size_t)nf), LAM__SCALAR(&pf),
                    LAM__OUT(b, sizeof(double) * 3 * (size_t)nv)};
  return lam__cl_launch(ctx, "lam_corner_sum", (size_t)nv, a, (int)(sizeof a / sizeof a[0]));
}
