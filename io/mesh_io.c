/*
 * mesh_io.c — lam_mesh_read / lam_mesh_write: format dispatch by extension,
 * whole-file loading, mesh validation before writing, atomic output, and
 * the helpers the per-format readers share.
 *
 * A file is read with one read() into memory after checking its size; each
 * reader then parses the buffer with explicit bounds. Readers check header
 * counts against the bytes that follow before they allocate, so a tiny file
 * announcing 10^12 elements costs nothing.
 */
#include "io/mesh_io.h"
#include "io/atomic.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <sys/stat.h>
#include <unistd.h>

static const char *lam__fmt_name(lam_mesh_format f) {
  switch (f) {
  case LAM_FMT_OFF: return "OFF";
  case LAM_FMT_OBJ: return "OBJ";
  case LAM_FMT_PLY: return "PLY";
  case LAM_FMT_STL: return "STL";
  default: return "?";
  }
}

lam_mesh_format lam__mesh_format_of(const char *path) {
  const char *slash = strrchr(path, '/');
  const char *dot = strrchr(slash ? slash + 1 : path, '.');
  if (!dot) return LAM_FMT_AUTO;
  char e[5] = {0};
  size_t n = strlen(dot + 1);
  if (n != 3) return LAM_FMT_AUTO;
  for (size_t i = 0; i < 3; i++) {
    char c = dot[1 + i];
    e[i] = (char)(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c);
  }
  if (!strcmp(e, "off")) return LAM_FMT_OFF;
  if (!strcmp(e, "obj")) return LAM_FMT_OBJ;
  if (!strcmp(e, "ply")) return LAM_FMT_PLY;
  if (!strcmp(e, "stl")) return LAM_FMT_STL;
  return LAM_FMT_AUTO;
}

/* Resolves fmt (AUTO: by extension) or fails with LAM_EUNSUPPORTED. */
static int lam__resolve_fmt(lam_ctx *ctx, const char *path, lam_mesh_format *fmt) {
  if (*fmt == LAM_FMT_AUTO) {
    *fmt = lam__mesh_format_of(path);
    if (*fmt == LAM_FMT_AUTO) {
      const char *slash = strrchr(path, '/');
      const char *dot = strrchr(slash ? slash + 1 : path, '.');
      return LAM_ERROR(ctx, LAM_EUNSUPPORTED,
                       "%s: unknown mesh file extension '%s' (expected .off, .obj, .ply or .stl)",
                       path, dot ? dot : "");
    }
  } else if (*fmt != LAM_FMT_OFF && *fmt != LAM_FMT_OBJ && *fmt != LAM_FMT_PLY &&
             *fmt != LAM_FMT_STL) {
    return LAM_ERROR(ctx, LAM_EUNSUPPORTED, "%s: unknown mesh format id %d", path, (int)*fmt);
  }
  return LAM_OK;
}

int lam__mesh_read_mem(lam_ctx *ctx, lam_mesh **out, const char *name, const void *buf,
                       size_t size, lam_mesh_format fmt, lam_read_info *info) {
  *out = NULL;
  lam_read_info local;
  if (!info) info = &local;
  memset(info, 0, sizeof *info);
  int st = lam__resolve_fmt(ctx, name, &fmt);
  if (st) return st;
  info->format = fmt;
  info->bytes = size;
  if (size == 0) return LAM_ERROR(ctx, LAM_EEMPTY, "%s: the file is empty", name);
  /* a UTF-8 byte-order mark before a text header (not STL: binary) */
  const unsigned char *u = buf;
  if (fmt != LAM_FMT_STL && size >= 3 && u[0] == 0xEF && u[1] == 0xBB && u[2] == 0xBF) {
    buf = u + 3;
    size -= 3;
  }
  switch (fmt) {
  case LAM_FMT_OFF: st = lam__read_off(ctx, out, name, buf, size, info); break;
  case LAM_FMT_OBJ: st = lam__read_obj(ctx, out, name, buf, size, info); break;
  case LAM_FMT_PLY: st = lam__read_ply(ctx, out, name, buf, size, info); break;
  default: st = lam__read_stl(ctx, out, name, buf, size, info); break;
  }
  if (st < 0 && *out) { /* a reader bug must not leak or hand out a mesh */
    lam_mesh_free(*out);
    *out = NULL;
  }
  return st;
}

