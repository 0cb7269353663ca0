/* test_topology.c — edges, incidence, components, boundary loops and the
 * mesh check (engine/topology.c), on generated meshes, the canonical dirty
 * fixtures and CGAL meshes. Structural results are compared with brute-force
 * references written independently of the library's algorithms. */
#include "fixtures.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>


/* ---- brute-force references ---------------------------------------------- */

static int cmp_pair(const void *a, const void *b) {
  const int32_t *x = a, *y = b;
  if (x[0] != y[0]) return x[0] < y[0] ? -1 : 1;
  return (x[1] > y[1]) - (x[1] < y[1]);
}

static int has_repeat(const int32_t *x) { return x[0] == x[1] || x[1] == x[2] || x[0] == x[2]; }

/* Every structural promise of lam_topology, checked against references. */
static void check_invariants(const lam_mesh *m, const lam_topology *t, const uint8_t *keep) {
  const int32_t nv = m->nv, nf = m->nf, nh = 3 * nf;
  assert_int_equal(t->nv, nv);
  assert_int_equal(t->nf, nf);

  /* edges: the sorted unique (min,max) pairs of the sides of faces without a
   * repeated index, by qsort */
  int32_t *pairs = malloc(sizeof(int32_t) * 2 * (size_t)(nh + 1));
  int32_t np = 0;
  for (int32_t f = 0; f < nf; f++) {
    if (has_repeat(m->F + 3 * f)) continue;
    for (int c = 0; c < 3; c++) {
      int32_t a = m->F[3 * f + c], b = m->F[3 * f + (c + 1) % 3];
      pairs[2 * np] = a < b ? a : b;
      pairs[2 * np + 1] = a < b ? b : a;
      np++;
    }
  }
  qsort(pairs, (size_t)np, 2 * sizeof(int32_t), cmp_pair);
  int32_t nu = 0;
  for (int32_t i = 0; i < np; i++)
    if (i == 0 || cmp_pair(pairs + 2 * i, pairs + 2 * (i - 1))) {
      pairs[2 * nu] = pairs[2 * i];
      pairs[2 * nu + 1] = pairs[2 * i + 1];
      nu++;
    }
  assert_int_equal(t->ne, nu);
  assert_memory_equal(t->E, pairs, sizeof(int32_t) * 2 * (size_t)nu);
  free(pairs);

  /* FE names the right edge, edge_faces counts the faces using it */
  int32_t *cnt = calloc((size_t)t->ne + 1, sizeof *cnt);
  for (int32_t f = 0; f < nf; f++)
    for (int c = 0; c < 3; c++) {
      int32_t h = 3 * f + c, e = t->FE[h];
      if (has_repeat(m->F + 3 * f)) {
        assert_int_equal(e, -1);
        continue;
      }
      assert_true(e >= 0 && e < t->ne);
      int32_t a = m->F[h], b = m->F[3 * f + (c + 1) % 3];
      assert_int_equal(t->E[2 * e], a < b ? a : b);
      assert_int_equal(t->E[2 * e + 1], a < b ? b : a);
      cnt[e]++;
    }
  for (int32_t e = 0; e < t->ne; e++) assert_int_equal(t->edge_faces[e], cnt[e]);
  free(cnt);

  /* incidence: every corner exactly once, under its vertex, increasing */
  assert_int_equal(t->vt_off[0], 0);
  assert_int_equal(t->vt_off[nv], nh);
  int32_t *seen = calloc((size_t)nh + 1, sizeof *seen);
  for (int32_t v = 0; v < nv; v++) {
    assert_true(t->vt_off[v] <= t->vt_off[v + 1]);
    for (int32_t k = t->vt_off[v]; k < t->vt_off[v + 1]; k++) {
      int32_t h = t->vt[k];
      assert_true(h >= 0 && h < nh);
      assert_int_equal(m->F[h], v);
      if (k > t->vt_off[v]) assert_true(t->vt[k - 1] < h);
      seen[h]++;
    }
  }
  for (int32_t h = 0; h < nh; h++) assert_int_equal(seen[h], 1);
  free(seen);

  /* components: label propagation to the minimum vertex id over the kept
   * faces until nothing changes (independent of union-find) */
  int32_t *lab = malloc(sizeof *lab * (size_t)(nv + 1));
  uint8_t *on = calloc((size_t)nv + 1, 1);
  for (int32_t v = 0; v < nv; v++) lab[v] = v;
  for (int32_t f = 0; f < nf; f++)
    if (!keep || keep[f]) on[m->F[3 * f]] = on[m->F[3 * f + 1]] = on[m->F[3 * f + 2]] = 1;
  for (int changed = 1; changed;) {
    changed = 0;
    for (int32_t f = 0; f < nf; f++) {
      if (keep && !keep[f]) continue;
      const int32_t *x = m->F + 3 * f;
      int32_t lo = lab[x[0]];
      for (int c = 1; c < 3; c++) if (lab[x[c]] < lo) lo = lab[x[c]];
      for (int c = 0; c < 3; c++)
        if (lab[x[c]] != lo) { lab[x[c]] = lo; changed = 1; }
    }
  }
  int32_t next = 0;
  for (int32_t v = 0; v < nv; v++) {
    if (!on[v]) {
      assert_int_equal(t->comp[v], -1);
      continue;
    }
    if (lab[v] == v) {
      /* a component's lowest vertex: ids come in that order */
      assert_int_equal(t->comp[v], next);
      next++;
    } else {
      assert_int_equal(t->comp[v], t->comp[lab[v]]);
    }
  }
  assert_int_equal(t->ncomp, next);
  free(lab);
  free(on);
}

