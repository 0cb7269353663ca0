/* test_smooth.c — the smoothers (engine/smooth.c) and the decomposition by
 * steps (engine/decompose.c): every smoother makes a noisy sphere smoother
 * (variance of the discrete Gaussian curvature drops), taubin keeps the
 * volume, bilateral keeps Fandisk's feature edges where implicit rounds
 * them, membrane of a bump on a tilted plane is the plane, thin plate
 * reproduces a quadratic height field, bdy smoothing of a boundary curve,
 * refusals, region-limited steps, geodesic regions against the analytic
 * distance, and the exact round trip of decompositions with every smoother,
 * with regions and with a base step. Poisson runs on both devices. */
#include "stack_util.h"

#define TWO_PI 6.283185307179586

static lam_ctx *ctx_of(void **state) {
  return su_ctx(state);
}

/* a unit sphere (level 3: 1280 faces) with radial noise of amp * mean edge */
static lam_mesh *noisy_sphere(lam_ctx *ctx, int level, double amp) {
  lam_mesh *m;
  su_ok(ctx, lam_mesh_sphere(ctx, &m, level, 1.0));
  double h = lam_mesh_mean_edge(m);
  unsigned seed = 7;
  for (int32_t v = 0; v < m->nv; v++) {
    double r = 1 + amp * h * fx_urand(&seed);
    for (int k = 0; k < 3; k++)
      m->V[3 * v + k] *= r;
  }
  return m;
}

static double angle(const double *a, const double *b, const double *c) { /* at a */
  double u[3], w[3];
  for (int k = 0; k < 3; k++) {
    u[k] = b[k] - a[k];
    w[k] = c[k] - a[k];
  }
  double d = u[0] * w[0] + u[1] * w[1] + u[2] * w[2];
  double x[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
  return atan2(sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]), d);
}

/* relative variance (var / mean^2) of the Gaussian curvature K_v = angle
 * defect / (area / 3) over the vertices with sel[v] (NULL = all) */
static double curv_var(const lam_mesh *m, const double *V, const uint8_t *sel, int defect2) {
  double *def = calloc((size_t)m->nv, sizeof *def), *ar = calloc((size_t)m->nv, sizeof *ar);
  for (int32_t v = 0; v < m->nv; v++)
    def[v] = TWO_PI;
  for (int32_t f = 0; f < m->nf; f++) {
    const int32_t *t = m->F + 3 * f;
    const double *p[3] = {V + 3 * t[0], V + 3 * t[1], V + 3 * t[2]};
    double u[3], w[3];
    for (int k = 0; k < 3; k++) {
      u[k] = p[1][k] - p[0][k];
      w[k] = p[2][k] - p[0][k];
    }
    double x[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
    double A = 0.5 * sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int c = 0; c < 3; c++) {
      def[t[c]] -= angle(p[c], p[(c + 1) % 3], p[(c + 2) % 3]);
      ar[t[c]] += A / 3;
    }
  }
  double s = 0, ss = 0;
  int n = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    if (sel && !sel[v]) continue;
    double K = defect2 ? def[v] * def[v] : def[v] / ar[v];
    s += K;
    ss += K * K;
    n++;
  }
  free(def);
  free(ar);
  double mean = s / n;
  if (defect2) return s;
  return (ss / n - mean * mean) / (mean * mean);
}

static double volume(const lam_mesh *m, const double *V) {
  double vol = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    const double *a = V + 3 * m->F[3 * f], *b = V + 3 * m->F[3 * f + 1],
                 *c = V + 3 * m->F[3 * f + 2];
    vol += (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) +
            a[2] * (b[0] * c[1] - b[1] * c[0])) /
           6;
  }
  return vol;
}

/* the moved vertices whose triangles have only moved corners (away from
 * the noisy fixed ring around a region) */
static uint8_t *deep_vertices(const lam_mesh *m, const uint8_t *moved) {
  uint8_t *deep = malloc((size_t)m->nv);
  memcpy(deep, moved, (size_t)m->nv);
  for (int32_t f = 0; f < m->nf; f++) {
    const int32_t *t = m->F + 3 * f;
    if (!moved[t[0]] || !moved[t[1]] || !moved[t[2]]) deep[t[0]] = deep[t[1]] = deep[t[2]] = 0;
  }
  return deep;
}

