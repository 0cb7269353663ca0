/*
 * topology.c — edges, vertex->triangle incidence, connected components,
 * boundary loops and the mesh check.
 *
 * Edges. Every side of a face is a half-edge h = 3f+c keyed by (min, max).
 * Half-edges are bucketed by their min vertex (a counting sort, linear), each
 * bucket is sorted by (max, h) — a bucket holds one vertex's edges to higher
 * vertices, so this stays linear unless valences explode — and each run of
 * equal max becomes one edge. Edge ids thus come out in lexicographic
 * (min, max) order with no global sort. A face with a repeated vertex index
 * has no area and glues nothing: it makes no edges and its three FE entries
 * are -1 (counting its sides would turn the edge it lies on into a phantom
 * non-manifold edge), so edge_faces is the number of faces on an edge.
 *
 * Edges and incidence cover every face; the keep mask only decides which
 * faces join vertices into components (components after dropping degenerate
 * faces, while FE stays defined for all faces).
 *
 * Components: union-find (union by smaller index, path halving) over the
 * kept faces, so a root is its component's lowest vertex and an ascending
 * sweep numbers components in order of their lowest vertex.
 *
 * Fans, orientation, duplicates: decided around each vertex from its own
 * corners (see vertex_local). A vertex is non-manifold when its faces form
 * more than one fan through edges with two faces; endpoints of edges with
 * more than two faces are left to that edge's count, so the two classes do
 * not report one defect twice.
 *
 * The check reports on the faces with valid indices: degenerate ones
 * (repeated index or 2A <= 1e-8 l^2; invalid indices are counted there too)
 * are counted, zero-area ones stay in the surface. Genus is sum over
 * components of (2 - chi - loops)/2, and -1 when that is no genus: not a
 * manifold, or not orientable (a Moebius strip has chi 0 and one loop).
 */
#include "internal.h"

#include <assert.h>
#include <inttypes.h>
#include <math.h>
#include <omp.h>
#include <stdio.h>

/* below this many items, starting threads costs more than it saves */
#define PAR_MIN 32768
/* 2A <= eps * longest_edge^2 is degenerate (the domain's default, lamina.h) */
#define DEGENERATE_EPS 1e-8
/* faces per block of the mean-edge sum: fixed blocks summed in order keep
 * the result independent of the thread count */
#define SUM_BLOCK 16384

static int nthreads(const lam_ctx *ctx) {
  return ctx && ctx->threads > 0 ? ctx->threads : 1;
}

/* ------------------------------------------------------------------------ */
/* Building the topology                                                    */
/* ------------------------------------------------------------------------ */

static int cmp_u64(const void *a, const void *b) {
  uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
  return (x > y) - (x < y);
}

static void sort_u64(uint64_t *k, int32_t n) {
  if (n > 24) {
    qsort(k, (size_t)n, sizeof *k, cmp_u64);
    return;
  }
  for (int32_t i = 1; i < n; i++) {
    uint64_t x = k[i];
    int32_t j = i - 1;
    while (j >= 0 && k[j] > x) { k[j + 1] = k[j]; j--; }
    k[j + 1] = x;
  }
}

static int repeated(const int32_t *F, int32_t f) {
  const int32_t *x = F + 3 * (size_t)f;
  return x[0] == x[1] || x[1] == x[2] || x[0] == x[2];
}

static int32_t uf_find(int32_t *p, int32_t x) {
  while (p[x] != x) {
    p[x] = p[p[x]];
    x = p[x];
  }
  return x;
}

static void uf_unite(int32_t *p, int32_t a, int32_t b) {
  a = uf_find(p, a);
  b = uf_find(p, b);
  if (a < b) p[b] = a;
  else if (b < a) p[a] = b;
}

void lam_topology_free(lam_topology *t) {
  if (!t) return;
  free(t->E);
  free(t->edge_faces);
  free(t->FE);
  free(t->vt_off);
  free(t->vt);
  free(t->comp);
  free(t);
}

