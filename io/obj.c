/*
 * obj.c — Wavefront OBJ reader and writer (geometry only).
 *
 * Reader: "v x y z [w | r g b [a]]" and "f" lines whose corners are v,
 * v/vt, v//vn or v/vt/vn with 1-based or negative (relative: -1 is the
 * latest vertex) indices; polygons are triangulated (as OFF's) and counted.
 * Texture, normal, grouping, material and free-form lines are skipped;
 * any other keyword is a syntax error. A first pass counts the "v" and "f"
 * lines so the vertex array is allocated once at its exact size; positive
 * indices may then refer to vertices defined later in the file, as the
 * format allows.
 */
#include "io/mesh_io.h"
#include "io/textscan.h"

#include <math.h>

/* Keywords that carry nothing a triangle mesh keeps. */
static const char *const obj_ignored[] = {
    "vt", "vn", "vp", "g", "o", "s", "usemtl", "mtllib", "l", "p", "cstype", "deg", "bmat",
    "step", "curv", "curv2", "surf", "parm", "trim", "hole", "scrv", "sp", "end", "con", "mg",
    "bevel", "c_interp", "d_interp", "lod", "shadow_obj", "trace_obj", "ctech", "stech",
    "maplib", "usemap", NULL};

/* "v" or "f" followed by a blank, exactly as both passes classify lines. */
static inline int obj_is_kw(const char *p, const char *end, char k) {
  return p[0] == k && p + 1 < end && lam__is_blank((unsigned char)p[1]);
}

static inline int obj_delim(const char *q, const char *end) {
  return q >= end || lam__is_space((unsigned char)*q) || *q == '#';
}

