/* report.c — the JSON-lines report, its summary table and `report merge`. */
#include "run.h"

#include "engine/internal.h" /* lam__utf8_len */
#include "io/atomic.h"

#include <errno.h>
#include <fcntl.h>
#include <sys/file.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* JSON has no NaN/Inf: unknown or non-finite numbers become null. */
static json_t *lam__num(double v) {
  return isfinite(v) ? json_real(v) : json_null();
}

json_t *lam_report_line(const lam_job *j, int64_t t, const lam_task_result *res,
                        const lam_run_extra *x) {
  json_t *l = json_object(), *ms = json_object(), *outs = json_array();
  if (!l || !ms || !outs) goto oom;
  const char *const *paths = NULL;
  int nout = t >= 0 ? lam_job_task_outputs(j, t, &paths) : lam_job_prepare_outputs(j, &paths);
  for (int k = 0; k < nout; k++)
    json_array_append_new(outs, lam_json_path(paths[k]));
  for (int s = 0; s < LAM_STAGE_COUNT; s++)
    json_object_set_new(ms, lam_stage_names[s], lam__num(res->stage_ms[s]));
  json_object_set_new(ms, "total", lam__num(x->wall_ms));
  json_object_set_new(ms, "sync", lam__num(x->sync_ms));
  const char *input = t >= 0 ? lam_job_task_input(j, t) : NULL;
  int ok = res->status >= 0;
  json_object_set_new(l, "job", json_string(lam_job_hash(j)));
  json_object_set_new(l, "task", t >= 0 ? json_integer(t) : json_string("prepare"));
  json_object_set_new(l, "ntasks", json_integer(lam_job_ntasks(j)));
  json_object_set_new(l, "input", input ? lam_json_path(input) : json_null());
  json_object_set_new(l, "outputs", outs);
  json_object_set_new(l, "status", json_string(ok ? "ok" : "failed"));
  json_object_set_new(l, "code", json_integer(res->status));
  json_object_set_new(l, "error", json_string(res->error));
  json_object_set_new(l, "warning", json_string(res->warning));
  json_object_set_new(l, "skipped", json_false());
  json_object_set_new(l, "ms", ms);
  json_object_set_new(l, "peak_mb", x->peak_mb >= 0 ? lam__num(x->peak_mb) : json_null());
  json_object_set_new(l, "pred_mb", lam__num(t >= 0 ? lam_job_task_mem_mb(j, t) : NAN));
  json_object_set_new(l, "residual", lam__num(res->residual));
  json_object_set_new(l, "triangles", json_integer(res->triangles));
  json_object_set_new(l, "flipped", json_integer(res->flipped));
  json_object_set_new(l, "worker", json_integer(x->worker));
  json_object_set_new(l, "shard", json_string(x->shard ? x->shard : ""));
  json_object_set_new(l, "finished", lam__num(x->finished));
  if (!json_is_string(json_object_get(l, "error"))) /* not UTF-8: keep the line valid */
    json_object_set_new(l, "error", json_string("(message not UTF-8)"));
  if (!json_is_string(json_object_get(l, "warning")))
    json_object_set_new(l, "warning", json_string("(message not UTF-8)"));
  return l;
oom:
  json_decref(l);
  json_decref(ms);
  json_decref(outs);
  return NULL;
}

json_t *lam_json_path(const char *path) {
  json_t *s = json_string(path);
  if (s) return s;
  size_t n = strlen(path);
  char *e = malloc(4 * n + 1);
  if (!e) return NULL;
  size_t o = 0;
  for (size_t k = 0; k < n;) { /* valid sequences kept, a stray byte escaped */
    size_t len = (size_t)lam__utf8_len((const unsigned char *)path + k, n - k);
    if (len) {
      memcpy(e + o, path + k, len), o += len, k += len;
    } else {
      o += (size_t)snprintf(e + o, 5, "\\x%02X", (unsigned char)path[k++]);
    }
  }
  e[o] = 0;
  s = json_string(e);
  free(e);
  return s;
}

