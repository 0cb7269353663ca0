/* levels.c — dispatch of the level kernels (levels.h) to OpenCL
 * (kernels/levels.cl) or to their C twins (ref_levels.c), by the context's
 * device. Absent optional arrays are passed to OpenCL as one-element dummies
 * with a has_/want_ flag, so kernels never see a NULL buffer. Counts come
 * from the per-triangle flags (scratch when the caller wants none). Every
 * kernel but compose runs LAM_LV_CHUNK consecutive triangles per work-item
 * (levels.cl says why) and takes the triangle count as its last argument. */
#include "levels.h"
#include "clrt.h"

#include <assert.h>
#include <string.h>

#define NARGS(a) ((int)(sizeof(a) / sizeof((a)[0])))

static int32_t count_flags(const uint8_t *flags, size_t n, uint8_t mask) {
  int32_t c = 0;
  for (size_t i = 0; i < n; i++) c += (flags[i] & mask) != 0;
  return c;
}

/* flags buffer for a CL launch: the caller's, or scratch */
static uint8_t *flags_buf(lam_ctx *ctx, uint8_t *flags, size_t n, uint8_t **scratch) {
  *scratch = NULL;
  if (flags) return flags;
  *scratch = lam__alloc(ctx, n, 1, "level kernel flags");
  return *scratch;
}

/* Work-items of a kernel that runs LAM_LV_CHUNK triangles each, rounded up
 * to a multiple of 256 (the runtime's bulk work-group size; the extra items
 * find no triangle): the runtime then never launches a remainder, and PoCL
 * compiles each kernel for one work-group size instead of two (~0.5-1.7 s
 * each, cold). */
static size_t chunks(size_t n) {
  size_t g = (n + LAM_LV_CHUNK - 1) / LAM_LV_CHUNK;
  return (g + 255) / 256 * 256;
}

static int check_nf(lam_ctx *ctx, int32_t nf) {
  if (nf < 0) return LAM_ERROR(ctx, LAM_EINVAL, "negative triangle count %d", nf);
  return LAM_OK;
}

int lam__k_encode(lam_ctx *ctx, int32_t nv, const double *A, const double *B,
                  int32_t nf, const int32_t *F, const double *Q0, double eps,
                  double *K, uint8_t *flags, int32_t *ndegenerate) {
  int st = check_nf(ctx, nf);
  if (st) return st;
  assert(A && B && F && Q0 && K);
  if (ctx->opts.device == LAM_DEVICE_C) {
    int32_t c = lam__ref_encode(nv, A, B, nf, F, Q0, eps, K, flags, ctx->threads);
    if (ndegenerate) *ndegenerate = c;
    return LAM_OK;
  }
  if (ndegenerate) *ndegenerate = 0;
  if (nf == 0) return LAM_OK;
  size_t n = (size_t)nf, vb = sizeof(double) * 3 * (size_t)nv;
  uint8_t *scratch, *fl = flags_buf(ctx, flags, n, &scratch);
  if (!fl) return LAM_ENOMEM;
  lam__clarg a[] = {LAM__IN(A, vb), LAM__IN(B, vb),
                    LAM__IN(F, sizeof(int32_t) * 3 * n), LAM__IN(Q0, sizeof(double) * 9 * n),
                    LAM__SCALAR(&eps), LAM__OUT(K, sizeof(double) * 9 * n),
                    LAM__OUT(fl, n), LAM__SCALAR(&nf)};
  st = lam__cl_launch(ctx, "lam_lv_encode", chunks(n), a, NARGS(a));
  if (st >= 0 && ndegenerate) *ndegenerate = count_flags(fl, n, LAM_LV_DEGENERATE);
  free(scratch);
  return st;
}

/* The CL polar kernels take the closed form's common case alone (a simple
 * top eigenvalue of Horn's matrix) and mark the other triangles
 * LAM_LV_REDO: those are redone here by the whole closed form
 * (lam_lv_polar_closed), which marks LAM_LV_NEAR3 the ones it cannot take
 * (a near-triple top eigenvalue, levels.h), redone in turn by the Jacobi
 * kernel: the C twin's choices, made per triangle. The redone values
 * overwrite the kernel's q and S (when q is given) or its H of weighting w
 * (when w is given), and the mark is cleared. Such triangles are rare
 * (K near a half-turn, or extrapolated through det 0), so the gather and
 * scatter cost nothing measurable. */
