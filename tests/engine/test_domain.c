/* test_domain.c — per-triangle geometry (the C twin and, on LAM_DEVICE_CL,
 * the OpenCL kernel), the cotan stiffness L, divergence and the default
 * gauge. Every device-dependent test runs once per device. */
#include "fixtures.h"
#include "engine/domain_priv.h"
#include "kernels/kernels.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const double pi = 3.14159265358979323846;
static const lam_device dev_c = LAM_DEVICE_C, dev_cl = LAM_DEVICE_CL;

/* ---- geometry ------------------------------------------------------------ */

static void check_geometry(const lam_domain *d, int expect_clamp_free) {
  const lam_mesh *m = lam_domain_mesh(d);
  const double *A = lam_domain_areas(d), *N = lam_domain_normals(d);
  const double *G = lam_domain_gradients(d), *Q = lam_domain_frames(d);
  const uint8_t *kept = lam_domain_kept(d);
  int32_t unclamped = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    const int32_t *t = m->F + 3 * (size_t)f;
    const double *p0 = m->V + 3 * (size_t)t[0], *p1 = m->V + 3 * (size_t)t[1],
                 *p2 = m->V + 3 * (size_t)t[2];
    const double *g = G + 9 * (size_t)f, *n = N + 3 * (size_t)f, *q = Q + 9 * (size_t)f;
    if (!kept[f]) {
      assert_true(A[f] == 0);
      for (int k = 0; k < 9; k++) {
        assert_true(g[k] == 0);
        assert_true(q[k] == (k % 4 == 0));
      }
      continue;
    }
    double e1[3], e2[3], c[3];
    for (int k = 0; k < 3; k++) e1[k] = p1[k] - p0[k], e2[k] = p2[k] - p0[k];
    c[0] = e1[1] * e2[2] - e1[2] * e2[1];
    c[1] = e1[2] * e2[0] - e1[0] * e2[2];
    c[2] = e1[0] * e2[1] - e1[1] * e2[0];
    double a = 0.5 * sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
    assert_true(fabs(A[f] - a) <= 1e-13 * a);
    double gs = 0, gmax = 0;
    for (int k = 0; k < 3; k++) {
      gs = fmax(gs, fabs(g[k] + g[3 + k] + g[6 + k]));
      for (int r = 0; r < 3; r++) gmax = fmax(gmax, fabs(g[3 * r + k]));
      assert_true(fabs(n[k] - c[k] / (2 * a)) <= 1e-12);
    }
    assert_true(gs <= 1e-13 * gmax); /* gradients sum to zero */
    /* grad(phi_c) . (p_u - p_c) = 1 for u != c... i.e. hat function values */
    double d10 = 0, d20 = 0;
    for (int k = 0; k < 3; k++) d10 += g[3 + k] * e1[k], d20 += g[6 + k] * e2[k];
    assert_true(fabs(d10 - 1) <= 1e-12 && fabs(d20 - 1) <= 1e-12);
    /* J_T(P) = I - n n^T */
    double J[9];
    for (int r = 0; r < 3; r++)
      for (int k = 0; k < 3; k++) J[3 * r + k] = e1[r] * g[3 + k] + e2[r] * g[6 + k];
    for (int r = 0; r < 3; r++)
      for (int k = 0; k < 3; k++)
        assert_true(fabs(J[3 * r + k] - ((r == k) - n[r] * n[k])) <= 1e-12);
    /* frame: orthonormal, det +1, first column along p1 - p0, third = n */
    for (int i = 0; i < 3; i++)
      for (int j = 0; j < 3; j++) {
        double s = 0;
        for (int r = 0; r < 3; r++) s += q[3 * r + i] * q[3 * r + j];
        assert_true(fabs(s - (i == j)) <= 1e-12);
      }
    double det = q[0] * (q[4] * q[8] - q[5] * q[7]) - q[1] * (q[3] * q[8] - q[5] * q[6]) +
                 q[2] * (q[3] * q[7] - q[4] * q[6]);
    assert_true(fabs(det - 1) <= 1e-12);
    double l1 = sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]);
    for (int r = 0; r < 3; r++) {
      assert_true(fabs(q[3 * r] - e1[r] / l1) <= 1e-12);
      assert_true(fabs(q[3 * r + 2] - n[r]) <= 1e-15);
    }
    /* cotangents from angles, and g = A grad(phi) when not clamped */
    const double *w = d->cot + 3 * (size_t)f, *gg = d->g + 9 * (size_t)f;
    if (!(d->flags[f] & LAM_TRI_CLAMPED)) {
      unclamped++;
      const double *P[3] = {p0, p1, p2};
      for (int cc = 0; cc < 3; cc++) {
        const double *o = P[cc], *u = P[(cc + 1) % 3], *x = P[(cc + 2) % 3];
        double a1[3], a2[3], cr[3];
        for (int k = 0; k < 3; k++) a1[k] = u[k] - o[k], a2[k] = x[k] - o[k];
        cr[0] = a1[1] * a2[2] - a1[2] * a2[1];
        cr[1] = a1[2] * a2[0] - a1[0] * a2[2];
        cr[2] = a1[0] * a2[1] - a1[1] * a2[0];
        double ang = atan2(sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]),
                           a1[0] * a2[0] + a1[1] * a2[1] + a1[2] * a2[2]);
        assert_true(fabs(w[cc] - 1 / tan(ang)) <= 1e-10 * fmax(1, fabs(w[cc])));
      }
      /* g sums cot-weighted edges: its rounding grows with the largest |cot| */
      double wm = fmax(1, fmax(fabs(w[0]), fmax(fabs(w[1]), fabs(w[2]))));
      for (int k = 0; k < 9; k++)
        assert_true(fabs(gg[k] - A[f] * g[k]) <= 1e-14 * wm * A[f] * gmax);
    } else {
      for (int cc = 0; cc < 3; cc++) assert_true(w[cc] >= 0 && w[cc] <= d->opts.cot_max);
    }
    /* every element matrix PSD: for a 3-vertex Laplacian with weights w,
     * w0+w1+w2 >= 0 and w0w1+w1w2+w2w0 >= 0 (= 1 exactly when unclamped) */
    double s1 = w[0] + w[1] + w[2], s2 = w[0] * w[1] + w[1] * w[2] + w[2] * w[0];
    assert_true(s1 >= 0 && s2 >= -1e-9);
    if (!(d->flags[f] & LAM_TRI_CLAMPED)) assert_true(fabs(s2 - 1) <= 1e-9 * fmax(1, s1 * s1));
  }
  if (expect_clamp_free) assert_int_equal(unclamped, m->nf);
}