struct lam_report {
  int fd;
  char *path;
  off_t size;  /* bytes of whole lines written */
  int64_t lost; /* lines that could not be written */
};

int lam_report_open(const char *path, lam_report **out, char *err, size_t errlen) {
  *out = NULL;
  lam_report *r = calloc(1, sizeof *r);
  if (!r || !(r->path = strdup(path))) {
    free(r);
    snprintf(err, errlen, "%s: out of memory", path);
    return -1;
  }
  /* truncated only once locked: a second run of the same job and shard
   * must not wipe the first one's lines */
  r->fd = open(path, O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0666);
  const char *what = "cannot create the report";
  int e = 0;
  if (r->fd >= 0 && flock(r->fd, LOCK_EX | LOCK_NB) != 0) {
    e = errno;
    what = e == EWOULDBLOCK ? "another lamina run writes this report (the same job and shard?): "
                              "wait for it to end, or give --report another file"
                            : "cannot lock the report";
  } else if (r->fd >= 0 && ftruncate(r->fd, 0) != 0 && errno != EINVAL) {
    e = errno; /* EINVAL: not a regular file (--report /dev/stdout) */
    what = "cannot truncate the report";
  } else if (r->fd < 0) {
    e = errno;
  }
  if (e) {
    if (e == EWOULDBLOCK)
      snprintf(err, errlen, "%s: %s", path, what);
    else
      snprintf(err, errlen, "%s: %s: %s", path, what, strerror(e));
    if (r->fd >= 0) close(r->fd);
    free(r->path);
    free(r);
    return -1;
  }
  *out = r;
  return 0;
}

int lam_report_append(lam_report *r, const json_t *line) {
  char *text = json_dumps(line, JSON_COMPACT);
  if (!text) {
    errno = ENOMEM;
    return -1;
  }
  size_t n = strlen(text);
  text[n] = '\n'; /* json_dumps' terminator becomes the newline */
  /* One write() per line: with O_APPEND a reader or a kill never sees two
   * lines interleaved, at worst a missing last line. */
  ssize_t w = write(r->fd, text, n + 1);
  int e = errno;
  free(text);
  if (w != (ssize_t)(n + 1)) {
    /* a partial line would make the whole report unreadable: cut it */
    if (w > 0 && ftruncate(r->fd, r->size) != 0) { /* nothing better to do */
    }
    r->lost++;
    errno = w < 0 ? e : ENOSPC; /* a short write: the file system is full */
    return -1;
  }
  r->size += (off_t)(n + 1);
  if (fsync(r->fd) == 0 || errno == EINVAL) return 0;
  r->lost++;
  return -1;
}

int64_t lam_report_lost(const lam_report *r) { return r ? r->lost : 0; }

void lam_report_close(lam_report *r) {
  if (!r) return;
  close(r->fd);
  free(r->path);
  free(r);
}

void lam_summary_init(lam_summary *s) {
  memset(s, 0, sizeof *s);
  s->t0 = INFINITY;
  s->t1 = -INFINITY;
}

static double lam__get(const json_t *o, const char *key) {
  json_t *v = json_object_get(o, key);
  return json_is_number(v) ? json_number_value(v) : 0.0;
}

