/*
 * region.c — per-triangle weights of a region on a domain's base (DESIGN
 * §4 "extract", §6 "region selector"): 1 inside, 0 outside, and a smooth
 * band of width `falloff` outside the region where the weight goes from 1
 * to 0 as 1 - smoothstep(dist / falloff), smoothstep(x) = 3x^2 - 2x^3.
 *
 * dist is the distance of the triangle's centroid to the region:
 *  - SPHERE, BOX: Euclidean, |c - center| - radius, or the distance to the
 *    box (0 inside);
 *  - FACES, VERTICES: through the mesh. Multi-source Dijkstra over the
 *    vertex graph (edges of the domain's faces, Euclidean edge lengths),
 *    sources = the corners of the region's triangles; a triangle's distance
 *    is the smallest over its corners of (corner distance + |centroid -
 *    corner|). No geodesic computation: a graph distance overestimates the
 *    geodesic a little (zig-zag), which only widens the band slightly.
 *  - GEODESIC: the same Dijkstra from the seed vertex alone; a triangle is
 *    inside when its distance (as above) is at most the radius, and the
 *    band is measured from there. Dijkstra over edges is an upper bound of
 *    the geodesic distance (a straight path across a regular grid zig-zags:
 *    at most ~8% longer with diagonals), so the region is never larger
 *    than the geodesic disc.
 * VERTICES selects the triangles with all three corners listed.
 */
#include "smooth_priv.h"

#include <math.h>

static double smooth_weight(double dist, double falloff) {
  if (dist <= 0) return 1;
  if (!(falloff > 0) || dist >= falloff) return 0;
  double x = dist / falloff;
  return 1 - x * x * (3 - 2 * x);
}

static void centroid(const lam_mesh *m, int32_t f, double c[3]) {
  const int32_t *t = m->F + 3 * (size_t)f;
  for (int k = 0; k < 3; k++)
    c[k] =
        (m->V[3 * (size_t)t[0] + k] + m->V[3 * (size_t)t[1] + k] + m->V[3 * (size_t)t[2] + k]) / 3;
}

static double dist3(const double a[3], const double b[3]) {
  double x = a[0] - b[0], y = a[1] - b[1], z = a[2] - b[2];
  return sqrt(x * x + y * y + z * z);
}

/* ---- a binary min-heap of (distance, vertex) with lazy deletion ---------- */

typedef struct {
  double d;
  int32_t v;
} heap_item;

static void heap_push(heap_item *h, size_t *n, double d, int32_t v) {
  size_t i = (*n)++;
  while (i > 0) {
    size_t p = (i - 1) / 2;
    if (h[p].d <= d) break;
    h[i] = h[p];
    i = p;
  }
  h[i].d = d;
  h[i].v = v;
}

static heap_item heap_pop(heap_item *h, size_t *n) {
  heap_item top = h[0], x = h[--*n];
  size_t i = 0;
  for (;;) {
    size_t c = 2 * i + 1;
    if (c >= *n) break;
    if (c + 1 < *n && h[c + 1].d < h[c].d) c++;
    if (h[c].d >= x.d) break;
    h[i] = h[c];
    i = c;
  }
  if (*n) h[i] = x;
  return top;
}

/* Graph distances (< limit; INFINITY beyond) from the corners of the
 * triangles with in[f] != 0, or from vertex seed alone when in is NULL. */
