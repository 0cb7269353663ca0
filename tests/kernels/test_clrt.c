/* test_clrt.c — the OpenCL runtime: device selection and its errors, one
 * program build per context, launches of every size (zero included), the
 * zero-copy and copying buffer paths, and the process-wide PoCL environment
 * (empty POCL_CACHE_DIR, thread budget) and the no-platform / no-device
 * errors, the latter in child processes since PoCL and the ICD loader read
 * their environment once per process. */
#define CL_TARGET_OPENCL_VERSION 120
#include "kfix.h"
#include "kernels/clrt.h"

#include <CL/cl.h>
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static char self_exe[4096];

/* The device part of lam_ctx_cl_device_name ("device (platform)"). */
static void device_part(const char *name, char *out, size_t cap) {
  snprintf(out, cap, "%s", name);
  char *p = strstr(out, " (");
  if (p) *p = 0;
}

/* CPU time of this thread in ms: a program build runs in the calling
 * thread (>= 20 ms of clang even from PoCL's cache), and unlike wall time
 * this does not grow when a loaded machine preempts the test. */
static double thread_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

static lam_ctx *ctx_sel(const char *sel) {
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.cl_device = sel;
  lam_ctx *ctx = NULL;
  assert_int_equal(lam_ctx_new(&ctx, &o), LAM_OK);
  return ctx;
}

static void test_build_once(void **state) {
  (void)state;
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_CL);
  assert_string_equal(lam_ctx_cl_device_name(ctx), "");
  double ms = -1;
  int st = lam_ctx_cl_init(ctx, &ms);
  if (st != LAM_OK) fail_msg("cl init: %s", lam_errmsg(ctx));
  assert_true(ms > 0);
  assert_true(strlen(lam_ctx_cl_device_name(ctx)) > 0);
  /* a second init reuses the program: nothing is rebuilt */
  double t0 = thread_ms(), ms2 = -1;
  assert_int_equal(lam_ctx_cl_init(ctx, &ms2), LAM_OK);
  assert_true(thread_ms() - t0 < 5.0);
  assert_true(ms2 == 0.0);
  assert_int_equal(lam_ctx_cl_init(ctx, NULL), LAM_OK);
  lam_ctx_free(ctx);
}

/* $LAMINA_CL_BINARY_CACHE: the first context saves the built program there,
 * the next builds from it; a damaged file falls back to the sources (and
 * is replaced). Kernels give the same bits on every path. */
static int count_programs(const char *dir, char *one, size_t cap) {
  int n = 0;
  DIR *d = opendir(dir);
  struct dirent *e;
  while (d && (e = readdir(d)))
    if (!strncmp(e->d_name, "lamina-program-", 15) && strstr(e->d_name, ".bin") &&
        !strstr(e->d_name, ".tmp")) {
      snprintf(one, cap, "%s/%s", dir, e->d_name);
      n++;
    }
  if (d) closedir(d);
  return n;
}

static kf_geom *geometry_on_fresh_ctx(const lam_mesh *m) {
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_CL);
  kf_geom *g = kf_geom_new(m->nf);
  if (lam_ctx_cl_init(ctx, NULL) != LAM_OK) fail_msg("cl init: %s", lam_errmsg(ctx));
  assert_int_equal(lam__k_geometry(ctx, m->nv, m->V, m->nf, m->F, KF_EPS, KF_COT_MAX, &g->o),
                   LAM_OK);
  lam_ctx_free(ctx);
  return g;
}