void lam_summary_add(lam_summary *s, const json_t *line) {
  if (!json_is_integer(json_object_get(line, "task"))) { /* the prepare phase */
    s->prepare_ms += lam__get(json_object_get(line, "ms"), "total");
    return;
  }
  if (json_is_true(json_object_get(line, "skipped"))) {
    s->skipped++;
    return;
  }
  const char *st = json_string_value(json_object_get(line, "status"));
  int ok = st && !strcmp(st, "ok");
  if (ok) {
    s->ok++;
    json_t *tv = json_object_get(line, "triangles");
    int64_t tri = json_is_integer(tv) && json_integer_value(tv) > 0 ? json_integer_value(tv) : 0;
    s->triangles = s->triangles > INT64_MAX - tri ? INT64_MAX : s->triangles + tri;
  } else {
    s->failed++;
  }
  json_t *ms = json_object_get(line, "ms");
  for (int k = 0; k < LAM_STAGE_COUNT; k++)
    s->stage_ms[k] += lam__get(ms, lam_stage_names[k]);
  double total = lam__get(ms, "total"), fin = lam__get(line, "finished");
  s->task_ms += total;
  s->sync_ms += lam__get(ms, "sync");
  double peak = lam__get(line, "peak_mb");
  if (peak > s->peak_mb) s->peak_mb = peak;
  if (fin > 0) {
    if (fin - total * 1e-3 < s->t0) s->t0 = fin - total * 1e-3;
    if (fin > s->t1) s->t1 = fin;
  }
}

static double lam__wall(const lam_summary *s, double wall_s) {
  if (wall_s > 0) return wall_s;
  return s->t1 > s->t0 ? s->t1 - s->t0 : 0.0;
}

static int64_t lam__not_run(const lam_summary *s) {
  int64_t n = s->total - s->ok - s->failed - s->skipped;
  return s->total > 0 && n > 0 ? n : 0;
}

void lam_summary_print(const lam_summary *s, double wall_s, FILE *f) {
  double wall = lam__wall(s, wall_s), stages = 0;
  for (int k = 0; k < LAM_STAGE_COUNT; k++)
    stages += s->stage_ms[k];
  fprintf(f, "tasks       %lld ok, %lld failed, %lld skipped (done before), %lld not run",
          (long long)s->ok, (long long)s->failed, (long long)s->skipped,
          (long long)lam__not_run(s));
  if (s->total > 0) fprintf(f, " (of %lld)", (long long)s->total);
  fputc('\n', f);
  fprintf(f,
          "throughput  %.3f meshes/s, %.4g triangles/s over %.2f s wall; peak %.0f MB per task\n",
          wall > 0 ? s->ok / wall : 0.0, wall > 0 ? (double)s->triangles / wall : 0.0, wall,
          s->peak_mb);
  if (s->prepare_ms > 0)
    fprintf(f, "prepare     %.2f s (once, before the tasks; part of the wall time)\n",
            s->prepare_ms * 1e-3);
  if (s->workers > 0)
    fprintf(f, "workers     %lld started, %.0f ms start-up each (PoCL, OpenCL program, context)\n",
            (long long)s->workers, s->startup_ms / (double)s->workers);
  /* Shares of the tasks' wall time; what no stage timed is "untimed". */
  double whole = s->task_ms > stages ? s->task_ms : stages;
  fprintf(f, "time share ");
  for (int k = 0; k < LAM_STAGE_COUNT; k++)
    fprintf(f, " %s %.1f%%", lam_stage_names[k], whole > 0 ? 100.0 * s->stage_ms[k] / whole : 0.0);
  fprintf(f, " untimed %.1f%% (of %.2f s in tasks)\n",
          whole > 0 ? 100.0 * (whole - stages) / whole : 0.0, whole * 1e-3);
  if (s->sync_ms > 0)
    fprintf(f, "sync        %.2f s making outputs durable, beside the next tasks\n",
            s->sync_ms * 1e-3);
}

json_t *lam_summary_json(const lam_summary *s, double wall_s) {
  double wall = lam__wall(s, wall_s);
  json_t *share = json_object();
  for (int k = 0; k < LAM_STAGE_COUNT; k++)
    json_object_set_new(share, lam_stage_names[k], json_real(s->stage_ms[k] * 1e-3));
  return json_pack(
      "{s:s,s:I,s:I,s:I,s:I,s:I,s:I,s:f,s:f,s:I,s:f,s:f,s:f,s:f,s:f,s:o}", "event", "summary",
      "total",
      (json_int_t)s->total, "ok", (json_int_t)s->ok, "failed", (json_int_t)s->failed, "skipped",
      (json_int_t)s->skipped, "not_run", (json_int_t)lam__not_run(s), "triangles",
      (json_int_t)s->triangles, "wall_s", wall, "prepare_s", s->prepare_ms * 1e-3, "workers",
      (json_int_t)s->workers, "startup_s", s->startup_ms * 1e-3, "sync_s", s->sync_ms * 1e-3,
      "meshes_per_s",
      wall > 0 ? s->ok / wall : 0.0, "triangles_per_s",
      wall > 0 ? (double)s->triangles / wall : 0.0, "peak_mb", s->peak_mb, "stage_s", share);
}