static lam_topology *topo(const lam_mesh *m, const uint8_t *keep) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_topology *t = NULL;
  int st = lam_topology_new(ctx, &t, m, keep);
  if (st != LAM_OK) fail_msg("lam_topology_new: %s", lam_errmsg(ctx));
  lam_ctx_free(ctx);
  check_invariants(m, t, keep);
  return t;
}

static void check(const lam_mesh *m, lam_mesh_report *r) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  int st = lam_mesh_check(ctx, m, r);
  if (st != LAM_OK) fail_msg("lam_mesh_check: %s", lam_errmsg(ctx));
  lam_ctx_free(ctx);
}

/* Loops of t (asserts success); checks each loop against the faces: every
 * boundary edge once, and (oriented) each traversed the way its face does. */
static int32_t loops_o(const lam_mesh *m, const lam_topology *t, int32_t **off, int32_t **lv,
                       int oriented) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  int32_t nl = -1;
  int st = lam_topology_boundary_loops(ctx, t, m, &nl, off, lv);
  if (st != LAM_OK) fail_msg("boundary loops: %s", lam_errmsg(ctx));
  lam_ctx_free(ctx);
  assert_int_equal((*off)[0], 0);
  int32_t nb = 0;
  for (int32_t e = 0; e < t->ne; e++) nb += t->edge_faces[e] == 1;
  assert_int_equal((*off)[nl], nb);
  /* each consecutive pair is a boundary edge traversed the way its face
   * traverses it, and every boundary edge comes exactly once */
  uint8_t *used = calloc((size_t)t->ne + 1, 1);
  for (int32_t l = 0; l < nl; l++) {
    int32_t a0 = (*off)[l], n = (*off)[l + 1] - a0;
    assert_true(n >= 3);
    for (int32_t i = 0; i < n; i++) {
      int32_t a = (*lv)[a0 + i], b = (*lv)[a0 + (i + 1) % n];
      int32_t e = -1;
      for (int32_t h = 0; h < 3 * m->nf && e < 0; h++) {
        int32_t f = h / 3, c = h % 3, x = m->F[h], y = m->F[3 * f + (c + 1) % 3];
        if ((x == a && y == b) || (!oriented && x == b && y == a)) e = t->FE[h];
      }
      assert_true(e >= 0); /* a -> b is a side of some face */
      assert_int_equal(t->edge_faces[e], 1);
      assert_int_equal(used[e], 0);
      used[e] = 1;
    }
  }
  free(used);
  return nl;
}

static int32_t loops(const lam_mesh *m, const lam_topology *t, int32_t **off, int32_t **lv) {
  return loops_o(m, t, off, lv, 1);
}

static void assert_clean_closed(const lam_mesh_report *r) {
  assert_int_equal(r->boundary_edges, 0);
  assert_int_equal(r->boundary_loops, 0);
  assert_int_equal(r->nonmanifold_edges, 0);
  assert_int_equal(r->nonmanifold_vertices, 0);
  assert_int_equal(r->degenerate_faces, 0);
  assert_int_equal(r->duplicate_faces, 0);
  assert_int_equal(r->isolated_vertices, 0);
  assert_int_equal(r->inconsistent_edges, 0);
}

/* ---- closed surfaces ------------------------------------------------------ */

static void test_sphere(void **state) {
  (void)state;
  for (int level = 0; level <= 3; level++) {
    lam_mesh *m = NULL;
    assert_int_equal(lam_mesh_sphere(NULL, &m, level, 2.0), LAM_OK);
    lam_topology *t = topo(m, NULL);
    assert_int_equal(2 * t->ne, 3 * m->nf); /* closed: every edge on two faces */
    for (int32_t e = 0; e < t->ne; e++) assert_int_equal(t->edge_faces[e], 2);
    assert_int_equal(t->ncomp, 1);
    lam_mesh_report r;
    check(m, &r);
    assert_clean_closed(&r);
    assert_int_equal(r.nv, m->nv);
    assert_int_equal(r.nf, m->nf);
    assert_int_equal(r.ne, t->ne);
    assert_int_equal(r.components, 1);
    assert_int_equal(r.euler, 2);
    assert_int_equal(r.genus, 0);
    double lo[3], hi[3];
    assert_true(fabs(r.bbox_diag - lam_mesh_bbox(m, lo, hi)) <= 1e-12 * r.bbox_diag);
    assert_memory_equal(r.bbox_lo, lo, sizeof lo);
    assert_true(fabs(r.mean_edge - lam_mesh_mean_edge(m)) <= 1e-12 * r.mean_edge);
    lam_topology_free(t);
    lam_mesh_free(m);
  }
}

static void test_torus(void **state) {
  (void)state;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_torus(NULL, &m, 16, 10, 2.0, 0.5), LAM_OK);
  lam_topology *t = topo(m, NULL);
  assert_int_equal(2 * t->ne, 3 * m->nf);
  lam_mesh_report r;
  check(m, &r);
  assert_clean_closed(&r);
  assert_int_equal(r.euler, 0);
  assert_int_equal(r.genus, 1);
  assert_int_equal(r.components, 1);
  lam_topology_free(t);
  lam_mesh_free(m);
}

/* Genus adds up over components: torus + sphere + torus = 2, chi = 2. */
static void test_genus_sum(void **state) {
  (void)state;
  lam_mesh *a, *b, *ab, *abc;
  assert_int_equal(lam_mesh_torus(NULL, &a, 12, 8, 2.0, 0.5), LAM_OK);
  assert_int_equal(lam_mesh_sphere(NULL, &b, 1, 1.0), LAM_OK);
  assert_int_equal(lam_mesh_concat(NULL, &ab, a, b), LAM_OK);
  assert_int_equal(lam_mesh_concat(NULL, &abc, ab, a), LAM_OK);
  lam_mesh_report r;
  check(abc, &r);
  assert_clean_closed(&r);
  assert_int_equal(r.components, 3);
  assert_int_equal(r.euler, 0 + 2 + 0);
  assert_int_equal(r.genus, 2);
  lam_mesh_free(a);
  lam_mesh_free(b);
  lam_mesh_free(ab);
  lam_mesh_free(abc);
}