static void test_binary_cache(void **state) {
  (void)state;
  lam_mesh *m = fx_cone();
  const char *dir = fx_tmpdir();
  char bin[4400];
  unsetenv("LAMINA_CL_BINARY_CACHE");
  kf_geom *ref = geometry_on_fresh_ctx(m); /* from the sources, nothing saved */
  assert_int_equal(count_programs(dir, bin, sizeof bin), 0);
  setenv("LAMINA_CL_BINARY_CACHE", dir, 1);
  kf_geom *saved = geometry_on_fresh_ctx(m); /* from the sources, saved */
  assert_int_equal(count_programs(dir, bin, sizeof bin), 1);
  struct stat sb;
  assert_int_equal(stat(bin, &sb), 0);
  off_t size = sb.st_size;
  kf_geom *loaded = geometry_on_fresh_ctx(m); /* from the binary */
  assert_int_equal(count_programs(dir, bin, sizeof bin), 1);
  assert_true(kf_geom_maxrel(ref, saved) == 0.0);
  assert_true(kf_geom_maxrel(ref, loaded) == 0.0);
  FILE *f = fopen(bin, "wb"); /* damaged: rebuilt from the sources */
  fputs("not a program", f);
  fclose(f);
  kf_geom *again = geometry_on_fresh_ctx(m);
  assert_true(kf_geom_maxrel(ref, again) == 0.0);
  assert_int_equal(count_programs(dir, bin, sizeof bin), 1);
  assert_int_equal(stat(bin, &sb), 0);
  assert_int_equal(sb.st_size, size);
  unsetenv("LAMINA_CL_BINARY_CACHE");
  kf_geom_free(ref), kf_geom_free(saved), kf_geom_free(loaded), kf_geom_free(again);
  lam_mesh_free(m);
  fx_rmdir(dir);
}

/* The first launch opens the device; init afterwards finds it built. */
static void test_lazy_open(void **state) {
  (void)state;
  lam_mesh *m = fx_cone();
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_CL);
  kf_geom *g = kf_geom_new(m->nf);
  assert_int_equal(lam__k_geometry(ctx, m->nv, m->V, m->nf, m->F, KF_EPS, KF_COT_MAX, &g->o),
                   LAM_OK);
  assert_true(strlen(lam_ctx_cl_device_name(ctx)) > 0);
  double t0 = thread_ms(), ms = -1;
  assert_int_equal(lam_ctx_cl_init(ctx, &ms), LAM_OK);
  assert_true(ms == 0.0 && thread_ms() - t0 < 5.0);
  kf_geom_free(g);
  lam_ctx_free(ctx);
  lam_mesh_free(m);
}

static void test_select_env_nonexistent(void **state) {
  (void)state;
  char dev[256];
  lam_ctx *ok = fx_ctx(LAM_DEVICE_CL);
  assert_int_equal(lam_ctx_cl_init(ok, NULL), LAM_OK);
  device_part(lam_ctx_cl_device_name(ok), dev, sizeof dev);
  lam_ctx_free(ok);

  setenv("LAMINA_CL_DEVICE", "nonexistent", 1);
  lam_ctx *ctx = fx_ctx(LAM_DEVICE_CL);
  assert_int_equal(lam_ctx_cl_init(ctx, NULL), LAM_ECL);
  assert_int_equal(lam_errcode(ctx), LAM_ECL);
  assert_int_equal(lam_errbackend(ctx), CL_DEVICE_NOT_FOUND);
  const char *msg = lam_errmsg(ctx);
  assert_non_null(strstr(msg, "\"nonexistent\""));
  assert_non_null(strstr(msg, "LAMINA_CL_DEVICE"));
  assert_non_null(strstr(msg, dev)); /* the platform list */
  assert_non_null(strstr(msg, "0:0 "));
  assert_non_null(strstr(msg, "--device c"));
  assert_null(strchr(msg, '\n'));
  assert_string_equal(lam_ctx_cl_device_name(ctx), "");
  /* launches on that context fail the same way, and keep failing cleanly */
  lam_mesh *m = fx_cone();
  kf_geom *g = kf_geom_new(m->nf);
  for (int rep = 0; rep < 2; rep++) {
    lam_errclear(ctx);
    assert_int_equal(lam__k_geometry(ctx, m->nv, m->V, m->nf, m->F, KF_EPS, KF_COT_MAX, &g->o),
                     LAM_ECL);
    assert_non_null(strstr(lam_errmsg(ctx), "nonexistent"));
  }
  kf_geom_free(g);
  lam_mesh_free(m);
  lam_ctx_free(ctx);

  /* an explicit option wins over the environment */
  lam_ctx *c2 = ctx_sel("0:0");
  assert_int_equal(lam_ctx_cl_init(c2, NULL), LAM_OK);
  lam_ctx_free(c2);
  unsetenv("LAMINA_CL_DEVICE");
}

