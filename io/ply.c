/*
 * ply.c — Stanford PLY reader (ascii, binary_little_endian,
 * binary_big_endian) and binary little-endian writer.
 *
 * Reader: elements and properties in any order, extra properties and extra
 * elements skipped (binary scalar-only elements in O(1), elements with lists
 * record by record), scalar types char/uchar/short/ushort/int/uint/float/
 * double and their int8/uint8/.../float64 names. The vertex element needs
 * scalar x, y, z (any type); the face element a list "vertex_indices" or
 * "vertex_index" with integer count and index types; polygons are
 * triangulated (io/mesh_io.h: lam__tris_poly). Header counts are checked against the bytes after the
 * header before anything is allocated.
 */
#include "io/mesh_io.h"
#include "io/textscan.h"

#include <math.h>

enum { PLY_I8 = 1, PLY_U8, PLY_I16, PLY_U16, PLY_I32, PLY_U32, PLY_F32, PLY_F64 };
static const int ply_size[] = {0, 1, 1, 2, 2, 4, 4, 4, 8};
enum { PLY_ASCII, PLY_LE, PLY_BE };
/* What a property is to us. */
enum { ROLE_NONE = 0, ROLE_X = 1, ROLE_Y, ROLE_Z, ROLE_INDICES };

#define PLY_MAXE 64   /* elements per header */
#define PLY_MAXP 1024 /* properties per header, all elements together */

typedef struct {
  int type;  /* scalar type, or the item type of a list */
  int ctype; /* count type of a list, 0 for a scalar */
  int role;
  const char *name;
  size_t nlen;
} ply_prop;

typedef struct {
  const char *name;
  size_t nlen;
  int64_t count;
  int p0, np; /* its properties: props[p0 .. p0+np) */
  int64_t line;
} ply_elem;

typedef struct {
  int fmt;
  int ne, np;
  ply_elem e[PLY_MAXE];
  ply_prop p[PLY_MAXP];
  int ivert, iface; /* element indices, -1 if absent */
} ply_header;

static int ply_type(const char *s, size_t n) {
  static const struct { const char *name; int t; } names[] = {
      {"char", PLY_I8},     {"int8", PLY_I8},     {"uchar", PLY_U8},   {"uint8", PLY_U8},
      {"short", PLY_I16},   {"int16", PLY_I16},   {"ushort", PLY_U16}, {"uint16", PLY_U16},
      {"int", PLY_I32},     {"int32", PLY_I32},   {"uint", PLY_U32},   {"uint32", PLY_U32},
      {"float", PLY_F32},   {"float32", PLY_F32}, {"double", PLY_F64}, {"float64", PLY_F64}};
  for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
    if (strlen(names[i].name) == n && !memcmp(s, names[i].name, n)) return names[i].t;
  return 0;
}

static int ply_is(const char *s, size_t n, const char *w) {
  return strlen(w) == n && !memcmp(s, w, n);
}

/* ---- binary scalar access (unaligned, either byte order) ----------------- */

static inline uint16_t ply_u16(const unsigned char *p, int sw) {
  uint16_t v;
  memcpy(&v, p, 2);
  return sw ? __builtin_bswap16(v) : v;
}
static inline uint32_t ply_u32(const unsigned char *p, int sw) {
  uint32_t v;
  memcpy(&v, p, 4);
  return sw ? __builtin_bswap32(v) : v;
}
static inline uint64_t ply_u64(const unsigned char *p, int sw) {
  uint64_t v;
  memcpy(&v, p, 8);
  return sw ? __builtin_bswap64(v) : v;
}

static inline double ply_getd(const unsigned char *p, int type, int sw) {
  switch (type) {
  case PLY_I8: return (int8_t)p[0];
  case PLY_U8: return p[0];
  case PLY_I16: return (int16_t)ply_u16(p, sw);
  case PLY_U16: return ply_u16(p, sw);
  case PLY_I32: return (int32_t)ply_u32(p, sw);
  case PLY_U32: return ply_u32(p, sw);
  case PLY_F32: {
    uint32_t u = ply_u32(p, sw);
    float f;
    memcpy(&f, &u, 4);
    return f;
  }
  default: {
    uint64_t u = ply_u64(p, sw);
    double d;
    memcpy(&d, &u, 8);
    return d;
  }
  }
}

