/* args.c — parsing and reporting helpers shared by every `lamina` command
 * (numbers, lists, region specs, contexts, error lines). */
#define _DEFAULT_SOURCE /* realpath */
#include "cli.h"
#include "engine/internal.h" /* lam__oneline */
#include "io/mesh_io.h"        /* lam__mesh_format_of */

#include <errno.h>
#include <fcntl.h>
#include <float.h>
#include <libgen.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

/* Plain decimal text: a sign or a digit first (strtol and strtod would skip
 * blanks, and strtod reads hex: neither is what a user typing a count or a
 * weight meant). */
static int lam__plain_number(const char *s) {
  const char *d = *s == '-' || *s == '+' ? s + 1 : s;
  return (*d >= '0' && *d <= '9') || (*d == '.' && d[1] >= '0' && d[1] <= '9')
             ? !(d[0] == '0' && (d[1] == 'x' || d[1] == 'X'))
             : 0;
}

int lam_cli_parse_long(const char *s, long lo, long hi, long *out) {
  char *end;
  errno = 0;
  long v = strtol(s, &end, 10);
  if (!lam__plain_number(s) || *end || errno || v < lo || v > hi) return -1;
  *out = v;
  return 0;
}

int lam_cli_parse_double(const char *s, double *out) {
  char *end;
  errno = 0;
  double v = strtod(s, &end);
  /* ERANGE on underflow too: a subnormal (or a value that rounds to 0) is
   * still the number typed, to the precision a double has */
  int under = errno == ERANGE && fabs(v) < DBL_MIN;
  if (!lam__plain_number(s) || *end || (errno && !under) || !isfinite(v)) return -1;
  *out = v;
  return 0;
}

/* Exactly n comma-separated finite numbers. */
int lam_cli_parse_doubles(const char *s, double *v, int n) {
  char buf[512];
  if (strlen(s) >= sizeof buf) return -1;
  strcpy(buf, s);
  char *p = buf;
  for (int k = 0; k < n; k++) {
    char *c = strchr(p, ',');
    if ((c != NULL) != (k + 1 < n)) return -1;
    if (c) *c = 0;
    if (lam_cli_parse_double(p, &v[k])) return -1;
    p = c ? c + 1 : p;
  }
  return 0;
}

/* Comma-separated non-negative integers; *out is the caller's (free()). */
int lam_cli_parse_int_list(const char *s, int **out, int *n) {
  *out = NULL;
  *n = 0;
  size_t cnt = 1;
  for (const char *p = s; *p; p++)
    cnt += *p == ',';
  int *v = malloc(cnt * sizeof *v);
  if (!v) return -1;
  const char *p = s;
  for (size_t k = 0; k < cnt; k++) {
    const char *c = strchr(p, ',');
    size_t len = c ? (size_t)(c - p) : strlen(p);
    char tmp[32];
    long x;
    if (len == 0 || len >= sizeof tmp) goto bad;
    memcpy(tmp, p, len);
    tmp[len] = 0;
    if (lam_cli_parse_long(tmp, 0, 1 << 20, &x)) goto bad;
    v[k] = (int)x;
    p = c ? c + 1 : p + len;
  }
  *out = v;
  *n = (int)cnt;
  return 0;
bad:
  free(v);
  return -1;
}

/* "J=VALUE" */
int lam_cli_parse_assign(const char *s, int *j, double *val) {
  const char *eq = strchr(s, '=');
  char tmp[32];
  long x;
  if (!eq || (size_t)(eq - s) >= sizeof tmp || eq == s) return -1;
  memcpy(tmp, s, (size_t)(eq - s));
  tmp[eq - s] = 0;
  if (lam_cli_parse_long(tmp, 0, 1 << 20, &x) || lam_cli_parse_double(eq + 1, val)) return -1;
  *j = (int)x;
  return 0;
}

int lam_cli_ends_with(const char *s, const char *suffix) {
  size_t a = strlen(s), b = strlen(suffix);
  if (a < b) return 0;
  for (size_t i = 0; i < b; i++) {
    char c = s[a - b + i];
    if (c >= 'A' && c <= 'Z') c = (char)(c - 'A' + 'a');
    if (c != suffix[i]) return 0;
  }
  return 1;
}

void lam_cli_resolve_dir(const char *dir, char *out, size_t n) {
  char probe[PATH_MAX], res[PATH_MAX];
  snprintf(probe, sizeof probe, "%s", dir);
  while (!realpath(*probe ? probe : "/", res)) {
    char *sl = strrchr(probe, '/');
    if (sl) {
      *sl = 0;
      continue;
    }
    /* a relative folder none of whose parts exists: under the working one */
    if (!realpath(".", res)) snprintf(res, sizeof res, ".");
    snprintf(out, n, "%s/%s", res, dir);
    return;
  }
  snprintf(out, n, "%s%s", strcmp(res, "/") ? res : "", dir + strlen(probe));
}

