/*
 * off.c — Geomview OFF reader and writer.
 *
 * Reader: optional header keyword [ST][C][N][4][n]OFF (the prefixes add
 * per-vertex values: texture, colour, normal, homogeneous w, dimension),
 * "OFF BINARY" is refused, then "nv nf [ne]", nv vertices, nf faces
 * "k i_1 .. i_k [colour]". '#' starts a comment anywhere. The values a
 * vertex needs (coordinates, w, normal, texture) or a face needs may span
 * lines; what follows them on their last line must be numbers (colours,
 * whose count varies) and is skipped, which is how COFF files and
 * colour-per-vertex plain OFF files are read alike (so two vertices on one
 * line are not supported: the counts then disagree and the read fails).
 * Polygons are fanned (v0, v_j, v_j+1), ear-clipped where the fan folds
 * (lam__mesh_wrap).
 */
#include "io/mesh_io.h"
#include "io/textscan.h"

#include <math.h>

#define OFF_ERR(code, ...) LAM_ERROR(ctx, code, __VA_ARGS__)

/* Skips whitespace and comments and reads one number; on failure returns
 * the error (truncation at the end of the file, else a syntax error). */
static int off_double(lam_ctx *ctx, lam__text *t, const char *name, const char *what,
                      int64_t idx, double *x) {
  lam__text_ws(t, '#');
  if (t->p >= t->end)
    return OFF_ERR(LAM_ETRUNCATED, "%s:%lld: the file ends in %s %lld", name,
                   (long long)t->line, what, (long long)idx);
  const char *q = lam__parse_double(t->p, t->end, x);
  if (!q || (q < t->end && !lam__is_space((unsigned char)*q) && *q != '#')) {
    char b[32];
    return OFF_ERR(LAM_EFORMAT, "%s:%lld: %s %lld: expected a number, got %s", name,
                   (long long)t->line, what, (long long)idx, lam__text_tok(t, b));
  }
  t->p = q;
  return LAM_OK;
}

static int off_int(lam_ctx *ctx, lam__text *t, const char *name, const char *what,
                   int64_t idx, int64_t *v) {
  lam__text_ws(t, '#');
  if (t->p >= t->end)
    return OFF_ERR(LAM_ETRUNCATED, "%s:%lld: the file ends in %s %lld", name,
                   (long long)t->line, what, (long long)idx);
  const char *q = lam__parse_int(t->p, t->end, v);
  if (!q || (q < t->end && !lam__is_space((unsigned char)*q) && *q != '#')) {
    char b[32];
    return OFF_ERR(LAM_EFORMAT, "%s:%lld: %s %lld: expected an integer, got %s", name,
                   (long long)t->line, what, (long long)idx, lam__text_tok(t, b));
  }
  t->p = q;
  return LAM_OK;
}