int lam_topology_new(lam_ctx *ctx, lam_topology **out, const lam_mesh *m,
                     const uint8_t *keep) {
  *out = NULL;
  const int nt = nthreads(ctx);
  const int32_t nv = m->nv, nf = m->nf;
  const int32_t *F = m->F;
  if (3 * (int64_t)nf > INT32_MAX)
    return LAM_ERROR(ctx, LAM_ENOMEM,
                     "mesh has %" PRId32 " faces: its 3*#F corners exceed 2^31-1", nf);
  const int32_t nh = 3 * nf;

  /* indices first: everything below indexes arrays by them */
  int32_t bad = nh;
#pragma omp parallel for reduction(min : bad) if (nh > PAR_MIN) num_threads(nt)
  for (int32_t h = 0; h < nh; h++)
    if ((F[h] < 0 || F[h] >= nv) && h < bad) bad = h;
  if (bad < nh)
    return LAM_ERROR(ctx, LAM_EINDEX,
                     "face %" PRId32 " uses vertex %" PRId32 ", outside [0,%" PRId32 ")",
                     bad / 3, F[bad], nv);

  int st = LAM_OK;
  int32_t *cur = NULL, *boff = NULL, *parent = NULL, *hv = NULL, *hb = NULL;
  uint64_t *key = NULL;
  uint8_t *on = NULL;
  lam_topology *t = lam__calloc(ctx, 1, sizeof *t, "topology");
  if (!t) return LAM_ENOMEM;
  t->nv = nv;
  t->nf = nf;
  t->FE = lam__alloc(ctx, (size_t)nh, sizeof *t->FE, "face edges");
  t->vt_off = lam__calloc(ctx, (size_t)nv + 1, sizeof *t->vt_off, "incidence offsets");
  t->vt = lam__alloc(ctx, (size_t)nh, sizeof *t->vt, "incidence");
  t->comp = lam__alloc(ctx, (size_t)nv, sizeof *t->comp, "components");
  cur = lam__alloc(ctx, (size_t)nv, sizeof *cur, "bucket cursors");
  boff = lam__calloc(ctx, (size_t)nv + 1, sizeof *boff, "edge buckets");
  if (!t->FE || !t->vt_off || !t->vt || !t->comp || !cur || !boff) {
    st = LAM_ENOMEM;
    goto cleanup;
  }

  /* Two counting sorts in one sweep, both stable in h: vertex -> corners
   * (so faces increase within each vertex) and lower vertex -> half-edges.
   * Each thread counts, then scatters, a contiguous range of faces with
   * cursors starting after the earlier ranges' entries: the result does not
   * depend on the thread count. */
  const int ns = nh > PAR_MIN ? nt : 1;
  size_t hsz;
  if (lam__mul((size_t)ns, (size_t)nv, &hsz)) {
    st = LAM_ERROR(ctx, LAM_ENOMEM, "histograms of %d x %" PRId32 " overflow", ns, nv);
    goto cleanup;
  }
  hv = lam__calloc(ctx, hsz, sizeof *hv, "incidence histograms");
  hb = lam__calloc(ctx, hsz, sizeof *hb, "edge bucket histograms");
  key = lam__alloc(ctx, (size_t)nh, sizeof *key, "half-edge keys");
  if (!hv || !hb || !key) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
#pragma omp parallel num_threads(ns) if (ns > 1)
  {
    const int k = omp_get_thread_num(), n = omp_get_num_threads();
    const int32_t f0 = (int32_t)((int64_t)nf * k / n), f1 = (int32_t)((int64_t)nf * (k + 1) / n);
    int32_t *cv = hv + (size_t)k * nv, *cb = hb + (size_t)k * nv;
    for (int32_t f = f0; f < f1; f++) {
      const int32_t *x = F + 3 * (size_t)f;
      cv[x[0]]++;
      cv[x[1]]++;
      cv[x[2]]++;
      if (repeated(F, f)) continue;
      cb[x[0] < x[1] ? x[0] : x[1]]++;
      cb[x[1] < x[2] ? x[1] : x[2]]++;
      cb[x[2] < x[0] ? x[2] : x[0]]++;
    }
#pragma omp barrier
#pragma omp single
    {
      int32_t sv = 0, sb = 0;
      for (int32_t v = 0; v < nv; v++) {
        t->vt_off[v] = sv;
        boff[v] = sb;
        for (int r = 0; r < n; r++) {
          int32_t a = hv[(size_t)r * nv + v], b = hb[(size_t)r * nv + v];
          hv[(size_t)r * nv + v] = sv;
          hb[(size_t)r * nv + v] = sb;
          sv += a;
          sb += b;
        }
      }
      t->vt_off[nv] = sv;
      boff[nv] = sb;
    }
    for (int32_t f = f0; f < f1; f++) {
      const int32_t *x = F + 3 * (size_t)f;
      const int skip = repeated(F, f);
      for (int c = 0; c < 3; c++) {
        int32_t h = 3 * f + c, a = x[c], b = x[c == 2 ? 0 : c + 1];
        t->vt[cv[a]++] = h;
        if (skip) {
          t->FE[h] = -1;
          continue;
        }
        int32_t lo = a < b ? a : b, hi = a < b ? b : a;
        key[cb[lo]++] = (uint64_t)(uint32_t)hi << 32 | (uint32_t)h;
      }
    }
  }
  free(hv);
  free(hb);
  hv = hb = NULL;

  /* sort each bucket and count its distinct upper vertices (= its edges) */
#pragma omp parallel for schedule(dynamic, 1024) if (nh > PAR_MIN) num_threads(nt)
  for (int32_t v = 0; v < nv; v++) {
    int32_t n = boff[v + 1] - boff[v], u = 0;
    uint64_t *k = key + boff[v];
    sort_u64(k, n);
    for (int32_t i = 0; i < n; i++)
      if (i == 0 || k[i] >> 32 != k[i - 1] >> 32) u++;
    cur[v] = u;
  }
  int32_t ne = 0;
  for (int32_t v = 0; v < nv; v++) {
    int32_t u = cur[v];
    cur[v] = ne; /* first edge id of the bucket */
    ne += u;
  }
  t->ne = ne;
  t->E = lam__alloc(ctx, 2 * (size_t)ne, sizeof *t->E, "edges");
  t->edge_faces = lam__alloc(ctx, (size_t)ne, sizeof *t->edge_faces, "edge face counts");
  if (!t->E || !t->edge_faces) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
#pragma omp parallel for schedule(dynamic, 1024) if (nh > PAR_MIN) num_threads(nt)
  for (int32_t v = 0; v < nv; v++) {
    const uint64_t *k = key + boff[v];
    int32_t n = boff[v + 1] - boff[v], e = cur[v] - 1;
    for (int32_t i = 0; i < n; i++) {
      int32_t hi = (int32_t)(k[i] >> 32), h = (int32_t)(k[i] & 0xffffffffu);
      if (i == 0 || k[i] >> 32 != k[i - 1] >> 32) {
        e++;
        t->E[2 * (size_t)e] = v;
        t->E[2 * (size_t)e + 1] = hi;
        t->edge_faces[e] = 0;
      }
      t->edge_faces[e]++;
      t->FE[h] = e;
    }
  }
  free(key);
  key = NULL;

  /* components over the kept faces */
  parent = lam__alloc(ctx, (size_t)nv, sizeof *parent, "union-find");
  on = lam__calloc(ctx, (size_t)nv, 1, "vertex marks");
  if (!parent || !on) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t v = 0; v < nv; v++) parent[v] = v;
  for (int32_t f = 0; f < nf; f++) {
    if (keep && !keep[f]) continue;
    const int32_t *x = F + 3 * (size_t)f;
    on[x[0]] = on[x[1]] = on[x[2]] = 1;
    uf_unite(parent, x[0], x[1]);
    uf_unite(parent, x[0], x[2]);
  }
  /* parents point to lower vertices, so an ascending sweep sees each root
   * (the component's lowest vertex) before the rest of its component */
  int32_t nc = 0;
  for (int32_t v = 0; v < nv; v++) {
    if (!on[v]) {
      t->comp[v] = -1;
      continue;
    }
    int32_t r = uf_find(parent, v);
    t->comp[v] = r == v ? nc++ : t->comp[r];
  }
  t->ncomp = nc;

  *out = t;
  t = NULL;