/* On the CL device, also compare with the C twin (DESIGN §9: 1e-12 rel). */
static void compare_with_twin(lam_ctx *ctx, const lam_domain *d) {
  if (lam_ctx_device(ctx) != LAM_DEVICE_CL) return;
  const lam_mesh *m = d->mesh;
  size_t nf = (size_t)m->nf;
  double *buf = malloc(sizeof(double) * 34 * nf);
  uint8_t *fl = malloc(nf);
  assert_non_null(buf);
  lam__geom_out o = {buf, buf + nf, buf + 4 * nf, buf + 13 * nf, buf + 22 * nf, buf + 25 * nf, fl};
  lam__ref_geometry(m->nv, m->V, m->nf, m->F, d->opts.degenerate_eps, d->opts.cot_max, &o, 1);
  assert_true(fx_maxrel(d->area, o.area, nf) <= 1e-12);
  assert_true(fx_maxrel(d->normal, o.normal, 3 * nf) <= 1e-12);
  assert_true(fx_maxrel(d->grad, o.grad, 9 * nf) <= 1e-12);
  assert_true(fx_maxrel(d->frame, o.frame, 9 * nf) <= 1e-12);
  assert_true(fx_maxrel(d->cot, o.cot, 3 * nf) <= 1e-12);
  assert_true(fx_maxrel(d->g, o.g, 9 * nf) <= 1e-12);
  assert_memory_equal(d->flags, fl, nf);
  free(buf);
  free(fl);
}