/* Integer types only (the header checks that counts and indices are). */
static inline int64_t ply_geti(const unsigned char *p, int type, int sw) {
  switch (type) {
  case PLY_I8: return (int8_t)p[0];
  case PLY_U8: return p[0];
  case PLY_I16: return (int16_t)ply_u16(p, sw);
  case PLY_U16: return ply_u16(p, sw);
  case PLY_I32: return (int32_t)ply_u32(p, sw);
  default: return ply_u32(p, sw);
  }
}

/* ---- header ------------------------------------------------------------- */

/* Next token on the current header line: *s, *n (n = 0 at the line end). */
static void ply_tok(lam__text *t, const char **s, size_t *n) {
  lam__text_blank(t);
  *s = t->p;
  *n = lam__text_toklen(t);
  t->p += *n;
}

static int ply_header_parse(lam_ctx *ctx, const char *name, lam__text *t, ply_header *h) {
  char b[32];
  const char *s;
  size_t n;
  h->fmt = -1;
  h->ivert = h->iface = -1;
  ply_tok(t, &s, &n);
  lam__text_blank(t);
  if (!ply_is(s, n, "ply") || !lam__text_eol(t, 0))
    return LAM_ERROR(ctx, LAM_EFORMAT, "%s:1: not a PLY file (no 'ply' line)", name);
  for (;;) {
    if (t->p >= t->end)
      return LAM_ERROR(ctx, LAM_ETRUNCATED, "%s:%lld: the file ends in the header", name,
                       (long long)t->line);
    t->p++; /* the '\n' ending the previous line */
    t->line++;
    int64_t line = t->line;
    ply_tok(t, &s, &n);
    if (n == 0) continue; /* blank line */
    if (ply_is(s, n, "comment") || ply_is(s, n, "obj_info")) {
      const char *nl = memchr(t->p, '\n', (size_t)(t->end - t->p));
      t->p = nl ? nl : t->end;
      continue;
    }
    if (ply_is(s, n, "end_header")) {
      lam__text_blank(t);
      if (t->p < t->end && *t->p != '\n')
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: unexpected %s after end_header", name,
                         (long long)line, lam__text_tok(t, b));
      if (t->p < t->end) {
        t->p++;
        t->line++;
      }
      break;
    }
    if (ply_is(s, n, "format")) {
      ply_tok(t, &s, &n);
      if (ply_is(s, n, "ascii")) h->fmt = PLY_ASCII;
      else if (ply_is(s, n, "binary_little_endian")) h->fmt = PLY_LE;
      else if (ply_is(s, n, "binary_big_endian")) h->fmt = PLY_BE;
      else
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: unknown PLY format '%.*s'", name,
                         (long long)line, (int)(n > 24 ? 24 : n), s);
      ply_tok(t, &s, &n); /* version: 1.0 is the only one there is */
      if (n == 0)
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: format line without a version", name,
                         (long long)line);
    } else if (ply_is(s, n, "element")) {
      if (h->ne == PLY_MAXE)
        return LAM_ERROR(ctx, LAM_EUNSUPPORTED, "%s:%lld: more than %d elements", name,
                         (long long)line, PLY_MAXE);
      ply_elem *e = &h->e[h->ne];
      ply_tok(t, &e->name, &e->nlen);
      lam__text_blank(t);
      const char *q = e->nlen ? lam__parse_int(t->p, t->end, &e->count) : NULL;
      if (!q || (q < t->end && !lam__is_space((unsigned char)*q)))
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: expected 'element <name> <count>'", name,
                         (long long)line);
      t->p = q;
      if (e->count < 0)
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: negative element count %lld", name,
                         (long long)line, (long long)e->count);
      e->p0 = h->np;
      e->np = 0;
      e->line = line;
      if (ply_is(e->name, e->nlen, "vertex") || ply_is(e->name, e->nlen, "face")) {
        int *slot = e->name[0] == 'v' ? &h->ivert : &h->iface;
        if (*slot >= 0)
          return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: a second '%.*s' element", name,
                           (long long)line, (int)e->nlen, e->name);
        *slot = h->ne;
        if (e->count > INT32_MAX)
          return LAM_ERROR(ctx, LAM_ECOUNT, "%s:%lld: %lld %.*s elements (limit %d)", name,
                           (long long)line, (long long)e->count, (int)e->nlen, e->name,
                           INT32_MAX);
      }
      h->ne++;
    } else if (ply_is(s, n, "property")) {
      if (h->ne == 0)
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: property before any element", name,
                         (long long)line);
      if (h->np == PLY_MAXP)
        return LAM_ERROR(ctx, LAM_EUNSUPPORTED, "%s:%lld: more than %d properties", name,
                         (long long)line, PLY_MAXP);
      ply_prop *p = &h->p[h->np];
      memset(p, 0, sizeof *p);
      ply_tok(t, &s, &n);
      if (ply_is(s, n, "list")) {
        ply_tok(t, &s, &n);
        p->ctype = ply_type(s, n);
        if (!p->ctype || p->ctype >= PLY_F32)
          return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: list count type '%.*s' is not an integer"
                           " type", name, (long long)line, (int)(n > 24 ? 24 : n), s);
        ply_tok(t, &s, &n);
      }
      p->type = ply_type(s, n);
      if (!p->type)
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: unknown property type '%.*s'", name,
                         (long long)line, (int)(n > 24 ? 24 : n), s);
      ply_tok(t, &p->name, &p->nlen);
      if (!p->nlen)
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: property without a name", name,
                         (long long)line);
      h->e[h->ne - 1].np++;
      h->np++;
    } else {
      return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: unknown header line '%.*s'", name,
                       (long long)line, (int)(n > 24 ? 24 : n), s);
    }
    lam__text_blank(t);
    if (t->p < t->end && *t->p != '\n')
      return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: unexpected %s at the end of the line", name,
                       (long long)line, lam__text_tok(t, b));
  }
  if (h->fmt < 0) return LAM_ERROR(ctx, LAM_EFORMAT, "%s: the PLY header has no format line", name);
  if (h->ivert < 0)
    return LAM_ERROR(ctx, LAM_EFORMAT, "%s: the PLY header has no vertex element", name);
  if (h->iface < 0)
    return LAM_ERROR(ctx, LAM_EEMPTY, "%s: the PLY header has no face element", name);

  /* roles */
  ply_elem *ev = &h->e[h->ivert], *ef = &h->e[h->iface];
  static const char *xyz[3] = {"x", "y", "z"};
  for (int c = 0; c < 3; c++) {
    int found = 0;
    for (int i = ev->p0; i < ev->p0 + ev->np; i++)
      if (ply_is(h->p[i].name, h->p[i].nlen, xyz[c])) {
        if (h->p[i].ctype)
          return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: vertex property %s is a list", name,
                           (long long)ev->line, xyz[c]);
        if (!found) h->p[i].role = ROLE_X + c;
        found = 1;
      }
    if (!found)
      return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: the vertex element has no '%s' property",
                       name, (long long)ev->line, xyz[c]);
  }
  int found = 0;
  for (int i = ef->p0; i < ef->p0 + ef->np && !found; i++)
    if (h->p[i].ctype && (ply_is(h->p[i].name, h->p[i].nlen, "vertex_indices") ||
                          ply_is(h->p[i].name, h->p[i].nlen, "vertex_index"))) {
      if (h->p[i].type >= PLY_F32)
        return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: face indices of a floating-point type",
                         name, (long long)ef->line);
      h->p[i].role = ROLE_INDICES;
      found = 1;
    }
  if (!found)
    return LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: the face element has no list property"
                     " 'vertex_indices' or 'vertex_index'", name, (long long)ef->line);
  return LAM_OK;
}