cleanup:
  free(cur);
  free(boff);
  free(hv);
  free(hb);
  free(key);
  free(parent);
  free(on);
  lam_topology_free(t);
  return st;
}

/* ------------------------------------------------------------------------ */
/* Edge -> half-edge lists and manifoldness                                 */
/* ------------------------------------------------------------------------ */

/* The half-edges of edge e are h[off[e]] .. h[off[e+1]-1], increasing. */
typedef struct {
  int32_t *off; /* #E+1 */
  int32_t *h;
} edge_halves;

static void edge_halves_free(edge_halves *eh) {
  free(eh->off);
  free(eh->h);
  eh->off = eh->h = NULL;
}

static int edge_halves_new(lam_ctx *ctx, const lam_topology *t, edge_halves *eh) {
  int32_t *cur = NULL;
  eh->off = lam__alloc(ctx, (size_t)t->ne + 1, sizeof *eh->off, "edge half-edge offsets");
  cur = lam__alloc(ctx, (size_t)t->ne, sizeof *cur, "edge cursors");
  if (!eh->off || !cur) goto fail;
  eh->off[0] = 0;
  for (int32_t e = 0; e < t->ne; e++) {
    cur[e] = eh->off[e];
    eh->off[e + 1] = eh->off[e] + t->edge_faces[e];
  }
  eh->h = lam__alloc(ctx, (size_t)eh->off[t->ne], sizeof *eh->h, "edge half-edges");
  if (!eh->h) goto fail;
  for (int32_t h = 0; h < 3 * t->nf; h++)
    if (t->FE[h] >= 0) eh->h[cur[t->FE[h]]++] = h;
  free(cur);
  return LAM_OK;
fail:
  free(cur);
  edge_halves_free(eh);
  return LAM_ENOMEM;
}

typedef struct {
  int32_t nm_edges, nm_vertices;
  int32_t first_edge[LAM_CHECK_FIRST][2];
  int32_t first_vertex[LAM_CHECK_FIRST];
} nm_info;

typedef struct {
  uint64_t ab; /* the other two vertices a < b of a face whose lowest is v */
  int32_t f;
} tri_key;

static int cmp_tri_key(const void *pa, const void *pb) {
  const tri_key *a = pa, *b = pb;
  if (a->ab != b->ab) return a->ab < b->ab ? -1 : 1;
  return (a->f > b->f) - (a->f < b->f);
}

static void sort_tri_keys(tri_key *k, int32_t n) {
  if (n > 24) {
    qsort(k, (size_t)n, sizeof *k, cmp_tri_key);
    return;
  }
  for (int32_t i = 1; i < n; i++) {
    tri_key x = k[i];
    int32_t j = i - 1;
    while (j >= 0 && cmp_tri_key(k + j, &x) > 0) { k[j + 1] = k[j]; j--; }
    k[j + 1] = x;
  }
}

/* What can be decided around one vertex v from its own corners alone (no
 * edge lookups: on large meshes those random accesses cost more than
 * everything else together). A neighbour w that occurs twice among v's
 * corners is an edge with two faces: it joins those corners into one fan
 * and, if both faces run the same way along it, is inconsistent; more than
 * twice is an edge with more than two faces. Corners of faces with a
 * repeated index take no part. */
typedef struct {
  uint64_t *nb;  /* 2*maxdeg: w << 32 | corner << 1 | (1 if the face runs v -> w) */
  int32_t *par;  /* maxdeg: union-find over the corners, -1 for skipped ones */
  tri_key *tri;  /* maxdeg */
} vertex_scratch;

static void vertex_local(const int32_t *F, int32_t v, const int32_t *vc, int32_t d,
                         const vertex_scratch *s, uint8_t *bad, int32_t *incons,
                         uint8_t *dup, const int32_t *pmap) {
  int32_t n = 0, nt = 0, fans = 0, on_nm_edge = 0;
  for (int32_t i = 0; i < d; i++) {
    int32_t f = vc[i] / 3, c = vc[i] % 3;
    const int32_t *x = F + 3 * (size_t)f;
    if (repeated(F, f)) {
      s->par[i] = -1;
      continue;
    }
    s->par[i] = i;
    int32_t nx = x[(c + 1) % 3], pv = x[(c + 2) % 3];
    s->nb[n++] = (uint64_t)(uint32_t)nx << 32 | (uint32_t)i << 1 | 1u;
    s->nb[n++] = (uint64_t)(uint32_t)pv << 32 | (uint32_t)i << 1;
    if (dup && v < nx && v < pv) {
      uint32_t a = (uint32_t)(nx < pv ? nx : pv), b = (uint32_t)(nx < pv ? pv : nx);
      s->tri[nt].ab = (uint64_t)a << 32 | b;
      s->tri[nt++].f = f;
    }
  }
  sort_u64(s->nb, n);
  for (int32_t i0 = 0, i1; i0 < n; i0 = i1) {
    const uint64_t w = s->nb[i0] >> 32;
    for (i1 = i0 + 1; i1 < n && s->nb[i1] >> 32 == w; i1++) continue;
    if (i1 - i0 == 2) {
      uint32_t p = (uint32_t)s->nb[i0], q = (uint32_t)s->nb[i0 + 1];
      uf_unite(s->par, (int32_t)(p >> 1), (int32_t)(q >> 1));
      if ((int64_t)w > v && (p & 1u) == (q & 1u)) (*incons)++;
    } else if (i1 - i0 > 2) {
      on_nm_edge = 1;
    }
  }
  for (int32_t i = 0; i < d && !on_nm_edge; i++)
    fans += s->par[i] >= 0 && uf_find(s->par, i) == i;
  bad[v] = !on_nm_edge && fans > 1;
  if (!dup) return;
  sort_tri_keys(s->tri, nt);
  for (int32_t i = 1; i < nt; i++)
    if (s->tri[i].ab == s->tri[i - 1].ab) dup[pmap ? pmap[s->tri[i].f] : s->tri[i].f] = 1;
}

