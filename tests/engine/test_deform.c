/* test_deform.c — engine/deform.c: warps (identities, analytic taper / twist
 * / bend), affine maps, the handle deformer (exact constraints, translation
 * invariance, linear and quadratic precision on planar grids, components
 * without constraints, errors), and DESIGN §5's checks on bases deformed
 * by these functions. */
#include "stack_util.h"

#define TD_PI 3.14159265358979323846

static double *copy_v(const lam_mesh *m) {
  double *X = malloc(sizeof(double) * 3 * (size_t)m->nv);
  assert_non_null(X);
  memcpy(X, m->V, sizeof(double) * 3 * (size_t)m->nv);
  return X;
}

/* A bumpy grid stretched to [0,2] x [0,1] with heights, so every axis has
 * an extent and the centre is not the origin. */
static lam_mesh *warp_mesh(lam_ctx *ctx) {
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 13, 0.3));
  for (int32_t v = 0; v < m->nv; v++) {
    m->V[3 * v] = 2 * m->V[3 * v] + 1;
    m->V[3 * v + 1] -= 3;
  }
  return m;
}

static void bbox_centre(const lam_mesh *m, double c[3], double lo[3], double hi[3]) {
  lam_mesh_bbox(m, lo, hi);
  for (int k = 0; k < 3; k++) c[k] = 0.5 * (lo[k] + hi[k]);
}

