/* resume.c — per-task records that let a re-run skip finished tasks.
 *
 * After a task's outputs are written (each atomically, by job.c), its worker
 * writes OUTDIR/.lamina/tasks/<t>.json holding the job hash, the size and
 * checksum of every output, the size and modification time of every file
 * the task read (lam_job_task_reads: its input, the source, bases, id
 * lists) and the task's report line. A task is skipped only when that
 * record exists, names the same job hash and the same output paths, every
 * output still has the recorded size and checksum and every file read the
 * recorded size and time: a killed run (record missing), an edited job
 * (hash differs), a damaged or replaced output (checksum differs) or an
 * edited input (size or time differs) all mean "recompute". */
#include "run.h"

#include "io/atomic.h"

#include <errno.h>
#include <inttypes.h>
#include <stdlib.h>
#include <string.h>
#include <dirent.h>
#include <glob.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

/* 4 lanes of multiply-rotate over 8-byte words (xxHash64's round, without
 * its finalisation subtleties): a word at a time, so hashing costs far less
 * than reading the file; the length is mixed in at the end. */
#define LAM__P1 0x9E3779B185EBCA87ull
#define LAM__P2 0xC2B2AE3D27D4EB4Full
static inline uint64_t lam__round(uint64_t h, uint64_t v) {
  h += v * LAM__P2;
  h = (h << 31) | (h >> 33);
  return h * LAM__P1;
}

int lam_file_digest(const char *path, int64_t *size, uint64_t *sum) {
  FILE *f = fopen(path, "rb");
  if (!f) return -1;
  enum { CHUNK = 1 << 20 };
  uint64_t *buf = malloc(CHUNK);
  if (!buf) {
    fclose(f);
    return -1;
  }
  uint64_t h[4] = {LAM__P1 + LAM__P2, LAM__P2, 0, (uint64_t)0 - LAM__P1};
  int64_t total = 0;
  size_t got;
  while ((got = fread(buf, 1, CHUNK, f)) > 0) {
    size_t words = got / 8;
    if (got % 8) { /* only the file's last chunk can be short: zero-pad it */
      memset((char *)buf + got, 0, 8 - got % 8);
      words++;
    }
    for (size_t k = 0; k < words; k++)
      h[k & 3] = lam__round(h[k & 3], buf[k]);
    total += (int64_t)got;
  }
  int bad = ferror(f);
  fclose(f);
  free(buf);
  if (bad) return -1;
  uint64_t r = (uint64_t)total * LAM__P1;
  for (int k = 0; k < 4; k++)
    r = lam__round(r ^ h[k], h[k]);
  r ^= r >> 29;
  *size = total;
  *sum = r;
  return 0;
}

int lam_mkdirs(const char *dir) {
  char buf[4096];
  size_t n = strlen(dir);
  if (n == 0 || n >= sizeof buf) {
    errno = ENAMETOOLONG;
    return -1;
  }
  memcpy(buf, dir, n + 1);
  for (size_t k = 1; k <= n; k++) {
    if (buf[k] != '/' && buf[k] != 0) continue;
    char c = buf[k];
    buf[k] = 0;
    if (mkdir(buf, 0777) != 0 && errno != EEXIST) return -1;
    buf[k] = c;
  }
  struct stat sb;
  if (stat(dir, &sb) != 0) return -1;
  if (!S_ISDIR(sb.st_mode)) {
    errno = ENOTDIR;
    return -1;
  }
  return 0;
}

char *lam_resume_path(const lam_job *j, int64_t t) {
  const char *od = lam_job_output_dir(j);
  size_t n = strlen(od) + 64;
  char *p = malloc(n);
  if (!p) return NULL;
  if (t >= 0)
    snprintf(p, n, "%s/.lamina/tasks/%" PRId64 ".json", od, t);
  else
    snprintf(p, n, "%s/.lamina/prepare.json", od);
  return p;
}

/* The files task t read, as [{path, size, mtime}] (mtime in ns); what the
 * prepare phase made for it, by the checksums its record holds (a shard
 * that prepares again makes the same bytes, at another time). */
typedef struct lam__rd { json_t *arr; const char *const *prep; int nprep; } lam__rd;