/* Loads the whole file: one allocation of its size, one read loop. */
static int lam__load(lam_ctx *ctx, const char *path, char **buf, size_t *size) {
  *buf = NULL;
  *size = 0;
  /* O_NONBLOCK so that a FIFO given by mistake cannot block the open */
  int fd = open(path, O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) {
    int e = errno;
    return LAM_ERROR_BACKEND(ctx, LAM_EIO, e, "%s: cannot open: %s", path, strerror(e));
  }
  int st = LAM_OK;
  struct stat sb;
  if (fstat(fd, &sb) != 0) {
    int e = errno;
    st = LAM_ERROR_BACKEND(ctx, LAM_EIO, e, "%s: cannot stat: %s", path, strerror(e));
    goto cleanup;
  }
  if (!S_ISREG(sb.st_mode)) {
    st = LAM_ERROR_BACKEND(ctx, LAM_EIO, S_ISDIR(sb.st_mode) ? EISDIR : EINVAL,
                           "%s: cannot read: %s", path,
                           S_ISDIR(sb.st_mode) ? "is a directory" : "not a regular file");
    goto cleanup;
  }
  if ((uint64_t)sb.st_size >= (uint64_t)(SIZE_MAX / 2)) {
    st = LAM_ERROR(ctx, LAM_ENOMEM, "%s: file of %lld bytes does not fit in memory", path,
                   (long long)sb.st_size);
    goto cleanup;
  }
  size_t n = (size_t)sb.st_size, got = 0;
  *buf = lam__alloc(ctx, n + 1, 1, "file contents");
  if (!*buf) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  while (got < n) {
    ssize_t r = read(fd, *buf + got, n - got);
    if (r < 0 && (errno == EINTR || errno == EAGAIN)) continue;
    if (r < 0) {
      int e = errno;
      st = LAM_ERROR_BACKEND(ctx, LAM_EIO, e, "%s: read failed at byte %zu: %s", path, got,
                             strerror(e));
      goto cleanup;
    }
    if (r == 0) break; /* the file shrank meanwhile: parse what is there */
    got += (size_t)r;
  }
  (*buf)[got] = 0;
  *size = got;
cleanup:
  close(fd);
  if (st) {
    free(*buf);
    *buf = NULL;
  }
  return st;
}

int lam_mesh_read(lam_ctx *ctx, lam_mesh **out, const char *path, lam_mesh_format fmt,
                  lam_read_info *info) {
  *out = NULL;
  if (info) memset(info, 0, sizeof *info);
  int st = lam__resolve_fmt(ctx, path, &fmt);
  if (st) return st;
  char *buf;
  size_t size;
  if ((st = lam__load(ctx, path, &buf, &size))) return st;
  st = lam__mesh_read_mem(ctx, out, path, buf, size, fmt, info);
  free(buf);
  return st;
}

/* ---- shared reader helpers ---------------------------------------------- */

int lam__tris_poly(lam_ctx *ctx, lam__tris *t, size_t first, int64_t k) {
  if (t->npoly == t->polycap) {
    size_t cap = t->polycap ? 2 * t->polycap : 64;
    int64_t *p = realloc(t->poly, 2 * cap * sizeof *p);
    if (!p) return LAM_ERROR(ctx, LAM_ENOMEM, "out of memory recording polygons");
    t->poly = p;
    t->polycap = cap;
  }
  t->poly[2 * t->npoly] = (int64_t)first;
  t->poly[2 * t->npoly++ + 1] = k;
  return LAM_OK;
}

void lam__tris_free(lam__tris *t) {
  free(t->F);
  free(t->poly);
  memset(t, 0, sizeof *t);
}