static double *smooth(lam_ctx *ctx, const lam_mesh *m, const lam_smooth_opts *o, uint8_t *moved) {
  double *Y = malloc(sizeof(double) * 3 * (size_t)m->nv);
  assert_non_null(Y);
  int st = lam_smooth(ctx, m, o, Y, moved);
  if (st < 0) fail_msg("%s: %s", lam_smoother_name(o->kind), lam_errmsg(ctx));
  return Y;
}

/* Every smoother lowers the curvature variance of a noisy sphere (membrane
 * and thin plate inside a cap region: a closed surface has no boundary). */
static void test_sphere_smoother(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m = noisy_sphere(ctx, 3, 0.15);
  lam_region cap;
  memset(&cap, 0, sizeof cap);
  cap.kind = LAM_REGION_SPHERE;
  cap.center[2] = 1;
  cap.radius = 0.9;
  uint8_t *moved = malloc((size_t)m->nv);
  for (int k = LAM_SMOOTH_IMPLICIT; k <= LAM_SMOOTH_THINPLATE; k++) {
    lam_smooth_opts o;
    lam_smooth_opts_default(&o, (lam_smoother)k);
    int regional = k == LAM_SMOOTH_MEMBRANE || k == LAM_SMOOTH_THINPLATE;
    if (regional) o.region = &cap;
    double *Y = smooth(ctx, m, &o, moved);
    int nmoved = 0;
    for (int32_t v = 0; v < m->nv; v++)
      nmoved += moved[v];
    /* inside a region a membrane is flat (K = 0, where var / mean^2 means
     * nothing): there the sum of squared angle defects of the moved
     * vertices measures the roughness */
    uint8_t *deep = regional ? deep_vertices(m, moved) : NULL;
    double before = curv_var(m, m->V, deep, regional);
    double after = curv_var(m, Y, deep, regional);
    free(deep);
    print_message("%-10s moved %4d: curvature variance %.4f -> %.4f\n", lam_smoother_name(o.kind),
                  nmoved, before, after);
    assert_true(after < 0.5 * before);
    assert_true(nmoved > 0);
    free(Y);
  }
  free(moved);
  lam_mesh_free(m);
}

/* Taubin's lambda|mu steps do not shrink: the volume stays within 1 %. */
static void test_taubin_volume(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m = noisy_sphere(ctx, 3, 0.15);
  lam_smooth_opts o;
  lam_smooth_opts_default(&o, LAM_SMOOTH_TAUBIN);
  double *Y = smooth(ctx, m, &o, NULL);
  double v0 = volume(m, m->V), v1 = volume(m, Y);
  lam_smooth_opts_default(&o, LAM_SMOOTH_IMPLICIT);
  o.iterations = 3;
  double *Z = smooth(ctx, m, &o, NULL);
  double v2 = volume(m, Z);
  print_message("volume %.5f -> taubin %.5f (%.3f%%), implicit %.5f (%.3f%%)\n", v0, v1,
                100 * (v1 - v0) / v0, v2, 100 * (v2 - v0) / v0);
  assert_true(fabs(v1 - v0) < 0.01 * v0);
  assert_true(fabs(v2 - v0) > fabs(v1 - v0)); /* the flow shrinks: taubin does something else */
  free(Y);
  free(Z);
  lam_mesh_free(m);
}

static void tri_normal(const double *V, const int32_t *t, double n[3]) {
  const double *a = V + 3 * t[0], *b = V + 3 * t[1], *c = V + 3 * t[2];
  double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]},
         w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
  n[0] = u[1] * w[2] - u[2] * w[1];
  n[1] = u[2] * w[0] - u[0] * w[2];
  n[2] = u[0] * w[1] - u[1] * w[0];
  double l = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  for (int k = 0; k < 3; k++)
    n[k] /= l;
}

/* Angles (degrees) between the normals of the two faces of every interior
 * edge; e2f holds the face pairs. */