/* Smallest bytes a record of element e can take: binary sizes, or two bytes
 * per ascii token; a face needs at least three indices. */
static uint64_t ply_min_record(const ply_header *h, const ply_elem *e) {
  uint64_t r = 0;
  for (int i = e->p0; i < e->p0 + e->np; i++) {
    const ply_prop *p = &h->p[i];
    int items = p->role == ROLE_INDICES ? 3 : 0;
    if (h->fmt == PLY_ASCII) r += 2 + 2 * (uint64_t)items;
    else r += (uint64_t)ply_size[p->ctype ? p->ctype : p->type] + (uint64_t)items * ply_size[p->type];
  }
  return r;
}

/* ---- data --------------------------------------------------------------- */

typedef struct {
  lam_ctx *ctx;
  const char *name;
  const ply_header *h;
  lam_read_info *info;
  double *V;
  int64_t nv;
  lam__tris tr;
  int64_t fleft; /* faces not yet read, for the growth estimate */
} ply_out;

/* Adds face f with corners idx[0..k) (already range-checked). */
static int ply_face(ply_out *o, const int32_t *idx, int64_t k) {
  if (k > 3) {
    o->info->polygons++;
    o->info->triangles_added += k - 3;
  }
  if (o->tr.n + (size_t)(k - 2) > o->tr.cap) {
    int st = lam__tris_grow(o->ctx, &o->tr, (size_t)(k - 2) + (size_t)o->fleft, o->name);
    if (st) return st;
  }
  if (k > 3) {
    int st = lam__tris_poly(o->ctx, &o->tr, o->tr.n, k);
    if (st) return st;
  }
  for (int64_t j = 2; j < k; j++) lam__tris_put(&o->tr, idx[0], idx[j - 1], idx[j]);
  return LAM_OK;
}