static void test_select_option(void **state) {
  (void)state;
  char dev[256], upper[256];
  lam_ctx *ctx = ctx_sel("0:0");
  assert_int_equal(lam_ctx_cl_init(ctx, NULL), LAM_OK);
  device_part(lam_ctx_cl_device_name(ctx), dev, sizeof dev);
  lam_ctx_free(ctx);

  /* case-insensitive substring of "platform device" */
  size_t n = strlen(dev);
  for (size_t i = 0; i <= n; i++)
    upper[i] = (char)(dev[i] >= 'a' && dev[i] <= 'z' ? dev[i] - 32 : dev[i]);
  ctx = ctx_sel(upper);
  assert_int_equal(lam_ctx_cl_init(ctx, NULL), LAM_OK);
  char dev2[256];
  device_part(lam_ctx_cl_device_name(ctx), dev2, sizeof dev2);
  assert_string_equal(dev, dev2);
  lam_ctx_free(ctx);

  const char *bad[] = {"7:3", "0:99", "no such device at all"};
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    ctx = ctx_sel(bad[i]);
    assert_int_equal(lam_ctx_cl_init(ctx, NULL), LAM_ECL);
    assert_non_null(strstr(lam_errmsg(ctx), bad[i]));
    assert_non_null(strstr(lam_errmsg(ctx), dev));
    lam_ctx_free(ctx);
  }
}

static void test_zero_sized(void **state) {
  (void)state;
  lam_ctx *ctx = kf_ctx(LAM_DEVICE_CL);
  const double V[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 5, 5, 5};
  int32_t F[3] = {0};
  kf_geom *g = kf_geom_new(0);
  assert_int_equal(lam__k_geometry(ctx, 4, V, 0, F, KF_EPS, KF_COT_MAX, &g->o), LAM_OK);
  double J[9];
  assert_int_equal(lam__k_jacobian(ctx, 4, V, 0, F, J, J), LAM_OK);
  /* no triangles but four vertices: every b_v is an empty sum */
  int32_t off[5] = {0, 0, 0, 0, 0}, vt[1] = {0};
  double b[12];
  for (int i = 0; i < 12; i++)
    b[i] = NAN;
  assert_int_equal(lam__k_divergence(ctx, 4, 0, off, vt, J, J, b), LAM_OK);
  for (int i = 0; i < 12; i++)
    assert_true(b[i] == 0.0);
  /* and nothing at all */
  assert_int_equal(lam__k_geometry(ctx, 0, V, 0, F, KF_EPS, KF_COT_MAX, &g->o), LAM_OK);
  assert_int_equal(lam__k_divergence(ctx, 0, 0, off, vt, J, J, b), LAM_OK);
  kf_geom_free(g);
}

static void test_bad_launches(void **state) {
  (void)state;
  lam_ctx *ctx = kf_ctx(LAM_DEVICE_CL);
  assert_int_equal(lam__cl_launch(ctx, "lam_no_such_kernel", 4, NULL, 0), LAM_ECL);
  assert_int_equal(lam_errbackend(ctx), CL_INVALID_KERNEL_NAME);
  assert_non_null(strstr(lam_errmsg(ctx), "lam_no_such_kernel"));
  assert_non_null(strstr(lam_errmsg(ctx), "CL_INVALID_KERNEL_NAME"));
  double x = 0;
  lam__clarg a[] = {LAM__IN(&x, sizeof x)};
  assert_int_equal(lam__cl_launch(ctx, "lam_jacobian", 1, a, 1), LAM_EINTERNAL);
  assert_non_null(strstr(lam_errmsg(ctx), "lam_jacobian"));
  /* a mistyped scalar is the backend's error, named */
  int32_t F[3] = {0, 1, 2};
  double V[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0}, G[9] = {0}, J[9];
  char tiny = 0;
  lam__clarg b[] = {LAM__IN(V, sizeof V), LAM__IN(F, sizeof F), LAM__IN(G, sizeof G),
                    LAM__SCALAR(&tiny)};
  assert_int_equal(lam__cl_launch(ctx, "lam_jacobian", 1, b, 4), LAM_ECL);
  assert_non_null(strstr(lam_errmsg(ctx), "CL_INVALID_ARG_SIZE"));
  assert_int_equal(lam_errbackend(ctx), CL_INVALID_ARG_SIZE);
  /* the context stays usable */
  assert_int_equal(lam__k_jacobian(ctx, 3, V, 1, F, G, J), LAM_OK);
}