int lam__read_obj(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                  size_t size, lam_read_info *info) {
  const char *end = buf + size;
  lam__tris tr = {0};
  double *V = NULL;
  int st = LAM_OK;
  char b[32];

  int64_t nvl = 0, nfl = 0;
  for (const char *p = buf; p < end;) {
    while (p < end && lam__is_blank((unsigned char)*p)) p++;
    if (p < end) {
      if (obj_is_kw(p, end, 'v')) nvl++;
      else if (obj_is_kw(p, end, 'f')) nfl++;
    }
    const char *nl = p < end ? memchr(p, '\n', (size_t)(end - p)) : NULL;
    p = nl ? nl + 1 : end;
  }
  if (nvl > INT32_MAX || nfl > INT32_MAX) {
    st = LAM_ERROR(ctx, LAM_ECOUNT, "%s: %lld vertex lines and %lld face lines (limit %d)", name,
                   (long long)nvl, (long long)nfl, INT32_MAX);
    goto cleanup;
  }
  if (nfl == 0) {
    st = LAM_ERROR(ctx, LAM_EEMPTY, "%s: the file has no faces (%lld vertices)", name,
                   (long long)nvl);
    goto cleanup;
  }
  V = lam__alloc(ctx, 3 * (size_t)nvl, sizeof *V, "vertices");
  if (!V) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  if ((st = lam__tris_grow(ctx, &tr, (size_t)nfl, name))) goto cleanup;

  lam__text t = {buf, end, 1};
  int64_t nv = 0, fseen = 0;
  while (t.p < t.end) {
    lam__text_blank(&t);
    if (t.p >= t.end) break;
    char c = *t.p;
    if (c == '\n') {
      t.p++;
      t.line++;
      continue;
    }
    if (c == '#') {
      lam__text_next_line(&t);
      continue;
    }
    if (obj_is_kw(t.p, t.end, 'v')) {
      if (nv == nvl) { /* both passes classify lines alike: a bug if not */
        st = LAM_ERROR(ctx, LAM_EINTERNAL, "%s:%lld: more vertex lines than counted (%lld)",
                       name, (long long)t.line, (long long)nvl);
        goto cleanup;
      }
      t.p += 2;
      double *v = V + 3 * nv;
      for (int k = 0; k < 3; k++) {
        lam__text_blank(&t);
        const char *q = t.p < t.end ? lam__parse_double(t.p, t.end, v + k) : NULL;
        if (!q || !obj_delim(q, t.end)) {
          st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: vertex %lld: expected a coordinate, got %s",
                         name, (long long)t.line, (long long)nv + 1, lam__text_tok(&t, b));
          goto cleanup;
        }
        t.p = q;
      }
      if (!isfinite(v[0]) || !isfinite(v[1]) || !isfinite(v[2])) {
        st = LAM_ERROR(ctx, LAM_ENONFINITE, "%s:%lld: vertex %lld has a non-finite coordinate",
                       name, (long long)t.line, (long long)nv + 1);
        goto cleanup;
      }
      if (lam__text_rest_numbers(&t, '#')) { /* w, or a colour */
        st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: vertex %lld: expected a number, got %s",
                       name, (long long)t.line, (long long)nv + 1, lam__text_tok(&t, b));
        goto cleanup;
      }
      nv++;
      continue;
    }
    if (obj_is_kw(t.p, t.end, 'f')) {
      t.p += 2;
      fseen++;
      int64_t k = 0;
      int32_t v0 = 0, prev = 0;
      size_t first = tr.n; /* the face's first triangle */
      for (;;) {
        lam__text_blank(&t);
        if (lam__text_eol(&t, '#')) break;
        int64_t idx, aux;
        const char *q = lam__parse_int(t.p, t.end, &idx);
        if (q && q < t.end && *q == '/') { /* v/vt, v//vn, v/vt/vn: check, ignore */
          q++;
          if (q < t.end && *q != '/' && !obj_delim(q, t.end)) q = lam__parse_int(q, t.end, &aux);
          if (q && q < t.end && *q == '/') {
            q++;
            if (!obj_delim(q, t.end)) q = lam__parse_int(q, t.end, &aux);
          }
        }
        if (!q || !obj_delim(q, t.end)) {
          st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: face: expected a vertex index, got %s", name,
                         (long long)t.line, lam__text_tok(&t, b));
          goto cleanup;
        }
        t.p = q;
        int64_t vi = idx > 0 ? idx - 1 : nv + idx; /* 0 is never valid */
        if (idx == 0 || vi < 0 || vi >= nvl) {
          if (idx < 0)
            st = LAM_ERROR(ctx, LAM_EINDEX,
                           "%s:%lld: face uses vertex %lld but only %lld vertices precede it",
                           name, (long long)t.line, (long long)idx, (long long)nv);
          else
            st = LAM_ERROR(ctx, LAM_EINDEX,
                           "%s:%lld: face uses vertex %lld but the file has %lld vertices", name,
                           (long long)t.line, (long long)idx, (long long)nvl);
          goto cleanup;
        }
        if (k == 0) {
          v0 = (int32_t)vi;
        } else if (k >= 2) {
          if (tr.n == tr.cap &&
              (st = lam__tris_grow(ctx, &tr, 1 + (size_t)(nfl - fseen), name)))
            goto cleanup;
          lam__tris_put(&tr, v0, prev, (int32_t)vi);
        }
        prev = (int32_t)vi;
        k++;
      }
      if (k < 3) {
        st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: face has %lld vertices (need 3 or more)", name,
                       (long long)t.line, (long long)k);
        goto cleanup;
      }
      if (k > 3) {
        info->polygons++;
        info->triangles_added += k - 3;
        if ((st = lam__tris_poly(ctx, &tr, first, k))) goto cleanup;
      }
      continue;
    }
    size_t n = lam__text_toklen(&t);
    int known = 0;
    for (int i = 0; obj_ignored[i] && !known; i++)
      known = strlen(obj_ignored[i]) == n && !memcmp(t.p, obj_ignored[i], n);
    if (!known) {
      st = LAM_ERROR(ctx, LAM_EFORMAT, "%s:%lld: unknown OBJ keyword %s", name,
                     (long long)t.line, lam__text_tok(&t, b));
      goto cleanup;
    }
    lam__text_next_line(&t);
  }
  if (nv != nvl) {
    st = LAM_ERROR(ctx, LAM_EINTERNAL, "%s: counted %lld vertices, parsed %lld", name,
                   (long long)nvl, (long long)nv);
    goto cleanup;
  }
  return lam__mesh_wrap(ctx, out, name, V, nv, &tr, info);
cleanup:
  free(V);
  lam__tris_free(&tr);
  return st;
}

int lam__write_obj(lam_ctx *ctx, const lam_mesh *m, FILE *fp) {
  fprintf(fp, "# lamina: %d vertices, %d triangles\n", m->nv, m->nf);
  lam__write_text_body(fp, m, "v ", 'f', 1);
  return LAM_OK;
}