/* Non-manifold edges (more than two faces) and vertices (more than one fan,
 * not on such an edge) with the lowest few of each; *incons (nullable) the
 * manifold edges used twice in one direction; dup (nullable, indexed through
 * pmap when given) marks faces with three distinct indices whose vertex set
 * equals an earlier face's. */
static int local_analyse(lam_ctx *ctx, const lam_topology *t, const lam_mesh *m,
                         nm_info *nm, int32_t *incons, uint8_t *dup, const int32_t *pmap) {
  int st = LAM_OK;
  const int32_t nv = t->nv, nh = t->vt_off[nv];
  memset(nm, 0, sizeof *nm);
  for (int32_t e = 0; e < t->ne; e++)
    if (t->edge_faces[e] > 2) {
      if (nm->nm_edges < LAM_CHECK_FIRST) {
        nm->first_edge[nm->nm_edges][0] = t->E[2 * (size_t)e];
        nm->first_edge[nm->nm_edges][1] = t->E[2 * (size_t)e + 1];
      }
      nm->nm_edges++;
    }
  int32_t maxdeg = 1;
  for (int32_t v = 0; v < nv; v++)
    if (t->vt_off[v + 1] - t->vt_off[v] > maxdeg) maxdeg = t->vt_off[v + 1] - t->vt_off[v];
  /* per-thread scratch is sized by the largest valence: keep its total
   * within the size of the incidence itself */
  int nt = nthreads(ctx);
  if (nh <= PAR_MIN || (int64_t)nt * maxdeg > nh) nt = 1;
  size_t per = (size_t)maxdeg, all;
  if (lam__mul(per, (size_t)nt, &all))
    return LAM_ERROR(ctx, LAM_ENOMEM, "vertex scratch of %d x %zu overflows", nt, per);
  uint64_t *nb = lam__alloc(ctx, 2 * all, sizeof *nb, "vertex neighbours");
  int32_t *par = lam__alloc(ctx, all, sizeof *par, "fan union-find");
  tri_key *tri = lam__alloc(ctx, all, sizeof *tri, "face keys");
  uint8_t *bad = lam__alloc(ctx, (size_t)nv, 1, "non-manifold vertex marks");
  if (!nb || !par || !tri || !bad) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  int32_t inc = 0;
#pragma omp parallel num_threads(nt) if (nt > 1) reduction(+ : inc)
  {
    const size_t k = (size_t)omp_get_thread_num();
    const vertex_scratch s = {nb + 2 * k * per, par + k * per, tri + k * per};
#pragma omp for schedule(dynamic, 1024)
    for (int32_t v = 0; v < nv; v++)
      vertex_local(m->F, v, t->vt + t->vt_off[v], t->vt_off[v + 1] - t->vt_off[v], &s, bad,
                   &inc, dup, pmap);
  }
  if (incons) *incons = inc;
  for (int32_t v = 0; v < nv; v++)
    if (bad[v]) {
      if (nm->nm_vertices < LAM_CHECK_FIRST) nm->first_vertex[nm->nm_vertices] = v;
      nm->nm_vertices++;
    }
cleanup:
  free(nb);
  free(par);
  free(tri);
  free(bad);
  return st;
}

/* "12-57, 4-9, ..." into buf (n listed out of total). */
static void list_pairs(char *buf, size_t sz, int32_t (*p)[2], int32_t total) {
  size_t k = 0;
  buf[0] = 0;
  int32_t n = total < LAM_CHECK_FIRST ? total : LAM_CHECK_FIRST;
  for (int32_t i = 0; i < n && k < sz; i++)
    k += (size_t)snprintf(buf + k, sz - k, "%s%" PRId32 "-%" PRId32, i ? ", " : "",
                          p[i][0], p[i][1]);
  if (total > n && k < sz) snprintf(buf + k, sz - k, ", ...");
}

static void list_ids(char *buf, size_t sz, const int32_t *p, int32_t total) {
  size_t k = 0;
  buf[0] = 0;
  int32_t n = total < LAM_CHECK_FIRST ? total : LAM_CHECK_FIRST;
  for (int32_t i = 0; i < n && k < sz; i++)
    k += (size_t)snprintf(buf + k, sz - k, "%s%" PRId32, i ? ", " : "", p[i]);
  if (total > n && k < sz) snprintf(buf + k, sz - k, ", ...");
}

