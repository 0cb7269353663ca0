/* ctx.c — the context: options, thread budget, last error, allocation. */
#define _GNU_SOURCE
#include "internal.h"
#include "kernels/clrt.h"

#include <errno.h>
#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

static const struct { int code; const char *text; } lam__codes[] = {
  {LAM_OK, "LAM_OK: success"},
  {LAM_ENOMEM, "LAM_ENOMEM: out of memory"},
  {LAM_EINVAL, "LAM_EINVAL: invalid argument"},
  {LAM_EIO, "LAM_EIO: file input/output error"},
  {LAM_EUNSUPPORTED, "LAM_EUNSUPPORTED: unsupported format"},
  {LAM_EFORMAT, "LAM_EFORMAT: malformed file"},
  {LAM_ETRUNCATED, "LAM_ETRUNCATED: truncated file"},
  {LAM_ECOUNT, "LAM_ECOUNT: header counts disagree with the data"},
  {LAM_EINDEX, "LAM_EINDEX: face index out of range"},
  {LAM_ENONFINITE, "LAM_ENONFINITE: NaN or Inf coordinate"},
  {LAM_EEMPTY, "LAM_EEMPTY: no faces"},
  {LAM_ENONMANIFOLD, "LAM_ENONMANIFOLD: mesh is not a 2-manifold"},
  {LAM_EMISMATCH, "LAM_EMISMATCH: connectivity differs"},
  {LAM_ESOLVER, "LAM_ESOLVER: sparse solver failure"},
  {LAM_ECL, "LAM_ECL: OpenCL failure"},
  {LAM_EINTERNAL, "LAM_EINTERNAL: internal error"},
  {LAM_WDEGENERATE, "LAM_WDEGENERATE: degenerate triangles treated"},
};

const char *lam_strerror(int status) {
  for (size_t i = 0; i < sizeof lam__codes / sizeof lam__codes[0]; i++)
    if (lam__codes[i].code == status) return lam__codes[i].text;
  return status < 0 ? "unknown error" : "unknown warning";
}

void lam_ctx_opts_default(lam_ctx_opts *o) {
  memset(o, 0, sizeof *o);
  o->device = LAM_DEVICE_CL;
}

/* A positive count, or 0. list: a comma-separated list counts by its
 * first entry (OMP_NUM_THREADS=4,2: 4 threads at the outer level). */
static int lam__env_int(const char *name, int list) {
  const char *s = getenv(name);
  if (!s || !*s) return 0;
  char *end;
  long v = strtol(s, &end, 10);
  int ok = *s >= '0' && *s <= '9' && (*end == 0 || (list && *end == ','));
  return (ok && v > 0 && v < 1 << 16) ? (int)v : 0;
}

/* Whether the file that maps this code is path: not when the program was
 * started by the dynamic loader as `ld.so PROGRAM` (/proc/self/exe is the
 * loader then), nor when the engine is a shared library. */
static int lam__maps_program(const char *path) {
  FILE *f = fopen("/proc/self/maps", "r");
  if (!f) return 0;
  uintptr_t at = (uintptr_t)&lam__maps_program;
  char line[4200];
  int same = 0;
  while (fgets(line, sizeof line, f)) {
    unsigned long lo, hi;
    int off = 0;
    if (sscanf(line, "%lx-%lx %*s %*s %*s %*s %n", &lo, &hi, &off) < 2 || !off) continue;
    if (at < lo || at >= hi) continue;
    line[strcspn(line, "\n")] = 0;
    same = !strcmp(line + off, path);
    break;
  }
  fclose(f);
  return same;
}

static const int lam__stop_sigs[] = {SIGTERM, SIGINT, SIGHUP, SIGUSR1};
#define LAM__NSTOP ((int)(sizeof lam__stop_sigs / sizeof lam__stop_sigs[0]))