/* Signed doubled area of 2D triangle (a, b, c). */
static double area2(const double *a, const double *b, const double *c) {
  return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
}

/* corner j of the fan F of a polygon: (c0, c1, c2), (c0, c2, c3), ... */
static int32_t fan_corner(const int32_t *F, int64_t j) {
  return j < 2 ? F[j] : F[3 * (j - 2) + 2];
}

/* A polygon's triangles: its fan when every fan triangle turns the
 * polygon's way (convex polygons, nearly all), else ear clipping in the
 * plane of its Newell normal, which keeps a concave polygon's triangles
 * inside it. A polygon that is not simple in that projection
 * (self-intersecting, or non-planar enough to fold) keeps its fan, and so
 * does one whose clipping would take the *budget left (the checks are
 * quadratic in k and the clipping up to cubic: a file of large concave
 * polygons must not take minutes). Returns 1 when the fan folds. */
static int polygon_triangulate(const double *V, int32_t *F, int64_t k, int64_t *budget) {
  int folds = 1;
  double n[3] = {0, 0, 0};
  for (int64_t j = 0; j < k; j++) {
    const double *a = V + 3 * (size_t)fan_corner(F, j), *b = V + 3 * (size_t)fan_corner(F, (j + 1) % k);
    n[0] += (a[1] - b[1]) * (a[2] + b[2]);
    n[1] += (a[2] - b[2]) * (a[0] + b[0]);
    n[2] += (a[0] - b[0]) * (a[1] + b[1]);
  }
  int ax = fabs(n[0]) > fabs(n[1]) ? (fabs(n[0]) > fabs(n[2]) ? 0 : 2)
                                   : (fabs(n[1]) > fabs(n[2]) ? 1 : 2);
  if (!(fabs(n[ax]) > 0)) return 0; /* no area: the fan, reported as degenerate faces */
  /* 2D coordinates in which the polygon runs counter-clockwise */
  int u = (ax + 1) % 3, w = (ax + 2) % 3;
  double sgn = n[ax] > 0 ? 1 : -1;
#define LAM__P2D(j, out) \
  ((out)[0] = V[3 * (size_t)fan_corner(F, j) + u], (out)[1] = sgn * V[3 * (size_t)fan_corner(F, j) + w])
  int fan_ok = 1;
  double p0[2], pa[2], pb[2];
  LAM__P2D(0, p0);
  LAM__P2D(1, pa);
  for (int64_t j = 2; j < k && fan_ok; j++) {
    LAM__P2D(j, pb);
    fan_ok = area2(p0, pa, pb) > 0;
    pa[0] = pb[0], pa[1] = pb[1];
  }
  if (fan_ok) return 0;
  if ((*budget -= k * k / 2) < 0) return 1;
  double (*P)[2] = malloc((size_t)k * sizeof *P);
  int32_t *c = malloc((size_t)k * sizeof *c), *idx = malloc((size_t)k * sizeof *idx);
  int32_t *out = malloc(3 * (size_t)(k - 2) * sizeof *out);
  if (!P || !c || !idx || !out) goto done; /* out of memory: the fan stays */
  for (int64_t j = 0; j < k; j++) {
    c[j] = fan_corner(F, j);
    LAM__P2D(j, P[j]);
    idx[j] = (int32_t)j;
  }
#undef LAM__P2D
  /* only a simple polygon is clipped: two edges that cross keep the fan */
  for (int64_t i = 0; i < k; i++)
    for (int64_t j = i + 2; j < k; j++) {
      if (i == 0 && j == k - 1) continue; /* adjacent through corner 0 */
      const double *a = P[i], *b = P[(i + 1) % k], *p = P[j], *q = P[(j + 1) % k];
      if (area2(a, b, p) * area2(a, b, q) < 0 && area2(p, q, a) * area2(p, q, b) < 0) goto done;
    }
  int64_t m = k, no = 0;
  while (m > 3) {
    int64_t ear = -1;
    for (int64_t i = 0; i < m && ear < 0; i++) {
      int32_t a = idx[(i + m - 1) % m], b = idx[i], d = idx[(i + 1) % m];
      if (!(area2(P[a], P[b], P[d]) > 0)) continue; /* reflex or flat */
      int inside = 0;
      int64_t q = 0;
      for (; q < m && !inside; q++) {
        int32_t x = idx[q];
        if (x == a || x == b || x == d) continue;
        inside = area2(P[a], P[b], P[x]) >= 0 && area2(P[b], P[d], P[x]) >= 0 &&
                 area2(P[d], P[a], P[x]) >= 0;
      }
      if ((*budget -= q + 1) < 0) goto done;
      if (!inside) ear = i;
    }
    if (ear < 0) goto done; /* no ear (self-intersecting): the fan stays */
    out[3 * no] = idx[(ear + m - 1) % m];
    out[3 * no + 1] = idx[ear];
    out[3 * no + 2] = idx[(ear + 1) % m];
    no++;
    memmove(idx + ear, idx + ear + 1, (size_t)(m - ear - 1) * sizeof *idx);
    m--;
  }
  out[3 * no] = idx[0], out[3 * no + 1] = idx[1], out[3 * no + 2] = idx[2];
  no++;
  for (int64_t e = 0; e < 3 * no; e++) F[e] = c[out[e]];
  folds = 0;
done:
  free(P);
  free(c);
  free(idx);
  free(out);
  return folds;
}