int lam__read_off(lam_ctx *ctx, lam_mesh **out, const char *name, const char *buf,
                  size_t size, lam_read_info *info) {
  lam__text t = {buf, buf + size, 1};
  lam__tris tr = {0};
  double *V = NULL;
  int st = LAM_OK;
  char b[32];
  int64_t nv = 0, nf = 0, ne = 0;
  int ncoord = 3;

  lam__text_ws(&t, '#');
  size_t n = lam__text_toklen(&t);
  if (n >= 3 && lam__word_eq(t.p + n - 3, 3, "off")) {
    /* prefix letters in their canonical order, each at most once */
    const char *k = t.p, *ke = t.p + n - 3;
    int dim = 0, hom = 0, extra = 0;
    if (ke - k >= 2 && k[0] == 'S' && k[1] == 'T') k += 2, extra += 2;
    if (k < ke && *k == 'C') k++; /* 1, 3 or 4 values: left to the line's rest */
    if (k < ke && *k == 'N') k++, extra += 3; /* normals; lowercase n is the dimension */
    if (k < ke && *k == '4') hom = 1, k++;
    if (k < ke && *k == 'n') dim = 1, k++;
    if (k != ke) {
      st = OFF_ERR(LAM_EFORMAT, "%s:%lld: expected an OFF header keyword, got %s", name,
                   (long long)t.line, lam__text_tok(&t, b));
      goto cleanup;
    }
    t.p += n;
    lam__text_blank(&t);
    size_t m = lam__text_toklen(&t);
    if (m == 6 && lam__word_eq(t.p, 6, "binary")) {
      st = OFF_ERR(LAM_EUNSUPPORTED, "%s:%lld: binary OFF is not supported", name,
                   (long long)t.line);
      goto cleanup;
    }
    if (dim) {
      int64_t d;
      if ((st = off_int(ctx, &t, name, "dimension of header", 0, &d))) goto cleanup;
      if (d < 3 || d > 64) {
        st = OFF_ERR(d < 3 ? LAM_EUNSUPPORTED : LAM_EFORMAT,
                     "%s:%lld: OFF dimension %lld (need 3 to 64)", name, (long long)t.line,
                     (long long)d);
        goto cleanup;
      }
      ncoord = (int)d;
    }
    ncoord += hom + extra;
  } else if (n && !lam__is_digit((unsigned char)*t.p)) {
    st = OFF_ERR(LAM_EFORMAT, "%s:%lld: expected an OFF header, got %s", name,
                 (long long)t.line, lam__text_tok(&t, b));
    goto cleanup;
  }

  if ((st = off_int(ctx, &t, name, "counts of header", 0, &nv))) goto cleanup;
  if ((st = off_int(ctx, &t, name, "counts of header", 0, &nf))) goto cleanup;
  lam__text_blank(&t);
  if (!lam__text_eol(&t, '#')) /* the edge count is optional and unused */
    if ((st = off_int(ctx, &t, name, "counts of header", 0, &ne))) goto cleanup;
  int64_t hline = t.line;
  if (lam__text_rest_numbers(&t, '#')) {
    st = OFF_ERR(LAM_EFORMAT, "%s:%lld: unexpected %s after the counts", name,
                 (long long)t.line, lam__text_tok(&t, b));
    goto cleanup;
  }
  if (nv < 0 || nf < 0 || ne < 0) {
    st = OFF_ERR(LAM_EFORMAT, "%s:%lld: negative count in header (%lld %lld %lld)", name,
                 (long long)hline, (long long)nv, (long long)nf, (long long)ne);
    goto cleanup;
  }
  if (nv > INT32_MAX || nf > INT32_MAX) {
    st = OFF_ERR(LAM_ECOUNT, "%s:%lld: header counts %lld vertices and %lld faces (limit %d)",
                 name, (long long)hline, (long long)nv, (long long)nf, INT32_MAX);
    goto cleanup;
  }
  /* smallest encodings: "0 0 0\n" per vertex, "3 0 0 0\n" per face */
  uint64_t need = (uint64_t)nv * 2 * (uint64_t)ncoord + (uint64_t)nf * 8;
  if (lam__counts_absurd(need, (uint64_t)(t.end - t.p))) {
    st = OFF_ERR(LAM_ECOUNT,
                 "%s:%lld: header announces %lld vertices and %lld faces (at least %llu bytes)"
                 " but only %zu bytes follow",
                 name, (long long)hline, (long long)nv, (long long)nf,
                 (unsigned long long)need, (size_t)(t.end - t.p));
    goto cleanup;
  }
  if (nf == 0) {
    st = OFF_ERR(LAM_EEMPTY, "%s:%lld: the header announces no faces", name, (long long)hline);
    goto cleanup;
  }

  V = lam__alloc(ctx, 3 * (size_t)nv, sizeof *V, "vertices");
  if (!V) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  if ((st = lam__tris_grow(ctx, &tr, (size_t)nf, name))) goto cleanup;

  for (int64_t i = 0; i < nv; i++) {
    double x;
    for (int c = 0; c < ncoord; c++) {
      if ((st = off_double(ctx, &t, name, "vertex", i, &x))) goto cleanup;
      if (c < 3) V[3 * i + c] = x;
    }
    if (!isfinite(V[3 * i]) || !isfinite(V[3 * i + 1]) || !isfinite(V[3 * i + 2])) {
      st = OFF_ERR(LAM_ENONFINITE, "%s:%lld: vertex %lld has a non-finite coordinate", name,
                   (long long)t.line, (long long)i);
      goto cleanup;
    }
    if (lam__text_rest_numbers(&t, '#')) {
      st = OFF_ERR(LAM_EFORMAT, "%s:%lld: vertex %lld: expected a number, got %s", name,
                   (long long)t.line, (long long)i, lam__text_tok(&t, b));
      goto cleanup;
    }
  }

  for (int64_t f = 0; f < nf; f++) {
    int64_t k, v0 = 0, prev = 0;
    if ((st = off_int(ctx, &t, name, "face", f, &k))) goto cleanup;
    if (k < 3) {
      st = OFF_ERR(LAM_EFORMAT, "%s:%lld: face %lld has %lld vertices (need 3 or more)", name,
                   (long long)t.line, (long long)f, (long long)k);
      goto cleanup;
    }
    if ((uint64_t)k > (uint64_t)(t.end - t.p) / 2) { /* before growing for them */
      st = OFF_ERR(LAM_ETRUNCATED, "%s:%lld: the file ends in face %lld (of %lld vertices)",
                   name, (long long)t.line, (long long)f, (long long)k);
      goto cleanup;
    }
    if (k > 3) {
      info->polygons++;
      info->triangles_added += k - 3;
      if ((st = lam__tris_grow(ctx, &tr, (size_t)(k - 3) + (size_t)(nf - f), name)) ||
          (st = lam__tris_poly(ctx, &tr, tr.n, k)))
        goto cleanup;
    }
    for (int64_t j = 0; j < k; j++) {
      int64_t v;
      if ((st = off_int(ctx, &t, name, "face", f, &v))) goto cleanup;
      if (v < 0 || v >= nv) {
        st = OFF_ERR(LAM_EINDEX, "%s:%lld: face %lld uses vertex %lld but the file has %lld"
                     " vertices", name, (long long)t.line, (long long)f, (long long)v,
                     (long long)nv);
        goto cleanup;
      }
      if (j == 0) v0 = v;
      else if (j >= 2) lam__tris_put(&tr, (int32_t)v0, (int32_t)prev, (int32_t)v);
      prev = v;
    }
    if (lam__text_rest_numbers(&t, '#')) {
      st = OFF_ERR(LAM_EFORMAT, "%s:%lld: face %lld: unexpected %s after its %lld indices",
                   name, (long long)t.line, (long long)f, lam__text_tok(&t, b), (long long)k);
      goto cleanup;
    }
  }
  lam__text_ws(&t, '#');
  if (t.p < t.end) {
    st = OFF_ERR(LAM_ECOUNT, "%s:%lld: data after the %lld faces the header announces (%s)",
                 name, (long long)t.line, (long long)nf, lam__text_tok(&t, b));
    goto cleanup;
  }
  return lam__mesh_wrap(ctx, out, name, V, nv, &tr, info);
cleanup:
  free(V);
  lam__tris_free(&tr);
  return st;
}

int lam__write_off(lam_ctx *ctx, const lam_mesh *m, FILE *fp) {
  fprintf(fp, "OFF\n%d %d 0\n", m->nv, m->nf);
  lam__write_text_body(fp, m, "", '3', 0);
  return LAM_OK;
}