/* ---- open surfaces and loops ---------------------------------------------- */

static double loop_area_xy(const lam_mesh *m, const int32_t *lv, int32_t n) {
  double s = 0;
  for (int32_t i = 0; i < n; i++) {
    const double *p = m->V + 3 * lv[i], *q = m->V + 3 * lv[(i + 1) % n];
    s += p[0] * q[1] - q[0] * p[1];
  }
  return 0.5 * s;
}

static void test_grid_loop(void **state) {
  (void)state;
  const int n = 9;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_grid(NULL, &m, n, 0.3), LAM_OK);
  lam_topology *t = topo(m, NULL);
  int32_t *off, *lv;
  assert_int_equal(loops(m, t, &off, &lv), 1);
  assert_int_equal(off[1], 4 * (n - 1));
  assert_int_equal(lv[0], 0); /* starts at its lowest vertex */
  for (int32_t i = 0; i < off[1]; i++) {
    const double *p = m->V + 3 * lv[i];
    assert_true(p[0] == 0 || p[0] == 1 || p[1] == 0 || p[1] == 1);
  }
  /* faces are counter-clockwise seen from +z: so is the outer boundary */
  assert_true(fabs(loop_area_xy(m, lv, off[1]) - 1.0) < 1e-12);
  free(off);
  free(lv);
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.boundary_edges, 4 * (n - 1));
  assert_int_equal(r.boundary_loops, 1);
  assert_int_equal(r.euler, 1);
  assert_int_equal(r.genus, 0);
  assert_int_equal(r.nonmanifold_vertices, 0);
  lam_topology_free(t);
  lam_mesh_free(m);
}

/* A grid with a square hole: two loops, the hole's turning the other way. */
static void test_annulus(void **state) {
  (void)state;
  const int n = 10;
  lam_mesh *g = NULL;
  assert_int_equal(lam_mesh_grid(NULL, &g, n, 0.0), LAM_OK);
  int32_t *F = malloc(sizeof(int32_t) * 3 * (size_t)g->nf);
  int32_t nf = 0;
  for (int32_t f = 0; f < g->nf; f++) {
    double cx = 0, cy = 0;
    for (int c = 0; c < 3; c++) {
      cx += g->V[3 * g->F[3 * f + c]] / 3;
      cy += g->V[3 * g->F[3 * f + c] + 1] / 3;
    }
    if (cx > 1.0 / 3 && cx < 2.0 / 3 && cy > 1.0 / 3 && cy < 2.0 / 3) continue;
    memcpy(F + 3 * nf++, g->F + 3 * f, 3 * sizeof *F);
  }
  lam_mesh *m = fx_from_arrays(g->nv, g->V, nf, F);
  free(F);
  lam_topology *t = topo(m, NULL);
  int32_t *off, *lv;
  assert_int_equal(loops(m, t, &off, &lv), 2);
  assert_int_equal(off[1], 4 * (n - 1));
  assert_int_equal(off[2] - off[1], 4 * 3); /* 3x3 quads removed */
  assert_true(fabs(loop_area_xy(m, lv, off[1]) - 1.0) < 1e-12);
  assert_true(fabs(loop_area_xy(m, lv + off[1], off[2] - off[1]) + 1.0 / 9) < 1e-12);
  free(off);
  free(lv);
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.boundary_loops, 2);
  assert_int_equal(r.euler, 0);
  assert_int_equal(r.genus, 0);
  assert_int_equal(r.isolated_vertices, 4); /* the corners inside the hole */
  lam_topology_free(t);
  lam_mesh_free(m);
  lam_mesh_free(g);
}

/* A fan of 300 triangles: valence far above small-bucket sizes. */
static void test_high_valence(void **state) {
  (void)state;
  const int k = 300;
  double *V = calloc(3 * (size_t)(k + 1), sizeof *V);
  int32_t *F = malloc(sizeof *F * 3 * (size_t)k);
  for (int i = 0; i < k; i++) {
    V[3 * (i + 1)] = cos(6.283185307179586 * i / k);
    V[3 * (i + 1) + 1] = sin(6.283185307179586 * i / k);
    /* shuffle the corner order of the faces' storage, not their orientation */
    int32_t x[3] = {0, 1 + (i * 7) % k, 1 + (i * 7 + 1) % k};
    int r = i % 3;
    for (int c = 0; c < 3; c++) F[3 * i + c] = x[(c + r) % 3];
  }
  lam_mesh *m = fx_from_arrays(k + 1, V, k, F);
  lam_topology *t = topo(m, NULL);
  assert_int_equal(t->vt_off[1] - t->vt_off[0], k);
  int32_t *off, *lv;
  assert_int_equal(loops(m, t, &off, &lv), 1);
  assert_int_equal(off[1], k);
  assert_true(loop_area_xy(m, lv, k) > 0);
  free(off);
  free(lv);
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.nonmanifold_vertices, 0);
  assert_int_equal(r.euler, 1);
  assert_int_equal(r.genus, 0);
  lam_topology_free(t);
  lam_mesh_free(m);
  free(V);
  free(F);
}

/* ---- components ----------------------------------------------------------- */