static int edge_pairs(const lam_mesh *m, int32_t **pairs) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_topology *t;
  su_ok(ctx, lam_topology_new(ctx, &t, m, NULL));
  int32_t *fa = malloc(sizeof *fa * 2 * (size_t)t->ne);
  for (int32_t e = 0; e < 2 * t->ne; e++)
    fa[e] = -1;
  for (int32_t f = 0; f < m->nf; f++)
    for (int c = 0; c < 3; c++) {
      int32_t e = t->FE[3 * f + c];
      fa[2 * e + (fa[2 * e] >= 0)] = f;
    }
  int n = 0;
  for (int32_t e = 0; e < t->ne; e++)
    if (t->edge_faces[e] == 2) {
      fa[2 * n] = fa[2 * e];
      fa[2 * n + 1] = fa[2 * e + 1];
      n++;
    }
  lam_topology_free(t);
  lam_ctx_free(ctx);
  *pairs = fa;
  return n;
}

static double dihedral(const lam_mesh *m, const double *V, const int32_t *pair) {
  double a[3], b[3];
  tri_normal(V, m->F + 3 * pair[0], a);
  tri_normal(V, m->F + 3 * pair[1], b);
  double d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  return acos(fmax(-1, fmin(1, d))) * 360 / TWO_PI;
}

/* mean |change| of the feature edges' dihedral angles (> 30 deg on the
 * input), degrees */
static double feature_change(const lam_mesh *m, const double *Y, const int32_t *pairs, int n,
                             int *nfeat) {
  double s = 0;
  int k = 0;
  for (int i = 0; i < n; i++) {
    double a0 = dihedral(m, m->V, pairs + 2 * i);
    if (a0 < 30) continue;
    s += fabs(dihedral(m, Y, pairs + 2 * i) - a0);
    k++;
  }
  *nfeat = k;
  return s / k;
}

/* Bilateral keeps Fandisk's sharp edges where implicit rounds them. */
static void test_bilateral_fandisk(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m = fx_cgal("fandisk.off");
  if (!m) return;
  int32_t *pairs;
  int n = edge_pairs(m, &pairs), nfeat = 0;
  lam_smooth_opts o;
  lam_smooth_opts_default(&o, LAM_SMOOTH_BILATERAL);
  double *Yb = smooth(ctx, m, &o, NULL);
  double cb = feature_change(m, Yb, pairs, n, &nfeat);
  lam_smooth_opts_default(&o, LAM_SMOOTH_IMPLICIT);
  double *Yi = smooth(ctx, m, &o, NULL);
  double ci = feature_change(m, Yi, pairs, n, &nfeat);
  double moved = su_maxdist(Yb, m->V, m->nv) / su_diag(m);
  print_message("fandisk: %d feature edges, mean dihedral change: bilateral %.2f deg, implicit "
                "%.2f deg (bilateral moved up to %.2e of the diagonal)\n",
                nfeat, cb, ci, moved);
  assert_true(nfeat > 100);
  assert_true(cb < 5);
  assert_true(ci > 5);
  assert_true(moved > 1e-4); /* it did filter */
  free(pairs);
  free(Yb);
  free(Yi);
  lam_mesh_free(m);
}

/* A bump on a tilted plane: the membrane over the whole open mesh with its
 * boundary fixed is the plane (n.x = d is harmonic), to 1e-10. */
static void test_membrane_plane(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 17, 0.0));
  const double n[3] = {0.3, -0.2, 0.93};
  for (int32_t v = 0; v < m->nv; v++) {
    double *p = m->V + 3 * v, x = p[0], y = p[1];
    double r2 = ((x - 0.5) * (x - 0.5) + (y - 0.4) * (y - 0.4)) / 0.09; /* 0 beyond r = 0.3 */
    double bump = r2 < 1 ? 0.2 * (1 - r2) * (1 - r2) : 0;
    p[2] = (1.0 - n[0] * x - n[1] * y) / n[2] + bump; /* on n.p = 1 plus the bump */
  }
  lam_smooth_opts o;
  lam_smooth_opts_default(&o, LAM_SMOOTH_MEMBRANE);
  double *Y = smooth(ctx, m, &o, NULL);
  double e = 0, b = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = Y + 3 * v, *q = m->V + 3 * v;
    e = fmax(e, fabs(n[0] * p[0] + n[1] * p[1] + n[2] * p[2] - 1));
    b = fmax(b, fabs(n[0] * q[0] + n[1] * q[1] + n[2] * q[2] - 1));
  }
  print_message("membrane: distance to the plane %.3e (bump %.3e)\n", e, b);
  assert_true(b > 0.1);
  assert_true(e < 1e-10);
  free(Y);
  lam_mesh_free(m);
}