static int nm_error(lam_ctx *ctx, nm_info *nm) {
  char le[160], lv[160], pe[220] = "", pv[220] = "";
  list_pairs(le, sizeof le, nm->first_edge, nm->nm_edges);
  list_ids(lv, sizeof lv, nm->first_vertex, nm->nm_vertices);
  if (nm->nm_edges)
    snprintf(pe, sizeof pe, "%" PRId32 " edge%s with more than two faces (first: %s)",
             nm->nm_edges, nm->nm_edges == 1 ? "" : "s", le);
  if (nm->nm_vertices)
    snprintf(pv, sizeof pv, "%" PRId32 " non-manifold %s (first: %s)",
             nm->nm_vertices, nm->nm_vertices == 1 ? "vertex" : "vertices", lv);
  return LAM_ERROR(ctx, LAM_ENONMANIFOLD, "mesh is not a 2-manifold: %s%s%s", pe,
                   *pe && *pv ? " and " : "", pv);
}

/* ------------------------------------------------------------------------ */
/* Boundary loops                                                           */
/* ------------------------------------------------------------------------ */

/* Traces the loops of a mesh already known to be manifold. Each loop starts
 * at its lowest vertex (the lower end of its lowest edge) and runs the way
 * that edge's face traverses it. */
static int trace_loops(lam_ctx *ctx, const lam_topology *t, const lam_mesh *m,
                       int32_t *nloops, int32_t **loop_off, int32_t **loop_v) {
  int st = LAM_OK;
  const int32_t nv = t->nv, *E = t->E;
  int32_t nb = 0, nl = 0, n = 0;
  int32_t *slot = NULL, *off = NULL, *lv = NULL;
  uint8_t *seen = NULL;
  for (int32_t e = 0; e < t->ne; e++) nb += t->edge_faces[e] == 1;
  slot = lam__alloc(ctx, 2 * (size_t)nv, sizeof *slot, "boundary slots");
  seen = lam__calloc(ctx, (size_t)t->ne, 1, "boundary marks");
  off = lam__alloc(ctx, (size_t)nb + 1, sizeof *off, "loop offsets");
  lv = lam__alloc(ctx, (size_t)nb, sizeof *lv, "loop vertices");
  if (!slot || !seen || !off || !lv) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (size_t i = 0; i < 2 * (size_t)nv; i++) slot[i] = -1;
  for (int32_t e = 0; e < t->ne; e++) {
    if (t->edge_faces[e] != 1) continue;
    for (int s = 0; s < 2; s++) {
      int32_t v = E[2 * (size_t)e + s];
      int32_t *sl = slot + 2 * (size_t)v;
      if (sl[0] < 0) sl[0] = e;
      else if (sl[1] < 0) sl[1] = e;
      else {
        st = LAM_ERROR(ctx, LAM_ENONMANIFOLD,
                       "mesh is not a 2-manifold: vertex %" PRId32
                       " is on more than two boundary edges", v);
        goto cleanup;
      }
    }
  }
  off[0] = 0;
  for (int32_t e0 = 0; e0 < t->ne; e0++) {
    if (t->edge_faces[e0] != 1 || seen[e0]) continue;
    const int32_t v0 = E[2 * (size_t)e0], start = n;
    int32_t prev = e0, v = E[2 * (size_t)e0 + 1];
    seen[e0] = 1;
    lv[n++] = v0;
    while (v != v0) {
      const int32_t *sl = slot + 2 * (size_t)v;
      int32_t next = sl[0] == prev ? sl[1] : sl[0];
      if (next < 0 || seen[next] || n >= nb) {
        st = LAM_ERROR(ctx, LAM_ENONMANIFOLD,
                       "mesh is not a 2-manifold: the boundary through vertex %" PRId32
                       " does not close", v);
        goto cleanup;
      }
      lv[n++] = v;
      seen[next] = 1;
      prev = next;
      v = E[2 * (size_t)next] == v ? E[2 * (size_t)next + 1] : E[2 * (size_t)next];
    }
    /* the walk went v0 -> E[e0][1]; turn it round if the edge's one face
     * goes the other way */
    int forward = 0;
    for (int32_t k = t->vt_off[v0]; k < t->vt_off[v0 + 1]; k++) {
      int32_t f = t->vt[k] / 3, c = t->vt[k] % 3;
      const int32_t *x = m->F + 3 * (size_t)f;
      if (repeated(m->F, f)) continue;
      if (x[(c + 1) % 3] == E[2 * (size_t)e0 + 1]) { forward = 1; break; }
      if (x[(c + 2) % 3] == E[2 * (size_t)e0 + 1]) break;
    }
    if (!forward)
      for (int32_t i = start + 1, j = n - 1; i < j; i++, j--) {
        int32_t x = lv[i];
        lv[i] = lv[j];
        lv[j] = x;
      }
    off[++nl] = n;
  }
  *nloops = nl;
  *loop_off = off;
  *loop_v = lv;
  off = lv = NULL;
cleanup:
  free(slot);
  free(seen);
  free(off);
  free(lv);
  return st;
}

int lam_topology_boundary_loops(lam_ctx *ctx, const lam_topology *t,
                                const lam_mesh *m, int32_t *nloops,
                                int32_t **loop_off, int32_t **loop_v) {
  assert(t->nv == m->nv && t->nf == m->nf);
  *nloops = 0;
  *loop_off = *loop_v = NULL;
  nm_info nm;
  int st = local_analyse(ctx, t, m, &nm, NULL, NULL, NULL);
  if (st < 0) return st;
  if (nm.nm_edges || nm.nm_vertices) return nm_error(ctx, &nm);
  return trace_loops(ctx, t, m, nloops, loop_off, loop_v);
}

/* ------------------------------------------------------------------------ */
/* Mesh check                                                               */
/* ------------------------------------------------------------------------ */

enum { FACE_OK = 0, FACE_FLAT = 1, FACE_REPEATED = 2, FACE_BADINDEX = 3 };

