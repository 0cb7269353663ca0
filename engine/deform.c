/*
 * deform.c — deforming a base mesh (DESIGN.md §5 takes the result as P'):
 * global warps along an axis (taper, twist, bend), affine maps, and the
 * handle deformer.
 *
 * Warps (Barr 1984, "Global and local deformations of solid primitives"),
 * on the axis through the bounding-box centre c of X, t = (x_a - lo_a) / L,
 * L = hi_a - lo_a the box's extent along the axis a:
 *  - taper: the cross-section about the axis is scaled by a0 + (a1 - a0) t;
 *  - twist: rotated about the axis (right-handed) by a0 + (a1 - a0) t;
 *  - bend: the axis becomes a circular arc of radius R = L / a0 through c,
 *    tangent to the axis there, curving towards u = (a+1)%3: a point at
 *    offset s = x_a - c_a and height h = x_u - c_u goes to the angle
 *    phi = s / R on the circle of radius R - h about (c_a, c_u + R). Arc
 *    length is kept along the axis (h = 0), so the axis keeps its length L.
 */
#include "domain_priv.h"

#include <math.h>

/* ---- affine maps and warps --------------------------------------------- */

void lam_affine_apply(const double M[12], int32_t nv, const double *X, double *Y) {
  for (int32_t v = 0; v < nv; v++) {
    const double *x = X + 3 * (size_t)v;
    double p0 = x[0], p1 = x[1], p2 = x[2]; /* X and Y may alias */
    double *y = Y + 3 * (size_t)v;
    for (int r = 0; r < 3; r++)
      y[r] = M[4 * r] * p0 + M[4 * r + 1] * p1 + M[4 * r + 2] * p2 + M[4 * r + 3];
  }
}

int lam_warp_apply(lam_ctx *ctx, const lam_warp *w, int32_t nv, const double *X, double *Y) {
  static const char *const names[] = {"taper", "twist", "bend"};
  if (!w) return LAM_ERROR(ctx, LAM_EINVAL, "warp is NULL");
  if ((int)w->kind < LAM_WARP_TAPER || w->kind > LAM_WARP_BEND)
    return LAM_ERROR(ctx, LAM_EINVAL, "unknown warp kind %d", (int)w->kind);
  const char *name = names[w->kind];
  if (w->axis < 0 || w->axis > 2)
    return LAM_ERROR(ctx, LAM_EINVAL, "%s axis %d is not 0 (x), 1 (y) or 2 (z)", name, w->axis);
  if (!isfinite(w->a0) || !isfinite(w->a1))
    return LAM_ERROR(ctx, LAM_EINVAL, "%s parameters %g, %g are not finite", name, w->a0, w->a1);
  if (nv < 0) return LAM_ERROR(ctx, LAM_EINVAL, "vertex count %d is negative", (int)nv);
  if (nv == 0) return LAM_OK;

  const int a = w->axis, u = (a + 1) % 3, q = (a + 2) % 3;
  double lo[3], hi[3], c[3];
  lam_mesh view = {.nv = nv, .nf = 0, .V = (double *)X, .F = NULL};
  lam_mesh_bbox(&view, lo, hi);
  for (int k = 0; k < 3; k++) c[k] = 0.5 * (lo[k] + hi[k]);
  double L = hi[a] - lo[a];
  if (!(L > 0) || !isfinite(L))
    return LAM_ERROR(ctx, LAM_EINVAL, "%s along %c: the mesh's extent along that axis is %g",
                     name, "xyz"[a], L);
  const double R = w->a0 != 0 ? L / w->a0 : INFINITY;

  for (int32_t v = 0; v < nv; v++) {
    const double *x = X + 3 * (size_t)v;
    double p[3] = {x[0], x[1], x[2]};
    double t = (p[a] - lo[a]) / L, su = p[u] - c[u], sq = p[q] - c[q];
    switch (w->kind) {
    case LAM_WARP_TAPER: {
      double k = w->a0 + (w->a1 - w->a0) * t;
      p[u] = c[u] + k * su;
      p[q] = c[q] + k * sq;
      break;
    }
    case LAM_WARP_TWIST: {
      double th = w->a0 + (w->a1 - w->a0) * t, cs = cos(th), sn = sin(th);
      p[u] = c[u] + cs * su - sn * sq;
      p[q] = c[q] + sn * su + cs * sq;
      break;
    }
    case LAM_WARP_BEND: {
      if (w->a0 == 0) break;
      /* forms that stay accurate as a0 -> 0 (R -> inf): R sin(s/R) -> s,
       * R (1 - cos phi) = 2 R sin^2(phi/2) -> 0 */
      double s = p[a] - c[a], phi = s / R, sh = sin(0.5 * phi);
      p[a] = c[a] + R * sin(phi) - su * sin(phi);
      p[u] = c[u] + 2 * R * sh * sh + su * cos(phi);
      break;
    }
    }
    double *y = Y + 3 * (size_t)v;
    y[0] = p[0];
    y[1] = p[1];
    y[2] = p[2];
  }
  return LAM_OK;
}
