/* fake_job.c — a test double of jobs/job.h for the runner's tests: tasks
 * that write deterministic files and fail, crash or sleep on demand. Linked
 * only into test_runner. Job file (JSON, relative paths against its folder):
 *   {"tasks": N, "output": DIR, "block": B, "mem_mb": M,
 *    "fail": [t...], "crash": [t...], "big": [t...] (predicts 1e6 MB),
 *    "sleep_ms": S, "slow": [t...] (only these sleep; default all; S < 0:
 *    lam_job_worker_new fails), "start_kill": K (the first K workers to start
 *    SIGKILL themselves before they are ready, counted across processes
 *    by the files JOB.startkill-<k>),
 *    "prepare": 1 (2: the prepare phase fails), "reads": 1 (task t reads its input
 *    DIR/in/<t>.off, which must exist), "edit": [t...] (those tasks append to their input while
 *    they run, as a user replacing it mid-run would), "log": FILE (per task run: "S t PID OMP POCL
 * THREADS NS" at its start and "E t NS" at its end, NS a CLOCK_MONOTONIC time; with "probe": 1
 * also "R t P N" after its sleep: P of the N pages of task t+1's input are in the page cache,
 * waiting up to 5 s for all of them), "limits":
 * {"threads": T, "workers": W, "memory_mb": M}} Task t writes DIR/t<t>.txt; with "prepare",
 * DIR/prepared.txt first (the tasks fail without it). */
#define _GNU_SOURCE
#include "jobs/job.h"

#include "io/atomic.h"

#include <fcntl.h>
#include <jansson.h>
#include <limits.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

const char *const lam_stage_names[LAM_STAGE_COUNT] = {"io", "kernels", "factor", "solve", "other"};

struct lam_job {
  char *path, *outdir, *log, hash[17];
  int64_t n, block;
  double mem;
  json_t *fail, *crash, *big, *slow, *edit;
  int sleep_ms, prepare, reads, start_kill, probe;
  lam_job_limits lim;
  char **inputs, **outputs; /* per task */
  char *prep_out;
};

struct lam_job_worker {
  const lam_job *j;
  lam_ctx *ctx;
  int threads;
};

static int in_list(const json_t *a, int64_t t) {
  size_t k;
  json_t *v;
  json_array_foreach(a, k, v) if (json_integer_value(v) == t) return 1;
  return 0;
}

int lam_job_load(const char *path, lam_job **out, char *err, size_t errlen) {
  *out = NULL;
  json_error_t je;
  json_t *root = json_load_file(path, 0, &je);
  if (!root) {
    snprintf(err, errlen, "%s:%d:%d: %s", path, je.line, je.column, je.text);
    return -1;
  }
  lam_job *j = calloc(1, sizeof *j);
  const char *outdir = "out", *log = NULL;
  json_int_t n = 0, block = 1;
  double mem = 10;
  int sleep_ms = 0, prepare = 0;
  json_t *lim = NULL;
  if (json_unpack_ex(root, &je, 0, "{s:I,s?s,s?I,s?F,s?o,s?o,s?o,s?i,s?o,s?i,s?s,s?o,s?i,s?o,s?i,s?i}",
                     "tasks", &n, "output", &outdir, "block", &block, "mem_mb", &mem, "fail",
                     &j->fail, "crash", &j->crash, "big", &j->big, "sleep_ms", &sleep_ms, "slow",
                     &j->slow, "prepare", &prepare, "log", &log, "limits", &lim, "reads", &j->reads,
                     "edit", &j->edit, "start_kill", &j->start_kill, "probe", &j->probe) ||
      n < 0) {
    snprintf(err, errlen, "%s: %s", path, n < 0 ? "tasks: negative" : je.text);
    json_decref(root);
    free(j);
    return -1;
  }
  if (lim)
    json_unpack(lim, "{s?i,s?i,s?F}", "threads", &j->lim.threads, "workers", &j->lim.workers,
                "memory_mb", &j->lim.memory_mb);
  json_incref(j->fail), json_incref(j->crash), json_incref(j->big), json_incref(j->slow);
  json_incref(j->edit);
  char dir[PATH_MAX], full[PATH_MAX + 64];
  snprintf(dir, sizeof dir, "%s", path);
  char *slash = strrchr(dir, '/');
  if (slash)
    *slash = 0;
  else
    strcpy(dir, ".");
  j->path = strdup(path);
  snprintf(full, sizeof full, "%s/%s", dir, outdir);
  j->outdir = strdup(full);
  if (log) {
    snprintf(full, sizeof full, "%s/%s", dir, log);
    j->log = strdup(full);
  }
  j->n = n, j->block = block, j->mem = mem, j->sleep_ms = sleep_ms, j->prepare = prepare;
  /* The hash of the file's bytes: any edit invalidates resumed outputs. */
  char *text = json_dumps(root, JSON_SORT_KEYS | JSON_COMPACT);
  uint64_t h = 1469598103934665603ull;
  for (const char *c = text; *c; c++)
    h = (h ^ (unsigned char)*c) * 1099511628211ull;
  free(text);
  snprintf(j->hash, sizeof j->hash, "%016llx", (unsigned long long)h);
  j->inputs = calloc((size_t)n + 1, sizeof *j->inputs);
  j->outputs = calloc((size_t)n + 1, sizeof *j->outputs);
  for (int64_t t = 0; t < n; t++) {
    snprintf(full, sizeof full, "%s/in/%lld.off", dir, (long long)t);
    j->inputs[t] = strdup(full);
    snprintf(full, sizeof full, "%s/t%lld.txt", j->outdir, (long long)t);
    j->outputs[t] = strdup(full);
  }
  snprintf(full, sizeof full, "%s/prepared.txt", j->outdir);
  j->prep_out = strdup(full);
  json_decref(root);
  *out = j;
  return 0;
}

