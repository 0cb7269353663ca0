/*
 * bench/kernels.c — the foundation kernels (geometry, Jacobian, divergence)
 * in OpenCL on PoCL against their plain-C twins (OpenMP), on a ~1.3M-face
 * icosphere (level 8) and CGAL's bunny00.
 *
 * Reported, all measured in this run:
 *  - program build time: cold (fresh POCL_CACHE_DIR) and warm (PoCL's disk
 *    cache filled), and the first launch of each kernel (PoCL compiles a
 *    work-group function per local size), each in a fresh process;
 *  - per kernel and thread count (1, 2): ns per triangle, median and min of
 *    --reps runs after 2 warm-ups, the C twin and OpenCL (a full lam__k_*
 *    call: buffer wrapping, launch, map/unmap) alternating with a short
 *    pause between runs (OpenMP's idle threads spin for a while after a
 *    parallel region and would steal PoCL's cores), their speed ratio (C time
 *    / CL time; the target is >= 0.8), and the compulsory bytes each kernel
 *    moves per second as a fraction of a STREAM triad measured in the same
 *    process at the same thread count.
 * PoCL reads POCL_MAX_PTHREAD_COUNT once per process, so every thread count
 * (and each build measurement) runs in a child process: this program
 * re-executes itself with a hidden mode argument.
 *
 * usage: bench_kernels [--reps N] [--level L] [--mesh FILE.off] [--threads T]
 *                      [--pause-us U]
 *   --reps: timed runs per kernel and device (default 7, at least 5)
 *   --level: icosphere level (default 8 = 1310720 faces)
 *   --mesh:  a mesh file (default <build>/cgal-data/data/meshes/bunny00.off)
 *   --threads: measure only this thread count (default 1 and 2)
 *   --pause-us: pause before each timed run (default 1000)
 */
#include "kernels/kernels.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "bench.h"

static char self_exe[4096];

