/* pool.c — the pool of worker processes behind `lamina run`.
 *
 * Why processes: OpenMP's thread pool does not survive fork, HDF5 is not
 * thread-safe, and a crash (abort, segfault) in one task must not end the
 * run. The parent therefore only parses the job (pure C + jansson), then
 * forks long-lived workers; each sets the thread variables of OpenMP,
 * OpenBLAS and PoCL and its own PoCL cache folder BEFORE any of them starts,
 * builds one lam_job_worker, and runs the task indices it reads from a pipe,
 * answering with the task's finished report line. A worker that dies has
 * its task reported failed with the signal, and a fresh worker takes its
 * slot.
 *
 * Scheduling: tasks go out in manifest order, each to an idle worker, as
 * long as the predicted memory (lam_job_task_mem_mb) of the running tasks
 * plus the new one fits the budget; a task that alone exceeds it fails
 * without running. Signals (SIGTERM, SIGINT, SIGUSR1, SIGHUP): the first stops
 * handing out tasks and lets the running ones finish, the second kills the
 * workers (their outputs are atomic, so nothing partial remains). */
#define _GNU_SOURCE
#include "run.h"

#include "io/atomic.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <time.h>
#include <sys/stat.h>
#include <unistd.h>

enum { LAM__MSG_READY = 1, LAM__MSG_INITFAIL, LAM__MSG_COMPUTED, LAM__MSG_RESULT };
enum { LAM__PENDING = 0, LAM__RUNNING, LAM__DONE };
enum { LAM__COMMIT_MAX = 4 };     /* tasks a worker's commit thread may hold */
enum { LAM__COMMIT_RETRIES = 3 }; /* reruns of a task whose worker died in its commit */
/* workers that may die before they are ready (killed, say by the OOM
 * killer, while loading) and be replaced; one more ends the run, as a
 * worker that cannot start at all would loop */
enum { LAM__START_RETRIES = 3 };
#define LAM__PREPARE (-1)
#define LAM__IDLE INT64_MIN

typedef struct lam__msg {
  int64_t task;
  int32_t kind;
  uint32_t len; /* bytes of text that follow (a report line, or an error) */
} lam__msg;

typedef struct lam__worker {
  pid_t pid;    /* 0: no process in this slot */
  int cmd, res; /* pipes: task indices out, messages in */
  int64_t task; /* running task (LAM__PREPARE, an index into todo), or LAM__IDLE */
  int64_t commit[LAM__COMMIT_MAX]; /* computed tasks whose outputs its commit
                                      thread makes durable */
  int ncommit;
  double mem;   /* predicted MB of the running task */
  int ready;    /* sent LAM__MSG_READY */
} lam__worker;

static int lam__sigpipe[2] = {-1, -1};
static volatile sig_atomic_t lam__last_signal;

static void lam__on_signal(int sig) {
  int e = errno;
  lam__last_signal = sig;
  if (lam__sigpipe[1] >= 0) {
    char c = 1;
    (void)!write(lam__sigpipe[1], &c, 1);
  }
  errno = e;
}

static double lam__unix_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* Reads or writes exactly n bytes (retrying short transfers and EINTR);
 * returns the bytes moved, < n on end of file or error. */
static size_t lam__read_full(int fd, void *buf, size_t n) {
  size_t got = 0;
  while (got < n) {
    ssize_t r = read(fd, (char *)buf + got, n - got);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) break;
    got += (size_t)r;
  }
  return got;
}

static size_t lam__write_full(int fd, const void *buf, size_t n) {
  size_t put = 0;
  while (put < n) {
    ssize_t w = write(fd, (const char *)buf + put, n - put);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) break;
    put += (size_t)w;
  }
  return put;
}

static int lam__send(int fd, int64_t task, int kind, const char *text) {
  lam__msg m = {.task = task, .kind = kind, .len = text ? (uint32_t)strlen(text) : 0};
  if (lam__write_full(fd, &m, sizeof m) != sizeof m) return -1;
  return lam__write_full(fd, text, m.len) == m.len ? 0 : -1;
}

/* ---- the worker process --------------------------------------------------- */

/* A PoCL cache folder of our own: PoCL breaks when processes share one
 * (NOTES.md). Folder <base>/lamina-w<slot>[.k] under $POCL_CACHE_DIR, else
 * $TMPDIR, else /tmp; the first whose lock we get, so concurrent runs on one
 * machine never share one while reruns reuse the compiled kernels. Returns
 * the lock's fd (held for the worker's life), or -1 with err set when no
 * such folder can be made (PoCL could not build the kernels either). */