static int ply_binary(ply_out *o, const unsigned char *p, const unsigned char *end) {
  lam_ctx *ctx = o->ctx;
  const ply_header *h = o->h;
  const char *name = o->name;
  int sw = (h->fmt == PLY_BE) == (__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__);
  int32_t *idx = NULL;
  size_t idxcap = 0;
  int st = LAM_OK;
  for (int ei = 0; ei < h->ne; ei++) {
    const ply_elem *e = &h->e[ei];
    const ply_prop *pp = h->p + e->p0;
    int is_v = ei == h->ivert, is_f = ei == h->iface;
    size_t stride = 0;
    int scalar = 1;
    for (int i = 0; i < e->np; i++) {
      scalar &= !pp[i].ctype;
      stride += (size_t)ply_size[pp[i].type];
    }
    if (scalar) { /* fixed-size records: one bounds check, direct offsets */
      size_t avail = (size_t)(end - p);
      if (stride && (uint64_t)e->count > avail / stride) {
        st = LAM_ERROR(ctx, LAM_ETRUNCATED, "%s: the file ends in %.*s %llu of %lld", name,
                       (int)e->nlen, e->name, (unsigned long long)(avail / stride),
                       (long long)e->count);
        goto cleanup;
      }
      if (is_v) {
        size_t off[3] = {0};
        int type[3] = {0};
        for (int i = 0, at = 0; i < e->np; at += ply_size[pp[i].type], i++)
          if (pp[i].role >= ROLE_X && pp[i].role <= ROLE_Z) {
            off[pp[i].role - ROLE_X] = (size_t)at;
            type[pp[i].role - ROLE_X] = pp[i].type;
          }
        double *V = o->V;
        int64_t v = 0;
        /* the common layouts in the host's byte order, without a switch */
        if (!sw && type[0] == type[1] && type[1] == type[2] &&
            (type[0] == PLY_F32 || type[0] == PLY_F64)) {
          int bad = 0;
          if (type[0] == PLY_F32) {
            for (; v < e->count; v++, p += stride) {
              float x, y, z;
              memcpy(&x, p + off[0], 4);
              memcpy(&y, p + off[1], 4);
              memcpy(&z, p + off[2], 4);
              V[3 * v] = x;
              V[3 * v + 1] = y;
              V[3 * v + 2] = z;
              bad |= !isfinite(x) | !isfinite(y) | !isfinite(z);
            }
          } else {
            for (; v < e->count; v++, p += stride) {
              memcpy(V + 3 * v, p + off[0], 8);
              memcpy(V + 3 * v + 1, p + off[1], 8);
              memcpy(V + 3 * v + 2, p + off[2], 8);
              bad |= !isfinite(V[3 * v]) | !isfinite(V[3 * v + 1]) | !isfinite(V[3 * v + 2]);
            }
          }
          for (int64_t i = 0; bad && i < e->count; i++)
            if (!isfinite(V[3 * i]) || !isfinite(V[3 * i + 1]) || !isfinite(V[3 * i + 2])) {
              st = LAM_ERROR(ctx, LAM_ENONFINITE, "%s: vertex %lld has a non-finite coordinate",
                             name, (long long)i);
              goto cleanup;
            }
        }
        for (; v < e->count; v++, p += stride) {
          double x = ply_getd(p + off[0], type[0], sw), y = ply_getd(p + off[1], type[1], sw),
                 z = ply_getd(p + off[2], type[2], sw);
          V[3 * v] = x;
          V[3 * v + 1] = y;
          V[3 * v + 2] = z;
          if (!isfinite(x + y + z) && !(isfinite(x) && isfinite(y) && isfinite(z))) {
            st = LAM_ERROR(ctx, LAM_ENONFINITE, "%s: vertex %lld has a non-finite coordinate",
                           name, (long long)v);
            goto cleanup;
          }
        }
      } else {
        p += stride * (size_t)e->count;
      }
      continue;
    }
    /* records with lists, walked one by one; the usual face record (only
     * "uchar 3" and three 32-bit indices in host order) takes a short cut */
    int fast = is_f && e->np == 1 && !sw && pp[0].ctype == PLY_U8 &&
               (pp[0].type == PLY_I32 || pp[0].type == PLY_U32);
    const uint32_t nv32 = (uint32_t)o->nv;
    for (int64_t r = 0; r < e->count; r++) {
      if (fast && (size_t)(end - p) >= 13 && p[0] == 3 && o->tr.n < o->tr.cap) {
        uint32_t t[3];
        memcpy(t, p + 1, 12);
        if (t[0] < nv32 && t[1] < nv32 && t[2] < nv32) {
          lam__tris_put(&o->tr, (int32_t)t[0], (int32_t)t[1], (int32_t)t[2]);
          p += 13;
          continue;
        } /* else the general path below reports the bad index */
      }
      if (is_f) o->fleft = e->count - r - 1;
      for (int i = 0; i < e->np; i++) {
        const ply_prop *q = &pp[i];
        size_t avail = (size_t)(end - p);
        if (!q->ctype) {
          size_t sz = (size_t)ply_size[q->type];
          if (avail < sz) goto truncated;
          if (is_v && q->role) o->V[3 * r + q->role - ROLE_X] = ply_getd(p, q->type, sw);
          p += sz;
          continue;
        }
        size_t csz = (size_t)ply_size[q->ctype], isz = (size_t)ply_size[q->type];
        if (avail < csz) goto truncated;
        int64_t k = ply_geti(p, q->ctype, sw);
        p += csz;
        avail -= csz;
        if (k < 0) {
          st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: %.*s %lld: negative list length %lld", name,
                         (int)e->nlen, e->name, (long long)r, (long long)k);
          goto cleanup;
        }
        if ((uint64_t)k > avail / isz) goto truncated;
        if (is_f && q->role == ROLE_INDICES) {
          if (k < 3) {
            st = LAM_ERROR(ctx, LAM_EFORMAT, "%s: face %lld has %lld vertices (need 3 or more)",
                           name, (long long)r, (long long)k);
            goto cleanup;
          }
          if ((size_t)k > idxcap) {
            free(idx);
            idxcap = (size_t)k < 64 ? 64 : (size_t)k;
            idx = lam__alloc(ctx, idxcap, sizeof *idx, "polygon corners");
            if (!idx) {
              st = LAM_ENOMEM;
              goto cleanup;
            }
          }
          for (int64_t j = 0; j < k; j++) {
            int64_t v = ply_geti(p + (size_t)j * isz, q->type, sw);
            if (v < 0 || v >= o->nv) {
              st = LAM_ERROR(ctx, LAM_EINDEX, "%s: face %lld uses vertex %lld but the file has"
                             " %lld vertices", name, (long long)r, (long long)v,
                             (long long)o->nv);
              goto cleanup;
            }
            idx[j] = (int32_t)v;
          }
          if ((st = ply_face(o, idx, k))) goto cleanup;
        }
        p += (size_t)k * isz;
      }
      if (is_v) {
        const double *x = o->V + 3 * r;
        if (!isfinite(x[0]) || !isfinite(x[1]) || !isfinite(x[2])) {
          st = LAM_ERROR(ctx, LAM_ENONFINITE, "%s: vertex %lld has a non-finite coordinate", name,
                         (long long)r);
          goto cleanup;
        }
      }
      continue;
    truncated:
      st = LAM_ERROR(ctx, LAM_ETRUNCATED, "%s: the file ends in %.*s %lld of %lld", name,
                     (int)e->nlen, e->name, (long long)r, (long long)e->count);
      goto cleanup;
    }
  }
  if (p != end)
    st = LAM_ERROR(ctx, LAM_ECOUNT, "%s: %zu bytes after the last element (the header counts"
                   " disagree with the data)", name, (size_t)(end - p));