static void test_geometry(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *ms[4] = {NULL};
  assert_int_equal(lam_mesh_sphere(ctx, &ms[0], 3, 1.5), LAM_OK);
  assert_int_equal(lam_mesh_grid(ctx, &ms[1], 12, 0.3), LAM_OK);
  ms[2] = fx_cone();
  ms[3] = fx_slivers();
  for (int i = 0; i < 4; i++) {
    lam_domain *d = fx_domain(ctx, ms[i], NULL);
    check_geometry(d, i < 3);
    compare_with_twin(ctx, d);
    lam_domain_free(d);
    lam_mesh_free(ms[i]);
  }
  lam_ctx_free(ctx);
}

static void test_needles_clamped_psd(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = fx_needle_grid(ctx);
  lam_domain *d = NULL;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_WDEGENERATE);
  assert_non_null(strstr(lam_errmsg(ctx), "clamped"));
  lam_domain_info info;
  lam_domain_get_info(d, &info);
  assert_int_equal(info.dropped, 0);
  assert_true(info.clamped >= 8);
  check_geometry(d, 0);
  compare_with_twin(ctx, d);
  lam_domain_free(d);
  /* with the clamp disabled the cotangents are the raw ones, unclamped */
  lam_domain_opts o;
  lam_domain_opts_default(&o);
  o.cot_max = INFINITY;
  assert_int_equal(lam_domain_new(ctx, &d, m, &o), LAM_OK);
  double wmin = 0;
  for (int32_t k = 0; k < 3 * m->nf; k++) wmin = fmin(wmin, d->cot[k]);
  assert_true(wmin < -100); /* a real needle: the clamp was needed */
  check_geometry(d, 1);
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static double sphere_area(lam_ctx *ctx, int level, double r) {
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &m, level, r), LAM_OK);
  lam_domain *d = fx_domain(ctx, m, NULL);
  double s = 0;
  for (int32_t f = 0; f < m->nf; f++) s += lam_domain_areas(d)[f];
  lam_domain_free(d);
  lam_mesh_free(m);
  return s;
}

static void test_sphere_area(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  double r = 2, exact = 4 * pi * r * r;
  double e4 = exact - sphere_area(ctx, 4, r), e5 = exact - sphere_area(ctx, 5, r);
  /* inscribed: the deficit is positive, small, and second order in h */
  assert_true(e5 > 0 && e5 < 2e-3 * exact);
  assert_true(e4 / e5 > 3.5 && e4 / e5 < 4.5);
  lam_ctx_free(ctx);
}

static void test_translation(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = NULL, *mt = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &m, 2, 0.2), LAM_OK);
  assert_int_equal(lam_mesh_copy(ctx, &mt, m), LAM_OK);
  for (int32_t k = 0; k < 3 * m->nv; k++) mt->V[k] += 1e6;
  lam_domain *d = fx_domain(ctx, m, NULL), *dt = fx_domain(ctx, mt, NULL);
  size_t nf = (size_t)m->nf;
  double *J = malloc(sizeof(double) * 9 * nf), *Jt = malloc(sizeof(double) * 9 * nf);
  double *Y = malloc(sizeof(double) * 3 * (size_t)m->nv);
  assert_int_equal(lam_domain_jacobian(ctx, d, m->V, J), LAM_OK);
  assert_int_equal(lam_domain_jacobian(ctx, dt, mt->V, Jt), LAM_OK);
  double e = fx_maxrel(Jt, J, 9 * nf);
  assert_true(e < 1e-9);
  /* a field far from the origin too */
  fx_smooth_field(m, Y);
  assert_int_equal(lam_domain_jacobian(ctx, d, Y, J), LAM_OK);
  for (int32_t k = 0; k < 3 * m->nv; k++) Y[k] += 1e6;
  assert_int_equal(lam_domain_jacobian(ctx, d, Y, Jt), LAM_OK);
  assert_true(fx_maxrel(Jt, J, 9 * nf) < 1e-9);
  free(J);
  free(Jt);
  free(Y);
  lam_domain_free(d);
  lam_domain_free(dt);
  lam_mesh_free(m);
  lam_mesh_free(mt);
  lam_ctx_free(ctx);
}