static void test_warp_identities(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = warp_mesh(ctx);
  double *Y = copy_v(m);
  for (int axis = 0; axis < 3; axis++) {
    lam_warp w = {.kind = LAM_WARP_TAPER, .axis = axis, .a0 = 1, .a1 = 1};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_true(fx_maxabs(Y, m->V, 3 * (size_t)m->nv) < 1e-15 * 8);
    w = (lam_warp){.kind = LAM_WARP_TWIST, .axis = axis, .a0 = 0, .a1 = 0};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_true(fx_maxabs(Y, m->V, 3 * (size_t)m->nv) < 1e-15 * 8);
    /* a full turn everywhere */
    w = (lam_warp){.kind = LAM_WARP_TWIST, .axis = axis, .a0 = 2 * TD_PI, .a1 = 2 * TD_PI};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_true(fx_maxabs(Y, m->V, 3 * (size_t)m->nv) < 1e-14);
    w = (lam_warp){.kind = LAM_WARP_BEND, .axis = axis, .a0 = 0, .a1 = 5};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_memory_equal(Y, m->V, sizeof(double) * 3 * (size_t)m->nv);
    /* a tiny bend is close to the identity (no loss of digits as R -> inf) */
    w.a0 = 1e-12;
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    assert_true(fx_maxabs(Y, m->V, 3 * (size_t)m->nv) < 1e-11);
  }
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_warp_taper_twist(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = warp_mesh(ctx);
  double c[3], lo[3], hi[3];
  bbox_centre(m, c, lo, hi);
  double *Y = copy_v(m);
  for (int axis = 0; axis < 3; axis++) {
    int a = axis, u = (a + 1) % 3, q = (a + 2) % 3;
    double L = hi[a] - lo[a];
    lam_warp w = {.kind = LAM_WARP_TAPER, .axis = axis, .a0 = 0.5, .a1 = 2};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    for (int32_t v = 0; v < m->nv; v++) {
      const double *x = m->V + 3 * v, *y = Y + 3 * v;
      double t = (x[a] - lo[a]) / L, k = 0.5 + 1.5 * t;
      assert_true(y[a] == x[a]);
      assert_true(fabs((y[u] - c[u]) - k * (x[u] - c[u])) < 1e-14);
      assert_true(fabs((y[q] - c[q]) - k * (x[q] - c[q])) < 1e-14);
    }
    w = (lam_warp){.kind = LAM_WARP_TWIST, .axis = axis, .a0 = -0.3, .a1 = 1.7};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    for (int32_t v = 0; v < m->nv; v++) {
      const double *x = m->V + 3 * v, *y = Y + 3 * v;
      double t = (x[a] - lo[a]) / L, th = -0.3 + 2.0 * t;
      double xu = x[u] - c[u], xq = x[q] - c[q], yu = y[u] - c[u], yq = y[q] - c[q];
      double r = hypot(xu, xq);
      assert_true(y[a] == x[a]);
      assert_true(fabs(hypot(yu, yq) - r) < 1e-14);
      if (r > 1e-3) { /* the angle turned, right-handed about +axis */
        double turned = atan2(xu * yq - xq * yu, xu * yu + xq * yq);
        double want = remainder(th, 2 * TD_PI);
        assert_true(fabs(remainder(turned - want, 2 * TD_PI)) < 1e-12);
      }
    }
  }
  /* in place (Y aliases X) gives the same result */
  lam_warp w = {.kind = LAM_WARP_TWIST, .axis = 2, .a0 = 0.1, .a1 = 0.9};
  su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
  double *Z = copy_v(m);
  su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, Z, Z));
  assert_memory_equal(Y, Z, sizeof(double) * 3 * (size_t)m->nv);
  free(Z);
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_warp_bend(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 21, 0.2)); /* x, y in [0,1], bumps in z */
  double c[3], lo[3], hi[3];
  bbox_centre(m, c, lo, hi);
  double *Y = copy_v(m);
  for (int sign = -1; sign <= 1; sign += 2) {
    double angle = sign * 0.9, /* |R| > every |h| */ L = hi[0] - lo[0], R = L / angle;
    lam_warp w = {.kind = LAM_WARP_BEND, .axis = 0, .a0 = angle, .a1 = 0};
    su_ok(ctx, lam_warp_apply(ctx, &w, m->nv, m->V, Y));
    /* the circle's centre: from the box centre, R towards +y */
    double oa = c[0], ou = c[1] + R;
    double prev[3] = {0, 0, 0}, arc = 0;
    int on_axis = 0;
    for (int32_t v = 0; v < m->nv; v++) {
      const double *x = m->V + 3 * v, *y = Y + 3 * v;
      double h = x[1] - c[1], s = x[0] - c[0];
      /* each point on the circle of radius R - h at angle s / R */
      double dist = hypot(y[0] - oa, y[1] - ou);
      assert_true(fabs(dist - fabs(R - h)) < 1e-13);
      double phi = atan2((y[0] - oa) * (R > 0 ? 1 : -1), (ou - y[1]) * (R > 0 ? 1 : -1));
      assert_true(fabs(phi - s / R) < 1e-13);
      assert_true(y[2] == x[2]);
      if (fabs(h) < 1e-15) { /* axis points: consecutive in x, arc length kept */
        if (on_axis++) arc += hypot(y[0] - prev[0], y[1] - prev[1]);
        memcpy(prev, y, sizeof prev);
      }
    }
    assert_int_equal(on_axis, 21);
    /* chords of 20 equal arcs of angle |angle|/20 on radius |R| */
    double chord = 2 * fabs(R) * sin(fabs(angle) / 40);
    assert_true(fabs(arc - 20 * chord) < 1e-13);
    assert_true(fabs(arc - L) < 1e-2); /* the arc itself has length L */
  }
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_warp_errors(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 5, 0.0)); /* flat: no extent along z */
  double *Y = copy_v(m);
  lam_warp w = {.kind = LAM_WARP_TAPER, .axis = 3, .a0 = 1, .a1 = 1};
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "axis 3"));
  w.axis = 2;
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "extent"));
  w = (lam_warp){.kind = LAM_WARP_TWIST, .axis = 0, .a0 = NAN, .a1 = 0};
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_EINVAL);
  w = (lam_warp){.kind = (lam_warp_kind)7, .axis = 0, .a0 = 0, .a1 = 0};
  assert_int_equal(lam_warp_apply(ctx, &w, m->nv, m->V, Y), LAM_EINVAL);
  assert_int_equal(lam_warp_apply(ctx, NULL, m->nv, m->V, Y), LAM_EINVAL);
  /* nothing was written by a failed call */
  assert_memory_equal(Y, m->V, sizeof(double) * 3 * (size_t)m->nv);
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

