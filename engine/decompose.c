/*
 * decompose.c — unsupervised global decomposition of a mesh into a detail
 * stack by implicit curvature flow (DESIGN.md §6; the paper's §3.3, Table 1,
 * smoother "implicit"; M. Desbrun et al., SIGGRAPH 1999).
 *
 *   Y_0 = input,   (M_p + t L_p) Y_p = M_p Y_{p-1},   p = 1..k,
 *
 * L_p the cotan stiffness and M_p the lumped barycentric mass (A_T/3 to each
 * corner) of the CURRENT surface Y_{p-1} (a new domain per pass), mesh
 * boundary vertices fixed. The time step is per connected component,
 * t_c = t_rel * h_c^2 with h_c the mean edge length of the component on the
 * current surface: one global mean would collapse small parts. The screened
 * solver takes one scalar t, so each component's rows are divided by its t_c
 * (components do not couple): (M/t_c + L) Y_p = (M/t_c) Y_{p-1}, the same
 * solution.
 *
 * The base is S_0 = Y_k; level i maps S_i = Y_{k-i} to S_{i+1} = Y_{k-i-1}
 * (so level 0 is the coarsest detail and level k-1 the finest), encoded in
 * the base's frames with the pin offsets of DESIGN §3; a full composition
 * gives back the input. Triangles degenerate on an intermediate surface get
 * K = I (counted, LAM_WDEGENERATE): the round trip is exact up to them.
 */
#include "stack_ops.h"

#include <math.h>
#include <stdio.h>

#define LAM__MAX_PASSES 64

/* One implicit smoothing pass of Y (#V by 3) into Z. fixed[v] marks the
 * mesh boundary. *dropped receives the pass's degenerate triangles. */
static int smooth_pass(lam_ctx *ctx, const lam_mesh *m, const uint8_t *fixed, double t_rel,
                       const double *Y, double *Z, int32_t *dropped) {
  int st = LAM_OK;
  int32_t nv = m->nv, nf = m->nf;
  lam_mesh cur = {nv, nf, (double *)Y, m->F};
  lam_domain *d = NULL;
  lam_solver *sv = NULL;
  double *mass = NULL, *hsum = NULL, *b = NULL, *pin_pos = NULL;
  int32_t *hcnt = NULL, *pins = NULL, *npin_c = NULL, *nv_c = NULL;

  int dst = lam_domain_new(ctx, &d, &cur, NULL);
  if (dst < 0) return dst;
  lam_domain_info di;
  lam_domain_get_info(d, &di);
  *dropped = di.dropped;
  const lam_topology *t = lam_domain_topology(d);
  const uint8_t *kept = lam_domain_kept(d);
  const double *area = lam_domain_areas(d);
  int32_t nc = t->ncomp;

  mass = lam__calloc(ctx, (size_t)nv, sizeof *mass, "lumped mass");
  b = lam__alloc(ctx, (size_t)nv, 3 * sizeof *b, "smoothing right-hand side");
  hsum = lam__calloc(ctx, (size_t)nc + 1, sizeof *hsum, "component edge sums");
  hcnt = lam__calloc(ctx, (size_t)nc + 1, sizeof *hcnt, "component edge counts");
  npin_c = lam__calloc(ctx, (size_t)nc + 1, sizeof *npin_c, "component pin counts");
  nv_c = lam__calloc(ctx, (size_t)nc + 1, sizeof *nv_c, "component sizes");
  pins = lam__alloc(ctx, (size_t)nv, sizeof *pins, "fixed vertices");
  pin_pos = lam__alloc(ctx, (size_t)nv, 3 * sizeof *pin_pos, "fixed positions");
  if (!mass || !b || !hsum || !hcnt || !npin_c || !nv_c || !pins || !pin_pos) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t f = 0; f < nf; f++) {
    if (!kept[f]) continue;
    const int32_t *tri = m->F + 3 * (size_t)f;
    int32_t c = t->comp[tri[0]];
    for (int k = 0; k < 3; k++) {
      mass[tri[k]] += area[f] / 3;
      const double *p = Y + 3 * (size_t)tri[k], *q = Y + 3 * (size_t)tri[(k + 1) % 3];
      hsum[c] += sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                      (p[2] - q[2]) * (p[2] - q[2]));
    }
    hcnt[c] += 3;
  }
  /* islands (components the domain pins whole) stay where they are: every
   * one of their vertices is a default pin, a normal component has one */
  int32_t ndp;
  const int32_t *dp = lam_domain_pins(d, &ndp);
  for (int32_t v = 0; v < nv; v++)
    if (t->comp[v] >= 0) nv_c[t->comp[v]]++;
  for (int32_t i = 0; i < ndp; i++)
    if (t->comp[dp[i]] >= 0) npin_c[t->comp[dp[i]]]++;

  int32_t np = 0;
  for (int32_t v = 0; v < nv; v++) {
    int32_t c = t->comp[v];
    int fix = c < 0 || fixed[v] || (nv_c[c] > 1 && npin_c[c] == nv_c[c]);
    if (fix) {
      pins[np] = v;
      memcpy(pin_pos + 3 * (size_t)np, Y + 3 * (size_t)v, 3 * sizeof(double));
      np++;
      mass[v] = 1; /* pinned rows are not solved; keep the mass positive */
    } else {
      double h = hsum[c] / hcnt[c];
      mass[v] /= t_rel * h * h;
    }
    for (int k = 0; k < 3; k++)
      b[3 * (size_t)v + k] = mass[v] * Y[3 * (size_t)v + k];
  }

  lam_solver_opts so;
  lam_solver_opts_default(&so);
  so.reuse = 1; /* same connectivity every pass */
  LAM_TRY(st = lam_solver_new_screened(ctx, &sv, d, mass, 1.0, pins, np, &so));
  LAM_TRY(st = lam_solver_solve(ctx, sv, b, pin_pos, Z, NULL));
  st = LAM_OK;