static uint8_t face_class(const lam_mesh *m, int32_t f, double *perimeter) {
  const int32_t *x = m->F + 3 * (size_t)f;
  *perimeter = 0;
  for (int c = 0; c < 3; c++)
    if (x[c] < 0 || x[c] >= m->nv) return FACE_BADINDEX;
  const double *p0 = m->V + 3 * (size_t)x[0], *p1 = m->V + 3 * (size_t)x[1],
               *p2 = m->V + 3 * (size_t)x[2];
  double a[3], b[3], d[3];
  for (int k = 0; k < 3; k++) {
    a[k] = p1[k] - p0[k];
    b[k] = p2[k] - p0[k];
    d[k] = p2[k] - p1[k];
  }
  double la = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
  double lb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2];
  double ld = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
  *perimeter = sqrt(la) + sqrt(lb) + sqrt(ld);
  if (x[0] == x[1] || x[1] == x[2] || x[0] == x[2]) return FACE_REPEATED;
  double cx = a[1] * b[2] - a[2] * b[1], cy = a[2] * b[0] - a[0] * b[2],
         cz = a[0] * b[1] - a[1] * b[0];
  double l2 = la > lb ? la : lb;
  if (ld > l2) l2 = ld;
  /* written so that NaN coordinates count as degenerate */
  return sqrt(cx * cx + cy * cy + cz * cz) > DEGENERATE_EPS * l2 ? FACE_OK : FACE_FLAT;
}

static void sort3(const int32_t *x, int32_t s[3]) {
  int32_t a = x[0], b = x[1], c = x[2], u;
  if (a > b) { u = a; a = b; b = u; }
  if (b > c) { u = b; b = c; c = u; }
  if (a > b) { u = a; a = b; b = u; }
  s[0] = a; s[1] = b; s[2] = c;
}

typedef struct {
  int32_t s[3], f;
} sorted_face;

static int cmp_sorted_face(const void *pa, const void *pb) {
  const sorted_face *a = pa, *b = pb;
  for (int k = 0; k < 3; k++)
    if (a->s[k] != b->s[k]) return a->s[k] < b->s[k] ? -1 : 1;
  return (a->f > b->f) - (a->f < b->f);
}

/* Marks dup[f] for faces with a repeated index whose vertex set equals an
 * earlier such face's (the others are found by local_analyse). */
static int mark_repeated_duplicates(lam_ctx *ctx, const lam_mesh *m, const uint8_t *cls,
                                    uint8_t *dup) {
  int32_t nrep = 0;
  for (int32_t f = 0; f < m->nf; f++) nrep += cls[f] == FACE_REPEATED;
  if (!nrep) return LAM_OK;
  sorted_face *sf = lam__alloc(ctx, (size_t)nrep, sizeof *sf, "repeated-index faces");
  if (!sf) return LAM_ENOMEM;
  int32_t k = 0;
  for (int32_t f = 0; f < m->nf; f++)
    if (cls[f] == FACE_REPEATED) {
      int32_t *x = sf[k].s;
      sort3(m->F + 3 * (size_t)f, x);
      /* compare vertex sets: {a,a,b} and {a,b,b} are both {a,b} */
      if (x[0] == x[1]) x[1] = x[2];
      sf[k++].f = f;
    }
  qsort(sf, (size_t)nrep, sizeof *sf, cmp_sorted_face);
  for (int32_t i = 1; i < nrep; i++)
    if (!memcmp(sf[i].s, sf[i - 1].s, sizeof sf[i].s)) dup[sf[i].f] = 1;
  free(sf);
  return LAM_OK;
}

/* 1 if the faces can be oriented consistently (breadth-first over edges with
 * two faces, each neighbour flipped or not to agree). */
static int orientable(lam_ctx *ctx, const lam_topology *t, const lam_mesh *m, int *result) {
  edge_halves eh0 = {0}, *eh = &eh0;
  int8_t *flip = lam__alloc(ctx, (size_t)t->nf, 1, "orientation marks");
  int32_t *queue = lam__alloc(ctx, (size_t)t->nf, sizeof *queue, "orientation queue");
  if (!flip || !queue || edge_halves_new(ctx, t, eh) < 0) {
    free(flip);
    free(queue);
    return LAM_ENOMEM;
  }
  memset(flip, -1, (size_t)t->nf);
  *result = 1;
  for (int32_t f0 = 0; f0 < t->nf && *result; f0++) {
    if (flip[f0] >= 0) continue;
    int32_t qh = 0, qt = 0;
    flip[f0] = 0;
    queue[qt++] = f0;
    while (qh < qt && *result) {
      int32_t f = queue[qh++];
      for (int c = 0; c < 3; c++) {
        int32_t h = 3 * f + c, e = t->FE[h];
        if (e < 0 || t->edge_faces[e] != 2) continue;
        int32_t o = eh->h[eh->off[e]] == h ? eh->h[eh->off[e] + 1] : eh->h[eh->off[e]];
        int32_t g = o / 3;
        /* same direction along the shared edge: exactly one may be flipped */
        int8_t want = (int8_t)(flip[f] ^ (m->F[h] == m->F[o]));
        if (flip[g] < 0) {
          flip[g] = want;
          queue[qt++] = g;
        } else if (flip[g] != want) {
          *result = 0;
          break;
        }
      }
    }
  }
  free(flip);
  free(queue);
  edge_halves_free(eh);
  return LAM_OK;
}

