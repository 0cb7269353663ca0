/* fixtures.c — see fixtures.h. */
#include "fixtures.h"

#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

lam_ctx *fx_ctx(lam_device dev) {
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.device = dev;
  lam_ctx *ctx = NULL;
  assert_int_equal(lam_ctx_new(&ctx, &o), LAM_OK);
  return ctx;
}

lam_mesh *fx_from_arrays(int32_t nv, const double *V, int32_t nf, const int32_t *F) {
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_new(NULL, &m, nv, nf), LAM_OK);
  memcpy(m->V, V, sizeof(double) * 3 * (size_t)nv);
  memcpy(m->F, F, sizeof(int32_t) * 3 * (size_t)nf);
  return m;
}

static lam_mesh *fx_ring(double h) {
  double V[7 * 3] = {0, 0, h};
  int32_t F[6 * 3];
  for (int k = 0; k < 6; k++) {
    V[3 * (k + 1)] = cos(k * 3.14159265358979323846 / 3);
    V[3 * (k + 1) + 1] = sin(k * 3.14159265358979323846 / 3);
    V[3 * (k + 1) + 2] = 0;
    F[3 * k] = 0;
    F[3 * k + 1] = k + 1;
    F[3 * k + 2] = (k + 1) % 6 + 1;
  }
  return fx_from_arrays(7, V, 6, F);
}
lam_mesh *fx_one_ring(void) { return fx_ring(0); }
lam_mesh *fx_cone(void) { return fx_ring(0.7); }

lam_mesh *fx_nm_vertex(void) {
  const double V[] = {0, 0, 0, 1, 0, 0, 1, 1, 0, -1, 0, 0.1, -1, -1, 0.2};
  const int32_t F[] = {0, 1, 2, 0, 3, 4};
  return fx_from_arrays(5, V, 2, F);
}

lam_mesh *fx_nm_edge(void) {
  const double V[] = {0, 0, 0, 1, 0, 0, 0.5, 1, 0, 0.5, -1, 0, 0.5, 0, 1};
  const int32_t F[] = {0, 1, 2, 1, 0, 3, 0, 1, 4};
  return fx_from_arrays(5, V, 3, F);
}

lam_mesh *fx_two_comp(void) {
  const double V[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1,
                      3, 0, 0, 4, 0, 0, 3, 1, 0, 3, 0, 1};
  const int32_t F[] = {0, 2, 1, 0, 1, 3, 1, 2, 3, 0, 3, 2,
                       4, 6, 5, 4, 5, 7, 5, 6, 7, 4, 7, 6};
  return fx_from_arrays(8, V, 8, F);
}

lam_mesh *fx_slivers(void) {
  /* see fixtures.h: faces 0 and 3 are flat, face 7 repeats an index */
  const double V[] = {0, 0, 0, 1, 0, 0, 2, 0, 0,
                      0, 1, 0, 1, 1e-9, 0, 2, 1, 0,
                      0, 2, 0, 1, 2, 0};
  const int32_t F[] = {0, 1, 4, 0, 4, 3, 1, 2, 5, 1, 5, 4,
                       3, 4, 7, 3, 7, 6, 4, 5, 7, 1, 4, 4};
  return fx_from_arrays(8, V, 8, F);
}

const char *fx_cgal_path(const char *name) {
  static char buf[4096];
  snprintf(buf, sizeof buf, "%s/%s", LAM_CGAL_DATA, name);
  return buf;
}

const char *fx_data_path(const char *name) {
  static char buf[4096];
  snprintf(buf, sizeof buf, "%s/%s", LAM_TEST_DATA, name);
  return buf;
}

lam_mesh *fx_cgal(const char *name) {
  const char *path = fx_cgal_path(name);
  if (access(path, R_OK) != 0) {
    const char *skip = getenv("LAMINA_SKIP_CGAL");
    if (skip && strcmp(skip, "1") == 0) return NULL;
    fail_msg("CGAL mesh %s missing (run ./setup.sh, which installs libcgal-demo, "
             "or set LAMINA_SKIP_CGAL=1)", path);
  }
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_C);
  lam_mesh *m = NULL;
  int st = lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL);
  if (st < 0) fail_msg("reading %s: %s", path, lam_errmsg(ctx));
  lam_ctx_free(ctx);
  return m;
}