/* Jacobians computed with host arrays at every alignment (zero copy where
 * PoCL can use the pointer, copies elsewhere) and as INOUT: equal to the C
 * twin bit for bit. */
static void test_alignment_paths(void **state) {
  (void)state;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_bumpy_sphere(NULL, &m, 3, 0.2), LAM_OK);
  size_t nf = (size_t)m->nf, nv = (size_t)m->nv;
  kf_geom *g = kf_geometry(LAM_DEVICE_C, m, KF_EPS, KF_COT_MAX);
  double *Y = kf_rand_array(3 * nv, 7);
  double *Jc = malloc(sizeof(double) * 9 * nf);
  lam_ctx *cctx = kf_ctx(LAM_DEVICE_C), *ctx = kf_ctx(LAM_DEVICE_CL);
  assert_int_equal(lam__k_jacobian(cctx, m->nv, Y, m->nf, m->F, g->o.grad, Jc), LAM_OK);

  const size_t shifts[] = {0, 16, 48, 8, 24}; /* bytes past a 128-byte boundary */
  for (size_t s = 0; s < sizeof shifts / sizeof shifts[0]; s++) {
    size_t sh = shifts[s];
    char *by = NULL, *bg = NULL, *bj = NULL;
    assert_int_equal(posix_memalign((void **)&by, 128, 3 * nv * 8 + 128), 0);
    assert_int_equal(posix_memalign((void **)&bg, 128, 9 * nf * 8 + 128), 0);
    assert_int_equal(posix_memalign((void **)&bj, 128, 9 * nf * 8 + 128), 0);
    double *y = (double *)(by + sh), *gr = (double *)(bg + sh), *J = (double *)(bj + sh);
    memcpy(y, Y, 3 * nv * 8);
    memcpy(gr, g->o.grad, 9 * nf * 8);
    for (size_t i = 0; i < 9 * nf; i++)
      J[i] = NAN;
    assert_int_equal(lam__k_jacobian(ctx, m->nv, y, m->nf, m->F, gr, J), LAM_OK);
    assert_memory_equal(J, Jc, 9 * nf * 8);
    /* INOUT: the kernel overwrites what was there */
    for (size_t i = 0; i < 9 * nf; i++)
      J[i] = 1e300;
    lam__clarg a[] = {LAM__IN(y, 3 * nv * 8), LAM__IN(m->F, 3 * nf * 4), LAM__IN(gr, 9 * nf * 8),
                      LAM__INOUT(J, 9 * nf * 8)};
    assert_int_equal(lam__cl_launch(ctx, "lam_jacobian", nf, a, 4), LAM_OK);
    assert_memory_equal(J, Jc, 9 * nf * 8);
    free(by);
    free(bg);
    free(bj);
  }
  free(Y);
  free(Jc);
  kf_geom_free(g);
  lam_mesh_free(m);
}

/* Sizes around the work-group size: the bulk and the remainder together
 * cover every item exactly once (NaN-filled outputs would show a gap). */
static void test_launch_sizes(void **state) {
  (void)state;
  lam_mesh *m = NULL;
  assert_int_equal(lam_mesh_grid(NULL, &m, 40, 0.3), LAM_OK); /* 3042 faces */
  const int32_t sizes[] = {1, 7, 255, 256, 257, 511, 1024, 1025, 3041};
  for (size_t s = 0; s < sizeof sizes / sizeof sizes[0]; s++) {
    assert_true(sizes[s] <= m->nf);
    lam_mesh *sub = fx_from_arrays(m->nv, m->V, sizes[s], m->F);
    kf_geom *a = kf_geometry(LAM_DEVICE_CL, sub, KF_EPS, KF_COT_MAX);
    kf_geom *b = kf_geometry(LAM_DEVICE_C, sub, KF_EPS, KF_COT_MAX);
    for (int32_t f = 0; f < sub->nf; f++)
      assert_true(isfinite(a->o.area[f]));
    assert_true(kf_geom_maxrel(a, b) == 0.0);
    kf_geom_free(a);
    kf_geom_free(b);
    lam_mesh_free(sub);
  }
  lam_mesh_free(m);
}