static void test_affine(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = warp_mesh(ctx);
  unsigned seed = 7;
  double M[12];
  for (int i = 0; i < 12; i++) M[i] = fx_urand(&seed);
  double *Y = copy_v(m), *Z = copy_v(m);
  lam_affine_apply(M, m->nv, m->V, Y);
  for (int32_t v = 0; v < m->nv; v++)
    for (int r = 0; r < 3; r++) {
      const double *x = m->V + 3 * v;
      double want = M[4 * r + 3] + M[4 * r] * x[0] + M[4 * r + 1] * x[1] + M[4 * r + 2] * x[2];
      assert_true(fabs(Y[3 * v + r] - want) < 1e-14);
    }
  lam_affine_apply(M, m->nv, Z, Z); /* in place */
  assert_memory_equal(Y, Z, sizeof(double) * 3 * (size_t)m->nv);
  free(Y);
  free(Z);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* ---- handle deformer ---------------------------------------------------- */

static const lam_handle_method methods[2] = {LAM_HANDLE_HARMONIC, LAM_HANDLE_BIHARMONIC};

/* M = rotation by angle about axis (unit) through point c, then + t */
static void rigid(double M[12], double angle, const double ax[3], const double c[3],
                  const double t[3]) {
  double n = sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2]);
  double x = ax[0] / n, y = ax[1] / n, z = ax[2] / n, cs = cos(angle), sn = sin(angle),
         k = 1 - cs;
  double R[9] = {cs + x * x * k,     x * y * k - z * sn, x * z * k + y * sn,
                 y * x * k + z * sn, cs + y * y * k,     y * z * k - x * sn,
                 z * x * k - y * sn, z * y * k + x * sn, cs + z * z * k};
  for (int r = 0; r < 3; r++) {
    double rc = 0;
    for (int j = 0; j < 3; j++) {
      M[4 * r + j] = R[3 * r + j];
      rc += R[3 * r + j] * c[j];
    }
    M[4 * r + 3] = c[r] - rc + t[r];
  }
}

static lam_handle_deformer *deformer(lam_ctx *ctx, const lam_mesh *m, const uint8_t *handle,
                                     const uint8_t *fixed, lam_handle_method method) {
  lam_handle_deformer *h = NULL;
  su_ok(ctx, lam_handle_deformer_new(ctx, &h, m, handle, fixed, method));
  assert_non_null(h);
  return h;
}

static void test_handle_constraints(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2));
  uint8_t *hd = calloc(m->nv, 1), *fx = calloc(m->nv, 1);
  int32_t nh = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    hd[v] = m->V[3 * v + 2] > 0.6;
    fx[v] = m->V[3 * v + 2] < -0.4;
    nh += hd[v];
  }
  assert_true(nh > 10);
  double *X = malloc(sizeof(double) * 3 * m->nv), *Y = malloc(sizeof(double) * 3 * m->nv);
  double M[12], ax[3] = {1, 0.3, 0}, c[3] = {0, 0, 0.8}, t[3] = {0.1, -0.2, 0.3};
  rigid(M, 0.7, ax, c, t);
  M[0] *= 1.2; /* not rigid: any affine map */
  lam_affine_apply(M, m->nv, m->V, Y);
  for (int k = 0; k < 2; k++) {
    lam_handle_deformer *h = deformer(ctx, m, hd, fx, methods[k]);
    su_ok(ctx, lam_handle_deformer_apply(ctx, h, M, X));
    lam_handle_deformer_info info;
    lam_handle_deformer_get_info(h, &info);
    assert_int_equal(info.handle, nh);
    assert_int_equal(info.held, 0);
    assert_true(info.residual < 1e-10);
    double moved = 0;
    for (int32_t v = 0; v < m->nv; v++) {
      if (hd[v]) assert_memory_equal(X + 3 * v, Y + 3 * v, 3 * sizeof(double));
      else if (fx[v]) assert_memory_equal(X + 3 * v, m->V + 3 * v, 3 * sizeof(double));
      else {
        assert_true(isfinite(X[3 * v]) && isfinite(X[3 * v + 1]) && isfinite(X[3 * v + 2]));
        moved = fmax(moved, su_maxdist(X + 3 * v, m->V + 3 * v, 1));
      }
    }
    assert_true(moved > 0.1); /* the free part follows the handle */
    /* a second transform on the same factor; the identity leaves all at rest */
    static const double I[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
    su_ok(ctx, lam_handle_deformer_apply(ctx, h, I, X));
    assert_true(fx_maxabs(X, m->V, 3 * (size_t)m->nv) == 0);
    lam_handle_deformer_free(h);
  }
  free(X);
  free(Y);
  free(hd);
  free(fx);
  lam_mesh_free(m);
}