static int graph_distances(lam_ctx *ctx, const lam_mesh *m, const lam_topology *t,
                           const uint8_t *in, int32_t seed, double limit, double *dist) {
  int32_t nv = m->nv;
  int32_t *off = NULL, *adj = NULL;
  int st = lam__vertex_adjacency(ctx, t, &off, &adj);
  if (st < 0) return st;
  /* each edge relaxation pushes at most once: 2 #E + #V entries bound it */
  heap_item *h = lam__alloc(ctx, 2 * (size_t)t->ne + (size_t)nv, sizeof *h, "distance heap");
  size_t hn = 0;
  if (!h) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  for (int32_t v = 0; v < nv; v++)
    dist[v] = INFINITY;
  if (!in) {
    dist[seed] = 0;
    heap_push(h, &hn, 0, seed);
  }
  for (int32_t f = 0; in && f < m->nf; f++)
    if (in[f])
      for (int c = 0; c < 3; c++) {
        int32_t v = m->F[3 * (size_t)f + c];
        if (dist[v] > 0) {
          dist[v] = 0;
          heap_push(h, &hn, 0, v);
        }
      }
  while (hn) {
    heap_item it = heap_pop(h, &hn);
    if (it.d > dist[it.v] || it.d >= limit) continue;
    const double *p = m->V + 3 * (size_t)it.v;
    for (int32_t i = off[it.v]; i < off[it.v + 1]; i++) {
      int32_t u = adj[i];
      double du = it.d + dist3(p, m->V + 3 * (size_t)u);
      if (du < dist[u] && du < limit) {
        dist[u] = du;
        heap_push(h, &hn, du, u);
      }
    }
  }
cleanup:
  free(off);
  free(adj);
  free(h);
  return st;
}

static int check_region(lam_ctx *ctx, const lam_mesh *m, const lam_region *r) {
  if (!(r->falloff >= 0) || !isfinite(r->falloff))
    return LAM_ERROR(ctx, LAM_EINVAL, "region falloff %g must be finite and >= 0", r->falloff);
  switch (r->kind) {
  case LAM_REGION_ALL:
    return LAM_OK;
  case LAM_REGION_SPHERE:
    for (int k = 0; k < 3; k++)
      if (!isfinite(r->center[k])) return LAM_ERROR(ctx, LAM_EINVAL, "sphere center is not finite");
    if (!(r->radius >= 0) || !isfinite(r->radius))
      return LAM_ERROR(ctx, LAM_EINVAL, "sphere radius %g must be finite and >= 0", r->radius);
    return LAM_OK;
  case LAM_REGION_BOX:
    for (int k = 0; k < 3; k++) {
      if (!isfinite(r->lo[k]) || !isfinite(r->hi[k]))
        return LAM_ERROR(ctx, LAM_EINVAL, "box corner is not finite");
      if (r->lo[k] > r->hi[k])
        return LAM_ERROR(ctx, LAM_EINVAL, "box has lo %g > hi %g along axis %c", r->lo[k], r->hi[k],
                         "xyz"[k]);
    }
    return LAM_OK;
  case LAM_REGION_FACES:
  case LAM_REGION_VERTICES: {
    int32_t lim = r->kind == LAM_REGION_FACES ? m->nf : m->nv;
    const char *what = r->kind == LAM_REGION_FACES ? "face" : "vertex";
    if (r->nids < 0 || (r->nids > 0 && !r->ids))
      return LAM_ERROR(ctx, LAM_EINVAL, "region has %d ids and %s array", (int)r->nids,
                       r->ids ? "an" : "no");
    for (int32_t i = 0; i < r->nids; i++)
      if (r->ids[i] < 0 || r->ids[i] >= lim)
        return LAM_ERROR(ctx, LAM_EINDEX, /* ids come from files: bad input, as a face's */
                         "%s%sregion id %d (id number %d) is not a %s of the mesh [0, %d)",
                         r->ids_source ? r->ids_source : "", r->ids_source ? ": " : "",
                         (int)r->ids[i], (int)i + 1, what, (int)lim);
    return LAM_OK;
  }
  case LAM_REGION_GEODESIC:
    if (r->seed < 0 || r->seed >= m->nv)
      return LAM_ERROR(ctx, LAM_EINVAL, "geodesic seed %d is not a vertex of the mesh [0, %d)",
                       (int)r->seed, (int)m->nv);
    if (!(r->radius >= 0) || !isfinite(r->radius))
      return LAM_ERROR(ctx, LAM_EINVAL, "geodesic radius %g must be finite and >= 0", r->radius);
    return LAM_OK;
  }
  return LAM_ERROR(ctx, LAM_EINVAL, "unknown region kind %d", (int)r->kind);
}