/* ---- child processes: PoCL reads its environment once per process ---- */

static int child_empty_cache(void) {
  /* an empty POCL_CACHE_DIR would abort PoCL; the runtime unsets it */
  setenv("POCL_CACHE_DIR", "", 1);
  lam_ctx *ctx = NULL;
  if (lam_ctx_new(&ctx, NULL) != LAM_OK) return 10;
  int st = lam_ctx_cl_init(ctx, NULL);
  if (st != LAM_OK) {
    fprintf(stderr, "%s\n", lam_errmsg(ctx));
    return 11;
  }
  if (getenv("POCL_CACHE_DIR")) return 12;
  lam_ctx_free(ctx);
  return 0;
}

static cl_uint pocl_compute_units(void) {
  cl_platform_id p;
  cl_uint np = 0, cu = 0;
  cl_device_id d;
  if (clGetPlatformIDs(1, &p, &np) != CL_SUCCESS || np == 0) return 0;
  if (clGetDeviceIDs(p, CL_DEVICE_TYPE_CPU, 1, &d, NULL) != CL_SUCCESS) return 0;
  clGetDeviceInfo(d, CL_DEVICE_MAX_COMPUTE_UNITS, sizeof cu, &cu, NULL);
  return cu;
}

/* threads=1: PoCL must run one thread; a second context asking for more
 * cannot change it (first wins); a preset variable is never overridden. */
static int child_threads(int preset) {
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.threads = 1;
  lam_ctx *a = NULL, *b = NULL;
  if (lam_ctx_new(&a, &o) != LAM_OK) return 20;
  if (lam_ctx_cl_init(a, NULL) != LAM_OK) return 21;
  const char *env = getenv("POCL_MAX_PTHREAD_COUNT");
  if (!env || strcmp(env, preset ? "2" : "1") != 0) return 22;
  if (pocl_compute_units() != (preset ? 2u : 1u)) return 23;
  o.threads = 2;
  if (lam_ctx_new(&b, &o) != LAM_OK || lam_ctx_cl_init(b, NULL) != LAM_OK) return 24;
  env = getenv("POCL_MAX_PTHREAD_COUNT");
  if (!env || strcmp(env, preset ? "2" : "1") != 0) return 25;
  lam_ctx_free(a);
  lam_ctx_free(b);
  return 0;
}

/* No platform (the ICD loader finds no vendor file) or a platform without
 * devices (PoCL with an unwritable cache): LAM_ECL, one line, the hint. */
static int child_no_platform(int which) {
  lam_ctx *ctx = NULL;
  if (lam_ctx_new(&ctx, NULL) != LAM_OK) return 30;
  if (lam_ctx_cl_init(ctx, NULL) != LAM_ECL) return 31;
  const char *msg = lam_errmsg(ctx);
  printf("%s\n", msg);
  if (!strstr(msg, "--device c") || strchr(msg, '\n')) return 32;
  if (which == 0 && (lam_errbackend(ctx) != -1001 || !strstr(msg, "no OpenCL platform"))) return 33;
  if (which == 1 && (lam_errbackend(ctx) != CL_DEVICE_NOT_FOUND || !strstr(msg, "(no devices)") ||
                     !strstr(msg, "POCL_CACHE_DIR")))
    return 34;
  /* launches fail the same way, without crashing */
  double V[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0}, G[9] = {0}, J[9];
  int32_t F[3] = {0, 1, 2};
  if (lam__k_jacobian(ctx, 3, V, 1, F, G, J) != LAM_ECL) return 35;
  lam_ctx_free(ctx);
  return 0;
}

/* Runs this program with `mode` and the environment variable `name` set
 * to `value` (NULL: unset); returns its exit status. */
static int run_child(const char *mode, const char *name, const char *value) {
  pid_t pid = fork();
  assert_true(pid >= 0);
  if (pid == 0) {
    if (value)
      setenv(name, value, 1);
    else
      unsetenv(name);
    execl(self_exe, self_exe, mode, (char *)NULL);
    _exit(127);
  }
  int status = 0;
  assert_int_equal(waitpid(pid, &status, 0), pid);
  if (!WIFEXITED(status)) fail_msg("child %s died by signal %d", mode, WTERMSIG(status));
  return WEXITSTATUS(status);
}