/* Max height error of the thin plate (and of the membrane, *em) for the
 * quadratic height field amp q(x, y) on a grid: boundary and first ring
 * carry it, the free vertices start at a wrong height. */
static double plate_error(lam_ctx *ctx, double amp, double *em) {
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 17, 0.0));
  uint8_t *moved = malloc((size_t)m->nv);
  lam_smooth_opts o;
  lam_smooth_opts_default(&o, LAM_SMOOTH_THINPLATE);
  double *Y = smooth(ctx, m, &o, moved); /* flat: the vertex roles only */
  int nfree = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    double x = m->V[3 * v], y = m->V[3 * v + 1];
    double q = amp * (0.7 * x * x - 0.4 * x * y + 0.3 * y * y + 0.2 * x);
    Y[3 * v + 2] = q;
    m->V[3 * v + 2] = moved[v] ? 0.5 * amp : q;
    nfree += moved[v];
  }
  assert_int_equal(nfree, 13 * 13);
  double *Z = smooth(ctx, m, &o, NULL);
  lam_smooth_opts_default(&o, LAM_SMOOTH_MEMBRANE);
  double *H = smooth(ctx, m, &o, NULL);
  double e = 0;
  *em = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    e = fmax(e, fabs(Z[3 * v + 2] - Y[3 * v + 2]));
    *em = fmax(*em, fabs(H[3 * v + 2] - Y[3 * v + 2]));
  }
  free(Y);
  free(Z);
  free(H);
  free(moved);
  lam_mesh_free(m);
  return e;
}

/* The thin plate reproduces a quadratic height field from its boundary
 * (and first ring). Its operator is that of the current surface (cotan L,
 * mixed mass), so reproduction is exact in the flat limit: the error,
 * relative to the amplitude, must fall like amp^2 (the metric's change),
 * and be below 1e-10 at amp 1e-5; the membrane (harmonic) does not
 * reproduce quadratics at any amplitude. */
static void test_thinplate_quadratic(void **state) {
  lam_ctx *ctx = ctx_of(state);
  double em1, em2, em3;
  double e1 = plate_error(ctx, 1e-1, &em1), e2 = plate_error(ctx, 1e-2, &em2),
         e3 = plate_error(ctx, 1e-5, &em3);
  print_message("thin plate: relative height error %.3e (amp 0.1), %.3e (0.01), %.3e (1e-5); "
                "membrane %.3e\n",
                e1 / 1e-1, e2 / 1e-2, e3 / 1e-5, em3 / 1e-5);
  assert_true(e3 / 1e-5 < 1e-10);
  assert_true(e2 / 1e-2 < 0.03 * (e1 / 1e-1)); /* ~ amp^2 */
  assert_true(em3 / 1e-5 > 1e-3);
}

/* Membrane / thinplate on a closed mesh without region: a clear refusal. */
static void test_refusals(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_sphere(ctx, &m, 2, 1.0));
  double *Y = malloc(sizeof(double) * 3 * (size_t)m->nv);
  lam_smooth_opts o;
  lam_smooth_opts_default(&o, LAM_SMOOTH_MEMBRANE);
  assert_int_equal(lam_smooth(ctx, m, &o, Y, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "no fixed vertex"));
  lam_smooth_opts_default(&o, LAM_SMOOTH_THINPLATE);
  assert_int_equal(lam_smooth(ctx, m, &o, Y, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "thin-plate"));
  o.iterations = 2;
  assert_int_equal(lam_smooth(ctx, m, &o, Y, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "iterations 2"));
  lam_smooth_opts_default(&o, LAM_SMOOTH_TAUBIN);
  o.mu = -0.4;
  assert_int_equal(lam_smooth(ctx, m, &o, Y, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "lambda"));
  lam_smooth_opts_default(&o, LAM_SMOOTH_POISSON);
  o.sigma = -1;
  assert_int_equal(lam_smooth(ctx, m, &o, Y, NULL), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "sigma -1"));
  lam_smooth_opts_default(&o, LAM_SMOOTH_BILATERAL);
  m->V[7] = NAN;
  assert_int_equal(lam_smooth(ctx, m, &o, Y, NULL), LAM_ENONFINITE);
  free(Y);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
}

