/*
 * stl.c — STL reader (ASCII and binary) and binary writer.
 *
 * Telling the two apart: a binary STL is 80 header bytes, a uint32
 * triangle count n and n records of 50 bytes, so its size is exactly
 * 84 + 50 n — and its header may well begin with "solid", as many
 * exporters write it. So: size = 84 + 50 n means binary; otherwise a file
 * that begins with "solid" and holds only text (no control bytes other
 * than whitespace) is ASCII; anything else is a binary file whose size
 * disagrees with its count.
 *
 * STL stores each triangle's corners by value. Vertices are welded by
 * exact position (bitwise equal coordinates, -0 and +0 alike) through an
 * open-addressing hash table, in first-seen order; the merged corners are
 * counted in info->stl_welded.
 */
#include "io/mesh_io.h"
#include "io/textscan.h"

#include <math.h>

/* ---- welding ------------------------------------------------------------ */

static inline uint64_t stl_bits(double d) {
  uint64_t u;
  d += 0.0; /* -0 -> +0 */
  memcpy(&u, &d, 8);
  return u;
}

/* murmur3's 64-bit finalizer: float-derived doubles have 29 zero low
 * bits, so every input bit must reach the low bits the table uses. */
static inline uint64_t stl_mix(uint64_t h) {
  h ^= h >> 33;
  h *= 0xFF51AFD7ED558CCDull;
  h ^= h >> 33;
  h *= 0xC4CEB9FE1A85EC53ull;
  return h ^ (h >> 33);
}

static inline uint64_t stl_hash(const double *p) {
  return stl_mix(stl_bits(p[0]) ^ stl_mix(stl_bits(p[1]) ^ stl_mix(stl_bits(p[2]))));
}

static inline float stl_f32(const unsigned char *p) {
  uint32_t u;
  memcpy(&u, p, 4);
#if __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
  u = __builtin_bswap32(u);
#endif
  float f;
  memcpy(&f, &u, 4);
  return f;
}

/* Inserts vertex id s of V into an empty-slot table (ids known distinct). */
static void stl_insert(int32_t *slot, size_t mask, const double *V, int32_t s) {
  size_t h = (size_t)stl_hash(V + 3 * (size_t)s) & mask;
  while (slot[h] >= 0) h = (h + 1) & mask;
  slot[h] = s;
}

/* Welds nc corners into *out: V in first-seen order, F[c] the vertex of
 * corner c. The corners are C (nc by 3, finite) or, when bin is given, the
 * float32 corners of binary STL records at bin (checked here). The table starts at about nc/2 slots (a
 * closed triangle mesh has nc/6 vertices) and doubles at half load, so it
 * stays small enough to be cache-friendly. */
static int stl_weld(lam_ctx *ctx, lam_mesh **out, const char *name, const double *C,
                    const unsigned char *bin, size_t nc, lam_read_info *info) {
  int st = LAM_OK;
  size_t cap = 1024;
  while (cap < nc / 2) cap *= 2;
  int32_t *slot = lam__alloc(ctx, cap, sizeof *slot, "weld table");
  double *V = lam__alloc(ctx, 3 * nc, sizeof *V, "vertices");
  lam__tris tr = {0};
  if (!slot || !V) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  if ((st = lam__tris_grow(ctx, &tr, nc / 3, name))) goto cleanup;
  memset(slot, 0xff, cap * sizeof *slot);
  int32_t nv = 0;
  for (size_t c = 0; c < nc; c++) {
    double p[3];
    if (bin) {
      const unsigned char *r = bin + 50 * (c / 3) + 12 + 12 * (c % 3);
      for (int k = 0; k < 3; k++) p[k] = stl_f32(r + 4 * k);
      if (!isfinite(p[0]) || !isfinite(p[1]) || !isfinite(p[2])) {
        st = LAM_ERROR(ctx, LAM_ENONFINITE, "%s: triangle %zu has a non-finite coordinate", name,
                       c / 3);
        goto cleanup;
      }
    } else {
      memcpy(p, C + 3 * c, sizeof p);
    }
    size_t mask = cap - 1, h = (size_t)stl_hash(p) & mask;
    for (;;) {
      int32_t s = slot[h];
      if (s < 0) {
        if ((size_t)nv + 1 > cap / 2) { /* grow and rehash, then insert */
          free(slot);
          cap *= 2;
          slot = lam__alloc(ctx, cap, sizeof *slot, "weld table");
          if (!slot) {
            st = LAM_ENOMEM;
            goto cleanup;
          }
          memset(slot, 0xff, cap * sizeof *slot);
          for (int32_t i = 0; i < nv; i++) stl_insert(slot, cap - 1, V, i);
        }
        s = nv++;
        for (int k = 0; k < 3; k++) V[3 * (size_t)s + k] = p[k] + 0.0; /* -0 -> +0 */
        stl_insert(slot, cap - 1, V, s);
        tr.F[c] = s;
        break;
      }
      const double *q = V + 3 * (size_t)s;
      if (q[0] == p[0] && q[1] == p[1] && q[2] == p[2]) {
        tr.F[c] = s;
        break;
      }
      h = (h + 1) & mask;
    }
  }
  tr.n = nc / 3;
  info->stl_welded = (int64_t)nc - nv;
  free(slot);
  slot = NULL;
  double *Vs = realloc(V, 3 * (size_t)(nv ? nv : 1) * sizeof *V);
  if (Vs) V = Vs;
  return lam__mesh_wrap(ctx, out, name, V, nv, &tr, info);
cleanup:
  free(slot);
  free(V);
  lam__tris_free(&tr);
  return st;
}