int lam_mesh_check(lam_ctx *ctx, const lam_mesh *m, lam_mesh_report *rep) {
  const int nt = nthreads(ctx);
  const int32_t nv = m->nv, nf = m->nf;
  int st = LAM_OK;
  uint8_t *cls = NULL, *dup = NULL, *used = NULL, *proper = NULL;
  int32_t *pF = NULL, *pmap = NULL, *loop_off = NULL, *loop_v = NULL;
  double *bsum = NULL;
  int64_t *bcnt = NULL, *cstat = NULL;
  lam_topology *t = NULL;

  memset(rep, 0, sizeof *rep);
  rep->nv = nv;
  rep->nf = nf;
  for (int i = 0; i < LAM_CHECK_FIRST; i++) {
    rep->first_nm_edge[i][0] = rep->first_nm_edge[i][1] = -1;
    rep->first_nm_vertex[i] = rep->first_degenerate[i] = rep->first_duplicate[i] = -1;
  }
  rep->bbox_diag = lam_mesh_bbox(m, rep->bbox_lo, rep->bbox_hi);

  /* per-face class and perimeter, summed in fixed blocks */
  const int32_t nblk = (int32_t)(((int64_t)nf + SUM_BLOCK - 1) / SUM_BLOCK);
  cls = lam__alloc(ctx, (size_t)nf, 1, "face classes");
  bsum = lam__alloc(ctx, (size_t)nblk, sizeof *bsum, "edge length sums");
  bcnt = lam__alloc(ctx, (size_t)nblk, sizeof *bcnt, "edge counts");
  if (!cls || !bsum || !bcnt) goto nomem;
#pragma omp parallel for schedule(static) if (nf > PAR_MIN) num_threads(nt)
  for (int32_t b = 0; b < nblk; b++) {
    double s = 0;
    int64_t c = 0;
    int32_t end = b == nblk - 1 ? nf : (b + 1) * SUM_BLOCK;
    for (int32_t f = b * SUM_BLOCK; f < end; f++) {
      double per;
      cls[f] = face_class(m, f, &per);
      s += per;
      c += cls[f] != FACE_BADINDEX;
    }
    bsum[b] = s;
    bcnt[b] = c;
  }
  double lsum = 0;
  int64_t nvalid = 0, nproper = 0;
  for (int32_t b = 0; b < nblk; b++) {
    lsum += bsum[b];
    nvalid += bcnt[b];
  }
  rep->mean_edge = nvalid ? lsum / (3.0 * (double)nvalid) : 0;
  for (int32_t f = 0; f < nf; f++) {
    if (cls[f] == FACE_OK || cls[f] == FACE_FLAT) nproper++;
    if (cls[f] != FACE_OK) {
      if (rep->degenerate_faces < LAM_CHECK_FIRST)
        rep->first_degenerate[rep->degenerate_faces] = f;
      rep->degenerate_faces++;
    }
  }

  /* isolated: on no face with valid indices */
  used = lam__calloc(ctx, (size_t)nv, 1, "vertex use");
  if (!used) goto nomem;
  for (int32_t f = 0; f < nf; f++)
    if (cls[f] != FACE_BADINDEX)
      for (int c = 0; c < 3; c++) used[m->F[3 * (size_t)f + c]] = 1;
  for (int32_t v = 0; v < nv; v++) rep->isolated_vertices += !used[v];

  /* The surface itself: the faces with three distinct valid indices. Faces
   * with a repeated index make no edges (see the banner) and join no
   * component; zero-area faces stay: they are still triangles. Faces with
   * invalid indices are left out of a copy (rare: the readers reject them). */
  lam_mesh pm = *m;
  if (nvalid < nf) {
    pF = lam__alloc(ctx, 3 * (size_t)nvalid, sizeof *pF, "valid faces");
    pmap = lam__alloc(ctx, (size_t)nvalid, sizeof *pmap, "valid face ids");
    if (!pF || !pmap) goto nomem;
    int32_t k = 0;
    for (int32_t f = 0; f < nf; f++)
      if (cls[f] != FACE_BADINDEX) {
        memcpy(pF + 3 * (size_t)k, m->F + 3 * (size_t)f, 3 * sizeof *pF);
        pmap[k++] = f;
      }
    pm.nf = k;
    pm.F = pF;
  }
  if (nproper < nvalid) {
    proper = lam__alloc(ctx, (size_t)pm.nf, 1, "proper faces");
    if (!proper) goto nomem;
    for (int32_t f = 0; f < pm.nf; f++) proper[f] = !repeated(pm.F, f);
  }
  if ((st = lam_topology_new(ctx, &t, &pm, proper)) < 0) goto cleanup;
  rep->ne = t->ne;
  rep->components = t->ncomp;
  for (int32_t e = 0; e < t->ne; e++) rep->boundary_edges += t->edge_faces[e] == 1;
  int64_t vref = 0;
  for (int32_t v = 0; v < nv; v++) vref += t->comp[v] >= 0;
  rep->euler = vref - t->ne + nproper;

  nm_info nm;
  dup = lam__calloc(ctx, (size_t)nf, 1, "duplicate marks");
  if (!dup) goto nomem;
  st = local_analyse(ctx, t, &pm, &nm, &rep->inconsistent_edges, dup, pmap);
  if (st < 0) goto cleanup;
  rep->nonmanifold_edges = nm.nm_edges;
  rep->nonmanifold_vertices = nm.nm_vertices;
  for (int32_t i = 0; i < LAM_CHECK_FIRST; i++) {
    rep->first_nm_edge[i][0] = i < nm.nm_edges ? nm.first_edge[i][0] : -1;
    rep->first_nm_edge[i][1] = i < nm.nm_edges ? nm.first_edge[i][1] : -1;
    rep->first_nm_vertex[i] = i < nm.nm_vertices ? nm.first_vertex[i] : -1;
  }

  if ((st = mark_repeated_duplicates(ctx, m, cls, dup)) < 0) goto cleanup;
  for (int32_t f = 0; f < nf; f++)
    if (dup[f]) {
      if (rep->duplicate_faces < LAM_CHECK_FIRST) rep->first_duplicate[rep->duplicate_faces] = f;
      rep->duplicate_faces++;
    }

  rep->boundary_loops = rep->genus = -1;
  if (nm.nm_edges || nm.nm_vertices) goto cleanup;
  int32_t nloops;
  st = trace_loops(ctx, t, &pm, &nloops, &loop_off, &loop_v);
  if (st == LAM_ENONMANIFOLD) {
    st = LAM_OK; /* reported as not computable, as documented */
    if (ctx) lam_errclear(ctx);
    goto cleanup;
  }
  if (st < 0) goto cleanup;
  rep->boundary_loops = nloops;
  if (rep->inconsistent_edges) {
    int ok;
    if ((st = orientable(ctx, t, &pm, &ok)) < 0) goto cleanup;
    if (!ok) goto cleanup; /* (2 - chi - b)/2 is no genus on a Moebius strip */
  }
  /* genus per component: V, E, F and loops of each */
  const int32_t nc = t->ncomp;
  cstat = lam__calloc(ctx, 4 * (size_t)nc, sizeof *cstat, "component counts");
  if (!cstat && nc) goto nomem;
  for (int32_t v = 0; v < nv; v++)
    if (t->comp[v] >= 0) cstat[4 * (size_t)t->comp[v]]++;
  for (int32_t e = 0; e < t->ne; e++) cstat[4 * (size_t)t->comp[t->E[2 * (size_t)e]] + 1]++;
  for (int32_t f = 0; f < pm.nf; f++)
    if (t->FE[3 * (size_t)f] >= 0) cstat[4 * (size_t)t->comp[pm.F[3 * (size_t)f]] + 2]++;
  for (int32_t l = 0; l < nloops; l++) cstat[4 * (size_t)t->comp[loop_v[loop_off[l]]] + 3]++;
  int64_t genus = 0;
  for (int32_t c = 0; c < nc; c++) {
    const int64_t *s = cstat + 4 * (size_t)c;
    int64_t twice = 2 - (s[0] - s[1] + s[2]) - s[3];
    if (twice < 0 || twice % 2) goto cleanup; /* not a closed-up orientable surface */
    genus += twice / 2;
  }
  rep->genus = genus > INT32_MAX ? -1 : (int32_t)genus;
  goto cleanup;

nomem:
  st = LAM_ENOMEM;
cleanup:
  free(cls);
  free(dup);
  free(used);
  free(proper);
  free(pF);
  free(pmap);
  free(loop_off);
  free(loop_v);
  free(bsum);
  free(bcnt);
  free(cstat);
  lam_topology_free(t);
  return st;
}