/* bdy: the boundary stays (bdy 0) or is smoothed along its curve (bdy 1):
 * a zig-zag boundary of a grid gets straighter and stays in its plane. */
static void test_bdy(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 13, 0.1));
  int n = 13;
  /* the bottom row (y = 0) zig-zags in y */
  for (int j = 1; j + 1 < n; j++)
    m->V[3 * j + 1] = (j % 2) ? 0.02 : -0.02;
  lam_smooth_opts o;
  lam_smooth_opts_default(&o, LAM_SMOOTH_POISSON);
  double *Y0 = smooth(ctx, m, &o, NULL);
  o.bdy = 1;
  o.iterations = 3;
  double *Y1 = smooth(ctx, m, &o, NULL);
  double z0 = 0, z1 = 0, moved0 = 0;
  for (int j = 1; j + 1 < n; j++) {
    z0 = fmax(z0, fabs(m->V[3 * j + 1]));
    z1 = fmax(z1, fabs(Y1[3 * j + 1]));
    moved0 = fmax(moved0, su_maxdist(Y0 + 3 * j, m->V + 3 * j, 1));
  }
  print_message("boundary zig-zag %.4f -> %.4f with bdy=1; bdy=0 moved it by %.1e\n", z0, z1,
                moved0);
  assert_true(moved0 == 0);
  assert_true(z1 < 0.3 * z0);
  /* the corner (y = 0, x = 0) is where two... it is a curve vertex: only
   * vertices where curves meet are held; grid corners are on one loop */
  free(Y0);
  free(Y1);
  lam_mesh_free(m);
}

/* Geodesic region on a plane grid: Dijkstra distances bound the Euclidean
 * ones from above (never a triangle farther than R), and within 8 %. */
static void test_geodesic(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_grid(ctx, &m, 41, 0.0));
  lam_domain *d = fx_domain(ctx, m, NULL);
  lam_region r;
  memset(&r, 0, sizeof r);
  r.kind = LAM_REGION_GEODESIC;
  r.seed = 20 * 41 + 20; /* (0.5, 0.5) */
  r.radius = 0.3;
  double *w = malloc(sizeof(double) * (size_t)m->nf);
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  int in = 0, bad_out = 0, bad_in = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    double c[2] = {0, 0};
    for (int k = 0; k < 3; k++)
      for (int j = 0; j < 2; j++)
        c[j] += m->V[3 * m->F[3 * f + k] + j] / 3;
    double dist = hypot(c[0] - 0.5, c[1] - 0.5);
    in += w[f] == 1;
    if (w[f] == 1 && dist > r.radius) bad_out++;
    if (w[f] == 0 && dist < r.radius / 1.09) bad_in++;
  }
  print_message("geodesic region: %d triangles in (disc area predicts %.0f)\n", in,
                TWO_PI / 2 * 0.09 * m->nf);
  assert_int_equal(bad_out, 0);
  assert_int_equal(bad_in, 0);
  assert_true(in > 0.75 * TWO_PI / 2 * 0.09 * m->nf);
  r.falloff = 0.1;
  su_ok(ctx, lam_region_weights(ctx, d, &r, w));
  int band = 0;
  for (int32_t f = 0; f < m->nf; f++)
    band += w[f] > 0 && w[f] < 1;
  assert_true(band > 0);
  r.seed = m->nv;
  assert_int_equal(lam_region_weights(ctx, d, &r, w), LAM_EINVAL);
  assert_non_null(strstr(lam_errmsg(ctx), "seed"));
  free(w);
  lam_domain_free(d);
  lam_mesh_free(m);
}

/* A decomposition with every smoother, regions and a base step: the full
 * composition gives back the input; region levels carry weights 1 inside,
 * 0 outside; region steps move nothing outside. */