/* ---- binary ------------------------------------------------------------- */

static int stl_binary(lam_ctx *ctx, lam_mesh **out, const char *name,
                      const unsigned char *buf, uint64_t n, lam_read_info *info) {
  if (n == 0) return LAM_ERROR(ctx, LAM_EEMPTY, "%s: the binary STL has no triangles", name);
  if (3 * n > (uint64_t)INT32_MAX)
    return LAM_ERROR(ctx, LAM_ECOUNT, "%s: %llu triangles (limit %d)", name,
                     (unsigned long long)n, INT32_MAX / 3);
  return stl_weld(ctx, out, name, NULL, buf + 84, 3 * (size_t)n, info);
}

/* ---- ASCII -------------------------------------------------------------- */

/* Next whitespace-separated token; 0 at the end of the file. */
static size_t stl_tok(lam__text *t) {
  lam__text_ws(t, 0);
  return lam__text_toklen(t);
}

static int stl_expect(lam_ctx *ctx, lam__text *t, const char *name, const char *w) {
  size_t n = stl_tok(t);
  if (n && lam__word_eq(t->p, n, w)) {
    t->p += n;
    return LAM_OK;
  }
  char b[32];
  if (!n)
    return LAM_ERROR(ctx, LAM_ETRUNCATED, "%s:%lld: the file ends where '%s' should be", name,
                     (long long)t->line, w);
  return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: expected '%s', got %s", name, (long long)t->line,
                   w, lam__text_tok(t, b));
}

static int stl_number(lam_ctx *ctx, lam__text *t, const char *name, double *x) {
  size_t n = stl_tok(t);
  char b[32];
  if (!n)
    return LAM_ERROR(ctx, LAM_ETRUNCATED, "%s:%lld: the file ends in a facet", name,
                     (long long)t->line);
  const char *q = lam__parse_double(t->p, t->end, x);
  if (q != t->p + n)
    return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: expected a number, got %s", name,
                     (long long)t->line, lam__text_tok(t, b));
  t->p = q;
  return LAM_OK;
}

/* Corners being collected (nc by 3 doubles, room for cap). */
typedef struct {
  double *C;
  size_t nc, cap;
} stl_corners;

static int stl_push(lam_ctx *ctx, stl_corners *c, const double *p, const char *name,
                    int64_t line) {
  if (c->nc == c->cap) {
    const size_t limit = (size_t)INT32_MAX / 3 * 3;
    size_t cap = c->cap ? 2 * c->cap : 3 * 1024;
    if (c->nc >= limit)
      return LAM_ERROR(ctx, LAM_ECOUNT, "%s:%lld: more than %d triangles", name,
                       (long long)line, INT32_MAX / 3);
    if (cap > limit) cap = limit;
    double *C = lam__alloc(ctx, 3 * cap, sizeof *C, "corners");
    if (!C) return LAM_ENOMEM;
    if (c->nc) memcpy(C, c->C, 3 * c->nc * sizeof *C);
    free(c->C);
    c->C = C;
    c->cap = cap;
  }
  memcpy(c->C + 3 * c->nc++, p, 3 * sizeof *p);
  return LAM_OK;
}