/* ---- stiffness ------------------------------------------------------------- */

/* Dense symmetric copy of the domain's L. */
static double *dense_L(const lam_domain *d) {
  int32_t n = d->mesh->nv;
  double *D = calloc((size_t)n * n, sizeof *D);
  assert_non_null(D);
  for (int32_t v = 0; v < n; v++) {
    assert_true(d->Lp[v + 1] > d->Lp[v]);
    assert_int_equal(d->Li[d->Lp[v + 1] - 1], v); /* diagonal last */
    for (int64_t k = d->Lp[v]; k < d->Lp[v + 1]; k++) {
      int64_t u = d->Li[k];
      assert_true(u <= v);
      if (k > d->Lp[v]) assert_true(u > d->Li[k - 1]); /* sorted, unique */
      D[(size_t)u * n + v] = D[(size_t)v * n + u] = d->Lx[k];
    }
  }
  return D;
}

/* L from the definition L_uv = sum_T A_T grad(phi_u) . grad(phi_v). */
static double *dense_reference(const lam_domain *d) {
  int32_t n = d->mesh->nv;
  double *D = calloc((size_t)n * n, sizeof *D);
  for (int32_t f = 0; f < d->mesh->nf; f++) {
    const int32_t *t = d->mesh->F + 3 * (size_t)f;
    const double *g = d->grad + 9 * (size_t)f;
    for (int a = 0; a < 3; a++)
      for (int b = 0; b < 3; b++)
        D[(size_t)t[a] * n + t[b]] +=
            d->area[f] * (g[3 * a] * g[3 * b] + g[3 * a + 1] * g[3 * b + 1] + g[3 * a + 2] * g[3 * b + 2]);
  }
  return D;
}

static void test_stiffness(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *ms[3] = {fx_cone(), NULL, NULL};
  assert_int_equal(lam_mesh_grid(ctx, &ms[1], 7, 0.4), LAM_OK);
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &ms[2], 1, 0.3), LAM_OK);
  unsigned seed = 7;
  for (int i = 0; i < 3; i++) {
    lam_domain *d = fx_domain(ctx, ms[i], NULL);
    int32_t n = ms[i]->nv;
    double *D = dense_L(d), *R = dense_reference(d);
    double scale = 0;
    for (size_t k = 0; k < (size_t)n * n; k++) scale = fmax(scale, fabs(R[k]));
    assert_true(fx_maxabs(D, R, (size_t)n * n) <= 1e-13 * scale);
    for (int32_t u = 0; u < n; u++) {
      double s = 0, a = 0;
      for (int32_t v = 0; v < n; v++) s += D[(size_t)u * n + v], a += fabs(D[(size_t)u * n + v]);
      assert_true(fabs(s) <= 1e-14 * a); /* rows sum to zero */
      assert_true(D[(size_t)u * n + u] > 0);
    }
    /* energy identity: x^T L x = sum_T A_T |J_T(x)|^2 */
    double *x = malloc(sizeof(double) * 3 * n), *J = malloc(sizeof(double) * 9 * ms[i]->nf);
    for (int32_t k = 0; k < 3 * n; k++) x[k] = fx_urand(&seed);
    assert_int_equal(lam_domain_jacobian(ctx, d, x, J), LAM_OK);
    double eL = 0, eJ = 0;
    for (int c = 0; c < 3; c++)
      for (int32_t u = 0; u < n; u++)
        for (int32_t v = 0; v < n; v++) eL += x[3 * u + c] * D[(size_t)u * n + v] * x[3 * v + c];
    for (int32_t f = 0; f < ms[i]->nf; f++)
      for (int k = 0; k < 9; k++) eJ += d->area[f] * J[9 * f + k] * J[9 * f + k];
    assert_true(eL > 0 && fabs(eL - eJ) <= 1e-12 * eJ);
    free(x);
    free(J);
    free(D);
    free(R);
    lam_domain_free(d);
    lam_mesh_free(ms[i]);
  }
  lam_ctx_free(ctx);
}

