/* retarget.c — dispatch of the re-targeting kernel (retarget.h) to OpenCL
 * (kernels/retarget.cl) or to its C twin (ref_retarget.c). */
#include "retarget.h"
#include "clrt.h"

#include <assert.h>

int lam__k_pullback(lam_ctx *ctx, const lam__pullback_in *in, double *Wd) {
  if (in->nf < 0 || in->nv < 0)
    return LAM_ERROR(ctx, LAM_EINVAL, "negative count (%d vertices, %d triangles)", in->nv,
                     in->nf);
  assert(in->P && in->F && in->ns && in->nt && in->gt && in->W && Wd);
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_pullback(in, Wd, ctx->threads);
    return LAM_OK;
  }
  if (in->nf == 0) return LAM_OK;
  size_t n = (size_t)in->nf, m9 = sizeof(double) * 9 * n, v3 = sizeof(double) * 3 * n;
  int nf = in->nf;
  lam__clarg a[] = {LAM__IN(in->P, sizeof(double) * 3 * (size_t)in->nv),
                    LAM__IN(in->F, sizeof(int32_t) * 3 * n),
                    LAM__IN(in->ns, v3),
                    LAM__IN(in->nt, v3),
                    LAM__IN(in->gt, m9),
                    LAM__IN(in->W, m9),
                    LAM__OUT(Wd, m9),
                    LAM__SCALAR(&nf)};
  /* rounded up to a multiple of 256 like the level kernels: one work-group
   * size per kernel (PoCL compiles one per size) */
  return lam__cl_launch(ctx, "lam_rt_pullback", (n + 255) / 256 * 256, a,
                        (int)(sizeof a / sizeof a[0]));
}