static void test_two_comp(void **state) {
  (void)state;
  lam_mesh *m = fx_two_comp();
  lam_topology *t = topo(m, NULL);
  assert_int_equal(t->ncomp, 2);
  for (int v = 0; v < 8; v++) assert_int_equal(t->comp[v], v < 4 ? 0 : 1);
  lam_mesh_report r;
  check(m, &r);
  assert_clean_closed(&r);
  assert_int_equal(r.components, 2);
  assert_int_equal(r.euler, 4);
  assert_int_equal(r.genus, 0);
  lam_topology_free(t);

  /* ids follow the lowest vertex, not the face order */
  lam_mesh *s = NULL;
  assert_int_equal(lam_mesh_copy(NULL, &s, m), LAM_OK);
  memcpy(s->F, m->F + 12, 12 * sizeof(int32_t));
  memcpy(s->F + 12, m->F, 12 * sizeof(int32_t));
  t = topo(s, NULL);
  for (int v = 0; v < 8; v++) assert_int_equal(t->comp[v], v < 4 ? 0 : 1);
  lam_topology_free(t);
  lam_mesh_free(s);
  lam_mesh_free(m);
}

/* Dropping a bridge face splits a component; edges do not depend on keep. */
static void test_keep_mask(void **state) {
  (void)state;
  lam_mesh *a = fx_two_comp();
  double V[9 * 3];
  int32_t F[9 * 3];
  memcpy(V, a->V, sizeof(double) * 24);
  V[24] = 2; V[25] = 0; V[26] = 3; /* vertex 8, only on the bridge */
  memcpy(F, a->F, sizeof(int32_t) * 24);
  F[24] = 3; F[25] = 7; F[26] = 8; /* bridge between the tetrahedra */
  lam_mesh *m = fx_from_arrays(9, V, 9, F);
  lam_topology *all = topo(m, NULL);
  assert_int_equal(all->ncomp, 1);
  uint8_t keep[9] = {1, 1, 1, 1, 1, 1, 1, 1, 0};
  lam_topology *kept = topo(m, keep);
  assert_int_equal(kept->ncomp, 2);
  assert_int_equal(kept->comp[8], -1);
  assert_int_equal(kept->comp[3], 0);
  assert_int_equal(kept->comp[7], 1);
  assert_int_equal(kept->ne, all->ne);
  assert_memory_equal(kept->FE, all->FE, sizeof(int32_t) * 27);
  /* dropping a face of the first tetrahedron too keeps it one component */
  keep[0] = 0;
  lam_topology *k2 = topo(m, keep);
  assert_int_equal(k2->ncomp, 2);
  lam_topology_free(all);
  lam_topology_free(kept);
  lam_topology_free(k2);
  lam_mesh_free(m);
  lam_mesh_free(a);
}

/* ---- dirty meshes ------------------------------------------------------- */

static void expect_loops_refused(const lam_mesh *m, const char *needle) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_topology *t = NULL;
  assert_int_equal(lam_topology_new(ctx, &t, m, NULL), LAM_OK);
  int32_t nl = 7, *off = (int32_t *)1, *lv = (int32_t *)1;
  assert_int_equal(lam_topology_boundary_loops(ctx, t, m, &nl, &off, &lv), LAM_ENONMANIFOLD);
  assert_int_equal(lam_errcode(ctx), LAM_ENONMANIFOLD);
  assert_null(off);
  assert_null(lv);
  assert_int_equal(nl, 0);
  if (!strstr(lam_errmsg(ctx), needle))
    fail_msg("message \"%s\" lacks \"%s\"", lam_errmsg(ctx), needle);
  lam_topology_free(t);
  lam_ctx_free(ctx);
}

static void test_nm_edge(void **state) {
  (void)state;
  lam_mesh *m = fx_nm_edge();
  lam_topology *t = topo(m, NULL);
  assert_int_equal(t->ne, 7);
  assert_int_equal(t->E[0], 0);
  assert_int_equal(t->E[1], 1);
  assert_int_equal(t->edge_faces[0], 3);
  lam_topology_free(t);
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.nonmanifold_edges, 1);
  assert_int_equal(r.first_nm_edge[0][0], 0);
  assert_int_equal(r.first_nm_edge[0][1], 1);
  assert_int_equal(r.first_nm_edge[1][0], -1);
  /* the edge's endpoints are reported through the edge */
  assert_int_equal(r.nonmanifold_vertices, 0);
  assert_int_equal(r.boundary_loops, -1);
  assert_int_equal(r.genus, -1);
  assert_int_equal(r.boundary_edges, 6);
  assert_int_equal(r.components, 1);
  expect_loops_refused(m, "1 edge with more than two faces (first: 0-1)");
  lam_mesh_free(m);
}

static void test_nm_vertex(void **state) {
  (void)state;
  lam_mesh *m = fx_nm_vertex();
  lam_topology *t = topo(m, NULL);
  assert_int_equal(t->ncomp, 1); /* joined through the shared vertex */
  lam_topology_free(t);
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.nonmanifold_vertices, 1);
  assert_int_equal(r.first_nm_vertex[0], 0);
  assert_int_equal(r.first_nm_vertex[1], -1);
  assert_int_equal(r.nonmanifold_edges, 0);
  assert_int_equal(r.boundary_loops, -1);
  assert_int_equal(r.genus, -1);
  assert_int_equal(r.euler, 5 - 6 + 2);
  expect_loops_refused(m, "1 non-manifold vertex (first: 0)");
  lam_mesh_free(m);

  /* an interior pinch: two tetrahedra sharing vertex 0 (closed fans) */
  lam_mesh *a = fx_two_comp();
  int32_t F[24];
  memcpy(F, a->F, sizeof F);
  for (int i = 12; i < 24; i++) if (F[i] == 4) F[i] = 0;
  lam_mesh *p = fx_from_arrays(8, a->V, 8, F);
  check(p, &r);
  assert_int_equal(r.nonmanifold_vertices, 1);
  assert_int_equal(r.first_nm_vertex[0], 0);
  assert_int_equal(r.isolated_vertices, 1);
  assert_int_equal(r.genus, -1);
  expect_loops_refused(p, "non-manifold vertex");
  lam_mesh_free(p);
  lam_mesh_free(a);
}