static int stl_ascii(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                     size_t size, lam_read_info *info) {
  lam__text t = {buf, buf + size, 1};
  stl_corners cs = {0};
  int st = LAM_OK;
  char b[32];
  int nsolid = 0;
  for (;;) {
    size_t n = stl_tok(&t);
    if (!n) break;
    if (!lam__word_eq(t.p, n, "solid")) {
      st = LAM_ERROR(ctx, nsolid ? LAM_ECOUNT : LAM_EFORMAT,
                     "%s:%lld: expected 'solid'%s, got %s", name, (long long)t.line,
                     nsolid ? " or the end of the file after 'endsolid'" : "",
                     lam__text_tok(&t, b));
      goto cleanup;
    }
    nsolid++;
    lam__text_next_line(&t); /* the solid's name */
    for (;;) {
      n = stl_tok(&t);
      if (!n) {
        st = LAM_ERROR(ctx, LAM_ETRUNCATED, "%s:%lld: the file ends before 'endsolid'", name,
                       (long long)t.line);
        goto cleanup;
      }
      if (lam__word_eq(t.p, n, "endsolid")) {
        lam__text_next_line(&t);
        break;
      }
      int64_t fline = t.line;
      double p[3];
      if ((st = stl_expect(ctx, &t, name, "facet"))) goto cleanup;
      if ((st = stl_expect(ctx, &t, name, "normal"))) goto cleanup;
      for (int k = 0; k < 3; k++) /* normals are recomputed by everyone: unchecked */
        if ((st = stl_number(ctx, &t, name, &p[k]))) goto cleanup;
      if ((st = stl_expect(ctx, &t, name, "outer"))) goto cleanup;
      if ((st = stl_expect(ctx, &t, name, "loop"))) goto cleanup;
      int k = 0;
      size_t start = cs.nc;
      for (;; k++) {
        n = stl_tok(&t);
        if (!n || !lam__word_eq(t.p, n, "vertex")) break;
        t.p += n;
        for (int c = 0; c < 3; c++)
          if ((st = stl_number(ctx, &t, name, &p[c]))) goto cleanup;
        if (!isfinite(p[0]) || !isfinite(p[1]) || !isfinite(p[2])) {
          st = LAM_ERROR(ctx, LAM_ENONFINITE, "%s:%lld: vertex with a non-finite coordinate",
                         name, (long long)t.line);
          goto cleanup;
        }
        /* a facet of k > 3 corners becomes the fan (c0, c_j-1, c_j) */
        if (k >= 3) {
          double c0[3], cp[3]; /* copies: a push may move the array */
          memcpy(c0, cs.C + 3 * start, sizeof c0);
          memcpy(cp, cs.C + 3 * (cs.nc - 1), sizeof cp);
          if ((st = stl_push(ctx, &cs, c0, name, t.line)) ||
              (st = stl_push(ctx, &cs, cp, name, t.line)))
            goto cleanup;
        }
        if ((st = stl_push(ctx, &cs, p, name, t.line))) goto cleanup;
      }
      if (k < 3) {
        st = LAM_ERROR(ctx, n ? LAM_EFORMAT : LAM_ETRUNCATED,
                       "%s:%lld: facet with %d vertices (need 3 or more)", name,
                       (long long)fline, k);
        goto cleanup;
      }
      if (k > 3) {
        info->polygons++;
        info->triangles_added += k - 3;
      }
      if ((st = stl_expect(ctx, &t, name, "endloop"))) goto cleanup;
      if ((st = stl_expect(ctx, &t, name, "endfacet"))) goto cleanup;
    }
  }
  if (cs.nc == 0) {
    st = LAM_ERROR(ctx, LAM_EEMPTY, "%s: the ASCII STL has no facets", name);
    goto cleanup;
  }
  st = stl_weld(ctx, out, name, cs.C, NULL, cs.nc, info);
  free(cs.C);
  return st;
cleanup:
  free(cs.C);
  return st;
}