static int lam__pocl_cache(int slot, char *err, size_t errlen) {
  const char *base = getenv("POCL_CACHE_DIR");
  char root[4096], dir[4200], lock[4300];
  if (base && *base)
    snprintf(root, sizeof root, "%s", base);
  else
    snprintf(root, sizeof root, "%s/lamina-pocl-%ld",
             getenv("TMPDIR") && *getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp", (long)getuid());
  for (int k = 0; k < 64; k++) {
    if (k == 0)
      snprintf(dir, sizeof dir, "%s/lamina-w%d", root, slot);
    else
      snprintf(dir, sizeof dir, "%s/lamina-w%d.%d", root, slot, k);
    snprintf(lock, sizeof lock, "%s/lock", dir);
    int fd = lam_mkdirs(dir) == 0 ? open(lock, O_RDWR | O_CREAT | O_CLOEXEC, 0666) : -1;
    if (fd < 0) {
      snprintf(err, errlen, "cannot make the PoCL cache folder %.700s: %s (POCL_CACHE_DIR or TMPDIR "
               "must name a writable folder)", dir, strerror(errno));
      return -1;
    }
    if (flock(fd, LOCK_EX | LOCK_NB) == 0) {
      setenv("POCL_CACHE_DIR", dir, 1);
      setenv("LAMINA_CL_BINARY_CACHE", dir, 0); /* kernels/clrt.c: the built program */
      return fd;
    }
    close(fd);
  }
  snprintf(err, errlen, "every PoCL cache folder %.700s/lamina-w%d[.1-63] is held by another process",
           root, slot);
  return -1;
}

/* Peak resident memory (MB) since the last reset. Linux resets VmHWM when
 * "5" is written to /proc/self/clear_refs; where that fails the peak is the
 * worker's since it started, which still bounds the task's. */
static void lam__hwm_reset(void) {
  int fd = open("/proc/self/clear_refs", O_WRONLY | O_CLOEXEC);
  if (fd < 0) return;
  (void)!write(fd, "5", 1);
  close(fd);
}

static double lam__hwm_mb(void) {
  FILE *f = fopen("/proc/self/status", "r");
  if (!f) return -1;
  char line[256];
  double mb = -1;
  while (fgets(line, sizeof line, f))
    if (!strncmp(line, "VmHWM:", 6)) mb = strtod(line + 6, NULL) / 1024.0;
  fclose(f);
  return mb;
}

/* The commit thread of a worker. A task's outputs are written by the worker
 * under their temporary names (deferred commits, io/atomic.h); this thread
 * makes them durable (fsync, rename, folder fsync), writes the resume
 * record and sends the report line, while the worker's main thread computes
 * the next tasks: the fsyncs no longer hold up the computation. It takes
 * the tasks in order from a queue of at most LAM__COMMIT_MAX and uses no
 * lam_ctx (HDF5, OpenCL and the context stay on the main thread). */
typedef struct lam__cjob { /* a computed task waiting for its commit */
  struct lam__cjob *next;
  int64_t k, t;
  lam_task_result r;
  lam_run_extra x;
  lam__atomic_batch *b; /* NULL: committed as written */
  json_t *reads;        /* the task's inputs as they were before it read them */
} lam__cjob;

typedef struct lam__committer {
  pthread_mutex_t mu, send_mu; /* the queue; the result pipe (both threads send) */
  pthread_cond_t cv;
  lam__cjob *head, *tail;
  int n, quit, broken; /* queued or committing; worker ending; parent gone */
  const lam_job *j;
  int res;
} lam__committer;

static int lam__csend(lam__committer *c, int64_t task, int kind, const char *text) {
  pthread_mutex_lock(&c->send_mu);
  int rc = lam__send(c->res, task, kind, text);
  pthread_mutex_unlock(&c->send_mu);
  return rc;
}

/* Removes task t's old record (a record exists only after a success) and
 * dead writers' temporary files, commits its batch, then writes its record
 * and sends its report line; a commit that fails fails the task (its
 * outputs removed). Returns lam__send's. */
static int lam__commit_task(lam__committer *c, lam__cjob *q) {
  const lam_job *j = c->j;
  lam_task_result *r = &q->r;
  char err[1024];
  double t0 = lam_cli_now_ms();
  lam_resume_forget(j, q->t);
  if (q->t >= 0) lam_resume_clean_temps(j, q->t); /* shards may share the prepare's */
  if (q->b && r->status >= 0 && lam__atomic_batch_commit(q->b, err, sizeof err) != 0) {
    r->status = LAM_EIO;
    snprintf(r->error, sizeof r->error, "%s", err);
    const char *const *outs;
    int n = lam_job_task_outputs(j, q->t, &outs);
    for (int o = 0; o < n; o++)
      unlink(outs[o]);
  }
  lam__atomic_batch_free(q->b); /* removes what was not committed (failed tasks) */
  q->x.sync_ms = q->b ? lam_cli_now_ms() - t0 : 0;
  q->x.finished = lam__unix_now();
  json_t *line = lam_report_line(j, q->t, r, &q->x);
  if (line && r->status >= 0 && lam_resume_record(j, q->t, line, q->reads, err, sizeof err) != 0)
    fprintf(stderr, "lamina run: task %lld: %s (it will be recomputed next run)\n",
            (long long)q->t, err);
  char *text = line ? json_dumps(line, JSON_COMPACT) : NULL;
  json_decref(line);
  json_decref(q->reads);
  int sent = lam__csend(c, q->k, LAM__MSG_RESULT, text);
  free(text);
  return sent;
}

static void *lam__committer_main(void *arg) {
  lam__committer *c = arg;
  pthread_mutex_lock(&c->mu);
  for (;;) {
    while (!c->head && !c->quit)
      pthread_cond_wait(&c->cv, &c->mu);
    lam__cjob *q = c->head;
    if (!q) break;
    pthread_mutex_unlock(&c->mu);
    int sent = lam__commit_task(c, q);
    pthread_mutex_lock(&c->mu);
    c->head = q->next; /* dequeued after its line is sent: see lam__committer_wait */
    if (!c->head) c->tail = NULL;
    c->n--;
    c->broken |= sent != 0;
    pthread_cond_broadcast(&c->cv);
    free(q);
  }
  pthread_mutex_unlock(&c->mu);
  return NULL;
}

/* Waits until the queue holds fewer than max tasks; returns the broken
 * flag. A task leaves the queue only after its line was sent, so the
 * parent, which learns of a task in commit from COMPUTED (sent after this
 * wait), never sees more than LAM__COMMIT_MAX per worker. */
static int lam__committer_wait(lam__committer *c, int max) {
  pthread_mutex_lock(&c->mu);
  while (c->n >= max)
    pthread_cond_wait(&c->cv, &c->mu);
  int broken = c->broken;
  pthread_mutex_unlock(&c->mu);
  return broken;
}

static void lam__worker_main(const lam_job *j, const int64_t *todo, int slot,
                             const lam_pool_opts *o, int cmd, int res, pid_t parent) {
  double t_start = lam_cli_now_ms();
  /* Die with the parent: a SIGKILLed run must not leave workers behind. */
  prctl(PR_SET_PDEATHSIG, SIGKILL);
  if (getppid() != parent) _exit(0);
  char num[16];
  snprintf(num, sizeof num, "%d", o->threads);
  setenv("OMP_NUM_THREADS", num, 1);
  /* stack files' `created`: the job's time, so that shards (and reruns)
   * write the same bytes (io/FORMAT.md) */
  struct stat jsb;
  if (!getenv("SOURCE_DATE_EPOCH") && stat(lam_job_path(j), &jsb) == 0) {
    char sde[32];
    snprintf(sde, sizeof sde, "%lld", (long long)jsb.st_mtime);
    setenv("SOURCE_DATE_EPOCH", sde, 1);
  }
  setenv("OPENBLAS_NUM_THREADS", num, 1);
  setenv("POCL_MAX_PTHREAD_COUNT", num, 1);
  char cache_err[1024] = ""; /* said if the device then fails to start */
  int lock = lam__pocl_cache(slot, cache_err, sizeof cache_err);
  char err[1024] = "";
  lam_job_worker *w = NULL;
  if (lam_job_worker_new(j, o->threads, &w, err, sizeof err) != 0) {
    lam__send(res, LAM__IDLE, LAM__MSG_INITFAIL,
              lock < 0 && cache_err[0] ? cache_err : err[0] ? err : "cannot create a worker");
    _exit(LAM_EXIT_INTERNAL);
  }
  /* LAMINA_COMMIT_THREAD=0: every output synced and renamed as it is
   * written, the task's line sent after (for comparisons and tests) */
  const char *ct = getenv("LAMINA_COMMIT_THREAD");
  lam__committer c = {.mu = PTHREAD_MUTEX_INITIALIZER,
                      .send_mu = PTHREAD_MUTEX_INITIALIZER,
                      .cv = PTHREAD_COND_INITIALIZER,
                      .j = j,
                      .res = res};
  pthread_t th;
  int threaded =
      !(ct && !strcmp(ct, "0")) && pthread_create(&th, NULL, lam__committer_main, &c) == 0;
  /* the start-up time (PoCL, OpenCL program, context) goes to the summary */
  char up[32];
  snprintf(up, sizeof up, "%.3f", lam_cli_now_ms() - t_start);
  lam__csend(&c, LAM__IDLE, LAM__MSG_READY, up);
  int64_t k;
  while (lam__read_full(cmd, &k, sizeof k) == sizeof k) {
    lam__cjob *q = calloc(1, sizeof *q);
    if (!q) break; /* the parent reports the task failed with the exit */
    q->k = k;
    q->t = k == LAM__PREPARE ? -1 : todo[k];
    q->r.residual = NAN;
    /* the prepare phase commits at once: the tasks read its outputs */
    q->b = threaded && q->t >= 0 ? lam__atomic_batch_new() : NULL;
    lam__atomic_defer(lam_job_worker_ctx(w), q->b);
    /* taken before the task reads them: an input replaced while the task
     * runs then fails the next run's check, and the task is recomputed */
    q->reads = lam_resume_reads(j, q->t);
    lam__hwm_reset();
    double t0 = lam_cli_now_ms();
    if (q->t < 0)
      lam_job_prepare_run(w, &q->r);
    else
      lam_job_task_run(w, q->t, &q->r);
    lam__atomic_defer(lam_job_worker_ctx(w), NULL);
    q->x = (lam_run_extra){.worker = slot,
                           .wall_ms = lam_cli_now_ms() - t0,
                           .peak_mb = lam__hwm_mb(),
                           .shard = o->shard};
    /* committed at once: its line follows every queued one's */
    int sync = !q->b;
    if (lam__committer_wait(&c, sync ? 1 : LAM__COMMIT_MAX)) break;
    if (sync) {
      int sent = lam__commit_task(&c, q);
      free(q);
      if (sent != 0) break;
      continue;
    }
    if (lam__csend(&c, k, LAM__MSG_COMPUTED, NULL) != 0) break;
    pthread_mutex_lock(&c.mu);
    if (c.tail)
      c.tail->next = q;
    else
      c.head = q;
    c.tail = q;
    c.n++;
    pthread_cond_broadcast(&c.cv);
    pthread_mutex_unlock(&c.mu);
  }
  if (threaded) {
    pthread_mutex_lock(&c.mu);
    c.quit = 1; /* after the queue drains */
    pthread_cond_broadcast(&c.cv);
    pthread_mutex_unlock(&c.mu);
    pthread_join(th, NULL);
  }
  lam_job_worker_free(w);
  if (lock >= 0) close(lock);
  exit(0);
}

/* ---- the parent ------------------------------------------------------------ */

typedef struct lam__pool {
  const lam_job *j;
  const int64_t *todo;
  int64_t n;
  const lam_pool_opts *o;
  lam_report *rep;
  lam_summary *sum;
  lam_pool_stats *st;
  lam__worker *w;
  int nw;
  unsigned char *state;   /* LAM__PENDING / RUNNING / DONE per todo entry */
  unsigned char *retried; /* reruns after its worker died during its commit */
  int64_t next;           /* no pending entry before this one */
  int64_t ahead;          /* entries up to here had their input prefetched */
  double used_mb;         /* predicted MB of the running tasks */
  double t_start, t_last; /* monotonic ms: run start, last progress line */
  int tty;
  int progress_open; /* a \r line is on the terminal */
  int start_deaths;  /* workers lost before they were ready */
} lam__pool;

static void lam__progress_clear(lam__pool *p) {
  if (p->progress_open) fputs("\r\033[K", stderr);
  p->progress_open = 0;
}

static void lam__progress(lam__pool *p, int force) {
  if (p->o->progress != LAM_PROGRESS_AUTO) return;
  double now = lam_cli_now_ms();
  if (!p->tty && !force && now - p->t_last < p->o->progress_s * 1e3) return;
  if (p->tty && !force && now - p->t_last < 200) return;
  p->t_last = now;
  int64_t done = p->st->done + p->st->failed;
  double el = (now - p->t_start) * 1e-3, rate = el > 0 ? done / el : 0;
  char eta[32] = "--";
  if (rate > 0 && done < p->n) {
    long s = (long)((p->n - done) / rate + 0.5);
    snprintf(eta, sizeof eta, "%ld:%02ld:%02ld", s / 3600, s / 60 % 60, s % 60);
  }
  fprintf(stderr, "%slamina run: %lld/%lld tasks, %lld failed, %.2f tasks/s, ETA %s%s",
          p->tty ? "\r\033[K" : "", (long long)done, (long long)p->n, (long long)p->st->failed,
          rate, eta, p->tty ? "" : "\n");
  p->progress_open = p->tty;
  fflush(stderr);
}

/* Records a finished task: report line, summary, progress, error line. */
static void lam__finish(lam__pool *p, int64_t k, json_t *line) {
  p->state[k] = LAM__DONE;
  const char *status = json_string_value(json_object_get(line, "status"));
  int ok = status && !strcmp(status, "ok");
  if (ok)
    p->st->done++;
  else
    p->st->failed++;
  if (lam_report_append(p->rep, line) != 0) {
    lam__progress_clear(p);
    fprintf(stderr, "lamina run: cannot append to the report: %s\n", strerror(errno));
  }
  lam_summary_add(p->sum, line);
  if (!ok) {
    lam__progress_clear(p);
    /* job.c's messages name the input already */
    fprintf(stderr, "lamina run: task %lld: %s\n", (long long)p->todo[k],
            json_string_value(json_object_get(line, "error")));
  }
  if (p->o->progress == LAM_PROGRESS_JSON) {
    json_t *ev =
        json_pack("{s:s,s:O,s:s,s:O,s:I,s:I,s:I}", "event", "task", "task",
                  json_object_get(line, "task"), "status", ok ? "ok" : "failed", "error",
                  json_object_get(line, "error"), "done", (json_int_t)(p->st->done + p->st->failed),
                  "failed", (json_int_t)p->st->failed, "total", (json_int_t)p->n);
    lam_report_event(ev);
  }
  lam__progress(p, 0);
}

/* A failure the parent decides (budget, dead worker). */
static void lam__fail(lam__pool *p, int64_t k, int worker, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static void lam__fail(lam__pool *p, int64_t k, int worker, const char *fmt, ...) {
  lam_task_result r;
  memset(&r, 0, sizeof r);
  r.status = LAM_EINTERNAL;
  r.residual = NAN;
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(r.error, sizeof r.error, fmt, ap);
  va_end(ap);
  lam_run_extra x = {
      .worker = worker, .peak_mb = -1, .finished = lam__unix_now(), .shard = p->o->shard};
  json_t *line = lam_report_line(p->j, k >= 0 ? p->todo[k] : -1, &r, &x);
  if (k >= 0 && line) lam__finish(p, k, line);
  json_decref(line);
}

static int lam__spawn(lam__pool *p, int slot) {
  int cmd[2], res[2];
  if (pipe(cmd) != 0) return -1;
  if (pipe(res) != 0) {
    close(cmd[0]);
    close(cmd[1]);
    return -1;
  }
  fflush(NULL); /* buffered output must not be written twice */
  pid_t parent = getpid(), pid = fork();
  if (pid < 0) {
    close(cmd[0]), close(cmd[1]), close(res[0]), close(res[1]);
    return -1;
  }
  if (pid == 0) {
    /* The run's signals are the parent's to handle; ignore them before the
     * handler's pipe goes away. A worker keeps only its own pipes. */
    signal(SIGINT, SIG_IGN);
    signal(SIGTERM, SIG_IGN);
    signal(SIGUSR1, SIG_IGN);
    signal(SIGHUP, SIG_IGN);
    signal(SIGPIPE, SIG_IGN);
    sigset_t none;
    sigemptyset(&none);
    sigprocmask(SIG_SETMASK, &none, NULL);
    for (int s = 0; s < p->nw; s++)
      if (p->w[s].pid > 0) close(p->w[s].cmd), close(p->w[s].res);
    close(lam__sigpipe[0]);
    close(lam__sigpipe[1]);
    lam__sigpipe[0] = lam__sigpipe[1] = -1;
    close(cmd[1]);
    close(res[0]);
    lam__worker_main(p->j, p->todo, slot, p->o, cmd[0], res[1], parent);
  }
  close(cmd[0]);
  close(res[1]);
  p->w[slot] = (lam__worker){
      .pid = pid, .cmd = cmd[1], .res = res[0], .task = LAM__IDLE, .mem = 0, .ready = 0};
  return 0;
}

/* Closes a worker's pipes and reaps it; returns its wait status. */
static int lam__reap(lam__worker *w, int kill_it) {
  int status = 0;
  if (w->pid <= 0) return 0;
  if (kill_it) kill(w->pid, SIGKILL);
  close(w->cmd);
  close(w->res);
  while (waitpid(w->pid, &status, 0) < 0 && errno == EINTR) {
  }
  w->pid = 0;
  w->task = LAM__IDLE;
  w->ncommit = 0;
  return status;
}

static void lam__describe_status(int status, char *buf, size_t n) {
  if (WIFSIGNALED(status))
    snprintf(buf, n, "killed by signal %d (%s)", WTERMSIG(status), strsignal(WTERMSIG(status)));
  else if (WIFEXITED(status))
    snprintf(buf, n, "exited with status %d", WEXITSTATUS(status));
  else
    snprintf(buf, n, "ended (wait status %d)", status);
}

/* The next pending entry that fits the memory budget, or -1. */
static int64_t lam__pick(lam__pool *p) {
  while (p->next < p->n && p->state[p->next] != LAM__PENDING)
    p->next++;
  for (int64_t k = p->next; k < p->n; k++) {
    if (p->state[k] != LAM__PENDING) continue;
    double m = lam_job_task_mem_mb(p->j, p->todo[k]);
    if (p->o->memory_mb <= 0 || p->used_mb + m <= p->o->memory_mb) return k;
  }
  return -1;
}

/* Read-ahead of an input file the pool hands out soon: the kernel reads it
 * while the workers compute, so a task seldom waits on a cold file (a
 * cluster file system, say). A hint, for regular files only (a builtin
 * mesh's name is none; a device is not even opened), in 128 KiB calls:
 * Linux reads at most the device's read-ahead window per call (the larger
 * of read_ahead_kb and max_sectors_kb: 128 KiB and 1280 KiB are common).
 * Up to 256 MiB a file: the worker's own reads take it from there. */
static void lam__prefetch(const char *path) {
  struct stat sb;
  if (!path || stat(path, &sb) != 0 || !S_ISREG(sb.st_mode)) return;
  int fd = open(path, O_RDONLY | O_CLOEXEC | O_NONBLOCK);
  if (fd < 0) return;
  const off_t step = (off_t)128 << 10, cap = (off_t)256 << 20;
  const off_t end = sb.st_size < cap ? sb.st_size : cap;
  for (off_t at = 0; at < end; at += step)
    (void)posix_fadvise(fd, at, step, POSIX_FADV_WILLNEED);
  close(fd);
}

static int lam__dispatch(lam__pool *p, int slot, int64_t k) {
  lam__worker *w = &p->w[slot];
  if (lam__write_full(w->cmd, &k, sizeof k) != sizeof k) return -1;
  w->task = k;
  w->mem = k >= 0 ? lam_job_task_mem_mb(p->j, p->todo[k]) : 0;
  p->used_mb += w->mem;
  if (k >= 0) p->state[k] = LAM__RUNNING;
  /* the inputs of the next tasks in line, one per worker */
  for (int64_t a = p->ahead > k ? p->ahead : k + 1; k >= 0 && a < p->n && a <= k + p->nw; a++) {
    if (p->state[a] == LAM__PENDING) lam__prefetch(lam_job_task_input(p->j, p->todo[a]));
    p->ahead = a + 1;
  }
  return 0;
}

static int lam__holds_prepare(const lam__pool *p) {
  for (int s = 0; s < p->nw; s++)
    if (p->w[s].pid > 0 && p->w[s].task == LAM__PREPARE) return 1;
  return 0;
}

/* Handles one message or the death of worker slot. Returns 0, or -1 when
 * the run cannot go on (a worker could not start: message printed). */
static int lam__on_worker(lam__pool *p, int slot, int *prepare_state) {
  lam__worker *w = &p->w[slot];
  lam__msg m;
  char *text = NULL;
  int alive = lam__read_full(w->res, &m, sizeof m) == sizeof m;
  if (alive && m.len) {
    text = malloc((size_t)m.len + 1);
    alive = text && lam__read_full(w->res, text, m.len) == m.len;
    if (text) text[alive ? m.len : 0] = 0;
  }
  if (!alive) {
    int64_t k = w->task, commit[LAM__COMMIT_MAX];
    int ncommit = w->ncommit;
    memcpy(commit, w->commit, sizeof commit);
    int was_ready = w->ready;
    pid_t pid = w->pid;
    int status = lam__reap(w, 1);
    p->used_mb -= w->mem;
    w->mem = 0;
    char why[128];
    lam__describe_status(status, why, sizeof why);
    free(text);
    lam__progress_clear(p);
    if (!was_ready) {
      int last = ++p->start_deaths > LAM__START_RETRIES;
      fprintf(stderr, "lamina run: worker %d (pid %d) %s while starting%s\n", slot, (int)pid, why,
              last ? "" : "; starting another");
      if (last) return -1;
      /* its task never began (a worker reads its command once ready); the
       * prepare phase goes to its replacement at once (a dispatch that
       * found the worker dead left it with no holder) */
      if (k >= 0) {
        p->state[k] = LAM__PENDING;
        if (k < p->next) p->next = k;
      } else if (*prepare_state == 0 && !lam__holds_prepare(p)) {
        if (lam__spawn(p, slot) != 0) {
          fprintf(stderr, "lamina run: cannot start a worker: %s\n", strerror(errno));
          return -1;
        }
        (void)lam__dispatch(p, slot, LAM__PREPARE); /* a death here comes back here */
      }
      return 0;
    }
    if (k == LAM__PREPARE) {
      fprintf(stderr, "lamina run: prepare phase: worker %d (pid %d) %s\n", slot, (int)pid, why);
      *prepare_state = -1;
    } else if (k != LAM__IDLE) {
      lam_resume_forget(p->j, p->todo[k]); /* as its commit would have */
      lam__fail(p, k, slot, "worker %d (pid %d) %s while running the task", slot, (int)pid, why);
    }
    /* Tasks computed before the death: done when their record verifies
     * (only the line was lost), else they run again, at most
     * LAM__COMMIT_RETRIES times (a commit that kills its worker would
     * otherwise take a task down with it every time). */
    for (int q = 0; q < ncommit; q++) {
      int64_t c = commit[q];
      json_t *line = NULL;
      if (lam_resume_check(p->j, p->todo[c], &line)) {
        lam__finish(p, c, line);
        json_decref(line);
      } else if (p->retried[c] < LAM__COMMIT_RETRIES) {
        p->retried[c]++;
        p->state[c] = LAM__PENDING;
        if (c < p->next) p->next = c;
      } else {
        lam__fail(p, c, slot, "worker %d (pid %d) %s while making the task's outputs durable",
                  slot, (int)pid, why);
      }
    }
    return 0; /* the slot is refilled by the main loop when work remains */
  }
  if (m.kind == LAM__MSG_READY) {
    w->ready = 1;
    p->sum->workers++;
    p->sum->startup_ms += text ? strtod(text, NULL) : 0;
  } else if (m.kind == LAM__MSG_INITFAIL) {
    lam__progress_clear(p);
    fprintf(stderr, "lamina run: worker %d: %s\n", slot, text ? text : "");
    free(text);
    return -1;
  } else if (m.kind == LAM__MSG_COMPUTED && m.task == w->task && m.task >= 0 &&
             w->ncommit < LAM__COMMIT_MAX) {
    /* written, not yet durable: the worker takes its next task meanwhile */
    w->commit[w->ncommit++] = w->task; /* the worker waits below LAM__COMMIT_MAX */
    w->task = LAM__IDLE;
    p->used_mb -= w->mem;
    w->mem = 0;
  } else if (m.kind == LAM__MSG_RESULT) {
    json_t *line = text ? json_loads(text, 0, NULL) : NULL;
    int64_t k = m.task;
    int q = 0;
    while (q < w->ncommit && w->commit[q] != k)
      q++;
    if (k >= 0 && q < w->ncommit) {
      w->commit[q] = w->commit[--w->ncommit];
    } else {
      k = w->task;
      p->used_mb -= w->mem;
      w->mem = 0;
      w->task = LAM__IDLE;
    }
    if (k == LAM__PREPARE) {
      const char *s = json_string_value(json_object_get(line, "status"));
      int ok = s && !strcmp(s, "ok");
      if (line) lam_report_append(p->rep, line), lam_summary_add(p->sum, line);
      if (!ok) {
        lam__progress_clear(p);
        fprintf(stderr, "lamina run: prepare phase: %s\n",
                json_string_value(json_object_get(line, "error")));
      }
      *prepare_state = ok ? 1 : -1;
    } else if (line) {
      lam__finish(p, k, line);
    } else {
      lam__fail(p, k, slot, "worker %d sent an unreadable result", slot);
    }
    json_decref(line);
  }
  free(text);
  return 0;
}

int lam_pool_run(const lam_job *j, const int64_t *todo, int64_t n, const lam_pool_opts *o,
                 lam_report *rep, lam_summary *sum, lam_pool_stats *st) {
  memset(st, 0, sizeof *st);
  lam__pool p = {.j = j,
                 .todo = todo,
                 .n = n,
                 .o = o,
                 .rep = rep,
                 .sum = sum,
                 .st = st,
                 .tty = isatty(2),
                 .t_start = lam_cli_now_ms()};
  p.t_last = p.t_start;
  p.state = calloc(n > 0 ? (size_t)n : 1, 1);
  p.retried = calloc(n > 0 ? (size_t)n : 1, 1);
  p.nw = o->workers > 0 ? o->workers : 1;
  p.w = calloc((size_t)p.nw, sizeof *p.w);
  struct pollfd *pfd = calloc((size_t)p.nw + 1, sizeof *pfd);
  int *slot_of = calloc((size_t)p.nw + 1, sizeof *slot_of);
  int rc = LAM_EXIT_INTERNAL, fatal = 0, stopping = 0, abandon = 0;
  struct sigaction sa, old[4];
  static const int sigs[4] = {SIGTERM, SIGINT, SIGUSR1, SIGHUP};
  if (!p.state || !p.retried || !p.w || !pfd || !slot_of || pipe(lam__sigpipe) != 0) {
    fprintf(stderr, "lamina run: cannot set up the worker pool: %s\n", strerror(errno));
    free(p.state), free(p.retried), free(p.w), free(pfd), free(slot_of);
    return LAM_EXIT_INTERNAL;
  }
  fcntl(lam__sigpipe[0], F_SETFL, O_NONBLOCK);
  fcntl(lam__sigpipe[1], F_SETFL, O_NONBLOCK);
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = lam__on_signal;
  sigemptyset(&sa.sa_mask);
  lam__last_signal = 0;
  for (int s = 0; s < 4; s++) {
    sigaction(sigs[s], NULL, &old[s]);
    lam_cli_catch(sigs[s], &sa);
  }
  struct sigaction ign = {.sa_handler = SIG_IGN}, oldpipe;
  sigaction(SIGPIPE, &ign, &oldpipe); /* a dead worker's pipe: EPIPE, not death */
  sigset_t stops; /* blocked by lam_cmd_run until here */
  sigemptyset(&stops);
  for (int s = 0; s < 4; s++) sigaddset(&stops, sigs[s]);
  sigprocmask(SIG_UNBLOCK, &stops, NULL);

  /* Tasks that alone exceed the budget fail without running. */
  for (int64_t k = 0; k < n; k++) {
    double m = lam_job_task_mem_mb(j, todo[k]);
    if (o->memory_mb > 0 && m > o->memory_mb)
      lam__fail(&p, k, -1,
                "predicted memory %.1f MB exceeds the memory budget of %.1f MB "
                "(--memory-mb or limits.memory_mb); not run",
                m, o->memory_mb);
  }
  /* prepare_state: 0 running or not needed yet, 1 done, -1 failed */
  int prepare_state = o->prepare ? 0 : 1;
  int64_t pending = 0;
  for (int64_t k = 0; k < n; k++)
    pending += p.state[k] == LAM__PENDING;
  if (o->prepare || pending > 0) {
    int nw = (int)(pending < p.nw ? (pending > 0 ? pending : 1) : p.nw);
    for (int s = 0; s < nw; s++)
      if (lam__spawn(&p, s) != 0) {
        fprintf(stderr, "lamina run: cannot start a worker: %s\n", strerror(errno));
        fatal = 1;
        break;
      }
    /* a worker dead already: its death, polled below, hands the prepare
     * phase on */
    if (!fatal && o->prepare) (void)lam__dispatch(&p, 0, LAM__PREPARE);
  }
  for (;;) {
    if (fatal || abandon) break;
    if (prepare_state < 0) stopping = 1;
    int running = 0; /* tasks computing or committing */
    for (int s = 0; s < p.nw; s++)
      running += p.w[s].pid > 0 && (p.w[s].task != LAM__IDLE || p.w[s].ncommit > 0);
    if (!stopping && prepare_state == 1) {
      for (int s = 0; s < p.nw && !fatal; s++) {
        if (p.w[s].pid > 0 && p.w[s].task != LAM__IDLE) continue;
        int64_t k = lam__pick(&p);
        if (k < 0) break;
        if (p.w[s].pid <= 0 && lam__spawn(&p, s) != 0) {
          fprintf(stderr, "lamina run: cannot start a worker: %s\n", strerror(errno));
          fatal = 1;
          break;
        }
        /* A broken pipe means the worker died: the poll below says how, and
         * the task stays pending. */
        if (lam__dispatch(&p, s, k) != 0) break;
        running++;
      }
    }
    if (fatal) break;
    if (running == 0 && (stopping || prepare_state == 1)) {
      if (stopping || lam__pick(&p) < 0) break;
    }
    int np = 0;
    pfd[np] = (struct pollfd){.fd = lam__sigpipe[0], .events = POLLIN, .revents = 0};
    slot_of[np++] = -1;
    for (int s = 0; s < p.nw; s++)
      if (p.w[s].pid > 0) {
        pfd[np] = (struct pollfd){.fd = p.w[s].res, .events = POLLIN, .revents = 0};
        slot_of[np++] = s;
      }
    int timeout = o->progress == LAM_PROGRESS_AUTO ? (p.tty ? 500 : 1000) : -1;
    int r = poll(pfd, (nfds_t)np, timeout);
    if (r < 0 && errno != EINTR) {
      fprintf(stderr, "lamina run: poll: %s\n", strerror(errno));
      fatal = 1;
      break;
    }
    if (r > 0 && (pfd[0].revents & POLLIN)) {
      char buf[64];
      int got = 0;
      ssize_t rd;
      while ((rd = read(lam__sigpipe[0], buf, sizeof buf)) > 0)
        got += (int)rd;
      for (int g = 0; g < got && !abandon; g++) {
        lam__progress_clear(&p);
        if (!stopping) {
          stopping = 1;
          st->interrupted = 1;
          fprintf(stderr,
                  "lamina run: %s: no new tasks; finishing the running ones "
                  "(signal again to abandon them)\n",
                  strsignal(lam__last_signal));
        } else {
          abandon = 1;
          fprintf(stderr, "lamina run: %s again: abandoning the running tasks\n",
                  strsignal(lam__last_signal));
        }
      }
    }
    for (int q = 1; q < np && r > 0 && !abandon; q++)
      if (pfd[q].revents & (POLLIN | POLLHUP | POLLERR))
        if (lam__on_worker(&p, slot_of[q], &prepare_state) != 0) fatal = 1;
    lam__progress(&p, 0);
  }
  /* Shut down: idle workers see end of file on their pipe and exit; busy
   * ones (abandon, fatal) are killed. */
  for (int s = 0; s < p.nw; s++) {
    if (p.w[s].pid <= 0) continue;
    int busy = p.w[s].task != LAM__IDLE || p.w[s].ncommit > 0;
    st->abandoned += (p.w[s].task >= 0) + p.w[s].ncommit;
    lam__reap(&p.w[s], busy);
  }
  for (int64_t k = 0; k < n; k++)
    st->not_run += p.state[k] != LAM__DONE;
  st->fatal = fatal;
  lam__progress(&p, 1);
  if (p.progress_open) fputc('\n', stderr);
  for (int s = 0; s < 4; s++)
    sigaction(sigs[s], &old[s], NULL);
  sigaction(SIGPIPE, &oldpipe, NULL);
  close(lam__sigpipe[0]);
  close(lam__sigpipe[1]);
  lam__sigpipe[0] = lam__sigpipe[1] = -1;
  if (fatal)
    rc = LAM_EXIT_INTERNAL;
  else if (st->interrupted && st->not_run > 0)
    rc = LAM_EXIT_REQUEUE;
  else if (st->failed > 0 || prepare_state < 0 || st->not_run > 0)
    rc = LAM_EXIT_TASKS;
  else
    rc = LAM_EXIT_OK;
  free(p.state);
  free(p.retried);
  free(p.w);
  free(pfd);
  free(slot_of);
  return rc;
}