/* Both classes in one message; more than LAM_CHECK_FIRST locations. */
static void test_nm_message(void **state) {
  (void)state;
  /* seven copies of the nm_edge fan sharing nothing, plus two bow-ties */
  lam_mesh *e = fx_nm_edge(), *b = fx_nm_vertex(), *acc = NULL, *tmp;
  assert_int_equal(lam_mesh_copy(NULL, &acc, e), LAM_OK);
  for (int i = 0; i < 6; i++) {
    assert_int_equal(lam_mesh_concat(NULL, &tmp, acc, e), LAM_OK);
    lam_mesh_free(acc);
    acc = tmp;
  }
  for (int i = 0; i < 2; i++) {
    assert_int_equal(lam_mesh_concat(NULL, &tmp, acc, b), LAM_OK);
    lam_mesh_free(acc);
    acc = tmp;
  }
  lam_mesh_report r;
  check(acc, &r);
  assert_int_equal(r.nonmanifold_edges, 7);
  assert_int_equal(r.nonmanifold_vertices, 2);
  for (int i = 0; i < LAM_CHECK_FIRST; i++) {
    assert_int_equal(r.first_nm_edge[i][0], 5 * i);
    assert_int_equal(r.first_nm_edge[i][1], 5 * i + 1);
  }
  assert_int_equal(r.first_nm_vertex[0], 35);
  assert_int_equal(r.first_nm_vertex[1], 40);
  expect_loops_refused(acc, "7 edges with more than two faces (first: 0-1, 5-6, 10-11, "
                            "15-16, 20-21, ...) and 2 non-manifold vertices (first: 35, 40)");
  lam_mesh_free(acc);
  lam_mesh_free(e);
  lam_mesh_free(b);
}

static void test_slivers(void **state) {
  (void)state;
  lam_mesh *m = fx_slivers();
  lam_topology *t = topo(m, NULL); /* face 7 repeats vertex 4: no edges */
  assert_int_equal(t->ne, 14);
  lam_topology_free(t);
  lam_mesh_report r;
  check(m, &r);
  /* 0 and 3 have 2A = 1e-9 against longest edges ~1 and ~1.4; 7 repeats 4 */
  assert_int_equal(r.degenerate_faces, 3);
  assert_int_equal(r.first_degenerate[0], 0);
  assert_int_equal(r.first_degenerate[1], 3);
  assert_int_equal(r.first_degenerate[2], 7);
  assert_int_equal(r.first_degenerate[3], -1);
  assert_int_equal(r.nonmanifold_edges, 0);
  assert_int_equal(r.nonmanifold_vertices, 0);
  assert_int_equal(r.ne, 14);
  assert_int_equal(r.euler, 8 - 14 + 7);
  assert_int_equal(r.boundary_loops, 1);
  assert_int_equal(r.genus, 0);
  assert_int_equal(r.duplicate_faces, 0);
  lam_mesh_free(m);

  /* degeneracy is relative to the triangle's size: a thin but clean
   * triangle (2A = 1e-6 l^2) is not degenerate, a scaled copy of a flat
   * one (2A = 1e-9 l^2) is, at any scale */
  const double V[] = {0, 0, 0, 1e6, 0, 0, 5e5, 1, 0, 0, 0, 0, 1e-6, 0, 0, 5e-7, 1e-15, 0,
                      0, 0, 0, 1e-3, 0, 0, 1, 1e-9, 0};
  /* the third: 2A = 1e-12, flat against its longest edge (~1), not against
   * its first (1e-3) */
  const int32_t F[] = {0, 1, 2, 3, 4, 5, 6, 7, 8};
  lam_mesh *s = fx_from_arrays(9, V, 3, F);
  check(s, &r);
  assert_int_equal(r.degenerate_faces, 2);
  assert_int_equal(r.first_degenerate[0], 1);
  assert_int_equal(r.first_degenerate[1], 2);
  lam_mesh_free(s);
}

static void test_duplicates(void **state) {
  (void)state;
  lam_mesh *a = NULL;
  assert_int_equal(lam_mesh_sphere(NULL, &a, 1, 1.0), LAM_OK);
  const int32_t nf = a->nf;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_new(NULL, &m, a->nv, nf + 4), LAM_OK);
  memcpy(m->V, a->V, sizeof(double) * 3 * (size_t)a->nv);
  memcpy(m->F, a->F, sizeof(int32_t) * 3 * (size_t)nf);
  const int32_t *f5 = a->F + 15, *f9 = a->F + 27;
  int32_t extra[12] = {f5[1], f5[2], f5[0],  /* face 5 rotated */
                       f9[0], f9[1], f9[2],  /* face 9 */
                       f5[2], f5[1], f5[0],  /* face 5 reversed */
                       0, 0, 1};             /* repeated index, unique */
  memcpy(m->F + 3 * (size_t)nf, extra, sizeof extra);
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.duplicate_faces, 3);
  assert_int_equal(r.first_duplicate[0], nf);
  assert_int_equal(r.first_duplicate[1], nf + 1);
  assert_int_equal(r.first_duplicate[2], nf + 2);
  assert_int_equal(r.first_duplicate[3], -1);
  assert_int_equal(r.nonmanifold_edges, 6); /* the doubled faces' edges */
  assert_int_equal(r.degenerate_faces, 1);
  assert_int_equal(r.first_degenerate[0], nf + 3);
  /* a second repeated-index face with the same vertex set is a duplicate */
  int32_t rep2[3] = {1, 0, 1};
  memcpy(m->F + 3 * (size_t)(nf + 1), rep2, sizeof rep2);
  check(m, &r);
  assert_int_equal(r.duplicate_faces, 3);
  assert_int_equal(r.first_duplicate[0], nf);
  assert_int_equal(r.first_duplicate[1], nf + 2);
  assert_int_equal(r.first_duplicate[2], nf + 3);
  lam_mesh_free(m);
  lam_mesh_free(a);
}