static void lam__add_read(void *arg, const char *path) {
  lam__rd *r = arg;
  json_t *arr = r->arr;
  for (int k = 0; k < r->nprep; k++)
    if (!strcmp(path, r->prep[k])) return; /* below */
  struct stat sb;
  json_int_t size = -1, ns = -1;
  if (stat(path, &sb) == 0) {
    size = (json_int_t)sb.st_size;
    ns = (json_int_t)sb.st_mtim.tv_sec * 1000000000 + sb.st_mtim.tv_nsec;
  }
  json_array_append_new(arr, json_pack("{s:o,s:I,s:I}", "path", lam_json_path(path), "size", size,
                                       "mtime", ns));
}

json_t *lam_resume_reads(const lam_job *j, int64_t t) {
  lam__rd r = {json_array(), NULL, t >= 0 ? lam_job_prepare_outputs(j, &r.prep) : 0};
  if (!r.arr) return NULL;
  lam_job_task_reads(j, t, lam__add_read, &r);
  if (r.nprep > 0) {
    char *path = lam_resume_path(j, -1);
    json_t *rec = path ? json_load_file(path, 0, NULL) : NULL;
    json_t *outs = json_object_get(rec, "outputs");
    json_array_append_new(r.arr, json_pack("{s:O}", "prepared", outs ? outs : json_null()));
    json_decref(rec);
    free(path);
  }
  return r.arr;
}

/* The outputs of task t (t < 0: the prepare phase). */
static int lam__outputs(const lam_job *j, int64_t t, const char *const **paths) {
  *paths = NULL;
  return t >= 0 ? lam_job_task_outputs(j, t, paths) : lam_job_prepare_outputs(j, paths);
}

int lam_resume_check(const lam_job *j, int64_t t, json_t **line) {
  if (line) *line = NULL;
  char *path = lam_resume_path(j, t);
  if (!path) return 0;
  json_t *rec = json_load_file(path, 0, NULL);
  free(path);
  if (!rec) return 0;
  int ok = 0;
  const char *const *outs;
  int nout = lam__outputs(j, t, &outs);
  json_t *arr = json_object_get(rec, "outputs");
  const char *hash = json_string_value(json_object_get(rec, "task_hash"));
  char th[65];
  lam_job_task_hash(j, t, th);
  if (!hash || strcmp(hash, th) != 0 || !json_is_array(arr) ||
      (int)json_array_size(arr) != nout)
    goto done;
  for (int k = 0; k < nout; k++) {
    json_t *o = json_array_get(arr, (size_t)k);
    const char *p = json_string_value(json_object_get(o, "path"));
    const char *sum = json_string_value(json_object_get(o, "sum"));
    json_t *size = json_object_get(o, "size");
    int64_t sz;
    uint64_t s;
    char hex[17];
    json_t *want = lam_json_path(outs[k]);
    int same = p && want && !strcmp(p, json_string_value(want));
    json_decref(want);
    if (!same || !sum || !json_is_integer(size)) goto done;
    if (lam_file_digest(outs[k], &sz, &s) != 0 || sz != json_integer_value(size)) goto done;
    snprintf(hex, sizeof hex, "%016" PRIx64, s);
    if (strcmp(hex, sum) != 0) goto done;
  }
  json_t *now = lam_resume_reads(j, t); /* the inputs as they are now */
  ok = now && json_equal(now, json_object_get(rec, "reads"));
  json_decref(now);
  if (!ok) goto done;
  if (line) {
    json_t *l = json_object_get(rec, "line");
    *line = json_is_object(l) ? json_deep_copy(l) : NULL;
    ok = *line != NULL;
    if (ok) { /* of this job now (its hash and task count may have moved) */
      json_object_set_new(*line, "job", json_string(lam_job_hash(j)));
      json_object_set_new(*line, "ntasks", json_integer(lam_job_ntasks(j)));
    }
  }
done:
  json_decref(rec);
  return ok;
}