int lam__read_stl(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                  size_t size, lam_read_info *info) {
  const unsigned char *u = (const unsigned char *)buf;
  uint64_t n = 0;
  if (size >= 84) {
    n = (uint64_t)u[80] | (uint64_t)u[81] << 8 | (uint64_t)u[82] << 16 | (uint64_t)u[83] << 24;
    if (84 + 50 * n == size) {
      info->binary = 1;
      return stl_binary(ctx, out, name, u, n, info);
    }
  }
  size_t i = 0;
  while (i < size && lam__is_space(u[i])) i++;
  int text = size - i >= 5 && lam__word_eq(buf + i, 5, "solid");
  for (size_t j = i; text && j < size; j++) /* stops at the first binary byte */
    text = u[j] >= 32 || u[j] == '\t' || u[j] == '\n' || u[j] == '\r' || u[j] == '\v' ||
           u[j] == '\f';
  if (text) return stl_ascii(ctx, out, name, buf, size, info);
  info->binary = 1;
  if (size < 84)
    return LAM_ERROR(ctx, LAM_ETRUNCATED, "%s: %zu bytes, shorter than a binary STL header (84)",
                     name, size);
  uint64_t need = 84 + 50 * n;
  if (size > need)
    return LAM_ERROR(ctx, LAM_ECOUNT, "%s: the binary STL announces %llu triangles (%llu bytes)"
                     " but the file has %zu bytes", name, (unsigned long long)n,
                     (unsigned long long)need, size);
  if (lam__counts_absurd(need - 84, size - 84))
    return LAM_ERROR(ctx, LAM_ECOUNT, "%s: the binary STL announces %llu triangles (%llu bytes)"
                     " but the file has only %zu bytes", name, (unsigned long long)n,
                     (unsigned long long)need, size);
  return LAM_ERROR(ctx, LAM_ETRUNCATED, "%s: the file ends in triangle %zu of %llu (%zu of %llu"
                   " bytes)", name, (size - 84) / 50, (unsigned long long)n, size,
                   (unsigned long long)need);
}

/* ---- writer ------------------------------------------------------------- */

static inline void stl_put(unsigned char *p, float f) {
  uint32_t u;
  memcpy(&u, &f, 4);
#if __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
  u = __builtin_bswap32(u);
#endif
  memcpy(p, &u, 4);
}

/* Binary STL stores float32: coordinates lose everything beyond ~7
 * significant digits (relative 6e-8), and vertices that differ only there
 * weld together on reading. Use OFF/OBJ/PLY to keep doubles exactly. */
int lam__write_stl(lam_ctx *ctx, const lam_mesh *m, FILE *fp) {
  unsigned char hdr[84];
  memset(hdr, ' ', 80);
  /* must not begin with "solid": naive readers would take it for ASCII */
  memcpy(hdr, "binary STL written by lamina", 28);
  uint32_t n = (uint32_t)m->nf;
  for (int k = 0; k < 4; k++) hdr[80 + k] = (unsigned char)(n >> (8 * k));
  fwrite(hdr, 1, 84, fp);
  unsigned char blk[50 * 1024];
  size_t at = 0;
  for (int32_t f = 0; f < m->nf; f++) {
    const int32_t *t = m->F + 3 * (size_t)f;
    const double *a = m->V + 3 * (size_t)t[0], *b = m->V + 3 * (size_t)t[1],
                 *c = m->V + 3 * (size_t)t[2];
    double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    double v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    double nn[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                    u[0] * v[1] - u[1] * v[0]};
    double len = sqrt(nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]);
    unsigned char *r = blk + at;
    for (int k = 0; k < 3; k++) stl_put(r + 4 * k, len > 0 ? (float)(nn[k] / len) : 0.0f);
    for (int k = 0; k < 3; k++) {
      stl_put(r + 12 + 4 * k, (float)a[k]);
      stl_put(r + 24 + 4 * k, (float)b[k]);
      stl_put(r + 36 + 4 * k, (float)c[k]);
    }
    r[48] = r[49] = 0;
    at += 50;
    if (at == sizeof blk) {
      fwrite(blk, 1, at, fp);
      at = 0;
    }
  }
  fwrite(blk, 1, at, fp);
  return LAM_OK;
}