void lam__omp_spin_exec(char **argv) {
  if (getenv("GOMP_SPINCOUNT") || getenv("OMP_WAIT_POLICY")) return;
  /* the binary's path, not /proc/self/exe: that would rename the process
   * "exe" (ps, top, pkill) */
  char self[4096];
  ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
  if (n <= 0 || (size_t)n >= sizeof self - 1) return;
  self[n] = 0;
  if (!lam__maps_program(self)) return; /* the loader would take argv[1] for the program */
  /* A stop signal would kill the new image before its handlers exist:
   * blocked across the exec (the mask survives it), the ones blocked here
   * listed for lam__omp_spin_release, after the pid (which the exec keeps:
   * an inherited list is not ours). */
  sigset_t stops, old;
  sigemptyset(&stops);
  for (int k = 0; k < LAM__NSTOP; k++) sigaddset(&stops, lam__stop_sigs[k]);
  sigprocmask(SIG_BLOCK, &stops, &old);
  char list[64];
  int len = snprintf(list, sizeof list, "%ld:", (long)getpid());
  for (int k = 0; k < LAM__NSTOP; k++)
    if (!sigismember(&old, lam__stop_sigs[k]))
      len += snprintf(list + len, sizeof list - (size_t)len, "%d,", lam__stop_sigs[k]);
  if (setenv("GOMP_SPINCOUNT", "3000", 1) == 0 && setenv("LAMINA_EXEC_BLOCKED", list, 1) == 0)
    execv(self, argv); /* returns only on failure: run as is */
  unsetenv("GOMP_SPINCOUNT");
  unsetenv("LAMINA_EXEC_BLOCKED");
  sigprocmask(SIG_SETMASK, &old, NULL);
}

void lam__omp_spin_release(sigset_t *blocked) {
  sigemptyset(blocked);
  const char *list = getenv("LAMINA_EXEC_BLOCKED");
  if (!list) return;
  char *end;
  long pid = strtol(list, &end, 10);
  const char *p = pid == (long)getpid() && *end == ':' ? end + 1 : "";
  while (*p) {
    long s = strtol(p, &end, 10);
    if (end == p) break;
    for (int k = 0; k < LAM__NSTOP; k++)
      if (s == lam__stop_sigs[k]) sigaddset(blocked, (int)s);
    p = *end == ',' ? end + 1 : end;
  }
  unsetenv("LAMINA_EXEC_BLOCKED");
}

/* CPUs we may use: the smallest of the affinity mask, OMP_NUM_THREADS and
 * SLURM_CPUS_PER_TASK (PoCL and OpenBLAS ignore the mask, so we must not). */
static int lam__default_threads(void) {
  int n = 0;
  cpu_set_t set;
  if (sched_getaffinity(0, sizeof set, &set) == 0) n = CPU_COUNT(&set);
  if (n <= 0) n = 1;
  int omp = lam__env_int("OMP_NUM_THREADS", 1);
  if (omp > 0 && omp < n) n = omp;
  int slurm = lam__env_int("SLURM_CPUS_PER_TASK", 0);
  if (slurm > 0 && slurm < n) n = slurm;
  return n;
}

int lam_ctx_new(lam_ctx **out, const lam_ctx_opts *opts) {
  *out = NULL;
  lam_ctx *c = calloc(1, sizeof *c);
  if (!c) return LAM_ENOMEM;
  if (opts) c->opts = *opts; else lam_ctx_opts_default(&c->opts);
  if (c->opts.device != LAM_DEVICE_CL && c->opts.device != LAM_DEVICE_C) {
    free(c);
    return LAM_EINVAL;
  }
  c->threads = c->opts.threads > 0 ? c->opts.threads : lam__default_threads();
  *out = c;
  return LAM_OK;
}

void lam_ctx_free(lam_ctx *ctx) {
  if (!ctx) return;
  lam__cl_free(ctx->cl);
  free(ctx);
}

const char *lam_errmsg(const lam_ctx *ctx) { return ctx ? ctx->err_msg : ""; }
int lam_errcode(const lam_ctx *ctx) { return ctx ? ctx->err_code : LAM_OK; }
int lam_errbackend(const lam_ctx *ctx) { return ctx ? ctx->err_backend : 0; }
void lam_errclear(lam_ctx *ctx) {
  ctx->err_code = LAM_OK;
  ctx->err_backend = 0;
  ctx->err_msg[0] = 0;
}
lam_device lam_ctx_device(const lam_ctx *ctx) { return ctx->opts.device; }
int lam_ctx_threads(const lam_ctx *ctx) { return ctx->threads; }