/* div(J(Y)) = L Y exactly, with or without clamping: the divergence uses the
 * element matrices of L (DESIGN §2), which is what makes P(J(Y)) = Y. */
static void test_divergence_matches_L(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *ms[3] = {fx_needle_grid(ctx), fx_slivers(), NULL};
  assert_int_equal(lam_mesh_grid(ctx, &ms[2], 10, 0.2), LAM_OK);
  for (int i = 0; i < 3; i++) {
    lam_domain *d = NULL;
    int st = lam_domain_new(ctx, &d, ms[i], NULL);
    assert_true(st == LAM_OK || st == LAM_WDEGENERATE);
    int32_t n = ms[i]->nv;
    double *Y = malloc(sizeof(double) * 3 * n), *J = malloc(sizeof(double) * 9 * ms[i]->nf);
    double *b = malloc(sizeof(double) * 3 * n), *LY = calloc(3 * (size_t)n, sizeof(double));
    fx_smooth_field(ms[i], Y);
    assert_int_equal(lam_domain_jacobian(ctx, d, Y, J), LAM_OK);
    assert_int_equal(lam_domain_divergence(ctx, d, J, b), LAM_OK);
    for (int32_t v = 0; v < n; v++)
      for (int64_t k = d->Lp[v]; k < d->Lp[v + 1]; k++) {
        int64_t u = d->Li[k];
        for (int c = 0; c < 3; c++) {
          LY[3 * u + c] += d->Lx[k] * Y[3 * v + c];
          if (u != v) LY[3 * v + c] += d->Lx[k] * Y[3 * u + c];
        }
      }
    double s = 0;
    for (int64_t k = 0; k < d->Lp[n]; k++) s = fmax(s, fabs(d->Lx[k]));
    assert_true(fx_maxabs(b, LY, 3 * (size_t)n) <= 1e-12 * s * 4);
    if (i == 0) assert_true(d->info.clamped > 0);
    if (i == 1) assert_true(d->info.dropped > 0);
    free(Y);
    free(J);
    free(b);
    free(LY);
    lam_domain_free(d);
    lam_mesh_free(ms[i]);
  }
  lam_ctx_free(ctx);
}

/* ---- degenerate input, gauge, info ---------------------------------------- */

static void test_slivers_info(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_mesh *m = fx_slivers();
  lam_domain *d = NULL;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_WDEGENERATE);
  assert_non_null(strstr(lam_errmsg(ctx), "3 of 8 triangles dropped"));
  lam_domain_info info;
  lam_domain_get_info(d, &info);
  assert_int_equal(info.nv, 8);
  assert_int_equal(info.nf, 8);
  assert_int_equal(info.dropped, 3); /* (0,1,4), (1,5,4) and the repeated (1,4,4) */
  assert_int_equal(info.components, 1);
  assert_int_equal(info.unreferenced, 0);
  assert_int_equal(info.npins, 1);
  const uint8_t *kept = lam_domain_kept(d);
  const uint8_t want[8] = {0, 1, 1, 0, 1, 1, 1, 0};
  assert_memory_equal(kept, want, 8);
  int32_t np;
  const int32_t *p = lam_domain_pins(d, &np);
  assert_int_equal(np, 1);
  assert_int_equal(p[0], 0);
  assert_true(fabs(info.bbox_diag - sqrt(8)) < 1e-12);
  lam_domain_free(d);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static lam_mesh *shifted_sphere(lam_ctx *ctx, int level, double r, double dx) {
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_sphere(ctx, &m, level, r), LAM_OK);
  for (int32_t v = 0; v < m->nv; v++) m->V[3 * v] += dx;
  return m;
}