static void test_isolated(void **state) {
  (void)state;
  lam_mesh *a = NULL;
  assert_int_equal(lam_mesh_sphere(NULL, &a, 1, 1.0), LAM_OK);
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_new(NULL, &m, a->nv + 2, a->nf), LAM_OK);
  /* two unused vertices, one before all others (shifting every index) */
  m->V[0] = 5; m->V[1] = 5; m->V[2] = 5;
  memcpy(m->V + 3, a->V, sizeof(double) * 3 * (size_t)a->nv);
  m->V[3 * (size_t)(a->nv + 1)] = -5;
  m->V[3 * (size_t)(a->nv + 1) + 1] = m->V[3 * (size_t)(a->nv + 1) + 2] = 0;
  for (int32_t i = 0; i < 3 * a->nf; i++) m->F[i] = a->F[i] + 1;
  lam_topology *t = topo(m, NULL);
  assert_int_equal(t->comp[0], -1);
  assert_int_equal(t->comp[a->nv + 1], -1);
  assert_int_equal(t->comp[1], 0);
  assert_int_equal(t->ncomp, 1);
  lam_topology_free(t);
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.isolated_vertices, 2);
  assert_int_equal(r.euler, 2); /* over the vertices on faces */
  assert_int_equal(r.genus, 0);
  assert_int_equal(r.components, 1);
  assert_true(r.bbox_hi[0] == 5 && r.bbox_lo[0] == -5); /* bbox: all vertices */
  lam_mesh_free(m);
  lam_mesh_free(a);
}

static void test_inconsistent(void **state) {
  (void)state;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_sphere(NULL, &m, 2, 1.0), LAM_OK);
  int32_t x = m->F[3 * 17 + 1];
  m->F[3 * 17 + 1] = m->F[3 * 17 + 2];
  m->F[3 * 17 + 2] = x;
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.inconsistent_edges, 3);
  assert_int_equal(r.nonmanifold_edges, 0);
  assert_int_equal(r.euler, 2);
  assert_int_equal(r.genus, 0); /* orientable, only badly oriented */
  lam_mesh_free(m);
}

/* A Moebius strip: a manifold with one boundary loop, not orientable. */
static void test_moebius(void **state) {
  (void)state;
  const int k = 12;
  double V[2 * 12 * 3];
  int32_t F[2 * 12 * 3];
  for (int i = 0; i < k; i++) {
    double u = 6.283185307179586 * i / k;
    for (int s = 0; s < 2; s++) {
      double w = s ? 0.3 : -0.3;
      double *p = V + 3 * (2 * i + s);
      p[0] = (1 + w * cos(u / 2)) * cos(u);
      p[1] = (1 + w * cos(u / 2)) * sin(u);
      p[2] = w * sin(u / 2);
    }
  }
  for (int i = 0; i < k; i++) {
    int32_t a = 2 * i, b = 2 * i + 1, c, d;
    if (i + 1 < k) { c = 2 * (i + 1); d = 2 * (i + 1) + 1; }
    else { c = 1; d = 0; } /* the half twist */
    int32_t q[6] = {a, c, b, b, c, d};
    memcpy(F + 6 * i, q, sizeof q);
  }
  lam_mesh *m = fx_from_arrays(2 * k, V, 2 * k, F);
  lam_topology *t = topo(m, NULL);
  int32_t *off, *lv;
  /* one loop; no direction can agree with every face of a Moebius strip */
  assert_int_equal(loops_o(m, t, &off, &lv, 0), 1);
  assert_int_equal(off[1], 2 * k);
  free(off);
  free(lv);
  lam_topology_free(t);
  lam_mesh_report r;
  check(m, &r);
  assert_true(r.inconsistent_edges >= 1);
  assert_int_equal(r.boundary_loops, 1);
  assert_int_equal(r.euler, 0);
  assert_int_equal(r.nonmanifold_edges + r.nonmanifold_vertices, 0);
  assert_int_equal(r.genus, -1);
  lam_mesh_free(m);
}

/* A Klein bottle: closed, 2 - chi - loops = 2 is even, yet it has no genus
 * (only the orientability test can tell it from a torus). */