static int polar_redo(lam_ctx *ctx, size_t n, const double *K, uint8_t *fl, uint8_t mark,
                      double *q, double *S, const lam__weight *w, double *H) {
  size_t m = 0;
  for (size_t i = 0; i < n; i++) m += (fl[i] & mark) != 0;
  if (m == 0) return LAM_OK;
  int st = LAM_OK;
  int32_t mi = (int32_t)m;
  size_t *idx = lam__alloc(ctx, m, sizeof *idx, "polar redo indices");
  double *buf = lam__alloc(ctx, m, (9 + 4 + 9 + 9 + 1) * sizeof(double), "polar redo");
  uint8_t *fs = lam__alloc(ctx, m, 1, "polar redo flags");
  uint8_t *mk = w && w->mask ? lam__alloc(ctx, m, 1, "polar redo mask") : NULL;
  if (!idx || !buf || !fs || (w && w->mask && !mk)) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  double *Ks = buf, *qs = Ks + 9 * m, *Ss = qs + 4 * m, *Hs = Ss + 9 * m, *as = Hs + 9 * m;
  m = 0;
  for (size_t i = 0; i < n; i++)
    if (fl[i] & mark) {
      fl[i] &= (uint8_t)~mark;
      memcpy(Ks + 9 * m, K + 9 * i, 9 * sizeof(double));
      if (w && w->a_t) as[m] = w->a_t[i];
      if (mk) mk[m] = w->mask[i];
      idx[m++] = i;
    }
  int closed = mark == LAM_LV_REDO; /* else Jacobi, which has no flags */
  lam__clarg a[5] = {LAM__IN(Ks, sizeof(double) * 9 * m), LAM__OUT(qs, sizeof(double) * 4 * m),
                     LAM__OUT(Ss, sizeof(double) * 9 * m)};
  int na = 3;
  if (closed) a[na++] = LAM__OUT(fs, m);
  a[na++] = LAM__SCALAR(&mi);
  LAM_TRY(st = lam__cl_launch(ctx, closed ? "lam_lv_polar_closed" : "lam_lv_polar_jacobi",
                              chunks(m), a, na));
  if (closed) LAM_TRY(st = polar_redo(ctx, m, Ks, fs, LAM_LV_NEAR3, qs, Ss, NULL, NULL));
  if (q)
    for (size_t j = 0; j < m; j++) {
      memcpy(q + 4 * idx[j], qs + 4 * j, 4 * sizeof(double));
      memcpy(S + 9 * idx[j], Ss + 9 * j, 9 * sizeof(double));
    }
  if (w) {
    lam__weight ws = {w->a, w->a_t ? as : NULL, w->invert, mk};
    LAM_TRY(st = lam__k_weight(ctx, mi, qs, Ss, &ws, Hs));
    for (size_t j = 0; j < m; j++) memcpy(H + 9 * idx[j], Hs + 9 * j, 9 * sizeof(double));
  }
cleanup:
  free(idx);
  free(buf);
  free(fs);
  free(mk);
  return st;
}

int lam__k_polar(lam_ctx *ctx, int32_t nf, const double *K, double *q,
                 double *S, uint8_t *flags, int32_t *nflipped) {
  int st = check_nf(ctx, nf);
  if (st) return st;
  assert(K && q && S);
  if (ctx->opts.device == LAM_DEVICE_C) {
    int32_t c = lam__ref_polar(nf, K, q, S, flags, ctx->threads);
    if (nflipped) *nflipped = c;
    return LAM_OK;
  }
  if (nflipped) *nflipped = 0;
  if (nf == 0) return LAM_OK;
  size_t n = (size_t)nf;
  uint8_t *scratch, *fl = flags_buf(ctx, flags, n, &scratch);
  if (!fl) return LAM_ENOMEM;
  lam__clarg a[] = {LAM__IN(K, sizeof(double) * 9 * n), LAM__OUT(q, sizeof(double) * 4 * n),
                    LAM__OUT(S, sizeof(double) * 9 * n), LAM__OUT(fl, n), LAM__SCALAR(&nf)};
  st = lam__cl_launch(ctx, "lam_lv_polar", chunks(n), a, NARGS(a));
  if (st >= 0) st = polar_redo(ctx, n, K, fl, LAM_LV_REDO, q, S, NULL, NULL);
  if (st >= 0 && nflipped) *nflipped = count_flags(fl, n, 0xff);
  free(scratch);
  return st;
}