void lam_job_free(lam_job *j) {
  if (!j) return;
  for (int64_t t = 0; t < j->n; t++)
    free(j->inputs[t]), free(j->outputs[t]);
  free(j->inputs), free(j->outputs), free(j->prep_out);
  json_decref(j->fail), json_decref(j->crash), json_decref(j->big), json_decref(j->slow);
  json_decref(j->edit);
  free(j->path), free(j->outdir), free(j->log);
  free(j);
}

const char *lam_job_path(const lam_job *j) {
  return j->path;
}
const char *lam_job_hash(const lam_job *j) {
  return j->hash;
}
const char *lam_job_output_dir(const lam_job *j) {
  return j->outdir;
}
int64_t lam_job_ntasks(const lam_job *j) {
  return j->n;
}
int64_t lam_job_block_size(const lam_job *j) {
  return j->block;
}
void lam_job_get_limits(const lam_job *j, lam_job_limits *l) {
  *l = j->lim;
}
const char *lam_job_task_input(const lam_job *j, int64_t t) {
  return j->inputs[t];
}
int lam_job_task_outputs(const lam_job *j, int64_t t, const char *const **paths) {
  *paths = (const char *const *)&j->outputs[t];
  return 1;
}
void lam_job_task_hash(const lam_job *j, int64_t t, char out[65]) {
  snprintf(out, 65, "%.48s%016llx", lam_job_hash(j), (unsigned long long)t);
}
void lam_job_task_reads(const lam_job *j, int64_t t, void (*fn)(void *, const char *), void *arg) {
  if (j->reads) fn(arg, j->inputs[t]); /* else builtin-like inputs: no files */
}
double lam_job_task_mem_mb(const lam_job *j, int64_t t) {
  return in_list(j->big, t) ? 1e6 : j->mem;
}
void lam_job_task_describe(const lam_job *j, int64_t t, void *stream) {
  fprintf(stream, "  writes %s\n", j->outputs[t]);
}

int lam_job_worker_new(const lam_job *j, int threads, lam_job_worker **out, char *err,
                       size_t errlen) {
  if (j->sleep_ms < 0) { /* a worker that cannot start */
    snprintf(err, errlen, "no OpenCL device found (fake)");
    return -1;
  }
  for (int k = 0; k < j->start_kill; k++) { /* claim a death, if one is left */
    char f[PATH_MAX + 32];
    snprintf(f, sizeof f, "%s.startkill-%d", j->path, k);
    int fd = open(f, O_CREAT | O_EXCL | O_WRONLY, 0644);
    if (fd >= 0) {
      close(fd);
      raise(SIGKILL);
    }
  }
  lam_job_worker *w = calloc(1, sizeof *w);
  if (!w || lam_ctx_new(&w->ctx, NULL) != LAM_OK) {
    snprintf(err, errlen, "out of memory");
    free(w);
    return -1;
  }
  w->j = j, w->threads = threads;
  *out = w;
  return 0;
}

lam_ctx *lam_job_worker_ctx(lam_job_worker *w) { return w->ctx; }

void lam_job_worker_free(lam_job_worker *w) {
  if (!w) return;
  lam_ctx_free(w->ctx);
  free(w);
}