int lam__tris_grow(lam_ctx *ctx, lam__tris *t, size_t more, const char *name) {
  if (t->n + more <= t->cap) return LAM_OK;
  if (t->n + more > (size_t)INT32_MAX || t->n + more < t->n)
    return LAM_ERROR(ctx, LAM_ECOUNT, "%s: more than %d triangles", name, INT32_MAX);
  size_t cap = t->cap < 1024 ? 1024 : t->cap;
  while (cap < t->n + more) cap *= 2;
  if (cap > (size_t)INT32_MAX) cap = (size_t)INT32_MAX;
  int32_t *F = lam__alloc(ctx, 3 * cap, sizeof *F, "faces");
  if (!F) return LAM_ENOMEM;
  if (t->n) memcpy(F, t->F, 3 * t->n * sizeof *F);
  free(t->F);
  t->F = F;
  t->cap = cap;
  return LAM_OK;
}

int lam__mesh_wrap(lam_ctx *ctx, lam_mesh **out, const char *name, double *V, int64_t nv,
                   lam__tris *t, lam_read_info *info) {
  *out = NULL;
  int st = LAM_OK;
  if (t->n == 0) {
    st = LAM_ERROR(ctx, LAM_EEMPTY, "%s: the file has no faces (%lld vertices)", name,
                   (long long)nv);
    goto cleanup;
  }
  if (nv > INT32_MAX || t->n > (size_t)INT32_MAX) {
    st = LAM_ERROR(ctx, LAM_ECOUNT, "%s: %lld vertices and %zu triangles exceed %d", name,
                   (long long)nv, t->n, INT32_MAX);
    goto cleanup;
  }
  lam_mesh *m = lam__calloc(ctx, 1, sizeof *m, "mesh");
  if (!m) {
    st = LAM_ENOMEM;
    goto cleanup;
  }
  /* give back the slack of the doubling growth */
  if (t->cap > t->n) {
    int32_t *F = realloc(t->F, 3 * t->n * sizeof *F);
    if (F) t->F = F;
  }
  /* work in proportion to the faces read, past a floor that clips a few
   * large polygons anyway (~0.3 s); a 100 MB file of concave 4096-gons
   * stops clipping after ~2 s */
  int64_t budget = 200000000 + 64 * (int64_t)t->n;
  for (size_t k = 0; k < t->npoly; k++)
    if (polygon_triangulate(V, t->F + 3 * (size_t)t->poly[2 * k], t->poly[2 * k + 1], &budget) &&
        info)
      info->polygons_folded++;
  free(t->poly);
  t->poly = NULL;
  t->npoly = t->polycap = 0;
  m->nv = (int32_t)nv;
  m->nf = (int32_t)t->n;
  m->V = V;
  m->F = t->F;
  *out = m;
  t->F = NULL;
  t->n = t->cap = 0;
  return LAM_OK;
cleanup:
  free(V);
  lam__tris_free(t);
  return st;
}