void lam_report_event(json_t *ev) {
  char *text = ev ? json_dumps(ev, JSON_COMPACT) : NULL;
  if (text) printf("%s\n", text);
  fflush(stdout);
  free(text);
  json_decref(ev);
}

/* ---- merge ----------------------------------------------------------------- */

typedef struct lam__entry {
  int64_t task; /* -1: prepare */
  int64_t seq;  /* reading order: later lines win */
  int ok;
  json_t *line;
} lam__entry;

static int lam__entry_cmp(const void *a, const void *b) {
  const lam__entry *x = a, *y = b;
  if (x->task != y->task) return x->task < y->task ? -1 : 1;
  return x->seq < y->seq ? -1 : x->seq > y->seq;
}

/* What is wrong with the numbers of report line l, or NULL: counts and
 * times are finite and not negative (a merge sums them), triangles an
 * integer (null: not measured); bounds far past any real run (1e15 ms is
 * 30 000 years). */
static const char *lam__bad_numbers(const json_t *l) {
  json_t *v = json_object_get(l, "triangles");
  if (v && !(json_is_integer(v) && json_integer_value(v) >= 0 &&
             json_integer_value(v) <= ((json_int_t)1 << 50)))
    return "\"triangles\" is not a count of triangles";
  static const char *const top[] = {"peak_mb", "pred_mb", "finished"};
  for (size_t k = 0; k < sizeof top / sizeof top[0]; k++)
    if ((v = json_object_get(l, top[k])) && !json_is_null(v) &&
        !(json_is_number(v) && json_number_value(v) >= 0 && json_number_value(v) <= 1e15))
      return "a number (peak_mb, pred_mb or finished) is negative, too large or not a number";
  json_t *ms = json_object_get(l, "ms");
  if (ms && !json_is_object(ms)) return "\"ms\" is not an object of stage times";
  const char *key;
  json_object_foreach(ms, key, v)
    if (!json_is_null(v) && !(json_is_number(v) && json_number_value(v) >= 0 && json_number_value(v) <= 1e15))
      return "a stage time in \"ms\" is negative, too large or not a number";
  return NULL;
}