static double median(double *v, int n) {
  qsort(v, (size_t)n, sizeof *v, bench_cmp_double);
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

static void *xmalloc(size_t n) {
  void *p = malloc(n ? n : 1);
  if (!p) {
    fprintf(stderr, "bench_kernels: out of memory (%zu bytes)\n", n);
    exit(2);
  }
  return p;
}

/* STREAM triad a = b + s c over 3 x 128 MB, best of 5, bytes/ns (= GB/s),
 * counted as STREAM does (24 bytes per element, no write-allocate). */
static double stream_triad(int threads) {
  size_t n = 16u << 20;
  double *a = xmalloc(n * sizeof *a), *b = xmalloc(n * sizeof *b), *c = xmalloc(n * sizeof *c);
#pragma omp parallel for schedule(static) num_threads(threads)
  for (size_t i = 0; i < n; i++) {
    a[i] = 0;
    b[i] = 1;
    c[i] = 2;
  }
  double best = 1e300;
  for (int r = 0; r < 5; r++) {
    double t0 = lam__now_ms();
#pragma omp parallel for schedule(static) num_threads(threads)
    for (size_t i = 0; i < n; i++)
      a[i] = b[i] + 3.0 * c[i];
    double t = lam__now_ms() - t0;
    if (t < best) best = t;
  }
  volatile double sink = a[n / 2];
  (void)sink;
  free(a);
  free(b);
  free(c);
  return 24.0 * (double)n / (best * 1e6);
}

/* vertex -> triangle incidence as lam_topology lays it out (3f+c entries,
 * increasing f per vertex): a counting sort. */
static void incidence(const lam_mesh *m, int32_t **off_out, int32_t **vt_out) {
  int32_t *off = calloc((size_t)m->nv + 1, sizeof *off);
  int32_t *fill = calloc((size_t)m->nv + 1, sizeof *fill);
  int32_t *vt = xmalloc(sizeof *vt * 3 * (size_t)m->nf);
  if (!off || !fill) exit(2);
  for (size_t i = 0; i < 3 * (size_t)m->nf; i++)
    off[m->F[i] + 1]++;
  for (int32_t v = 0; v < m->nv; v++)
    off[v + 1] += off[v];
  for (size_t i = 0; i < 3 * (size_t)m->nf; i++) {
    int32_t v = m->F[i];
    vt[off[v] + fill[v]++] = (int32_t)i;
  }
  free(fill);
  *off_out = off;
  *vt_out = vt;
}

typedef struct bufs {
  lam__geom_out o;
  double *J, *W, *b;
  int32_t *vt_off, *vt;
} bufs;

static void bufs_alloc(bufs *B, const lam_mesh *m) {
  size_t nf = (size_t)m->nf, nv = (size_t)m->nv;
  B->o.area = xmalloc(8 * nf);
  B->o.normal = xmalloc(24 * nf);
  B->o.grad = xmalloc(72 * nf);
  B->o.frame = xmalloc(72 * nf);
  B->o.cot = xmalloc(24 * nf);
  B->o.g = xmalloc(72 * nf);
  B->o.flags = xmalloc(nf);
  B->J = xmalloc(72 * nf);
  B->W = xmalloc(72 * nf);
  B->b = xmalloc(24 * nv);
  incidence(m, &B->vt_off, &B->vt);
  /* a W that is not J(P) itself: a fixed rotation-like field */
  for (size_t i = 0; i < 9 * nf; i++)
    B->W[i] = (i % 4 == 0) ? 1.0 : 0.01 * (double)(i % 7);
}

static void bufs_free(bufs *B) {
  free(B->o.area);
  free(B->o.normal);
  free(B->o.grad);
  free(B->o.frame);
  free(B->o.cot);
  free(B->o.g);
  free(B->o.flags);
  free(B->J);
  free(B->W);
  free(B->b);
  free(B->vt_off);
  free(B->vt);
}

enum { K_GEOMETRY, K_JACOBIAN, K_DIVERGENCE, K_N };
static const char *const knames[K_N] = {"geometry", "jacobian", "divergence"};

static int run_kernel(lam_ctx *ctx, int k, const lam_mesh *m, bufs *B) {
  switch (k) {
  case K_GEOMETRY:
    return lam__k_geometry(ctx, m->nv, m->V, m->nf, m->F, 1e-8, 57.289961630759425, &B->o);
  case K_JACOBIAN:
    return lam__k_jacobian(ctx, m->nv, m->V, m->nf, m->F, B->o.grad, B->J);
  default:
    return lam__k_divergence(ctx, m->nv, m->nf, B->vt_off, B->vt, B->o.g, B->W, B->b);
  }
}

/* Compulsory traffic: every input read once, every output written once
 * (shared vertices read once each). */
static double kernel_bytes(int k, const lam_mesh *m) {
  double nf = m->nf, nv = m->nv;
  switch (k) {
  case K_GEOMETRY:
    return 12 * nf + 24 * nv + (8 + 24 + 72 + 72 + 24 + 72 + 1) * nf;
  case K_JACOBIAN:
    return 12 * nf + 24 * nv + 72 * nf + 72 * nf;
  default:
    return 4 * (nv + 1) + 12 * nf + 72 * nf + 72 * nf + 24 * nv;
  }
}

static lam_mesh *load_mesh(const char *which, const char *path, int level) {
  lam_ctx *ctx = NULL;
  lam_mesh *m = NULL;
  if (lam_ctx_new(&ctx, NULL) != LAM_OK) exit(2);
  int st = strcmp(which, "sphere") == 0 ? lam_mesh_sphere(ctx, &m, level, 1.0)
                                        : lam_mesh_read(ctx, &m, path, LAM_FMT_AUTO, NULL);
  if (st < 0) {
    fprintf(stderr, "bench_kernels: %s: %s\n", strcmp(which, "sphere") ? path : "sphere",
            lam_errmsg(ctx));
    m = NULL;
  }
  lam_ctx_free(ctx);
  return m;
}

/* ---- child: one thread count, both devices, one mesh -------------------- */

static int child_run(int threads, const char *which, const char *path, int level, int reps,
                     int pause_us) {
  lam_mesh *m = load_mesh(which, path, level);
  if (!m) return 3;
  const char *label =
      strcmp(which, "sphere") ? strrchr(path, '/') ? strrchr(path, '/') + 1 : path : "sphere";
  double triad = stream_triad(threads);
  bufs B;
  bufs_alloc(&B, m);
  lam_ctx_opts o;
  lam_ctx_opts_default(&o);
  o.threads = threads;
  lam_ctx *ctx[2] = {NULL, NULL};
  o.device = LAM_DEVICE_C;
  lam_ctx_new(&ctx[0], &o);
  o.device = LAM_DEVICE_CL;
  lam_ctx_new(&ctx[1], &o);
  if (lam_ctx_cl_init(ctx[1], NULL) != LAM_OK) {
    fprintf(stderr, "bench_kernels: %s\n", lam_errmsg(ctx[1]));
    return 4;
  }
  double *t[2] = {xmalloc(sizeof(double) * (size_t)reps), xmalloc(sizeof(double) * (size_t)reps)};
  for (int k = 0; k < K_N; k++) {
    /* warm-up: first launches compile work-group functions, fault pages */
    for (int d = 0; d < 2; d++)
      for (int w = 0; w < 2; w++)
        if (run_kernel(ctx[d], k, m, &B) != LAM_OK) {
          fprintf(stderr, "bench_kernels: %s: %s\n", knames[k], lam_errmsg(ctx[d]));
          return 5;
        }
    /* C and CL alternate, so a disturbance (a shared machine) hits both;
     * the pause lets OpenMP's idle threads stop spinning before PoCL runs */
    for (int r = 0; r < reps; r++)
      for (int d = 0; d < 2; d++) {
        struct timespec pause = {0, pause_us * 1000L};
        if (pause_us > 0) nanosleep(&pause, NULL);
        double t0 = lam__now_ms();
        run_kernel(ctx[d], k, m, &B);
        t[d][r] = lam__now_ms() - t0;
      }
    double ns[2], lo[2];
    for (int d = 0; d < 2; d++) {
      ns[d] = median(t[d], reps) * 1e6 / m->nf; /* sorts t[d] */
      lo[d] = t[d][0] * 1e6 / m->nf;
    }
    double gbs = kernel_bytes(k, m) / (ns[1] * m->nf);
    printf("%-12s %8d %-10s %2d  %7.2f %7.2f  %7.2f %7.2f  %5.2fx %5.2fx  %6.2f %5.1f%%  %6.2f\n",
           label, m->nf, knames[k], threads, ns[0], lo[0], ns[1], lo[1], ns[0] / ns[1],
           lo[0] / lo[1], gbs, 100 * gbs / triad, triad);
    fflush(stdout);
  }
  free(t[0]);
  free(t[1]);
  lam_ctx_free(ctx[0]);
  lam_ctx_free(ctx[1]);
  bufs_free(&B);
  lam_mesh_free(m);
  return 0;
}

/* ---- child: program build and first launches, in a given cache dir ----- */

static int child_build(const char *cachedir, const char *tag) {
  setenv("POCL_CACHE_DIR", cachedir, 1);
  lam_ctx *ctx = NULL;
  lam_mesh *m = NULL;
  double t0 = lam__now_ms(), build = 0;
  if (lam_ctx_new(&ctx, NULL) != LAM_OK) return 2;
  if (lam_ctx_cl_init(ctx, &build) != LAM_OK) {
    fprintf(stderr, "bench_kernels: %s\n", lam_errmsg(ctx));
    return 4;
  }
  double open = lam__now_ms() - t0;
  /* 1000 faces: both the bulk and the remainder launch shapes are compiled */
  if (lam_mesh_grid(ctx, &m, 24, 0.2) != LAM_OK) return 3;
  m->nf = 1000;
  bufs B;
  bufs_alloc(&B, m);
  double first[K_N];
  for (int k = 0; k < K_N; k++) {
    double t1 = lam__now_ms();
    if (run_kernel(ctx, k, m, &B) != LAM_OK) return 5;
    first[k] = lam__now_ms() - t1;
  }
  printf("%-5s  build %8.1f ms  (open+build %8.1f ms)  first launch: geometry %7.1f  "
         "jacobian %7.1f  divergence %7.1f ms\n",
         tag, build, open, first[0], first[1], first[2]);
  printf("       device: %s\n", lam_ctx_cl_device_name(ctx));
  bufs_free(&B);
  lam_mesh_free(m);
  lam_ctx_free(ctx);
  return 0;
}

/* ---- parent ------------------------------------------------------------- */

static int spawn(char *const argv[], const char *pocl_threads) {
  fflush(stdout);
  pid_t pid = fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    if (pocl_threads) setenv("POCL_MAX_PTHREAD_COUNT", pocl_threads, 1);
    execv(self_exe, argv);
    _exit(127);
  }
  int status = 0;
  if (waitpid(pid, &status, 0) != pid || !WIFEXITED(status)) return -1;
  return WEXITSTATUS(status);
}