static char *fmt_int(char *p, int64_t v) {
  char tmp[24];
  int n = 0;
  uint64_t u = v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v;
  do {
    tmp[n++] = (char)('0' + u % 10);
    u /= 10;
  } while (u);
  if (v < 0) *p++ = '-';
  while (n) *p++ = tmp[--n];
  return p;
}

void lam__write_text_body(FILE *fp, const lam_mesh *m, const char *vtag, char ftag, int base) {
  /* %.17g round-trips every double exactly */
  for (int32_t i = 0; i < m->nv; i++) {
    const double *v = m->V + 3 * (size_t)i;
    fprintf(fp, "%s%.17g %.17g %.17g\n", vtag, v[0], v[1], v[2]);
  }
  char line[80];
  for (int32_t f = 0; f < m->nf; f++) {
    const int32_t *t = m->F + 3 * (size_t)f;
    char *p = line;
    *p++ = ftag;
    for (int c = 0; c < 3; c++) {
      *p++ = ' ';
      p = fmt_int(p, (int64_t)t[c] + base);
    }
    *p++ = '\n';
    fwrite(line, 1, (size_t)(p - line), fp);
  }
}

/* ---- writing ------------------------------------------------------------- */

/* The writers index V through F and the readers reject NaN: refuse meshes
 * that would make an out-of-bounds read or a file we cannot read back. */
static int lam__check_mesh(lam_ctx *ctx, const lam_mesh *m, const char *path) {
  if (m->nv < 0 || m->nf < 0 || (m->nv && !m->V) || (m->nf && !m->F))
    return LAM_ERROR(ctx, LAM_EINVAL, "%s: invalid mesh (%d vertices, %d faces)", path, m->nv,
                     m->nf);
  for (size_t i = 0; i < 3 * (size_t)m->nf; i++)
    if (m->F[i] < 0 || m->F[i] >= m->nv)
      return LAM_ERROR(ctx, LAM_EINDEX, "%s: face %zu uses vertex %d but the mesh has %d vertices",
                       path, i / 3, m->F[i], m->nv);
  for (size_t i = 0; i < 3 * (size_t)m->nv; i++)
    if (!isfinite(m->V[i]))
      return LAM_ERROR(ctx, LAM_ENONFINITE, "%s: vertex %zu has a non-finite coordinate", path,
                       i / 3);
  return LAM_OK;
}

int lam_mesh_write(lam_ctx *ctx, const lam_mesh *m, const char *path, lam_mesh_format fmt) {
  int st = lam__resolve_fmt(ctx, path, &fmt);
  if (st) return st;
  if ((st = lam__check_mesh(ctx, m, path))) return st;
  lam__atomic a;
  if ((st = lam__atomic_open(ctx, &a, path, 1))) return st;
  switch (fmt) {
  case LAM_FMT_OFF: st = lam__write_off(ctx, m, a.fp); break;
  case LAM_FMT_OBJ: st = lam__write_obj(ctx, m, a.fp); break;
  case LAM_FMT_PLY: st = lam__write_ply(ctx, m, a.fp); break;
  default: st = lam__write_stl(ctx, m, a.fp); break;
  }
  if (st) {
    lam__atomic_abort(&a);
    return st;
  }
  if (ferror(a.fp)) {
    int e = errno ? errno : EIO;
    lam__atomic_abort(&a);
    return LAM_ERROR_BACKEND(ctx, LAM_EIO, e, "%s: writing %s failed: %s", path,
                             lam__fmt_name(fmt), strerror(e));
  }
  return lam__atomic_commit(ctx, &a);
}