/* The weight arguments as kernel arguments (dummies for absent arrays). */
typedef struct weight_args {
  double a;
  int has_at, invert, has_mask;
  double dummy_a;
  uint8_t dummy_mask;
} weight_args;

/* Fills wa and writes the six kernel arguments a, a_t, has_at, invert,
 * mask, has_mask (in the kernels' order) to dst; returns 6. wa must live
 * until the launch. */
static int weight_clargs(lam__clarg *dst, weight_args *wa, const lam__weight *w, size_t n) {
  wa->a = w->a;
  wa->has_at = w->a_t != NULL;
  wa->invert = w->invert != 0;
  wa->has_mask = w->mask != NULL;
  wa->dummy_a = 0;
  wa->dummy_mask = 1;
  dst[0] = LAM__SCALAR(&wa->a);
  dst[1] = wa->has_at ? LAM__IN(w->a_t, sizeof(double) * n) : LAM__IN(&wa->dummy_a, sizeof(double));
  dst[2] = LAM__SCALAR(&wa->has_at);
  dst[3] = LAM__SCALAR(&wa->invert);
  dst[4] = wa->has_mask ? LAM__IN(w->mask, n) : LAM__IN(&wa->dummy_mask, 1);
  dst[5] = LAM__SCALAR(&wa->has_mask);
  return 6;
}

/* The weighting of (q, S) on the device: into H (lam_lv_weight) or, with
 * mul, onto C as C <- H C (lam_lv_weight_mul); the arguments are the same. */
static int weight_launch(lam_ctx *ctx, int32_t nf, const double *q, const double *S,
                         const lam__weight *w, double *out, int mul) {
  size_t n = (size_t)nf;
  weight_args wa;
  lam__clarg a[10] = {LAM__IN(q, sizeof(double) * 4 * n), LAM__IN(S, sizeof(double) * 9 * n)};
  int na = 2 + weight_clargs(a + 2, &wa, w, n);
  a[na++] = mul ? LAM__INOUT(out, sizeof(double) * 9 * n) : LAM__OUT(out, sizeof(double) * 9 * n);
  a[na++] = LAM__SCALAR(&nf);
  return lam__cl_launch(ctx, mul ? "lam_lv_weight_mul" : "lam_lv_weight", chunks(n), a, na);
}

int lam__k_weight(lam_ctx *ctx, int32_t nf, const double *q, const double *S,
                  const lam__weight *w, double *H) {
  int st = check_nf(ctx, nf);
  if (st) return st;
  assert(q && S && w && H);
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_weight(nf, q, S, w, H, ctx->threads);
    return LAM_OK;
  }
  return nf == 0 ? LAM_OK : weight_launch(ctx, nf, q, S, w, H, 0);
}

int lam__k_polar_weight(lam_ctx *ctx, int32_t nf, const double *K,
                        const lam__weight *w, double *H, uint8_t *flags,
                        int32_t *nflipped) {
  int st = check_nf(ctx, nf);
  if (st) return st;
  assert(K && w && H);
  if (ctx->opts.device == LAM_DEVICE_C) {
    int32_t c = lam__ref_polar_weight(nf, K, w, H, flags, ctx->threads);
    if (nflipped) *nflipped = c;
    return LAM_OK;
  }
  if (nflipped) *nflipped = 0;
  if (nf == 0) return LAM_OK;
  size_t n = (size_t)nf;
  uint8_t *scratch, *fl = flags_buf(ctx, flags, n, &scratch);
  if (!fl) return LAM_ENOMEM;
  weight_args wa;
  lam__clarg a[10] = {LAM__IN(K, sizeof(double) * 9 * n)};
  int na = 1 + weight_clargs(a + 1, &wa, w, n);
  a[na++] = LAM__OUT(H, sizeof(double) * 9 * n);
  a[na++] = LAM__OUT(fl, n);
  a[na++] = LAM__SCALAR(&nf);
  st = lam__cl_launch(ctx, "lam_lv_polar_weight", chunks(n), a, na);
  if (st >= 0) st = polar_redo(ctx, n, K, fl, LAM_LV_REDO, NULL, NULL, w, H);
  if (st >= 0 && nflipped) *nflipped = count_flags(fl, n, 0xff);
  free(scratch);
  return st;
}