static void test_pins_islands(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  /* big sphere + an isolated vertex + tiny sphere (an island) + small sphere */
  lam_mesh *a = shifted_sphere(ctx, 2, 1, 0), *tiny = shifted_sphere(ctx, 1, 1e-12, 3);
  lam_mesh *small = shifted_sphere(ctx, 1, 1e-3, -3), *iso = NULL, *t1 = NULL, *t2 = NULL, *m = NULL;
  const double Viso[3] = {0, 5, 0};
  assert_int_equal(lam_mesh_new(ctx, &iso, 1, 0), LAM_OK);
  memcpy(iso->V, Viso, sizeof Viso);
  assert_int_equal(lam_mesh_concat(ctx, &t1, a, iso), LAM_OK);
  assert_int_equal(lam_mesh_concat(ctx, &t2, t1, tiny), LAM_OK);
  assert_int_equal(lam_mesh_concat(ctx, &m, t2, small), LAM_OK);
  lam_domain *d = NULL;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_WDEGENERATE);
  assert_non_null(strstr(lam_errmsg(ctx), "1 component (42 vertices) pinned whole, too small"));
  lam_domain_info info;
  lam_domain_get_info(d, &info);
  assert_int_equal(info.components, 3);
  assert_int_equal(info.unreferenced, 1);
  assert_int_equal(info.dropped, 0);
  int32_t np;
  const int32_t *p = lam_domain_pins(d, &np);
  assert_int_equal(np, info.npins);
  /* 0 (big sphere), 162 (isolated), 163..204 (the whole tiny sphere), 205 */
  assert_int_equal(np, 1 + 1 + 42 + 1);
  assert_int_equal(p[0], 0);
  assert_int_equal(p[1], a->nv);
  for (int i = 0; i < 42; i++) assert_int_equal(p[2 + i], a->nv + 1 + i);
  assert_int_equal(p[44], a->nv + 1 + tiny->nv);
  for (int i = 1; i < np; i++) assert_true(p[i] > p[i - 1]);
  assert_int_equal(d->islands, 1);
  lam_domain_free(d);
  lam_mesh_free(a);
  lam_mesh_free(tiny);
  lam_mesh_free(small);
  lam_mesh_free(iso);
  lam_mesh_free(t1);
  lam_mesh_free(t2);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_errors(void **state) {
  lam_ctx *ctx = fx_ctx_state(state);
  lam_domain *d = NULL;
  lam_mesh *m = fx_cone();
  m->F[4] = 7;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_EINDEX);
  assert_null(d);
  assert_non_null(strstr(lam_errmsg(ctx), "face 1 uses vertex 7 of 7"));
  m->F[4] = -1;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_EINDEX);
  m->F[4] = 2;
  m->V[5] = NAN;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_ENONFINITE);
  assert_non_null(strstr(lam_errmsg(ctx), "vertex 1"));
  m->V[5] = INFINITY;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_ENONFINITE);
  m->V[5] = 0;
  /* scales whose squared areas leave the double range are refused; well
   * inside it the cone's areas scale as s^2 */
  lam_domain_info di;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_OK);
  lam_domain_get_info(d, &di);
  double diag0 = di.bbox_diag, area0 = lam_domain_areas(d)[0];
  lam_domain_free(d);
  static const double sc[] = {1e60, 1e-60, 1e40, 1e-40};
  for (int k = 0; k < 4; k++) {
    lam_mesh *c = fx_cone();
    for (int32_t i = 0; i < 3 * c->nv; i++) c->V[i] *= sc[k];
    d = NULL;
    int st = lam_domain_new(ctx, &d, c, NULL);
    if (k < 2) {
      assert_int_equal(st, LAM_ENONFINITE);
      assert_null(d);
      assert_non_null(strstr(lam_errmsg(ctx), "out of range"));
    } else {
      assert_int_equal(st, LAM_OK);
      lam_domain_get_info(d, &di);
      assert_true(fabs(di.bbox_diag / (sc[k] * diag0) - 1) < 1e-12);
      assert_true(fabs(lam_domain_areas(d)[0] / (sc[k] * sc[k] * area0) - 1) < 1e-12);
      lam_domain_free(d);
    }
    lam_mesh_free(c);
  }
  lam_domain_opts o;
  lam_domain_opts_default(&o);
  assert_true(fabs(o.cot_max - 1 / tan(pi / 180)) < 1e-12);
  assert_true(o.degenerate_eps == 1e-8);
  o.cot_max = 0;
  assert_int_equal(lam_domain_new(ctx, &d, m, &o), LAM_EINVAL);
  o.cot_max = NAN;
  assert_int_equal(lam_domain_new(ctx, &d, m, &o), LAM_EINVAL);
  lam_domain_opts_default(&o);
  o.degenerate_eps = -1;
  assert_int_equal(lam_domain_new(ctx, &d, m, &o), LAM_EINVAL);
  /* everything degenerate: the ring flattened onto a line */
  for (int32_t v = 0; v < m->nv; v++) m->V[3 * v + 1] = m->V[3 * v + 2] = 0;
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_EEMPTY);
  assert_null(d);
  lam_mesh_free(m);
  assert_int_equal(lam_mesh_new(ctx, &m, 3, 0), LAM_OK);
  assert_int_equal(lam_domain_new(ctx, &d, m, NULL), LAM_EEMPTY);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* The domain owns a copy of the mesh; L does not depend on the thread count. */