/* A translated handle with no fixed vertex moves everything by the same
 * translation (constants are harmonic and bi-harmonic); a handle holding
 * every vertex reproduces any rigid map exactly. */
static void test_handle_rigid(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2));
  for (int32_t v = 0; v < m->nv; v++) m->V[3 * v] += 100; /* far from the origin */
  uint8_t *hd = calloc(m->nv, 1), *all = malloc(m->nv);
  memset(all, 1, m->nv);
  for (int32_t v = 0; v < m->nv; v++) hd[v] = m->V[3 * v + 1] > 0.5;
  double *X = malloc(sizeof(double) * 3 * m->nv), *Y = malloc(sizeof(double) * 3 * m->nv);
  double M[12] = {1, 0, 0, 0.5, 0, 1, 0, -1.5, 0, 0, 1, 2.5};
  lam_affine_apply(M, m->nv, m->V, Y);
  double R[12], ax[3] = {0.2, 1, -0.4}, c[3] = {100, 0.1, 0}, t[3] = {1, 2, 3};
  rigid(R, 2.1, ax, c, t);
  for (int k = 0; k < 2; k++) {
    lam_handle_deformer *h = deformer(ctx, m, hd, NULL, methods[k]);
    su_ok(ctx, lam_handle_deformer_apply(ctx, h, M, X));
    assert_true(su_maxdist(X, Y, m->nv) < 1e-12);
    lam_handle_deformer_free(h);
    h = deformer(ctx, m, all, NULL, methods[k]);
    lam_handle_deformer_info info;
    lam_handle_deformer_get_info(h, &info);
    assert_int_equal(info.n_free, 0);
    su_ok(ctx, lam_handle_deformer_apply(ctx, h, R, X));
    double *Z = malloc(sizeof(double) * 3 * m->nv);
    lam_affine_apply(R, m->nv, m->V, Z);
    assert_memory_equal(X, Z, sizeof(double) * 3 * m->nv);
    free(Z);
    lam_handle_deformer_free(h);
  }
  free(X);
  free(Y);
  free(hd);
  free(all);
  lam_mesh_free(m);
}

/* Planar n x n grid with every interior vertex moved in the plane: the
 * cotan Laplacian has linear precision on any planar mesh, so with the outer
 * ring (harmonic) or the two outer rings (bi-harmonic: (L d)_k = 0 at every
 * vertex the free rows reach) on the handle, an affine map of the handle is
 * reproduced on the whole mesh. */