cleanup:
  free(idx);
  return st;
}

static int ply_ascii(ply_out *o, lam__text *t) {
  lam_ctx *ctx = o->ctx;
  const ply_header *h = o->h;
  const char *name = o->name;
  int32_t *idx = NULL;
  size_t idxcap = 0;
  int st = LAM_OK;
  char b[32];
  for (int ei = 0; ei < h->ne; ei++) {
    const ply_elem *e = &h->e[ei];
    const ply_prop *pp = h->p + e->p0;
    int is_v = ei == h->ivert, is_f = ei == h->iface;
    if (e->np == 0) continue; /* empty records: nothing to read, however many */
    for (int64_t r = 0; r < e->count; r++) {
      if (is_f) o->fleft = e->count - r - 1;
      for (int i = 0; i < e->np; i++) {
        const ply_prop *q = &pp[i];
        int64_t k = 1;
        if (q->ctype) {
          lam__text_ws(t, 0);
          if (t->p >= t->end) goto truncated;
          const char *z = lam__parse_int(t->p, t->end, &k);
          if (!z || (z < t->end && !lam__is_space((unsigned char)*z))) goto bad;
          t->p = z;
          if (k < 0) {
            st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: %.*s %lld: negative list length %lld",
                           name, (long long)t->line, (int)e->nlen, e->name, (long long)r,
                           (long long)k);
            goto cleanup;
          }
          if ((uint64_t)k > (uint64_t)(t->end - t->p) / 2) goto truncated;
        }
        int indices = is_f && q->role == ROLE_INDICES;
        if (indices) {
          if (k < 3) {
            st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: face %lld has %lld vertices (need 3 or"
                           " more)", name, (long long)t->line, (long long)r, (long long)k);
            goto cleanup;
          }
          if ((size_t)k > idxcap) {
            free(idx);
            idxcap = (size_t)k < 64 ? 64 : (size_t)k;
            idx = lam__alloc(ctx, idxcap, sizeof *idx, "polygon corners");
            if (!idx) {
              st = LAM_ENOMEM;
              goto cleanup;
            }
          }
        }
        for (int64_t j = 0; j < k; j++) {
          lam__text_ws(t, 0);
          if (t->p >= t->end) goto truncated;
          const char *z;
          if (indices) {
            int64_t v;
            z = lam__parse_int(t->p, t->end, &v);
            if (!z || (z < t->end && !lam__is_space((unsigned char)*z))) goto bad;
            if (v < 0 || v >= o->nv) {
              st = LAM_ERROR(ctx, LAM_EINDEX, "%s:%lld: face %lld uses vertex %lld but the file"
                             " has %lld vertices", name, (long long)t->line, (long long)r,
                             (long long)v, (long long)o->nv);
              goto cleanup;
            }
            idx[j] = (int32_t)v;
          } else {
            double x;
            z = lam__parse_double(t->p, t->end, &x);
            if (!z || (z < t->end && !lam__is_space((unsigned char)*z))) goto bad;
            if (is_v && q->role) {
              if (!isfinite(x)) {
                st = LAM_ERROR(ctx, LAM_ENONFINITE, "%s:%lld: vertex %lld has a non-finite"
                               " coordinate", name, (long long)t->line, (long long)r);
                goto cleanup;
              }
              o->V[3 * r + q->role - ROLE_X] = x;
            }
          }
          t->p = z;
        }
        if (indices && (st = ply_face(o, idx, k))) goto cleanup;
      }
      continue;
    truncated:
      st = LAM_ERROR(ctx, LAM_ETRUNCATED, "%s:%lld: the file ends in %.*s %lld of %lld", name,
                     (long long)t->line, (int)e->nlen, e->name, (long long)r,
                     (long long)e->count);
      goto cleanup;
    bad:
      st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: %.*s %lld: expected a number, got %s", name,
                     (long long)t->line, (int)e->nlen, e->name, (long long)r,
                     lam__text_tok(t, b));
      goto cleanup;
    }
  }
  lam__text_ws(t, 0);
  if (t->p < t->end)
    st = LAM_ERROR(ctx, LAM_ECOUNT, "%s:%lld: data after the last element (the header counts"
                   " disagree with the data): %s", name, (long long)t->line, lam__text_tok(t, b));