static void test_decompose_steps(void **state) {
  lam_ctx *ctx = ctx_of(state);
  lam_mesh *m;
  su_ok(ctx, lam_mesh_bumpy_sphere(ctx, &m, 3, 0.2));
  lam_region cap, geo;
  memset(&cap, 0, sizeof cap);
  memset(&geo, 0, sizeof geo);
  cap.kind = LAM_REGION_SPHERE;
  cap.center[2] = 1.1;
  cap.radius = 0.7;
  cap.falloff = 0.2;
  geo.kind = LAM_REGION_GEODESIC;
  geo.seed = 5;
  geo.radius = 0.8;
  lam_decompose_step st[9];
  memset(st, 0, sizeof st);
  lam_smoother kinds[9] = {LAM_SMOOTH_POISSON,   LAM_SMOOTH_MEMBRANE,  LAM_SMOOTH_TAUBIN,
                           LAM_SMOOTH_THINPLATE, LAM_SMOOTH_BILATERAL, LAM_SMOOTH_IMPLICIT,
                           LAM_SMOOTH_POISSON,   LAM_SMOOTH_IMPLICIT,  LAM_SMOOTH_IMPLICIT};
  for (int i = 0; i < 9; i++)
    lam_smooth_opts_default(&st[i].smooth, kinds[i]);
  st[1].smooth.region = &cap;
  st[3].smooth.region = &geo;
  st[6].smooth.sigma = 3;
  st[6].smooth.bdy = 1;
  st[6].smooth.region = &cap;
  st[6].name = "smooth 3.0 bdy";
  /* the last step is a base step: a sphere of the same connectivity */
  lam_mesh *sph;
  su_ok(ctx, lam_mesh_sphere(ctx, &sph, 3, 1.0));
  st[8].base = sph;
  lam_stack *s = NULL;
  int rc = lam_decompose(ctx, &s, m, st, 9);
  if (rc < 0) fail_msg("%s", lam_errmsg(ctx));
  assert_int_equal(lam_stack_nlevels(s), 9);
  double *X = su_compose(ctx, s, NULL);
  double e = su_maxdist(X, m->V, m->nv) / su_diag(m);
  print_message("9-step decomposition: round trip %.3e of the diagonal\n", e);
  assert_true(e < 1e-8);
  /* the base is the base step's mesh */
  assert_true(su_maxdist(lam_domain_mesh(lam_stack_domain(s))->V, sph->V, m->nv) == 0);
  lam_level_info li;
  su_ok(ctx, lam_stack_level_info(s, 0, &li));
  assert_string_equal(li.name, "base 9");
  su_ok(ctx, lam_stack_level_info(s, 2, &li));
  assert_string_equal(li.name, "smooth 3.0 bdy");
  assert_true(li.has_weights);
  su_ok(ctx, lam_stack_level_info(s, 7, &li)); /* step 2: membrane in the cap */
  assert_string_equal(li.name, "membrane 2");
  assert_true(li.has_weights);
  su_ok(ctx, lam_stack_level_info(s, 8, &li));
  assert_false(li.has_weights);
  /* level 7 alone (the others disabled is not the test: use = {7}) acts
   * only where its weights are 1: composing every level but 7 differs from
   * the input only inside the cap */
  uint8_t use[9] = {1, 1, 1, 1, 1, 1, 1, 0, 1};
  lam_compose_opts co;
  memset(&co, 0, sizeof co);
  co.use = use;
  free(X);
  X = su_compose(ctx, s, &co);
  double far = 0, near = 0;
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = m->V + 3 * v;
    double dc = sqrt(p[0] * p[0] + p[1] * p[1] + (p[2] - 1.1) * (p[2] - 1.1));
    double dv = su_maxdist(X + 3 * v, p, 1);
    if (dc > 1.2) far = fmax(far, dv);
    if (dc < 0.5) near = fmax(near, dv);
  }
  print_message("without the membrane level: moved %.3e near the cap, %.3e far away\n", near, far);
  assert_true(near > 1e-2);
  assert_true(far < 0.05 * near); /* the Poisson solve spreads a little */
  free(X);
  lam_stack_free(s);
  /* errors */
  st[8].base = m;
  lam_mesh *bad;
  su_ok(ctx, lam_mesh_sphere(ctx, &bad, 2, 1.0));
  st[8].base = bad;
  assert_int_equal(lam_decompose(ctx, &s, m, st, 9), LAM_EMISMATCH);
  assert_non_null(strstr(lam_errmsg(ctx), "step 9"));
  assert_int_equal(lam_decompose(ctx, &s, m, st, 0), LAM_EINVAL);
  assert_null(s);
  lam_mesh_free(bad);
  lam_mesh_free(sph);
  lam_mesh_free(m);
}

/* A bumpy sphere plus one face with a repeated vertex (no edges, no area;
 * it once overran the region's edge counts). */