int lam_ctx_seterror(lam_ctx *ctx, int code, const char *fmt, ...) {
  if (!ctx) return code;
  ctx->err_code = code;
  ctx->err_backend = 0;
  ctx->err_file = NULL;
  ctx->err_line = 0;
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(ctx->err_msg, sizeof ctx->err_msg, fmt, ap);
  va_end(ap);
  lam__oneline(ctx->err_msg);
  return code;
}

FILE *lam__fopen_read(const char *path) {
  int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) return NULL;
  int fl = fcntl(fd, F_GETFL);
  FILE *fp = fl < 0 || fcntl(fd, F_SETFL, fl & ~O_NONBLOCK) < 0 ? NULL : fdopen(fd, "rb");
  if (!fp) {
    int e = errno;
    close(fd);
    errno = e;
  }
  return fp;
}

int lam__utf8_len(const unsigned char *u, size_t n) {
  if (n == 0) return 0;
  int k = u[0] < 0x80 ? 1 : (u[0] & 0xe0) == 0xc0 && u[0] >= 0xc2 ? 2
          : (u[0] & 0xf0) == 0xe0 ? 3 : (u[0] & 0xf8) == 0xf0 && u[0] <= 0xf4 ? 4 : 0;
  if (k == 0 || (size_t)k > n) return 0;
  for (int c = 1; c < k; c++)
    if ((u[c] & 0xc0) != 0x80) return 0;
  if (k == 3 && ((u[0] == 0xe0 && u[1] < 0xa0) || (u[0] == 0xed && u[1] >= 0xa0))) return 0;
  if (k == 4 && ((u[0] == 0xf0 && u[1] < 0x90) || (u[0] == 0xf4 && u[1] >= 0x90))) return 0;
  return k;
}

void lam__oneline(char *s) {
  for (unsigned char *c = (unsigned char *)s; *c; c++)
    if (*c < 0x20 || *c == 0x7f) *c = *c == '\n' || *c == '\t' || *c == '\r' ? ' ' : '?';
}

int lam__error(lam_ctx *ctx, int code, int backend, const char *file, int line,
               const char *fmt, ...) {
  if (!ctx) return code;
  ctx->err_code = code;
  ctx->err_backend = backend;
  ctx->err_file = file;
  ctx->err_line = line;
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(ctx->err_msg, sizeof ctx->err_msg, fmt, ap);
  va_end(ap);
  lam__oneline(ctx->err_msg);
  return code;
}

/* Large arrays are touched once right after allocation, and on these VMs
 * faulting in fresh 4 KiB pages costs more than the work that fills them
 * (a 3-level compose at 1.3 M triangles allocates ~280 MB; a third of a
 * binary PLY read was page faults). Blocks of 4 MiB and more are therefore
 * 2 MiB-aligned and advised to use transparent huge pages; they stay
 * ordinary free()-able blocks. */
#define LAM__HUGE_MIN ((size_t)4 << 20)

void *lam__huge_malloc(size_t bytes) {
  if (bytes < LAM__HUGE_MIN) return malloc(bytes ? bytes : 1);
  void *p = NULL;
  if (posix_memalign(&p, (size_t)2 << 20, bytes)) return NULL;
  madvise(p, bytes, MADV_HUGEPAGE); /* advice only: failure is harmless */
  return p;
}

void *lam__huge_calloc(size_t n, size_t sz) {
  size_t bytes;
  if (lam__mul(n, sz, &bytes)) return NULL;
  if (bytes < LAM__HUGE_MIN) return calloc(n ? n : 1, sz ? sz : 1);
  void *p = lam__huge_malloc(bytes);
  if (p) memset(p, 0, bytes);
  return p;
}

void *lam__alloc(lam_ctx *ctx, size_t n, size_t sz, const char *what) {
  size_t bytes;
  void *p = NULL;
  if (lam__mul(n, sz, &bytes) == 0) p = lam__huge_malloc(bytes);
  if (!p)
    LAM_ERROR(ctx, LAM_ENOMEM, "out of memory allocating %s (%zu x %zu bytes)",
              what, n, sz);
  return p;
}

void *lam__calloc(lam_ctx *ctx, size_t n, size_t sz, const char *what) {
  void *p = lam__huge_calloc(n, sz);
  if (!p)
    LAM_ERROR(ctx, LAM_ENOMEM, "out of memory allocating %s (%zu x %zu bytes)",
              what, n, sz);
  return p;
}

double lam__now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}