static void test_copy_and_determinism(void **state) {
  lam_device dev = *(const lam_device *)*state;
  lam_ctx_opts co;
  lam_ctx_opts_default(&co);
  co.device = dev;
  co.threads = 1;
  lam_ctx *c1 = NULL, *c2 = NULL;
  assert_int_equal(lam_ctx_new(&c1, &co), LAM_OK);
  co.threads = 2;
  assert_int_equal(lam_ctx_new(&c2, &co), LAM_OK);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(c1, &m, 3, 0.3), LAM_OK);
  lam_domain *d1 = fx_domain(c1, m, NULL), *d2 = fx_domain(c2, m, NULL);
  m->V[0] += 1; /* the domain must not see this */
  assert_true(lam_domain_mesh(d1)->V[0] != m->V[0]);
  assert_int_equal(d1->info.nnz_L, d2->info.nnz_L);
  /* on a closed triangle mesh the upper triangle holds #V + #E entries */
  const lam_topology *t = lam_domain_topology(d1);
  assert_int_equal(d1->info.nnz_L, (int64_t)m->nv + t->ne);
  assert_memory_equal(d1->Lp, d2->Lp, sizeof(int64_t) * ((size_t)m->nv + 1));
  assert_memory_equal(d1->Li, d2->Li, sizeof(int64_t) * (size_t)d1->info.nnz_L);
  assert_memory_equal(d1->Lx, d2->Lx, sizeof(double) * (size_t)d1->info.nnz_L);
  size_t nv = (size_t)m->nv;
  double *W = malloc(sizeof(double) * 9 * (size_t)m->nf), *b1 = malloc(sizeof(double) * 3 * nv),
         *b2 = malloc(sizeof(double) * 3 * nv);
  unsigned seed = 3;
  for (int32_t k = 0; k < 9 * m->nf; k++) W[k] = fx_urand(&seed);
  assert_int_equal(lam_domain_divergence(c1, d1, W, b1), LAM_OK);
  assert_int_equal(lam_domain_divergence(c2, d2, W, b2), LAM_OK);
  assert_memory_equal(b1, b2, sizeof(double) * 3 * nv);
  free(W);
  free(b1);
  free(b2);
  lam_domain_free(d1);
  lam_domain_free(d2);
  lam_mesh_free(m);
  lam_ctx_free(c1);
  lam_ctx_free(c2);
}

#define BOTH(fn)                                                    \
  {#fn "/C", fn, NULL, NULL, (void *)&dev_c}, {#fn "/CL", fn, NULL, NULL, (void *)&dev_cl}

int main(void) {
  const struct CMUnitTest tests[] = {
      BOTH(test_geometry),
      BOTH(test_needles_clamped_psd),
      BOTH(test_sphere_area),
      BOTH(test_translation),
      BOTH(test_stiffness),
      BOTH(test_divergence_matches_L),
      BOTH(test_slivers_info),
      BOTH(test_pins_islands),
      BOTH(test_errors),
      BOTH(test_copy_and_determinism),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