/* path with its folder resolved */
static void lam__file_key(const char *path, char *key, size_t n) {
  char d[PATH_MAX], b[PATH_MAX], r[PATH_MAX];
  snprintf(d, sizeof d, "%s", path);
  snprintf(b, sizeof b, "%s", path);
  lam_cli_resolve_dir(dirname(d), r, sizeof r);
  snprintf(key, n, "%s/%s", r, basename(b));
}

void lam_cli_file_of(const char *path, lam_cli_file *f) {
  struct stat sb;
  f->exists = stat(path, &sb) == 0;
  f->dev = f->exists ? sb.st_dev : 0;
  f->ino = f->exists ? sb.st_ino : 0;
  lam__file_key(path, f->key, sizeof f->key);
}

int lam_cli_file_is(const lam_cli_file *f, const char *path) {
  struct stat sb;
  int exists = stat(path, &sb) == 0;
  if (exists != f->exists) return 0;
  if (exists) return f->dev == sb.st_dev && f->ino == sb.st_ino;
  char key[sizeof f->key]; /* two names of files still to be made */
  lam__file_key(path, key, sizeof key);
  return !strcmp(f->key, key);
}

int lam_cli_same_file(const char *a, const char *b) {
  lam_cli_file f;
  lam_cli_file_of(a, &f);
  return lam_cli_file_is(&f, b);
}

int lam_cli_check_stack_out(const char *cmd, const char *out) {
  if (lam_cli_ends_with(out, ".h5")) return 0;
  return lam_cli_usage_error(cmd, "-o '%s': a stack file is HDF5 and its name must end in .h5",
                             out);
}

int lam_cli_vtkhdf_case(const char *name) {
  size_t n = strlen(name);
  return lam_cli_ends_with(name, ".hdf") && strcmp(name + n - 4, ".hdf") != 0;
}

int lam_cli_check_surface_out(const char *cmd, const char *opt, const char *out) {
  if (lam_cli_vtkhdf_case(out))
    return lam_cli_usage_error(cmd, "%s '%s': " LAM_CLI_VTKHDF_CASE, opt, out);
  if (lam_cli_ends_with(out, ".hdf") || lam__mesh_format_of(out) != LAM_FMT_AUTO) return 0;
  return lam_cli_usage_error(cmd, "%s '%s': the name must end in .off, .obj, .ply, .stl or .hdf "
                             "(VTKHDF, for ParaView)", opt, out);
}

/* Makes the context of a command. */
int lam_cli_make_ctx(const char *cmd, const lam_cli_common *c, lam_ctx **ctx) {
  int st = lam_ctx_new(ctx, &c->ctx);
  if (st) return lam_cli_fail(cmd, *ctx, st);
  return LAM_EXIT_OK;
}

void lam_cli_common_init(lam_cli_common *c) {
  lam_ctx_opts_default(&c->ctx);
  c->ctx.blas_release = 1; /* one thread of control calls the BLAS */
  lam_solver_opts_default(&c->solver);
}

/* Prints "lamina CMD: FILE: <ctx message>" for errors whose message does not
 * name the file (operations on data already read); returns the exit code. */
int lam_cli_fail_file(const char *cmd, const char *file, lam_ctx *ctx, int status) {
  const char *msg = lam_errmsg(ctx);
  char f[PATH_MAX];
  snprintf(f, sizeof f, "%s", file);
  lam__oneline(f);
  fprintf(stderr, "lamina %s: %s: %s\n", cmd, f, *msg ? msg : lam_strerror(status));
  return lam_cli_exit_code(status);
}

int lam_cli_edit_lock(const char *cmd, const char *path) {
  for (int tries = 0; tries < 1000; tries++) {
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) return -1;
    if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
      if (tries == 0) fprintf(stderr, "lamina %s: waiting for another edit of %s\n", cmd, path);
      if (flock(fd, LOCK_EX) != 0) {
        close(fd);
        return -1;
      }
    }
    struct stat a, b;
    if (fstat(fd, &a) == 0 && stat(path, &b) == 0 && a.st_dev == b.st_dev && a.st_ino == b.st_ino)
      return fd;
    close(fd); /* replaced while we waited: lock the new file */
  }
  return -1;
}

/* Prints a warning's message as a note (the command still succeeds). */
void lam_cli_note(const char *cmd, lam_ctx *ctx, int st) {
  if (st > 0) fprintf(stderr, "lamina %s: note: %s\n", cmd, lam_errmsg(ctx));
}