cleanup:
  lam_solver_free(sv);
  lam_domain_free(d);
  free(mass);
  free(b);
  free(hsum);
  free(hcnt);
  free(npin_c);
  free(nv_c);
  free(pins);
  free(pin_pos);
  return st;
}

int lam_decompose_implicit(lam_ctx *ctx, lam_stack **out, const lam_mesh *m, int passes,
                           double t_rel) {
  *out = NULL;
  if (!m) return LAM_ERROR(ctx, LAM_EINVAL, "mesh is NULL");
  if (passes < 1 || passes > LAM__MAX_PASSES)
    return LAM_ERROR(ctx, LAM_EINVAL, "passes %d outside [1, %d]", passes, LAM__MAX_PASSES);
  if (!(t_rel > 0) || !isfinite(t_rel))
    return LAM_ERROR(ctx, LAM_EINVAL, "time step %g (mean-edge^2 units) must be finite and > 0",
                     t_rel);
  int st = LAM_OK, wst = LAM_OK;
  int32_t nv = m->nv;
  size_t n3 = 3 * (size_t)nv;
  lam_stack *s = NULL;
  lam_topology *topo = NULL;
  uint8_t *fixed = NULL;
  double *Y = NULL;
  int32_t dropped_max = 0, ndeg_total = 0;

  /* the boundary of the whole mesh (all faces); the first pass's domain
   * validates coordinates and faces */
  LAM_TRY(st = lam_topology_new(ctx, &topo, m, NULL));
  fixed = lam__calloc(ctx, (size_t)nv, 1, "boundary marks");
  Y = lam__alloc(ctx, (size_t)passes + 1, n3 * sizeof(double), "smoothed surfaces");
  if (!fixed || !Y) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t e = 0; e < topo->ne; e++)
    if (topo->edge_faces[e] == 1) {
      fixed[topo->E[2 * (size_t)e]] = 1;
      fixed[topo->E[2 * (size_t)e + 1]] = 1;
    }
  memcpy(Y, m->V, n3 * sizeof(double));
  for (int p = 1; p <= passes; p++) {
    int32_t dropped = 0;
    LAM_TRY(st = smooth_pass(ctx, m, fixed, t_rel, Y + (size_t)(p - 1) * n3, Y + (size_t)p * n3,
                             &dropped));
    if (dropped > dropped_max) dropped_max = dropped;
  }

  lam_mesh base = {nv, m->nf, Y + (size_t)passes * n3, m->F};
  LAM_TRY(wst = st = lam_stack_new(ctx, &s, &base, NULL));
  for (int i = 0; i < passes; i++) {
    char name[64];
    int32_t ndeg = 0;
    snprintf(name, sizeof name, "implicit %d", passes - i);
    LAM_TRY(st = lam__stack_insert_encoded_count(ctx, s, i, name, Y + (size_t)(passes - i) * n3,
                                                 Y + (size_t)(passes - i - 1) * n3, &ndeg));
    ndeg_total += ndeg;
  }
  *out = s;
  s = NULL;
  /* the base domain's own warning (dropped or clamped triangles of S_0)
   * stands unless transforms were lost, which matters more */
  st = wst;
  if (ndeg_total)
    st = LAM_ERROR(ctx, LAM_WDEGENERATE,
                   "%d triangle transforms set to the identity (degenerate on an intermediate "
                   "surface; the round trip is exact up to them); at most %d of %d triangles "
                   "dropped from a smoothing pass",
                   (int)ndeg_total, (int)dropped_max, (int)m->nf);
cleanup:
  lam_stack_free(s);
  lam_topology_free(topo);
  free(fixed);
  free(Y);
  return st;
}