int lam_resume_record(const lam_job *j, int64_t t, const json_t *line, json_t *reads, char *err,
                      size_t errlen) {
  const char *const *outs;
  int nout = lam__outputs(j, t, &outs);
  char *path = lam_resume_path(j, t);
  json_t *rec = json_object(), *arr = json_array();
  char *text = NULL;
  lam_ctx *ctx = NULL;
  int rc = -1;
  if (!path || !rec || !arr || !reads) {
    snprintf(err, errlen, "out of memory writing a resume record");
    goto done;
  }
  for (int k = 0; k < nout; k++) {
    int64_t sz;
    uint64_t s;
    char hex[17];
    if (lam_file_digest(outs[k], &sz, &s) != 0) {
      snprintf(err, errlen, "%s: cannot read the output back: %s", outs[k], strerror(errno));
      goto done;
    }
    snprintf(hex, sizeof hex, "%016" PRIx64, s);
    json_array_append_new(
        arr, json_pack("{s:o,s:I,s:s}", "path", lam_json_path(outs[k]), "size", (json_int_t)sz,
                       "sum", hex));
  }
  char th[65];
  lam_job_task_hash(j, t, th);
  json_object_set_new(rec, "job", json_string(lam_job_hash(j)));
  json_object_set_new(rec, "task_hash", json_string(th));
  json_object_set_new(rec, "task", json_integer(t));
  json_object_set(rec, "outputs", arr);
  json_object_set(rec, "reads", reads);
  json_object_set_new(rec, "line", json_deep_copy(line));
  text = json_dumps(rec, JSON_COMPACT);
  char *slash = strrchr(path, '/');
  *slash = 0;
  int mk = lam_mkdirs(path);
  *slash = '/';
  if (!text || mk != 0) {
    snprintf(err, errlen, "%s: cannot create the folder: %s", path, strerror(errno));
    goto done;
  }
  lam__atomic a;
  if (lam_ctx_new(&ctx, NULL) != LAM_OK) goto done;
  if (lam__atomic_open(ctx, &a, path, 1) != LAM_OK) {
    snprintf(err, errlen, "%s", lam_errmsg(ctx));
    goto done;
  }
  fputs(text, a.fp);
  fputc('\n', a.fp);
  if (lam__atomic_commit(ctx, &a) != LAM_OK) {
    snprintf(err, errlen, "%s", lam_errmsg(ctx));
    goto done;
  }
  rc = 0;
done:
  lam_ctx_free(ctx);
  free(text);
  free(path);
  json_decref(arr);
  json_decref(rec);
  return rc;
}

/* Whether the writer pid of a temporary file is gone: no such process, or
 * a zombie (dead, but not yet reaped: a killed run's workers are reparented
 * and may wait a while for that). */
static int lam__pid_gone(long pid) {
  if (kill((pid_t)pid, 0) != 0) return errno == ESRCH;
  char path[64], buf[256];
  snprintf(path, sizeof path, "/proc/%ld/stat", pid);
  FILE *f = fopen(path, "r");
  if (!f) return 0;
  size_t n = fread(buf, 1, sizeof buf - 1, f);
  fclose(f);
  buf[n] = 0;
  const char *paren = strrchr(buf, ')'); /* "pid (comm) S ..." */
  return paren && paren[1] == ' ' && (paren[2] == 'Z' || paren[2] == 'X');
}

/* io/atomic.c names its temporary files ".<name>.tmp-<pid>-<salt>" beside
 * the target; a killed writer leaves its own behind. */
void lam_resume_clean_temps(const lam_job *j, int64_t t) {
  const char *const *outs;
  int nout = lam__outputs(j, t, &outs);
  for (int k = 0; k < nout; k++) {
    const char *slash = strrchr(outs[k], '/');
    char pat[4200];
    if (!slash || snprintf(pat, sizeof pat, "%.*s/.%s.tmp-*", (int)(slash - outs[k]), outs[k],
                           slash + 1) >= (int)sizeof pat)
      continue;
    glob_t g;
    if (glob(pat, GLOB_NOSORT, NULL, &g) != 0) continue;
    for (size_t m = 0; m < g.gl_pathc; m++) {
      const char *base = strrchr(g.gl_pathv[m], '/') + 1;
      long pid = lam__atomic_temp_pid(base);
      if (pid > 0 && lam__pid_gone(pid)) unlink(g.gl_pathv[m]);
    }
    globfree(&g);
  }
}

void lam_resume_sweep_temps(const char *dir) {
  DIR *d = opendir(dir);
  if (!d) return;
  struct dirent *e;
  while ((e = readdir(d))) {
    long pid = lam__atomic_temp_pid(e->d_name);
    if (pid <= 0 || !lam__pid_gone(pid)) continue;
    char path[4352];
    if (snprintf(path, sizeof path, "%s/%s", dir, e->d_name) < (int)sizeof path) unlink(path);
  }
  closedir(d);
}

void lam_resume_forget(const lam_job *j, int64_t t) {
  char *path = lam_resume_path(j, t);
  if (path) remove(path);
  free(path);
}