static long long mono_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void log_line(const lam_job *j, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void log_line(const lam_job *j, const char *fmt, ...) {
  if (!j->log) return;
  FILE *f = fopen(j->log, "a");
  if (!f) return;
  va_list ap;
  va_start(ap, fmt);
  vfprintf(f, fmt, ap);
  va_end(ap);
  fclose(f);
}

/* Pages of the file at path in the page cache (*total: its pages), -1 when
 * it cannot be mapped. Also used by test_runner.c. */
long fake_resident_pages(const char *path, long *total);
long fake_resident_pages(const char *path, long *total) {
  int fd = open(path, O_RDONLY);
  struct stat sb;
  long n = -1, ps = sysconf(_SC_PAGESIZE);
  if (fd < 0 || fstat(fd, &sb) != 0 || sb.st_size == 0) goto done;
  *total = (long)((sb.st_size + ps - 1) / ps);
  void *m = mmap(NULL, (size_t)sb.st_size, PROT_READ, MAP_SHARED, fd, 0);
  unsigned char *vec = malloc((size_t)*total);
  if (m != MAP_FAILED && vec && mincore(m, (size_t)sb.st_size, vec) == 0)
    for (long k = n = 0; k < *total; k++) n += vec[k] & 1;
  free(vec);
  if (m != MAP_FAILED) munmap(m, (size_t)sb.st_size);
done:
  if (fd >= 0) close(fd);
  return n;
}

static int write_file(lam_job_worker *w, const char *path, int64_t t, lam_task_result *res) {
  lam__atomic a;
  if (lam__atomic_open(w->ctx, &a, path, 1) != LAM_OK) goto fail;
  /* Depends on t only, so runs of equal jobs in other folders compare. */
  for (int k = 0; k < 200; k++)
    fprintf(a.fp, "task %lld line %d\n", (long long)t, k);
  if (lam__atomic_commit(w->ctx, &a) != LAM_OK) goto fail;
  return LAM_OK;
fail:
  snprintf(res->error, sizeof res->error, "%s", lam_errmsg(w->ctx));
  return res->status = LAM_EIO;
}

int lam_job_prepare_outputs(const lam_job *j, const char *const **paths) {
  *paths = (const char *const *)&j->prep_out;
  return j->prepare ? 1 : 0;
}

int lam_job_prepare_run(lam_job_worker *w, lam_task_result *res) {
  if (w->j->prepare == 2) {
    snprintf(res->error, sizeof res->error, "source.off: not a mesh");
    return res->status = LAM_EFORMAT;
  }
  return write_file(w, w->j->prep_out, -1, res);
}

int lam_job_task_run(lam_job_worker *w, int64_t t, lam_task_result *res) {
  const lam_job *j = w->j;
  const char *omp = getenv("OMP_NUM_THREADS"), *pocl = getenv("POCL_CACHE_DIR");
  log_line(j, "S %lld %d %s %s %d %lld\n", (long long)t, (int)getpid(), omp ? omp : "-",
           pocl ? pocl : "-", w->threads, mono_ns());
  if (j->sleep_ms > 0 && (!j->slow || in_list(j->slow, t))) {
    struct timespec ts = {j->sleep_ms / 1000, (long)(j->sleep_ms % 1000) * 1000000L};
    nanosleep(&ts, NULL);
  }
  if (j->probe && t + 1 < j->n) { /* a busy disk may take longer: up to 5 s */
    long total = 0, in = fake_resident_pages(j->inputs[t + 1], &total);
    for (int k = 0; k < 500 && in >= 0 && in < total; k++) {
      nanosleep(&(struct timespec){0, 10000000L}, NULL);
      in = fake_resident_pages(j->inputs[t + 1], &total);
    }
    log_line(j, "R %lld %ld %ld\n", (long long)t, in, total);
  }
  if (in_list(j->crash, t)) abort();
  if (in_list(j->edit, t)) {
    FILE *f = fopen(j->inputs[t], "a");
    if (f) fputs("edited while its task ran\n", f), fclose(f);
  }
  if (in_list(j->fail, t)) {
    snprintf(res->error, sizeof res->error, "%s: line 3: corrupt face", j->inputs[t]);
    return res->status = LAM_EFORMAT;
  }
  if (j->prepare && access(j->prep_out, F_OK) != 0) {
    snprintf(res->error, sizeof res->error, "%s: missing (prepare phase not run)", j->prep_out);
    return res->status = LAM_EINTERNAL;
  }
  for (int s = 0; s < LAM_STAGE_COUNT; s++)
    res->stage_ms[s] = s + 1;
  res->triangles = 100 * (t + 1);
  res->residual = 1e-12;
  int st = write_file(w, j->outputs[t], t, res);
  log_line(j, "E %lld %lld\n", (long long)t, mono_ns());
  return st;
}