static void test_klein(void **state) {
  (void)state;
  const int nu = 8, nv = 6;
  lam_mesh *tor = NULL;
  assert_int_equal(lam_mesh_torus(NULL, &tor, nu, nv, 2.0, 0.7), LAM_OK);
  /* the torus's faces, glued back across i = nu with j -> -j */
  for (int i = 0; i < nu; i++)
    for (int j = 0; j < nv; j++) {
      int i1 = (i + 1) % nu, ja = j, jb = (j + 1) % nv;
      if (i + 1 == nu) {
        ja = (nv - j) % nv;
        jb = (nv - j - 1 + nv) % nv;
      }
      int32_t a = i * nv + j, b = i1 * nv + ja, c = i1 * nv + jb, d = i * nv + (j + 1) % nv;
      int32_t q[6] = {a, b, c, a, c, d};
      memcpy(tor->F + 6 * (i * nv + j), q, sizeof q);
    }
  lam_topology *t = topo(tor, NULL);
  assert_int_equal(2 * t->ne, 3 * tor->nf);
  lam_topology_free(t);
  lam_mesh_report r;
  check(tor, &r);
  assert_int_equal(r.nonmanifold_edges + r.nonmanifold_vertices + r.degenerate_faces, 0);
  assert_int_equal(r.boundary_loops, 0);
  assert_int_equal(r.euler, 0);
  assert_true(r.inconsistent_edges > 0);
  assert_int_equal(r.genus, -1);
  lam_mesh_free(tor);
}

static void test_bad_index(void **state) {
  (void)state;
  lam_mesh *m = fx_two_comp();
  m->F[3 * 5 + 2] = 8;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_topology *t = (lam_topology *)1;
  assert_int_equal(lam_topology_new(ctx, &t, m, NULL), LAM_EINDEX);
  assert_null(t);
  assert_non_null(strstr(lam_errmsg(ctx), "face 5 uses vertex 8"));
  m->F[0] = -1;
  assert_int_equal(lam_topology_new(ctx, &t, m, NULL), LAM_EINDEX);
  assert_non_null(strstr(lam_errmsg(ctx), "face 0 uses vertex -1"));
  /* the check reports instead of failing: both faces are unusable */
  lam_mesh_report r;
  assert_int_equal(lam_mesh_check(ctx, m, &r), LAM_OK);
  assert_int_equal(r.degenerate_faces, 2);
  assert_int_equal(r.first_degenerate[0], 0);
  assert_int_equal(r.first_degenerate[1], 5);
  assert_int_equal(r.ne, 12); /* two open tetrahedra keep all their edges */
  assert_int_equal(r.boundary_loops, 2);
  assert_int_equal(r.genus, 0);
  lam_ctx_free(ctx);
  lam_mesh_free(m);
}

static void test_empty(void **state) {
  (void)state;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_new(NULL, &m, 3, 0), LAM_OK);
  memset(m->V, 0, sizeof(double) * 9);
  lam_topology *t = topo(m, NULL);
  assert_int_equal(t->ne, 0);
  assert_int_equal(t->ncomp, 0);
  int32_t *off, *lv;
  assert_int_equal(loops(m, t, &off, &lv), 0);
  free(off);
  free(lv);
  lam_topology_free(t);
  lam_mesh_report r;
  check(m, &r);
  assert_int_equal(r.isolated_vertices, 3);
  assert_int_equal(r.euler, 0);
  assert_int_equal(r.components, 0);
  assert_true(r.mean_edge == 0);
  lam_mesh_free(m);
}

/* ---- printing -------------------------------------------------------------- */

static void test_print(void **state) {
  (void)state;
  lam_mesh *m = fx_nm_edge();
  lam_mesh_report r;
  check(m, &r);
  char *buf = NULL;
  size_t len = 0;
  FILE *f = open_memstream(&buf, &len);
  lam_mesh_report_print(&r, f);
  fclose(f);
  assert_non_null(strstr(buf, "non-manifold edges:"));
  assert_non_null(strstr(buf, " 1 (first: 0-1)\n"));
  assert_non_null(strstr(buf, "boundary loops:"));
  assert_non_null(strstr(buf, "n/a (not a manifold)"));
  /* aligned: every value starts in the same column */
  int col = -1, lines = 0;
  for (char *line = buf; *line; lines++) {
    char *nl = strchr(line, '\n');
    assert_non_null(nl);
    char *colon = strchr(line, ':');
    assert_true(colon && colon < nl);
    char *v = colon + 1;
    while (*v == ' ') v++;
    if (col < 0) col = (int)(v - line);
    assert_int_equal((int)(v - line), col);
    line = nl + 1;
  }
  assert_true(lines >= 17);
  free(buf);
  lam_mesh_free(m);
}

/* ---- threads and scale ------------------------------------------------------ */

static void same_topology(const lam_topology *a, const lam_topology *b, int32_t nv, int32_t nf) {
  assert_int_equal(a->ne, b->ne);
  assert_int_equal(a->ncomp, b->ncomp);
  assert_memory_equal(a->E, b->E, sizeof(int32_t) * 2 * (size_t)a->ne);
  assert_memory_equal(a->edge_faces, b->edge_faces, sizeof(int32_t) * (size_t)a->ne);
  assert_memory_equal(a->FE, b->FE, sizeof(int32_t) * 3 * (size_t)nf);
  assert_memory_equal(a->vt_off, b->vt_off, sizeof(int32_t) * ((size_t)nv + 1));
  assert_memory_equal(a->vt, b->vt, sizeof(int32_t) * 3 * (size_t)nf);
  assert_memory_equal(a->comp, b->comp, sizeof(int32_t) * (size_t)nv);
}