/* ------------------------------------------------------------------------ */
/* Printing                                                                 */
/* ------------------------------------------------------------------------ */

#define KEY_WIDTH 23 /* "non-manifold vertices:" plus one space */

static void row(FILE *f, const char *key, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void row(FILE *f, const char *key, const char *fmt, ...) {
  char k[64];
  snprintf(k, sizeof k, "%s:", key);
  fprintf(f, "%-*s", KEY_WIDTH, k);
  va_list ap;
  va_start(ap, fmt);
  vfprintf(f, fmt, ap);
  va_end(ap);
  fputc('\n', f);
}

void lam_mesh_report_print(const lam_mesh_report *r, void *FILE_stream) {
  FILE *f = FILE_stream;
  char buf[200];
  int32_t pairs[LAM_CHECK_FIRST][2];
  const int manifold = r->nonmanifold_edges == 0 && r->nonmanifold_vertices == 0;
  row(f, "vertices", "%" PRId32, r->nv);
  row(f, "faces", "%" PRId32, r->nf);
  row(f, "edges", "%" PRId32, r->ne);
  row(f, "components", "%" PRId32, r->components);
  row(f, "boundary edges", "%" PRId32, r->boundary_edges);
  if (r->boundary_loops >= 0) row(f, "boundary loops", "%" PRId32, r->boundary_loops);
  else row(f, "boundary loops", "n/a (not a manifold)");
  row(f, "euler characteristic", "%" PRId64, r->euler);
  if (r->genus >= 0) row(f, "genus", "%" PRId32, r->genus);
  else row(f, "genus", "n/a (%s)", manifold ? "non-orientable" : "not a manifold");
  memcpy(pairs, r->first_nm_edge, sizeof pairs);
  list_pairs(buf, sizeof buf, pairs, r->nonmanifold_edges);
  row(f, "non-manifold edges", "%" PRId32 "%s%s%s", r->nonmanifold_edges,
      *buf ? " (first: " : "", buf, *buf ? ")" : "");
  list_ids(buf, sizeof buf, r->first_nm_vertex, r->nonmanifold_vertices);
  row(f, "non-manifold vertices", "%" PRId32 "%s%s%s", r->nonmanifold_vertices,
      *buf ? " (first: " : "", buf, *buf ? ")" : "");
  list_ids(buf, sizeof buf, r->first_degenerate, r->degenerate_faces);
  row(f, "degenerate faces", "%" PRId32 "%s%s%s", r->degenerate_faces,
      *buf ? " (first: " : "", buf, *buf ? ")" : "");
  list_ids(buf, sizeof buf, r->first_duplicate, r->duplicate_faces);
  row(f, "duplicate faces", "%" PRId32 "%s%s%s", r->duplicate_faces,
      *buf ? " (first: " : "", buf, *buf ? ")" : "");
  row(f, "isolated vertices", "%" PRId32, r->isolated_vertices);
  row(f, "inconsistent edges", "%" PRId32, r->inconsistent_edges);
  row(f, "bbox", "[%.6g %.6g %.6g] - [%.6g %.6g %.6g]", r->bbox_lo[0], r->bbox_lo[1],
      r->bbox_lo[2], r->bbox_hi[0], r->bbox_hi[1], r->bbox_hi[2]);
  row(f, "bbox diagonal", "%.6g", r->bbox_diag);
  row(f, "mean edge", "%.6g", r->mean_edge);
}