int lam__k_weight_mul(lam_ctx *ctx, int32_t nf, const double *q, const double *S,
                      const lam__weight *w, double *C) {
  int st = check_nf(ctx, nf);
  if (st) return st;
  assert(q && S && w && C);
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_weight_mul(nf, q, S, w, C, ctx->threads);
    return LAM_OK;
  }
  return nf == 0 ? LAM_OK : weight_launch(ctx, nf, q, S, w, C, 1);
}

int lam__k_mask_mul(lam_ctx *ctx, int32_t nf, int nk, const double *const *K,
                    const uint8_t *const *mask, int first, double *C) {
  int st = check_nf(ctx, nf);
  if (st) return st;
  assert(nk >= 0 && nk <= LAM_LV_MASK_MAX && C && (nk == 0 || (K && mask)));
  if (ctx->opts.device == LAM_DEVICE_C || nk == 0) {
    lam__ref_mask_mul(nf, nk, K, mask, first, C, ctx->threads); /* nk = 0: C = I or C */
    return LAM_OK;
  }
  if (nf == 0) return LAM_OK;
  size_t n = (size_t)nf, m9 = sizeof(double) * 9 * n;
  int has_mask = 0;
  lam__clarg a[2 * LAM_LV_MASK_MAX + 5];
  int na = 0;
  double dummy_k[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  uint8_t dummy_mask = 1;
  for (int l = 0; l < LAM_LV_MASK_MAX; l++)
    a[na++] = l < nk ? LAM__IN(K[l], m9) : LAM__IN(dummy_k, sizeof dummy_k);
  for (int l = 0; l < LAM_LV_MASK_MAX; l++) {
    int h = l < nk && mask[l];
    has_mask |= h << l;
    a[na++] = h ? LAM__IN(mask[l], n) : LAM__IN(&dummy_mask, 1);
  }
  a[na++] = LAM__SCALAR(&nk);
  a[na++] = LAM__SCALAR(&has_mask);
  a[na++] = LAM__SCALAR(&first);
  a[na++] = LAM__INOUT(C, m9);
  a[na++] = LAM__SCALAR(&nf);
  /* one triangle per work-item, rounded up like chunks() */
  return lam__cl_launch(ctx, "lam_lv_mask_mul", (n + 255) / 256 * 256, a, na);
}

int lam__k_compose(lam_ctx *ctx, int32_t nf, int32_t nlev, const double *H,
                   const int8_t *order, double *K) {
  int st = check_nf(ctx, nf);
  if (st) return st;
  assert(K && (H || nlev == 0));
  if (nlev < 0) return LAM_ERROR(ctx, LAM_EINVAL, "negative level count %d", nlev);
  if (order) {
    if (nlev > 127)
      return LAM_ERROR(ctx, LAM_EINVAL, "%d levels: a logical order holds at most 127", nlev);
    for (size_t i = 0; i < (size_t)nf * (size_t)nlev; i++)
      if (order[i] < -1 || order[i] >= nlev)
        return LAM_ERROR(ctx, LAM_EINVAL,
                         "logical order of triangle %zu, position %zu: level %d not in [-1, %d)",
                         i / (size_t)nlev, i % (size_t)nlev, order[i], nlev);
  }
  size_t hn;
  if (lam__mul((size_t)nlev, (size_t)nf * 9 * sizeof(double), &hn))
    return LAM_ERROR(ctx, LAM_ENOMEM, "%d levels of %d triangles overflow", nlev, nf);
  if (ctx->opts.device == LAM_DEVICE_C) {
    lam__ref_compose(nf, nlev, H, order, K, ctx->threads);
    return LAM_OK;
  }
  if (nf == 0) return LAM_OK;
  size_t n = (size_t)nf;
  double dummy_h[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  int8_t dummy_order = -1;
  int has_order = order != NULL;
  lam__clarg a[] = {
      LAM__SCALAR(&nf), LAM__SCALAR(&nlev),
      nlev > 0 ? LAM__IN(H, hn) : LAM__IN(dummy_h, sizeof dummy_h),
      has_order ? LAM__IN(order, n * (size_t)nlev) : LAM__IN(&dummy_order, 1),
      LAM__SCALAR(&has_order), LAM__OUT(K, sizeof(double) * 9 * n)};
  /* one triangle per work-item, rounded up like chunks() */
  return lam__cl_launch(ctx, "lam_lv_compose", (n + 255) / 256 * 256, a, NARGS(a));
}

int lam__k_deform(lam_ctx *ctx, const lam__deform_in *in,
                  const lam__deform_out *out, int32_t *nflagged) {
  int st = check_nf(ctx, in->nf);
  if (st) return st;
  assert(in->P && in->F && in->kept && in->Q0 && in->tg && (in->K || in->lev));
  assert(!out->W != !out->B && (!out->B || (in->gt && !out->Qp && !out->D)));
  assert(!in->lev || (out->B && in->lev->q && in->lev->S));
  if (in->mode < LAM_DEFORM_AREA || in->mode > LAM_DEFORM_LINEAR)
    return LAM_ERROR(ctx, LAM_EINVAL, "deforming-factor mode %d is not area (0), none (1) "
                     "or linear (2)", in->mode);
  if (ctx->opts.device == LAM_DEVICE_C) {
    int32_t c = lam__ref_deform(in, out, ctx->threads);
    if (nflagged) *nflagged = c;
    return LAM_OK;
  }
  if (nflagged) *nflagged = 0;
  if (in->nf == 0) return LAM_OK;
  size_t n = (size_t)in->nf, m9 = sizeof(double) * 9 * n;
  uint8_t *scratch, *fl = flags_buf(ctx, out->flags, n, &scratch);
  if (!fl) return LAM_ENOMEM;
  int mode = in->mode, nf = in->nf, has_C = in->K != NULL;
  double dummy_C = 0;
  weight_args wa;
  /* the B kernels read no Q0 (levels.cl: LAM_LV_DEGEN_REDO) */
  lam__clarg a[24] = {LAM__IN(in->P, sizeof(double) * 3 * (size_t)in->nv),
                      LAM__IN(in->F, sizeof(int32_t) * 3 * n), LAM__IN(in->kept, n)};
  int na = 3;
  if (!out->B) a[na++] = LAM__IN(in->Q0, m9);
  a[na++] = LAM__IN(in->tg, sizeof(double) * 4 * n);
  double *extra = NULL; /* Q' or D when only the other one is wanted */
  const char *kname = "lam_lv_deform";
  if (in->lev) {
    kname = "lam_lv_deform_div_w";
    a[na++] = has_C ? LAM__IN(in->K, m9) : LAM__IN(&dummy_C, sizeof dummy_C);
    a[na++] = LAM__SCALAR(&has_C);
    a[na++] = LAM__IN(in->lev->q, sizeof(double) * 4 * n);
    a[na++] = LAM__IN(in->lev->S, m9);
    na += weight_clargs(a + na, &wa, &in->lev->w, n);
  } else {
    a[na++] = LAM__IN(in->K, m9);
  }
  a[na++] = LAM__SCALAR(&mode);
  if (out->B) {
    if (!in->lev) kname = "lam_lv_deform_div";
    a[na++] = LAM__IN(in->gt, sizeof(double) * 4 * n);
    a[na++] = LAM__OUT(out->B, m9);
  } else {
    a[na++] = LAM__OUT(out->W, m9);
    if (out->Qp || out->D) {
      kname = "lam_lv_deform_pin";
      if (!out->Qp || !out->D) {
        extra = lam__alloc(ctx, n, 9 * sizeof(double), "deform scratch");
        if (!extra) {
          free(scratch);
          return LAM_ENOMEM;
        }
      }
      a[na++] = LAM__OUT(out->Qp ? out->Qp : extra, m9);
      a[na++] = LAM__OUT(out->D ? out->D : extra, m9);
    }
  }
  a[na++] = LAM__OUT(fl, n);
  a[na++] = LAM__SCALAR(&nf);
  st = lam__cl_launch(ctx, kname, chunks(n), a, na);
  free(extra);
  if (st >= 0 && out->B) {
    lam__deform_out o1 = *out;
    o1.flags = fl;
    for (size_t i = 0; i < n; i++)
      if (fl[i] & LAM_LV_REDO) lam__ref_deform_tri(in, &o1, i);
  }
  if (st >= 0 && nflagged) *nflagged = count_flags(fl, n, 0xff);
  free(scratch);
  return st;
}