static void remove_tree(const char *dir) {
  char cmd[4200];
  snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
  if (system(cmd) != 0) fprintf(stderr, "bench_kernels: could not remove %s\n", dir);
}

int main(int argc, char **argv) {
  bench_start(argv);
  ssize_t len = readlink("/proc/self/exe", self_exe, sizeof self_exe - 1);
  if (len <= 0) return 1;
  self_exe[len] = 0;
  if (argc == 3 && strcmp(argv[1], "--child-build") == 0) return child_build(argv[2], "?");
  if (argc == 4 && strcmp(argv[1], "--child-build") == 0) return child_build(argv[2], argv[3]);
  if (argc == 8 && strcmp(argv[1], "--child-run") == 0)
    return child_run(atoi(argv[2]), argv[3], argv[4], atoi(argv[5]), atoi(argv[6]), atoi(argv[7]));

  int reps = 7, level = 8, only_threads = 0, pause_us = 1000;
  char mesh[4096];
  /* <build>/bench/bench_kernels -> <build>/cgal-data/data/meshes/ */
  snprintf(mesh, sizeof mesh, "%s", self_exe);
  char *slash = strrchr(mesh, '/');
  if (slash) *slash = 0;
  slash = strrchr(mesh, '/');
  if (slash) *slash = 0;
  strncat(mesh, "/cgal-data/data/meshes/bunny00.off", sizeof mesh - strlen(mesh) - 1);
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--reps") && i + 1 < argc)
      reps = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--level") && i + 1 < argc)
      level = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--mesh") && i + 1 < argc)
      snprintf(mesh, sizeof mesh, "%s", argv[++i]);
    else if (!strcmp(argv[i], "--threads") && i + 1 < argc)
      only_threads = atoi(argv[++i]);
    else if (!strcmp(argv[i], "--pause-us") && i + 1 < argc)
      pause_us = atoi(argv[++i]);
    else {
      fprintf(stderr,
              "usage: %s [--reps N] [--level L] [--mesh FILE] [--threads T] [--pause-us U]\n",
              argv[0]);
      return 1;
    }
  }
  if (reps < 5) reps = 5;

  printf("# bench_kernels: OpenCL (PoCL) kernels vs their C twins\n\n");
  printf("## program build (each in a fresh process)\n");
  const char *tmp = getenv("TMPDIR");
  char cache[4096];
  snprintf(cache, sizeof cache, "%s/lamina-bench-pocl-XXXXXX", tmp && *tmp ? tmp : "/tmp");
  if (!mkdtemp(cache)) {
    perror("mkdtemp");
    return 1;
  }
  char *bargs_cold[] = {self_exe, "--child-build", cache, "cold", NULL};
  char *bargs_warm[] = {self_exe, "--child-build", cache, "warm", NULL};
  if (spawn(bargs_cold, NULL) != 0 || spawn(bargs_warm, NULL) != 0)
    fprintf(stderr, "bench_kernels: build measurement failed\n");
  remove_tree(cache);

  printf("\n## per kernel, ns per triangle: median and min of %d runs (C and CL alternating)"
         " after 2 warm-ups;\n",
         reps);
  printf("## ratio = C time / CL time (target >= 0.8), of the medians and of the mins;\n");
  printf("## GB/s = compulsory bytes / median CL time, %% of the STREAM triad measured in the "
         "same process\n");
  printf("%-12s %8s %-10s %2s  %7s %7s  %7s %7s  %6s %6s  %6s %6s  %6s\n", "mesh", "faces",
         "kernel", "T", "C med", "C min", "CL med", "CL min", "ratio", "(min)", "GB/s", "triad",
         "triad GB/s");
  const char *which[2] = {"sphere", "file"};
  for (int w = 0; w < 2; w++)
    for (int t = 1; t <= 2; t++) {
      if (only_threads && t != only_threads) continue;
      char ts[16], ls[16], rs[16], ps[16];
      snprintf(ts, sizeof ts, "%d", t);
      snprintf(ls, sizeof ls, "%d", level);
      snprintf(rs, sizeof rs, "%d", reps);
      snprintf(ps, sizeof ps, "%d", pause_us);
      char *args[] = {self_exe, "--child-run", ts, (char *)which[w], mesh, ls, rs, ps, NULL};
      int rc = spawn(args, ts);
      if (rc != 0)
        fprintf(stderr, "bench_kernels: %s at %d threads failed (%d)\n", w ? mesh : "sphere", t,
                rc);
    }
  return 0;
}