static void mkdir_p(const char *path) {
  char buf[8192];
  snprintf(buf, sizeof buf, "%s", path);
  for (char *p = buf + 1; *p; p++)
    if (*p == '/') {
      *p = 0;
      mkdir(buf, 0777);
      *p = '/';
    }
  mkdir(buf, 0777);
}

static void test_env_empty_cache_dir(void **state) {
  (void)state;
  /* With POCL_CACHE_DIR unset PoCL caches in $XDG_CACHE_HOME/pocl/kcache:
   * make that this test's own (warm) cache folder, or a temporary one. */
  const char *pc = getenv("POCL_CACHE_DIR");
  char xdg[4096], link[4200];
  const char *tmp = NULL;
  if (pc && *pc && pc[0] == '/') {
    snprintf(link, sizeof link, "%s/xdg/pocl", pc);
    mkdir_p(link);
    snprintf(xdg, sizeof xdg, "%s/xdg", pc);
    snprintf(link, sizeof link, "%s/pocl/kcache", xdg);
    if (symlink(pc, link) != 0) assert_int_equal(access(link, F_OK), 0);
  } else {
    snprintf(xdg, sizeof xdg, "%s", tmp = fx_tmpdir());
  }
  const char *old = getenv("XDG_CACHE_HOME");
  char *saved = old ? strdup(old) : NULL;
  setenv("XDG_CACHE_HOME", xdg, 1);
  int rc = run_child("--child-empty-cache", "POCL_MAX_PTHREAD_COUNT", NULL);
  if (saved)
    setenv("XDG_CACHE_HOME", saved, 1);
  else
    unsetenv("XDG_CACHE_HOME");
  free(saved);
  if (tmp) fx_rmdir(tmp);
  assert_int_equal(rc, 0);
}

static void test_env_threads(void **state) {
  (void)state;
  assert_int_equal(run_child("--child-threads", "POCL_MAX_PTHREAD_COUNT", NULL), 0);
  assert_int_equal(run_child("--child-threads-preset", "POCL_MAX_PTHREAD_COUNT", "2"), 0);
}

static void test_no_platform_no_device(void **state) {
  (void)state;
  const char *empty = fx_tmpdir();
  assert_int_equal(run_child("--child-no-platform", "OCL_ICD_VENDORS", empty), 0);
  fx_rmdir(empty);
  assert_int_equal(run_child("--child-no-device", "POCL_CACHE_DIR", "/proc/lamina-unwritable"), 0);
}

int main(int argc, char **argv) {
  if (argc > 1 && strcmp(argv[1], "--child-empty-cache") == 0) return child_empty_cache();
  if (argc > 1 && strcmp(argv[1], "--child-threads") == 0) return child_threads(0);
  if (argc > 1 && strcmp(argv[1], "--child-threads-preset") == 0) return child_threads(1);
  if (argc > 1 && strcmp(argv[1], "--child-no-platform") == 0) return child_no_platform(0);
  if (argc > 1 && strcmp(argv[1], "--child-no-device") == 0) return child_no_platform(1);
  ssize_t n = readlink("/proc/self/exe", self_exe, sizeof self_exe - 1);
  if (n <= 0) return 1;
  self_exe[n] = 0;
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_env_empty_cache_dir),
      cmocka_unit_test(test_env_threads),
      cmocka_unit_test(test_no_platform_no_device),
      cmocka_unit_test(test_build_once),
      cmocka_unit_test(test_lazy_open),
      cmocka_unit_test(test_binary_cache),
      cmocka_unit_test(test_select_env_nonexistent),
      cmocka_unit_test(test_select_option),
      cmocka_unit_test(test_zero_sized),
      cmocka_unit_test(test_bad_launches),
      cmocka_unit_test(test_alignment_paths),
      cmocka_unit_test(test_launch_sizes),
  };
  return cmocka_run_group_tests(tests, NULL, kf_ctx_teardown);
}