cleanup:
  free(idx);
  return st;
}

int lam__read_ply(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                  size_t size, lam_read_info *info) {
  lam__text t = {buf, buf + size, 1};
  ply_out o = {ctx, name, NULL, info, NULL, 0, {0}, 0};
  int st;
  ply_header *h = lam__calloc(ctx, 1, sizeof *h, "PLY header");
  if (!h) return LAM_ENOMEM;
  o.h = h;
  if ((st = ply_header_parse(ctx, name, &t, h))) goto cleanup;
  info->binary = h->fmt != PLY_ASCII;

  /* the element needing the most is named: it is the implausible count */
  uint64_t need = 0, most = 0;
  int worst = h->ivert;
  for (int i = 0; i < h->ne; i++) {
    uint64_t ni = lam__sat_mul((uint64_t)h->e[i].count, ply_min_record(h, &h->e[i]));
    need = lam__sat_add(need, ni);
    if (ni > most) most = ni, worst = i;
  }
  size_t avail = (size_t)(t.end - t.p);
  if (lam__counts_absurd(need, avail)) {
    const ply_elem *e = &h->e[worst];
    st = LAM_ERROR(ctx, LAM_ECOUNT, "%s:%lld: the header announces %lld %.*s elements (with the"
                   " others at least %llu bytes of data) but only %zu bytes follow it", name,
                   (long long)e->line, (long long)e->count, (int)e->nlen, e->name,
                   (unsigned long long)need, avail);
    goto cleanup;
  }
  o.nv = h->e[h->ivert].count;
  int64_t nf = h->e[h->iface].count;
  if (nf == 0) {
    st = LAM_ERROR(ctx, LAM_EEMPTY, "%s:%lld: the header announces no faces", name,
                   (long long)h->e[h->iface].line);
    goto cleanup;
  }
  o.V = lam__alloc(ctx, 3 * (size_t)o.nv, sizeof *o.V, "vertices");
  if (!o.V) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  if ((st = lam__tris_grow(ctx, &o.tr, (size_t)nf, name))) goto cleanup;
  if (h->fmt == PLY_ASCII) st = ply_ascii(&o, &t);
  else st = ply_binary(&o, (const unsigned char *)t.p, (const unsigned char *)t.end);
  if (st) goto cleanup;
  free(h);
  return lam__mesh_wrap(ctx, out, name, o.V, o.nv, &o.tr, o.info);
cleanup:
  free(h);
  free(o.V);
  lam__tris_free(&o.tr);
  return st;
}