static lam_mesh *sphere_with_repeated_vertex(lam_ctx *ctx) {
  lam_mesh *sp = NULL, *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(ctx, &sp, 2, 0.2), LAM_OK);
  assert_int_equal(lam_mesh_new(ctx, &m, sp->nv, sp->nf + 1), LAM_OK);
  memcpy(m->V, sp->V, sizeof(double) * 3 * (size_t)sp->nv);
  memcpy(m->F, sp->F, sizeof(int32_t) * 3 * (size_t)sp->nf);
  const int32_t bad[3] = {0, 0, 1};
  memcpy(m->F + 3 * (size_t)sp->nf, bad, sizeof bad);
  lam_mesh_free(sp);
  return m;
}

/* Non-manifold and tiny inputs: every smoother with bdy = 1 either works
 * or refuses clearly; the vertices of the non-manifold edge stay. */
static void test_nonmanifold(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *ms[4] = {fx_nm_edge(), fx_nm_vertex(), fx_cone(), sphere_with_repeated_vertex(ctx)};
  for (int i = 0; i < 4; i++) {
    lam_mesh *m = ms[i];
    double *Y = malloc(sizeof(double) * 3 * (size_t)m->nv);
    uint8_t *moved = malloc((size_t)m->nv);
    for (int k = LAM_SMOOTH_IMPLICIT; k <= LAM_SMOOTH_THINPLATE; k++) {
      lam_smooth_opts o;
      lam_smooth_opts_default(&o, (lam_smoother)k);
      o.bdy = 1;
      int st = lam_smooth(ctx, m, &o, Y, moved);
      if (st < 0) {
        assert_int_equal(st, LAM_EINVAL); /* thin plate: nothing left to solve */
        continue;
      }
      for (int32_t v = 0; v < m->nv; v++)
        if (!moved[v]) assert_memory_equal(Y + 3 * v, m->V + 3 * v, 3 * sizeof(double));
      if (i == 0) assert_false(moved[0] || moved[1]); /* the edge of three triangles */
    }
    free(Y);
    free(moved);
    lam_mesh_free(m);
  }
  lam_ctx_free(ctx);
}

/* The poisson and bilateral smoothers give the same surface on the OpenCL
 * device and on the C twins (the kernels agree to rounding; the solve is
 * shared). */
static void test_devices_agree(void **state) {
  (void)state;
  lam_ctx *c = fx_ctx(LAM_DEVICE_C), *g = fx_ctx(LAM_DEVICE_CL);
  lam_mesh *m = noisy_sphere(c, 3, 0.15);
  lam_smooth_opts o;
  for (int k = 0; k < 2; k++) {
    lam_smooth_opts_default(&o, k ? LAM_SMOOTH_BILATERAL : LAM_SMOOTH_POISSON);
    o.sigma = 2.0;
    o.sigma_n = 0.4;
    o.iterations = 2;
    double *a = smooth(c, m, &o, NULL), *b = smooth(g, m, &o, NULL);
    double rel = fx_maxrel(b, a, 3 * (size_t)m->nv);
    print_message("%s: CL vs C %.3g\n", lam_smoother_name(o.kind), rel);
    assert_true(rel < 1e-10);
    free(a);
    free(b);
  }
  lam_mesh_free(m);
  lam_ctx_free(c);
  lam_ctx_free(g);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      SU_BOTH(test_sphere_smoother),
      cmocka_unit_test_prestate(test_taubin_volume, &su_dev_c),
      cmocka_unit_test_prestate(test_bilateral_fandisk, &su_dev_c),
      cmocka_unit_test_prestate(test_membrane_plane, &su_dev_c),
      cmocka_unit_test_prestate(test_thinplate_quadratic, &su_dev_c),
      cmocka_unit_test(test_refusals),
      cmocka_unit_test(test_devices_agree),
      cmocka_unit_test(test_nonmanifold),
      SU_BOTH(test_bdy),
      cmocka_unit_test_prestate(test_geodesic, &su_dev_c),
      SU_BOTH(test_decompose_steps),
  };
  if (getenv("LAM_TEST_FILTER")) cmocka_set_test_filter(getenv("LAM_TEST_FILTER"));
  return cmocka_run_group_tests(tests, NULL, su_teardown);
}