/* Large enough for the threaded paths; results independent of threads. */
static void test_threads_deterministic(void **state) {
  (void)state;
  lam_mesh *s = NULL, *tor = NULL, *m = NULL;
  assert_int_equal(lam_mesh_sphere(NULL, &s, 5, 1.0), LAM_OK);
  assert_int_equal(lam_mesh_torus(NULL, &tor, 120, 80, 3.0, 1.0), LAM_OK);
  assert_int_equal(lam_mesh_concat(NULL, &m, tor, s), LAM_OK);
  m->F[3 * 100 + 1] = m->F[3 * 100]; /* a repeated index: no edges there */
  lam_topology *t[2];
  lam_mesh_report r[2];
  for (int k = 0; k < 2; k++) {
    lam_ctx_opts o;
    lam_ctx_opts_default(&o);
    o.device = LAM_DEVICE_C;
    o.threads = k ? 2 : 1;
    lam_ctx *ctx = NULL;
    assert_int_equal(lam_ctx_new(&ctx, &o), LAM_OK);
    assert_int_equal(lam_ctx_threads(ctx), o.threads);
    assert_int_equal(lam_topology_new(ctx, &t[k], m, NULL), LAM_OK);
    assert_int_equal(lam_mesh_check(ctx, m, &r[k]), LAM_OK);
    lam_ctx_free(ctx);
  }
  check_invariants(m, t[0], NULL);
  same_topology(t[0], t[1], m->nv, m->nf);
  assert_memory_equal(&r[0], &r[1], sizeof r[0]);
  assert_int_equal(r[0].components, 2);
  assert_int_equal(r[0].degenerate_faces, 1);
  assert_int_equal(r[0].boundary_loops, 1); /* the hole left by face 100 */
  assert_int_equal(r[0].genus, 1);
  lam_topology_free(t[0]);
  lam_topology_free(t[1]);
  lam_mesh_free(s);
  lam_mesh_free(tor);
  lam_mesh_free(m);
}

/* ---- real meshes ------------------------------------------------------------ */

static void test_cgal_fandisk(void **state) {
  (void)state;
  lam_mesh *m = fx_cgal("fandisk.off");
  if (!m) skip();
  /* the paper's Fandisk counts (NOTES.md) */
  assert_int_equal(m->nv, 6475);
  assert_int_equal(m->nf, 12946);
  lam_topology *t = topo(m, NULL);
  lam_topology_free(t);
  lam_mesh_report r;
  check(m, &r);
  /* a closed genus-0 part: chi = 2, so E = 3F/2 = 19419 */
  assert_clean_closed(&r);
  assert_int_equal(r.ne, 19419);
  assert_int_equal(r.components, 1);
  assert_int_equal(r.euler, 2);
  assert_int_equal(r.genus, 0);
  lam_mesh_free(m);
}

/* Dirty and higher-genus CGAL meshes (triangle-only files). The figures were
 * cross-checked against an independent reference (hash maps of half-edges,
 * BFS components and fans, written apart from topology.c): it agreed with
 * lam_mesh_check on all 13 counts for every plain OFF mesh of the data set. */
static void test_cgal_dirty(void **state) {
  (void)state;
  static const struct {
    const char *name;
    int32_t nv, nf, ne, comps, bedges, loops, euler, genus, nmv, nmv0, incons;
  } cases[] = {
    /* closed genus 3 */
    {"refined_elephant.off", 44460, 88928, 133392, 1, 0, 0, -4, 3, 0, -1, 0},
    /* the same genus with 106 holes punched in */
    {"elephant-with-holes.off", 2798, 4463, 7371, 1, 1353, 106, -110, 3, 0, -1, 0},
    /* faces flipped at random: orientable, so still genus 0 */
    {"blobby-shuffled.off", 2027, 4050, 6075, 1, 0, 0, 2, 0, 0, -1, 3069},
    /* two pinched boundary vertices: no loops, no genus */
    {"polygon_mesh.off", 16344, 32245, 48612, 1, 489, -1, -23, -1, 2, 4113, 0},
  };
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
    lam_mesh *m = fx_cgal(cases[i].name);
    if (!m) skip();
    lam_mesh_report r;
    check(m, &r);
    assert_int_equal(r.nv, cases[i].nv);
    assert_int_equal(r.nf, cases[i].nf);
    assert_int_equal(r.ne, cases[i].ne);
    assert_int_equal(r.components, cases[i].comps);
    assert_int_equal(r.boundary_edges, cases[i].bedges);
    assert_int_equal(r.boundary_loops, cases[i].loops);
    assert_int_equal(r.euler, cases[i].euler);
    assert_int_equal(r.genus, cases[i].genus);
    assert_int_equal(r.nonmanifold_vertices, cases[i].nmv);
    assert_int_equal(r.first_nm_vertex[0], cases[i].nmv0);
    assert_int_equal(r.inconsistent_edges, cases[i].incons);
    assert_int_equal(r.nonmanifold_edges, 0);
    assert_int_equal(r.degenerate_faces, 0);
    assert_int_equal(r.duplicate_faces, 0);
    assert_int_equal(r.isolated_vertices, 0);
    lam_topology *t = topo(m, NULL); /* the structural invariants at scale */
    lam_topology_free(t);
    lam_mesh_free(m);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(test_sphere),
    cmocka_unit_test(test_torus),
    cmocka_unit_test(test_genus_sum),
    cmocka_unit_test(test_grid_loop),
    cmocka_unit_test(test_annulus),
    cmocka_unit_test(test_high_valence),
    cmocka_unit_test(test_two_comp),
    cmocka_unit_test(test_keep_mask),
    cmocka_unit_test(test_nm_edge),
    cmocka_unit_test(test_nm_vertex),
    cmocka_unit_test(test_nm_message),
    cmocka_unit_test(test_slivers),
    cmocka_unit_test(test_duplicates),
    cmocka_unit_test(test_isolated),
    cmocka_unit_test(test_inconsistent),
    cmocka_unit_test(test_moebius),
    cmocka_unit_test(test_klein),
    cmocka_unit_test(test_bad_index),
    cmocka_unit_test(test_empty),
    cmocka_unit_test(test_print),
    cmocka_unit_test(test_threads_deterministic),
    cmocka_unit_test(test_cgal_fandisk),
    cmocka_unit_test(test_cgal_dirty),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