static void test_handle_linear_precision(void **state) {
  lam_ctx *ctx = su_ctx(state);
  const int n = 15;
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, n, 0.0));
  unsigned seed = 3;
  for (int i = 1; i < n - 1; i++)
    for (int j = 1; j < n - 1; j++)
      for (int k = 0; k < 2; k++) m->V[3 * (i * n + j) + k] += 0.2 / (n - 1) * fx_urand(&seed);
  uint8_t *hd = calloc(m->nv, 1);
  double *X = malloc(sizeof(double) * 3 * m->nv), *Y = malloc(sizeof(double) * 3 * m->nv);
  double M[12];
  for (int q = 0; q < 12; q++) M[q] = (q % 5 == 0) + 0.3 * fx_urand(&seed);
  lam_affine_apply(M, m->nv, m->V, Y);
  for (int k = 0; k < 2; k++) {
    for (int rings = 1; rings <= 2; rings++) {
      for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
          int ring = 1 + (int)fmin(fmin(i, j), fmin(n - 1 - i, n - 1 - j));
          hd[i * n + j] = ring <= rings;
        }
      lam_handle_deformer *h = deformer(ctx, m, hd, NULL, methods[k]);
      su_ok(ctx, lam_handle_deformer_apply(ctx, h, M, X));
      double err = su_maxdist(X, Y, m->nv);
      if (rings > k) assert_true(err < 1e-12);
      else assert_true(err > 1e-4); /* one ring is not enough for bi-harmonic */
      lam_handle_deformer_free(h);
    }
  }
  free(X);
  free(Y);
  free(hd);
  lam_mesh_free(m);
}

/* A strip with all diagonals one way: on fields constant across it, L is
 * the 1D second difference (diagonal cotangents vanish) and M^-1 L keeps
 * its scale on the border rows (half weight, half mass), so lifting the two
 * right columns by 1 with the two left columns fixed gives exactly the
 * linear ramp (harmonic) and the cubic through the four clamped columns
 * (bi-harmonic: the 1D biharmonic stencil annihilates cubics). */
static void test_handle_strip_profiles(void **state) {
  lam_ctx *ctx = su_ctx(state);
  const int nx = 21, ny = 5;
  double h = 1.0 / (nx - 1);
  double *V = malloc(sizeof(double) * 3 * nx * ny);
  int32_t *F = malloc(sizeof(int32_t) * 6 * (nx - 1) * (ny - 1)), *f = F;
  for (int i = 0; i < ny; i++)
    for (int j = 0; j < nx; j++) {
      double *p = V + 3 * (i * nx + j);
      p[0] = j * h, p[1] = i * h, p[2] = 0.25;
    }
  for (int i = 0; i + 1 < ny; i++)
    for (int j = 0; j + 1 < nx; j++) {
      int32_t a = i * nx + j, b = a + 1, c = a + nx + 1, d = a + nx;
      int32_t t[6] = {a, b, c, a, c, d};
      memcpy(f, t, sizeof t);
      f += 6;
    }
  lam_mesh *m = fx_from_arrays(nx * ny, V, (nx - 1) * (ny - 1) * 2, F);
  uint8_t *hd = calloc(m->nv, 1), *fx = calloc(m->nv, 1);
  for (int i = 0; i < ny; i++) {
    fx[i * nx] = fx[i * nx + 1] = 1;
    hd[i * nx + nx - 1] = hd[i * nx + nx - 2] = 1;
  }
  double M[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1}, *X = malloc(sizeof(double) * 3 * m->nv);
  /* the cubic p with p(x0) = p(x1) = 0, p(x_{n-2}) = p(x_{n-1}) = 1 */
  double xs[4] = {0, h, 1 - h, 1}, ys[4] = {0, 0, 1, 1};
  for (int k = 0; k < 2; k++) {
    lam_handle_deformer *hdf = deformer(ctx, m, hd, fx, methods[k]);
    su_ok(ctx, lam_handle_deformer_apply(ctx, hdf, M, X));
    double err = 0;
    for (int32_t v = 0; v < m->nv; v++) {
      double x = m->V[3 * v], want = (x - h) / (1 - 2 * h);
      if (k == 1) {
        want = 0;
        for (int a = 0; a < 4; a++) {
          double l = ys[a];
          for (int b = 0; b < 4; b++)
            if (b != a) l *= (x - xs[b]) / (xs[a] - xs[b]);
          want += l;
        }
      }
      if (fx[v]) want = 0;
      if (hd[v]) want = 1;
      err = fmax(err, fabs(X[3 * v + 2] - 0.25 - want));
      err = fmax(err, fabs(X[3 * v] - m->V[3 * v]) + fabs(X[3 * v + 1] - m->V[3 * v + 1]));
    }
    assert_true(err < 1e-12);
    lam_handle_deformer_free(hdf);
  }
  free(X);
  free(hd);
  free(fx);
  free(V);
  free(F);
  lam_mesh_free(m);
}