const char *fx_tmpdir(void) {
  static char bufs[8][4096];
  static int slot;
  char *b = bufs[slot++ % 8];
  const char *t = getenv("TMPDIR");
  snprintf(b, 4096, "%s/lamina-test-XXXXXX", t && *t ? t : "/tmp");
  assert_non_null(mkdtemp(b));
  return b;
}

void fx_rmdir(const char *dir) {
  DIR *d = opendir(dir);
  if (!d) return;
  struct dirent *e;
  char p[8192];
  while ((e = readdir(d))) {
    if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
    snprintf(p, sizeof p, "%s/%s", dir, e->d_name);
    struct stat s;
    if (lstat(p, &s) == 0 && S_ISDIR(s.st_mode)) fx_rmdir(p);
    else unlink(p);
  }
  closedir(d);
  rmdir(dir);
}

int fx_dir_count(const char *dir) {
  DIR *d = opendir(dir);
  if (!d) return -1;
  int n = 0;
  struct dirent *e;
  while ((e = readdir(d)))
    if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) n++;
  closedir(d);
  return n;
}

double fx_maxabs(const double *a, const double *b, size_t n) {
  double m = 0;
  for (size_t i = 0; i < n; i++) {
    double d = fabs(a[i] - b[i]);
    if (!(d <= m)) m = d; /* NaN propagates as the max */
  }
  return m;
}

double fx_maxrel(const double *a, const double *b, size_t n) {
  double s = 1;
  for (size_t i = 0; i < n; i++) if (fabs(b[i]) > s) s = fabs(b[i]);
  return fx_maxabs(a, b, n) / s;
}

lam_ctx *fx_ctx_state(void **state) {
  lam_device dev = *(const lam_device *)*state;
  lam_ctx *ctx = fx_ctx(dev);
  if (dev == LAM_DEVICE_CL) {
    int st = lam_ctx_cl_init(ctx, NULL);
    if (st != LAM_OK) fail_msg("OpenCL device unavailable: %s", lam_errmsg(ctx));
  }
  return ctx;
}

lam_domain *fx_domain(lam_ctx *ctx, const lam_mesh *m, const lam_domain_opts *o) {
  lam_domain *d = NULL;
  int st = lam_domain_new(ctx, &d, m, o);
  if (st < 0) fail_msg("lam_domain_new: %s (%s)", lam_strerror(st), lam_errmsg(ctx));
  assert_non_null(d);
  return d;
}

double fx_urand(unsigned *s) {
  *s = *s * 1103515245u + 12345u;
  return ((*s >> 8) & 0xffffff) / (double)0x1000000 * 2 - 1;
}

void fx_smooth_field(const lam_mesh *m, double *Y) {
  for (int32_t v = 0; v < m->nv; v++) {
    const double *p = m->V + 3 * (size_t)v;
    Y[3 * v] = sin(2 * p[0]) + p[1] * p[2];
    Y[3 * v + 1] = cos(p[1] + p[2]) - 0.5 * p[0];
    Y[3 * v + 2] = p[0] * p[0] - p[2] + 0.3 * sin(3 * p[1]);
  }
}

lam_mesh *fx_needle_grid(lam_ctx *ctx) {
  lam_mesh *m = NULL;
  const double h = 1.0 / 8;
  assert_int_equal(lam_mesh_grid(ctx, &m, 9, 0.0), LAM_OK);
  for (int32_t v = 0; v < m->nv; v++) {
    double *p = m->V + 3 * (size_t)v;
    if (v / 9 == 4) {
      p[0] += h / 2;
      p[1] = 5 * h - 1e-4 + 1e-5 * (v % 3);
    }
  }
  return m;
}
