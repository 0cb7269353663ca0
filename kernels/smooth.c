/* smooth.c (kernels) — dispatch of the smoother kernels (smooth.h) to
 * OpenCL (kernels/smooth.cl) or to their C twins (ref_smooth.c). */
#include "smooth.h"
#include "clrt.h"

#define NARGS(a) ((int)(sizeof(a) / sizeof((a)[0])))

/* work-items rounded up to a multiple of 256 (levels.c says why) */
static size_t items(size_t n) {
  return (n + 255) / 256 * 256;
}

int lam__k_nfilter(lam_ctx *ctx, const lam__nfilter_in *in, double *out) {
  if (in->nf < 0) return LAM_ERROR(ctx, LAM_EINVAL, "negative triangle count %d", in->nf);
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_nfilter(in, out, ctx->threads);
    return LAM_OK;
  }
  if (in->nf == 0) return LAM_OK;
  size_t n = (size_t)in->nf;
  double sn = in->sigma_n, sup = in->support, cell = in->cell, lx = in->lo[0], ly = in->lo[1],
         lz = in->lo[2];
  uint32_t nb = in->nbuckets;
  int32_t nf = in->nf;
  lam__clarg a[] = {LAM__IN(in->c, sizeof(double) * 3 * n),
                    LAM__IN(in->n, sizeof(double) * 3 * n),
                    LAM__IN(in->area, sizeof(double) * n),
                    LAM__IN(in->comp, sizeof(int32_t) * n),
                    LAM__IN(in->sigma, sizeof(double) * n),
                    LAM__SCALAR(&sn),
                    LAM__SCALAR(&sup),
                    LAM__SCALAR(&nb),
                    LAM__IN(in->off, sizeof(int32_t) * ((size_t)nb + 1)),
                    LAM__IN(in->tri, sizeof(int32_t) * n),
                    LAM__SCALAR(&cell),
                    LAM__SCALAR(&lx),
                    LAM__SCALAR(&ly),
                    LAM__SCALAR(&lz),
                    LAM__OUT(out, sizeof(double) * 3 * n),
                    LAM__SCALAR(&nf)};
  return lam__cl_launch(ctx, "lam_sm_nfilter", items(n), a, NARGS(a));
}

int lam__k_rotate(lam_ctx *ctx, int32_t nf, const double *n, const double *m, double *W) {
  if (nf < 0) return LAM_ERROR(ctx, LAM_EINVAL, "negative triangle count %d", nf);
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_rotate(nf, n, m, W, ctx->threads);
    return LAM_OK;
  }
  if (nf == 0) return LAM_OK;
  size_t k = (size_t)nf;
  lam__clarg a[] = {LAM__IN(n, sizeof(double) * 3 * k), LAM__IN(m, sizeof(double) * 3 * k),
                    LAM__OUT(W, sizeof(double) * 9 * k), LAM__SCALAR(&nf)};
  return lam__cl_launch(ctx, "lam_sm_rotate", items(k), a, NARGS(a));
}