/* A component with no constraint is held at rest, whatever the method. */
static void test_handle_held_components(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *a, *b, *m;
  su_ok(ctx, lam_mesh_sphere(ctx, &a, 2, 1.0));
  su_ok(ctx, lam_mesh_sphere(ctx, &b, 2, 0.5));
  for (int32_t v = 0; v < b->nv; v++) b->V[3 * v] += 3;
  su_ok(ctx, lam_mesh_concat(ctx, &m, a, b));
  uint8_t *hd = calloc(m->nv, 1);
  for (int32_t v = 0; v < a->nv; v++) hd[v] = m->V[3 * v + 2] > 0.5;
  double *X = malloc(sizeof(double) * 3 * m->nv);
  double M[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0.3};
  for (int k = 0; k < 2; k++) {
    lam_handle_deformer *h = deformer(ctx, m, hd, NULL, methods[k]);
    lam_handle_deformer_info info;
    lam_handle_deformer_get_info(h, &info);
    assert_int_equal(info.held, b->nv);
    su_ok(ctx, lam_handle_deformer_apply(ctx, h, M, X));
    assert_memory_equal(X + 3 * a->nv, m->V + 3 * a->nv, sizeof(double) * 3 * b->nv);
    /* the free component translates with its handle */
    for (int32_t v = 0; v < a->nv; v++) assert_true(fabs(X[3 * v + 2] - m->V[3 * v + 2] - 0.3) < 1e-12);
    lam_handle_deformer_free(h);
  }
  free(X);
  free(hd);
  lam_mesh_free(a);
  lam_mesh_free(b);
  lam_mesh_free(m);
}

static void test_handle_errors(void **state) {
  lam_ctx *ctx = su_ctx(state);
  lam_mesh *m = fx_one_ring();
  uint8_t hd[7] = {1, 0, 0, 0, 0, 0, 0}, fx[7] = {1, 1, 0, 0, 0, 0, 0}, none[7] = {0};
  lam_handle_deformer *h = (lam_handle_deformer *)1;
  assert_int_equal(lam_handle_deformer_new(ctx, &h, m, hd, fx, LAM_HANDLE_HARMONIC), LAM_EINVAL);
  assert_null(h);
  assert_non_null(strstr(lam_errmsg(ctx), "vertex 0 is in both"));
  assert_int_equal(lam_handle_deformer_new(ctx, &h, m, none, NULL, LAM_HANDLE_HARMONIC), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "no vertex"));
  assert_int_equal(lam_handle_deformer_new(ctx, &h, m, hd, NULL, (lam_handle_method)9), LAM_EINVAL);
  h = deformer(ctx, m, hd, NULL, LAM_HANDLE_BIHARMONIC);
  double M[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, NAN}, X[21];
  assert_int_equal(lam_handle_deformer_apply(ctx, h, M, X), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "entry 11"));
  lam_handle_deformer_free(h);
  lam_handle_deformer_free(NULL);
  lam_mesh_free(m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_warp_identities),
      cmocka_unit_test(test_warp_taper_twist),
      cmocka_unit_test(test_warp_bend),
      cmocka_unit_test(test_warp_errors),
      cmocka_unit_test(test_affine),
      SU_BOTH(test_handle_constraints),
      SU_BOTH(test_handle_rigid),
      SU_BOTH(test_handle_linear_precision),
      SU_BOTH(test_handle_strip_profiles),
      cmocka_unit_test_prestate(test_handle_held_components, &su_dev_c),
      cmocka_unit_test_prestate(test_handle_errors, &su_dev_c),
  };
  return cmocka_run_group_tests(tests, NULL, su_teardown);
}