int lam_region_weights(lam_ctx *ctx, const lam_domain *d, const lam_region *r, double *w) {
  if (!d || !r || !w)
    return LAM_ERROR(ctx, LAM_EINVAL,
                     "region weights need a domain, a region "
                     "and an output array");
  const lam_mesh *m = lam_domain_mesh(d);
  int st = check_region(ctx, m, r);
  if (st) return st;
  int32_t nf = m->nf;

  if (r->kind == LAM_REGION_ALL) {
    for (int32_t f = 0; f < nf; f++)
      w[f] = 1;
    return LAM_OK;
  }
  if (r->kind == LAM_REGION_SPHERE || r->kind == LAM_REGION_BOX) {
    for (int32_t f = 0; f < nf; f++) {
      double c[3], dist;
      centroid(m, f, c);
      if (r->kind == LAM_REGION_SPHERE) {
        dist = dist3(c, r->center) - r->radius;
      } else {
        double q = 0;
        for (int k = 0; k < 3; k++) {
          double e = fmax(fmax(r->lo[k] - c[k], c[k] - r->hi[k]), 0);
          q += e * e;
        }
        dist = sqrt(q);
      }
      w[f] = smooth_weight(dist, r->falloff);
    }
    return LAM_OK;
  }

  if (r->kind == LAM_REGION_GEODESIC) {
    double *gd = lam__alloc(ctx, (size_t)m->nv, sizeof *gd, "geodesic distances");
    if (!gd) return LAM_ENOMEM;
    st = graph_distances(ctx, m, lam_domain_topology(d), NULL, r->seed, INFINITY, gd);
    for (int32_t f = 0; st == LAM_OK && f < nf; f++) {
      double c[3], best = INFINITY;
      centroid(m, f, c);
      for (int k = 0; k < 3; k++) {
        int32_t v = m->F[3 * (size_t)f + k];
        if (isfinite(gd[v])) best = fmin(best, gd[v] + dist3(c, m->V + 3 * (size_t)v));
      }
      w[f] = smooth_weight(best - r->radius, r->falloff);
    }
    free(gd);
    return st;
  }

  /* FACES / VERTICES */
  uint8_t *in = lam__calloc(ctx, (size_t)nf, 1, "region triangles");
  uint8_t *vin = NULL;
  double *dist = NULL;
  if (!in) return LAM_ENOMEM;
  if (r->kind == LAM_REGION_FACES) {
    for (int32_t i = 0; i < r->nids; i++)
      in[r->ids[i]] = 1;
  } else {
    vin = lam__calloc(ctx, (size_t)m->nv, 1, "region vertices");
    if (!vin) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
    for (int32_t i = 0; i < r->nids; i++)
      vin[r->ids[i]] = 1;
    for (int32_t f = 0; f < nf; f++) {
      const int32_t *t = m->F + 3 * (size_t)f;
      in[f] = vin[t[0]] && vin[t[1]] && vin[t[2]];
    }
  }
  if (r->falloff > 0) {
    dist = lam__alloc(ctx, (size_t)m->nv, sizeof *dist, "vertex distances");
    if (!dist) {
      st = LAM_ENOMEM;
      goto cleanup;
    }
    LAM_TRY(st = graph_distances(ctx, m, lam_domain_topology(d), in, -1, r->falloff, dist));
  }
  for (int32_t f = 0; f < nf; f++) {
    if (in[f] || !dist) {
      w[f] = in[f] ? 1 : 0;
      continue;
    }
    double c[3], best = INFINITY;
    centroid(m, f, c);
    for (int k = 0; k < 3; k++) {
      int32_t v = m->F[3 * (size_t)f + k];
      if (isfinite(dist[v])) best = fmin(best, dist[v] + dist3(c, m->V + 3 * (size_t)v));
    }
    w[f] = smooth_weight(best, r->falloff);
  }
cleanup:
  free(in);
  free(vin);
  free(dist);
  return st;
}