int lam_report_merge(const char *out, const char *const *in, int nin, lam_summary *s, char *err,
                     size_t errlen) {
  lam__entry *e = NULL;
  size_t n = 0, cap = 0;
  char *buf = NULL, *hash = NULL;
  size_t bufcap = 0;
  int rc = LAM_EXIT_INPUT;
  lam_ctx *ctx = NULL;
  lam_summary_init(s);
  json_int_t ntasks = -1; /* the job's, the same on every line */
  for (int f = 0; f < nin; f++) {
    FILE *fp = fopen(in[f], "r");
    if (!fp) {
      snprintf(err, errlen, "%s: cannot open: %s", in[f], strerror(errno));
      goto done;
    }
    ssize_t len;
    long lineno = 0;
    while ((len = getline(&buf, &bufcap, fp)) >= 0) {
      lineno++;
      if (len <= 1) continue;
      json_error_t je;
      json_t *l = json_loads(buf, 0, &je);
      if (!l && buf[len - 1] != '\n' && feof(fp)) break; /* the last line, cut by a kill */
      const char *h = json_string_value(json_object_get(l, "job"));
      json_t *task = json_object_get(l, "task"), *jn = json_object_get(l, "ntasks");
      json_int_t nt = json_is_integer(jn) ? json_integer_value(jn) : -1;
      json_int_t t = json_is_integer(task) ? json_integer_value(task) : 0;
      const char *prep = json_string_value(task);
      const char *why = !l                        ? je.text
                        : strlen(buf) != (size_t)len ? "holds a NUL byte"
                        : !h                        ? "no \"job\" hash"
                        : !(json_is_integer(task) || (prep && !strcmp(prep, "prepare")))
                            ? "no \"task\" (an index, or \"prepare\")"
                        : hash && strcmp(hash, h) ? "comes from another job (job hash differs)"
                        : nt < 1                  ? "no \"ntasks\" (a positive integer)"
                        : ntasks >= 0 && nt != ntasks ? "\"ntasks\" differs from the lines before"
                        : t < 0 || t >= nt            ? "\"task\" outside 0 .. ntasks - 1"
                                                      : lam__bad_numbers(l);
      if (why) {
        snprintf(err, errlen, "%s:%ld: %s", in[f], lineno, why);
        json_decref(l);
        fclose(fp);
        goto done;
      }
      if (!hash && !(hash = strdup(h))) goto oom_file;
      ntasks = nt;
      if (n == cap) {
        size_t nc = cap ? 2 * cap : 256;
        lam__entry *ne = realloc(e, nc * sizeof *e);
        if (!ne) goto oom_file;
        e = ne;
        cap = nc;
      }
      const char *st = json_string_value(json_object_get(l, "status"));
      e[n] = (lam__entry){.task = json_is_integer(task) ? json_integer_value(task) : -1,
                          .seq = (int64_t)n,
                          .ok = st && !strcmp(st, "ok"),
                          .line = l};
      n++;
      s->total = (int64_t)ntasks;
      continue;
    oom_file:
      json_decref(l);
      fclose(fp);
      snprintf(err, errlen, "%s: out of memory", in[f]);
      rc = LAM_EXIT_INTERNAL;
      goto done;
    }
    int rerr = ferror(fp) ? errno : 0; /* a folder: EISDIR */
    fclose(fp);
    if (rerr) {
      snprintf(err, errlen, "%s: cannot read: %s", in[f], strerror(rerr));
      goto done;
    }
  }
  if (n == 0) {
    snprintf(err, errlen, "no report lines in the input%s: nothing to merge (a shard with no "
             "tasks, or one that has not run yet, leaves an empty report)", nin == 1 ? "" : "s");
    goto done;
  }
  qsort(e, n, sizeof *e, lam__entry_cmp);
  if (lam_ctx_new(&ctx, NULL) != LAM_OK) {
    rc = LAM_EXIT_INTERNAL;
    goto done;
  }
  lam__atomic a;
  if (lam__atomic_open(ctx, &a, out, 1) != LAM_OK) {
    snprintf(err, errlen, "%s", lam_errmsg(ctx));
    rc = LAM_EXIT_INPUT;
    goto done;
  }
  for (size_t g = 0; g < n;) {
    size_t end = g, pick = g;
    while (end < n && e[end].task == e[g].task)
      end++;
    for (size_t k = g; k < end; k++)
      if (e[k].ok || !e[pick].ok) pick = k; /* last ok, else last */
    char *text = json_dumps(e[pick].line, JSON_COMPACT);
    if (text) fprintf(a.fp, "%s\n", text);
    free(text);
    lam_summary_add(s, e[pick].line);
    g = end;
  }
  if (lam__atomic_commit(ctx, &a) != LAM_OK) {
    snprintf(err, errlen, "%s", lam_errmsg(ctx));
    rc = LAM_EXIT_INPUT;
    goto done;
  }
  rc = LAM_EXIT_OK;
done:
  for (size_t k = 0; k < n; k++)
    json_decref(e[k].line);
  free(e);
  free(buf);
  free(hash);
  lam_ctx_free(ctx);
  return rc;
}