void lam_cli_note_defects(const char *cmd, lam_ctx *ctx, const char *path, const lam_mesh *m) {
  lam_mesh_report r;
  if (lam_mesh_check(ctx, m, &r) != LAM_OK) return; /* only a note: say nothing */
  if (!r.nonmanifold_edges && !r.nonmanifold_vertices && !r.duplicate_faces &&
      !r.inconsistent_edges)
    return;
  fprintf(stderr, "lamina %s: note: %s is not a clean manifold (", cmd, path);
  const char *sep = "";
  if (r.nonmanifold_edges) {
    fprintf(stderr, "%d non-manifold edges, the first %d-%d", (int)r.nonmanifold_edges,
            (int)r.first_nm_edge[0][0], (int)r.first_nm_edge[0][1]);
    sep = "; ";
  }
  if (r.nonmanifold_vertices) {
    fprintf(stderr, "%s%d non-manifold vertices, the first %d", sep, (int)r.nonmanifold_vertices,
            (int)r.first_nm_vertex[0]);
    sep = "; ";
  }
  if (r.duplicate_faces) {
    fprintf(stderr, "%s%d duplicate faces, the first %d", sep, (int)r.duplicate_faces,
            (int)r.first_duplicate[0]);
    sep = "; ";
  }
  if (r.inconsistent_edges) fprintf(stderr, "%s%d edges with inconsistent orientation", sep,
                                    (int)r.inconsistent_edges);
  fprintf(stderr, "): it is processed as a set of triangles, the vertices of non-manifold edges "
                  "held by the smoothers; `lamina info %s` lists the defects\n", path);
}

int lam_cli_parse_region(const char *spec, lam_region *r, const char **ids_path) {
  memset(r, 0, sizeof *r);
  *ids_path = NULL;
  const char *colon = strchr(spec, ':');
  if (!colon || !colon[1]) return -1;
  size_t klen = (size_t)(colon - spec);
  const char *v = colon + 1;
  double x[6];
  if (klen == 6 && !strncmp(spec, "sphere", 6)) {
    if (lam_cli_parse_doubles(v, x, 4) || x[3] < 0) return -1;
    r->kind = LAM_REGION_SPHERE;
    memcpy(r->center, x, sizeof r->center);
    r->radius = x[3];
  } else if (klen == 3 && !strncmp(spec, "box", 3)) {
    if (lam_cli_parse_doubles(v, x, 6) || x[0] > x[3] || x[1] > x[4] || x[2] > x[5]) return -1;
    r->kind = LAM_REGION_BOX;
    memcpy(r->lo, x, sizeof r->lo);
    memcpy(r->hi, x + 3, sizeof r->hi);
  } else if (klen == 8 && !strncmp(spec, "geodesic", 8)) {
    long seed;
    const char *comma = strchr(v, ',');
    char tmp[32];
    if (!comma || (size_t)(comma - v) >= sizeof tmp) return -1;
    memcpy(tmp, v, (size_t)(comma - v));
    tmp[comma - v] = 0;
    if (lam_cli_parse_long(tmp, 0, INT32_MAX, &seed) || lam_cli_parse_double(comma + 1, &x[0]) ||
        x[0] < 0)
      return -1;
    r->kind = LAM_REGION_GEODESIC;
    r->seed = (int32_t)seed;
    r->radius = x[0];
  } else if (klen == 5 && !strncmp(spec, "faces", 5)) {
    r->kind = LAM_REGION_FACES;
    *ids_path = v;
  } else if (klen == 8 && !strncmp(spec, "vertices", 8)) {
    r->kind = LAM_REGION_VERTICES;
    *ids_path = v;
  } else {
    return -1;
  }
  return 0;
}

int lam_cli_parse_deform_mode(const char *s, lam_deform_mode *mode) {
  static const char *const names[] = {"area", "none", "linear"};
  for (int k = 0; k < 3; k++)
    if (!strcmp(s, names[k])) {
      *mode = (lam_deform_mode)k;
      return 0;
    }
  return -1;
}

int lam_cli_write_surface(lam_ctx *ctx, const lam_mesh *m, const char *path) {
  return lam_cli_ends_with(path, ".hdf") ? lam_vtkhdf_write(ctx, m, path)
                                         : lam_mesh_write(ctx, m, path, LAM_FMT_AUTO);
}

int lam_cli_levels_use(const char *cmd, const char *stack_path, const int *levels, int n,
                       int nl, uint8_t **use) {
  if (!(*use = calloc((size_t)nl + 1, 1))) {
    fprintf(stderr, "lamina %s: out of memory\n", cmd);
    return LAM_EXIT_INTERNAL;
  }
  for (int k = 0; k < n; k++) {
    if (levels[k] >= nl) {
      fprintf(stderr, "lamina %s: --levels: level %d out of range (%s has %d levels)\n", cmd,
              levels[k], stack_path, nl);
      free(*use);
      *use = NULL;
      return LAM_EXIT_USAGE;
    }
    if ((*use)[levels[k]]) {
      fprintf(stderr, "lamina %s: --levels: level %d is listed twice\n", cmd, levels[k]);
      free(*use);
      *use = NULL;
      return LAM_EXIT_USAGE;
    }
    (*use)[levels[k]] = 1;
  }
  return 0;
}