/* ---- writer ------------------------------------------------------------- */

static inline void ply_put32(unsigned char *p, uint32_t v) {
#if __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
  v = __builtin_bswap32(v);
#endif
  memcpy(p, &v, 4);
}
static inline void ply_put64(unsigned char *p, double d) {
  uint64_t v;
  memcpy(&v, &d, 8);
#if __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
  v = __builtin_bswap64(v);
#endif
  memcpy(p, &v, 8);
}

int lam__write_ply(lam_ctx *ctx, const lam_mesh *m, FILE *fp) {
  fprintf(fp,
          "ply\nformat binary_little_endian 1.0\ncomment written by lamina\n"
          "element vertex %d\nproperty double x\nproperty double y\nproperty double z\n"
          "element face %d\nproperty list uchar int vertex_indices\nend_header\n",
          m->nv, m->nf);
  /* staged in blocks so each fwrite moves many records */
  unsigned char blk[24 * 2048];
  size_t n = 0;
  for (int32_t i = 0; i < m->nv; i++) {
    for (int c = 0; c < 3; c++) ply_put64(blk + n + 8 * c, m->V[3 * (size_t)i + c]);
    n += 24;
    if (n == sizeof blk) {
      fwrite(blk, 1, n, fp);
      n = 0;
    }
  }
  for (int32_t f = 0; f < m->nf; f++) {
    if (n + 13 > sizeof blk) {
      fwrite(blk, 1, n, fp);
      n = 0;
    }
    blk[n] = 3;
    for (int c = 0; c < 3; c++) ply_put32(blk + n + 1 + 4 * c, (uint32_t)m->F[3 * (size_t)f + c]);
    n += 13;
  }
  fwrite(blk, 1, n, fp);
  return LAM_OK;
}
