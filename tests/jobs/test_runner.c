/* test_runner.c — the batch runner (jobs/run.c, pool.c, report.c, shard.c,
 * resume.c) against the fake job of fake_job.c: shards, resume after a kill,
 * failing and crashing tasks, signals, memory budget, report merge. Each run
 * is `lamina run` in a forked child, as a user (or Slurm) would start it. */
#define _GNU_SOURCE
#include "fixtures.h"
#include "jobs/run.h"

#include "engine/internal.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

/* ---- helpers ---------------------------------------------------------------- */

/* snprintf that fails the test when the text does not fit. */
#define PATHF(buf, size, ...) assert_true(snprintf(buf, size, __VA_ARGS__) < (int)(size))

static char *job_file(const char *dir, const char *name, const char *json) {
  static char path[8][1024];
  static int slot;
  char *p = path[slot++ % 8];
  PATHF(p, 1024, "%s/%s", dir, name);
  FILE *f = fopen(p, "w");
  assert_non_null(f);
  fputs(json, f);
  fclose(f);
  return p;
}

static void sleep_ms(int ms) {
  struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
  nanosleep(&ts, NULL);
}

/* Forks `lamina CMD args...` (stdout and stderr to DIR/out.txt, err.txt). */
static pid_t start(const char *dir, const char *cmd, char **args) {
  pid_t pid = fork();
  assert_true(pid >= 0);
  if (pid == 0) {
    char out[1024], err[1024];
    PATHF(out, sizeof out, "%s/out.txt", dir);
    PATHF(err, sizeof err, "%s/err.txt", dir);
    if (!freopen(out, "w", stdout) || !freopen(err, "w", stderr)) _exit(99);
    setvbuf(stderr, NULL, _IONBF, 0); /* as a terminal's: the tests read it live */
    char *argv[32];
    int argc = 0;
    argv[argc++] = (char *)cmd;
    for (; args[argc - 1] && argc < 31; argc++)
      argv[argc] = args[argc - 1];
    argv[argc] = NULL;
    int rc = !strcmp(cmd, "run") ? lam_cmd_run(argc, argv) : lam_cmd_report(argc, argv);
    fflush(NULL);
    exit(rc);
  }
  return pid;
}

static int finish(pid_t pid) {
  int status;
  while (waitpid(pid, &status, 0) < 0)
    assert_int_equal(errno, EINTR);
  assert_true(WIFEXITED(status));
  return WEXITSTATUS(status);
}

#define RUN(dir, cmd, ...) finish(start(dir, cmd, (char *[]){__VA_ARGS__, NULL}))

static char *slurp(const char *path) {
  FILE *f = fopen(path, "rb");
  if (!f) return NULL;
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  rewind(f);
  char *s = malloc((size_t)n + 1);
  assert_int_equal(fread(s, 1, (size_t)n, f), (size_t)n);
  s[n] = 0;
  fclose(f);
  return s;
}

static void dump_err(const char *dir) {
  char p[1024];
  PATHF(p, sizeof p, "%s/err.txt", dir);
  char *s = slurp(p);
  if (s && *s) fprintf(stderr, "--- lamina stderr:\n%s---\n", s);
  free(s);
}

/* The report's lines as a JSON array (fails the test on a bad line). */
static json_t *read_report(const char *path) {
  FILE *f = fopen(path, "r");
  assert_non_null(f);
  json_t *a = json_array();
  char *line = NULL;
  size_t cap = 0;
  while (getline(&line, &cap, f) > 0) {
    json_error_t je;
    json_t *l = json_loads(line, 0, &je);
    if (!l) fprintf(stderr, "bad report line: %s (%s)\n", line, je.text);
    assert_non_null(l);
    json_array_append_new(a, l);
  }
  free(line);
  fclose(f);
  return a;
}

static json_t *line_of(json_t *rep, int64_t t) {
  size_t k;
  json_t *l;
  json_array_foreach(rep, k, l) if (json_integer_value(json_object_get(l, "task")) == t) return l;
  return NULL;
}

static const char *str(json_t *l, const char *key) {
  return json_string_value(json_object_get(l, key));
}

/* Task t's output is complete and exactly what the fake writes. */
static int output_ok(const char *outdir, int64_t t) {
  char p[1024], want[64];
  PATHF(p, sizeof p, "%s/t%lld.txt", outdir, (long long)t);
  char *s = slurp(p);
  if (!s) return 0;
  int ok = 1;
  const char *c = s;
  for (int k = 0; k < 200 && ok; k++) {
    int n = snprintf(want, sizeof want, "task %lld line %d\n", (long long)t, k);
    ok = strncmp(c, want, (size_t)n) == 0;
    c += n;
  }
  ok = ok && *c == 0;
  free(s);
  return ok;
}

static int exists(const char *dir, const char *name) {
  char p[1024];
  PATHF(p, sizeof p, "%s/%s", dir, name);
  return access(p, F_OK) == 0;
}

/* Task starts recorded in the fake's log: counts[t] += 1 per start. */
static int log_starts(const char *log, int *counts, int n, int *pids, int *npids) {
  FILE *f = fopen(log, "r");
  int total = 0;
  if (npids) *npids = 0;
  if (!f) return 0;
  char line[2048], pocl[1024], omp[32];
  long long t, ns;
  int pid, thr;
  while (fgets(line, sizeof line, f)) {
    if (sscanf(line, "S %lld %d %31s %1023s %d %lld", &t, &pid, omp, pocl, &thr, &ns) != 6)
      continue;
    if (t >= 0 && t < n) counts[t]++;
    total++;
    if (pids) {
      int seen = 0;
      for (int k = 0; k < *npids; k++)
        seen |= pids[k] == pid;
      if (!seen && *npids < 64) pids[(*npids)++] = pid;
    }
  }
  fclose(f);
  return total;
}

static void setup_env(void) {
  unsetenv("SLURM_ARRAY_TASK_ID");
  unsetenv("SLURM_ARRAY_TASK_MIN");
  unsetenv("SLURM_ARRAY_TASK_COUNT");
}

/* ---- shards ------------------------------------------------------------------ */

static void test_shard_cover(void **state) {
  (void)state;
  for (int64_t nt = 0; nt <= 45; nt++)
    for (int64_t b = 1; b <= 7; b++) {
      int64_t nb = lam_shard_nblocks(nt, b);
      assert_int_equal(nb, (nt + b - 1) / b);
      for (int64_t n = 1; n <= 13; n++) {
        int seen[64] = {0};
        int64_t prev_hi = 0, smin = INT64_MAX, smax = 0;
        for (int64_t i = 0; i < n; i++) {
          int64_t lo, hi;
          lam_shard_range(nt, b, i, n, &lo, &hi);
          assert_true(lo <= hi);
          assert_int_equal(lo, prev_hi);        /* contiguous, in order */
          assert_true(lo % b == 0 || lo == nt); /* whole blocks */
          prev_hi = hi;
          for (int64_t t = lo; t < hi; t++)
            seen[t]++;
          int64_t blocks = lam_shard_nblocks(hi, b) - lam_shard_nblocks(lo, b);
          if (blocks < smin) smin = blocks;
          if (blocks > smax) smax = blocks;
        }
        assert_int_equal(prev_hi, nt);
        for (int64_t t = 0; t < nt; t++)
          assert_int_equal(seen[t], 1);
        if (nb > 0) assert_true(smax - smin <= 1); /* balanced to one block */
      }
      /* Array indices: block b is tasks [b*B, min((b+1)*B, n)), each task once. */
      int seen[64] = {0};
      for (int64_t k = 0; k <= nb + 2; k++) {
        int64_t lo, hi;
        lam_shard_block(nt, b, k, &lo, &hi);
        if (k >= nb) assert_int_equal(hi - lo, 0);
        for (int64_t t = lo; t < hi; t++)
          seen[t]++, assert_int_equal(t / b, k);
      }
      for (int64_t t = 0; t < nt; t++)
        assert_int_equal(seen[t], 1);
    }
}

static void test_shard_parse_env(void **state) {
  (void)state;
  int64_t i, n;
  assert_int_equal(lam_shard_parse("2/5", &i, &n), 0);
  assert_int_equal(i, 2);
  assert_int_equal(n, 5);
  assert_int_equal(lam_shard_parse("0/1", &i, &n), 0);
  const char *bad[] = {"5/5", "-1/3", "1/0", "1", "a/3", "1/3x", "/3", "1/", "", " 1/2", "+1/2",
                       "1/ 2", "1/+2"};
  for (size_t k = 0; k < sizeof bad / sizeof *bad; k++)
    assert_int_equal(lam_shard_parse(bad[k], &i, &n), -1);
  lam_shard_slurm s;
  char err[256];
  setup_env();
  assert_int_equal(lam_shard_from_env(&s, err, sizeof err), 0);
  setenv("SLURM_ARRAY_TASK_ID", "7", 1);
  setenv("SLURM_ARRAY_TASK_MIN", "7", 1); /* resubmitted alone: still block 7 */
  assert_int_equal(lam_shard_from_env(&s, err, sizeof err), 1);
  assert_int_equal(s.id, 7);
  assert_int_equal(s.min, 7);
  assert_int_equal(s.count, -1);
  setenv("SLURM_ARRAY_TASK_COUNT", "x", 1);
  assert_int_equal(lam_shard_from_env(&s, err, sizeof err), -1);
  assert_non_null(strstr(err, "SLURM_ARRAY_TASK_COUNT"));
  setenv("SLURM_ARRAY_TASK_COUNT", "3", 1);
  setenv("SLURM_ARRAY_TASK_ID", "+7", 1);
  assert_int_equal(lam_shard_from_env(&s, err, sizeof err), -1);
  setup_env();
}

/* A Slurm array index runs exactly its block and names its report. */
static void test_slurm_array_block(void **state) {
  (void)state;
  const char *d = fx_tmpdir();
  char *job = job_file(d, "job.json", "{\"tasks\": 10, \"block\": 3, \"log\": \"log.txt\"}");
  char out[1024], log[1024];
  PATHF(out, sizeof out, "%s/out", d);
  PATHF(log, sizeof log, "%s/log.txt", d);
  setenv("SLURM_ARRAY_TASK_ID", "2", 1);
  setenv("SLURM_ARRAY_TASK_MIN", "2", 1);
  int rc = RUN(d, "run", job);
  setup_env();
  if (rc) dump_err(d);
  assert_int_equal(rc, 0);
  int counts[10] = {0};
  assert_int_equal(log_starts(log, counts, 10, NULL, NULL), 3);
  for (int t = 0; t < 10; t++)
    assert_int_equal(counts[t], t >= 6 && t < 9);
  assert_true(exists(out, "report.array-2.jsonl"));
  fx_rmdir(d);
}

/* ---- failures, crashes, workers ---------------------------------------------------- */

static void test_fail_and_crash(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  char *job = job_file(d, "job.json",
                       "{\"tasks\": 12, \"fail\": [3], \"crash\": [5, 6], \"log\": \"log.txt\"}");
  char out[1024], rep[1024], log[1024];
  PATHF(out, sizeof out, "%s/out", d);
  PATHF(rep, sizeof rep, "%s/report.jsonl", out);
  PATHF(log, sizeof log, "%s/log.txt", d);
  int rc = RUN(d, "run", job, "--workers", "2", "--threads", "2", "--quiet");
  assert_int_equal(rc, LAM_EXIT_TASKS);
  json_t *r = read_report(rep);
  assert_int_equal(json_array_size(r), 12);
  for (int t = 0; t < 12; t++) {
    json_t *l = line_of(r, t);
    assert_non_null(l);
    int bad = t == 3 || t == 5 || t == 6;
    assert_string_equal(str(l, "status"), bad ? "failed" : "ok");
    assert_int_equal(output_ok(out, t), !bad);
    if (!bad) {
      assert_int_equal(json_integer_value(json_object_get(l, "triangles")), 100 * (t + 1));
      assert_true(json_real_value(json_object_get(json_object_get(l, "ms"), "solve")) == 4.0);
      assert_true(json_number_value(json_object_get(l, "peak_mb")) > 0);
    }
  }
  assert_non_null(strstr(str(line_of(r, 3), "error"), "corrupt face"));
  assert_non_null(strstr(str(line_of(r, 5), "error"), "signal 6"));
  assert_non_null(strstr(str(line_of(r, 6), "error"), "signal 6"));
  /* Two crashes: a crashed worker is replaced when tasks remain to hand out,
   * so 2 + 2 processes, or 2 + 1 when the last crash came after the other
   * worker had taken the remaining tasks (it depends on the schedule). */
  int counts[12] = {0}, pids[64], npids;
  /* Tasks whose outputs the crashed worker's commit thread was making
   * durable run again, so 12 starts plus up to 4 (the commit queue) per
   * crash; the crashing tasks themselves are not retried. */
  int starts = log_starts(log, counts, 12, pids, &npids);
  assert_true(starts >= 12 && starts <= 12 + 2 * 4);
  for (int t = 0; t < 12; t++)
    assert_true(counts[t] >= 1 && counts[t] <= (t == 5 || t == 6 ? 1 : 3));
  assert_true(npids == 3 || npids == 4);
  char p[1024];
  PATHF(p, sizeof p, "%s/err.txt", d);
  char *err = slurp(p);
  assert_non_null(strstr(err, "task 3: "));
  assert_non_null(strstr(err, "corrupt face"));
  free(err);
  json_decref(r);
  fx_rmdir(d);
}

/* workers x threads never exceed T; each live worker its own PoCL cache. */
static void test_threads_split(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  char *job = job_file(d, "job.json", "{\"tasks\": 6, \"sleep_ms\": 30, \"log\": \"log.txt\"}");
  char log[1024];
  PATHF(log, sizeof log, "%s/log.txt", d);
  const char *cases[][3] = {{"4", "3", "1"}, {"4", "2", "2"}, {"2", "5", "1"}};
  for (int c = 0; c < 3; c++) {
    remove(log);
    int rc = RUN(d, "run", job, "--threads", (char *)cases[c][0], "--workers", (char *)cases[c][1],
                 "--force", "--quiet");
    assert_int_equal(rc, 0);
    FILE *f = fopen(log, "r");
    char line[2048], omp[32], pocl[1024], dirs[8][1024];
    int ndirs = 0, pids[8], thr, pid;
    long long t, ns;
    while (fgets(line, sizeof line, f)) {
      if (sscanf(line, "S %lld %d %31s %1023s %d %lld", &t, &pid, omp, pocl, &thr, &ns) != 6)
        continue;
      assert_string_equal(omp, cases[c][2]);
      assert_int_equal(thr, atoi(cases[c][2]));
      int k = 0;
      while (k < ndirs && pids[k] != pid)
        k++;
      if (k == ndirs && ndirs < 8) {
        pids[ndirs] = pid;
        snprintf(dirs[ndirs++], 1024, "%s", pocl);
      }
    }
    fclose(f);
    int T = atoi(cases[c][0]), per = atoi(cases[c][2]);
    assert_true(ndirs * per <= T);
    for (int a = 0; a < ndirs; a++)
      for (int b = a + 1; b < ndirs; b++)
        assert_string_not_equal(dirs[a], dirs[b]);
  }
  fx_rmdir(d);
}

/* ---- resume ---------------------------------------------------------------------- */

/* Finished tasks' records (not the temporary files of records being written). */
static int count_records(const char *outdir) {
  char p[1024];
  PATHF(p, sizeof p, "%s/.lamina/tasks", outdir);
  DIR *dir = opendir(p);
  int n = 0;
  struct dirent *e;
  while (dir && (e = readdir(dir)))
    n += e->d_name[0] != '.' && strlen(e->d_name) > 5 &&
         !strcmp(e->d_name + strlen(e->d_name) - 5, ".json");
  if (dir) closedir(dir);
  return n;
}

/* SIGKILL mid-run; the rerun computes only the unfinished tasks and the
 * outputs equal an uninterrupted run's. */
static void test_resume_after_kill(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  const int n = 16;
  char *job = job_file(d, "job.json",
                       "{\"tasks\": 16, \"sleep_ms\": 60, \"log\": \"log.txt\", \"prepare\": 1}");
  char out[1024], log[1024];
  PATHF(out, sizeof out, "%s/out", d);
  PATHF(log, sizeof log, "%s/log.txt", d);
  pid_t pid = start(d, "run", (char *[]){job, "--workers", "2", "--threads", "2", "--quiet", NULL});
  for (int w = 0; w < 400 && count_records(out) < 5; w++)
    sleep_ms(10);
  kill(pid, SIGKILL);
  int status;
  waitpid(pid, &status, 0);
  assert_true(WIFSIGNALED(status));
  sleep_ms(50); /* the workers die with the parent (PR_SET_PDEATHSIG) */

  lam_job *j;
  char err[512];
  assert_int_equal(lam_job_load(job, &j, err, sizeof err), 0);
  int finished[16], nfin = 0;
  for (int t = 0; t < n; t++) {
    finished[t] = lam_resume_check(j, t, NULL);
    nfin += finished[t];
    if (finished[t]) assert_true(output_ok(out, t));
  }
  assert_true(nfin >= 5 && nfin < n);
  assert_int_equal(lam_resume_check(j, -1, NULL), 1); /* prepare done once */
  /* The killed run's report names no task whose outputs are not durable:
   * a line is written only after its task's commit and record. */
  char rep0[1024];
  PATHF(rep0, sizeof rep0, "%s/report.jsonl", out);
  json_t *r0 = read_report(rep0);
  for (size_t q = 0; q < json_array_size(r0); q++) {
    json_t *t = json_object_get(json_array_get(r0, q), "task");
    if (!json_is_integer(t)) continue; /* the prepare phase */
    assert_true(finished[json_integer_value(t)]);
  }
  json_decref(r0);
  remove(log);
  int rc = RUN(d, "run", job, "--workers", "2", "--quiet");
  assert_int_equal(rc, 0);
  int counts[16] = {0};
  log_starts(log, counts, n, NULL, NULL);
  for (int t = 0; t < n; t++) {
    assert_int_equal(counts[t], !finished[t]); /* only the unfinished, once each */
    assert_true(output_ok(out, t));
    assert_int_equal(lam_resume_check(j, t, NULL), 1);
  }
  /* The killed writers' temporary files (".t3.txt.tmp-PID-SALT") are gone. */
  DIR *dir = opendir(out);
  struct dirent *e;
  while ((e = readdir(dir)))
    assert_null(strstr(e->d_name, ".tmp-"));
  closedir(dir);
  char rep[1024];
  PATHF(rep, sizeof rep, "%s/report.jsonl", out);
  json_t *r = read_report(rep);
  assert_int_equal(json_array_size(r), n);
  for (int t = 0; t < n; t++)
    assert_int_equal(json_is_true(json_object_get(line_of(r, t), "skipped")), finished[t]);
  json_decref(r);

  /* A damaged output is recomputed, and only it; --force redoes all. */
  char p[1024];
  PATHF(p, sizeof p, "%s/t7.txt", out);
  FILE *f = fopen(p, "r+");
  fputs("TASK", f);
  fclose(f);
  remove(log);
  assert_int_equal(RUN(d, "run", job, "--quiet"), 0);
  memset(counts, 0, sizeof counts);
  assert_int_equal(log_starts(log, counts, n, NULL, NULL), 1);
  assert_int_equal(counts[7], 1);
  assert_true(output_ok(out, 7));
  remove(log);
  assert_int_equal(RUN(d, "run", job, "--force", "--quiet"), 0);
  assert_int_equal(log_starts(log, counts, n, NULL, NULL), n);
  lam_job_free(j);

  /* An edited job (new hash) recomputes everything. */
  job = job_file(d, "job.json",
                 "{\"tasks\": 16, \"sleep_ms\": 0, \"log\": \"log.txt\", \"prepare\": 1}");
  remove(log);
  assert_int_equal(RUN(d, "run", job, "--quiet"), 0);
  assert_int_equal(log_starts(log, counts, n, NULL, NULL), n);
  fx_rmdir(d);
}

/* A fresh run folder (returned) with an empty input folder in it (in). */
static const char *inputs_dir(char *in, size_t len) {
  setup_env();
  const char *d = fx_tmpdir();
  PATHF(in, len, "%s/in", d);
  assert_int_equal(mkdir(in, 0777), 0);
  return d;
}

/* An input replaced while its task runs: the record keeps the input as it
 * was before the task read it, so the next run sees the change and
 * recomputes that task (it used to keep the stale output for good); an
 * input edited between runs is recomputed too, the others are skipped. */
static void test_resume_input_edited(void **state) {
  (void)state;
  char in[1024], p[1024], log[1024];
  const char *d = inputs_dir(in, sizeof in);
  for (int t = 0; t < 4; t++) {
    PATHF(p, sizeof p, "%s/%d.off", in, t);
    FILE *f = fopen(p, "w");
    fprintf(f, "input %d\n", t);
    fclose(f);
  }
  PATHF(log, sizeof log, "%s/log.txt", d);
  char *job = job_file(d, "job.json", "{\"tasks\": 4, \"reads\": 1, \"edit\": [2], \"log\": \"log.txt\"}");
  assert_int_equal(RUN(d, "run", job, "--workers", "1", "--quiet"), 0);
  /* the job edits nothing now: what follows sees only the one mid-run edit */
  job = job_file(d, "job.json", "{\"tasks\": 4, \"reads\": 1, \"log\": \"log.txt\"}");
  assert_int_equal(RUN(d, "run", job, "--workers", "1", "--quiet"), 0); /* new hash: all 4 */
  remove(log);
  PATHF(p, sizeof p, "%s/1.off", in);
  FILE *f = fopen(p, "a");
  fputs("edited between runs\n", f);
  fclose(f);
  assert_int_equal(RUN(d, "run", job, "--workers", "1", "--quiet"), 0);
  int counts[4] = {0};
  assert_int_equal(log_starts(log, counts, 4, NULL, NULL), 1);
  assert_int_equal(counts[1], 1);

  /* the mid-run edit, with the job unchanged between the two runs */
  job = job_file(d, "job.json", "{\"tasks\": 4, \"reads\": 1, \"edit\": [2], \"log\": \"log.txt\"}");
  assert_int_equal(RUN(d, "run", job, "--workers", "1", "--quiet"), 0);
  remove(log);
  assert_int_equal(RUN(d, "run", job, "--workers", "1", "--quiet"), 0);
  memset(counts, 0, sizeof counts);
  assert_int_equal(log_starts(log, counts, 4, NULL, NULL), 1);
  assert_int_equal(counts[2], 1); /* edited while it ran: recomputed */
  fx_rmdir(d);
}

/* The pool reads ahead the inputs of the tasks next in line: while task t
 * runs (one worker), task t+1's input is in the page cache, though every
 * input was evicted from it before the run. 20 MiB inputs: past one call's
 * read-ahead window (read_ahead_kb: 128 KiB to 8 MiB). */
long fake_resident_pages(const char *path, long *total); /* fake_job.c */
static void test_prefetch_inputs(void **state) {
  (void)state;
  char in[1024], p[1024], log[1024];
  const char *d = inputs_dir(in, sizeof in);
  static char block[1 << 20];
  memset(block, 'x', sizeof block);
  long total = 0, res = 0;
  for (int t = 0; t < 3; t++) {
    PATHF(p, sizeof p, "%s/%d.off", in, t);
    int fd = open(p, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    assert_true(fd >= 0);
    for (int k = 0; k < 20; k++)
      assert_int_equal(write(fd, block, sizeof block), (ssize_t)sizeof block);
    assert_int_equal(fsync(fd), 0); /* clean pages can be dropped */
    assert_int_equal(posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED), 0);
    close(fd);
    if (t == 1) res = fake_resident_pages(p, &total);
  }
  if (res != 0) { /* tmpfs keeps every page: nothing to see */
    printf("  (page cache not droppable here: %ld of %ld pages stay; not checked)\n", res, total);
    fx_rmdir(d);
    return;
  }
  PATHF(log, sizeof log, "%s/log.txt", d);
  char *job = job_file(d, "job.json",
                       "{\"tasks\": 3, \"reads\": 1, \"probe\": 1, \"sleep_ms\": 500, "
                       "\"log\": \"log.txt\"}");
  assert_int_equal(RUN(d, "run", job, "--workers", "1", "--quiet"), 0);
  FILE *f = fopen(log, "r");
  assert_non_null(f);
  char line[512];
  int seen = 0;
  while (fgets(line, sizeof line, f)) {
    long long t;
    long in_cache, pages;
    if (sscanf(line, "R %lld %ld %ld", &t, &in_cache, &pages) != 3) continue;
    assert_int_equal(pages, total);
    /* task t+1's input, read ahead: 0 without it, 40 % with one call (an
     * 8 MiB window); the kernel may skip a few pages under load (the whole
     * suite on 2 cores once left 36 of 5120 out) */
    assert_true(in_cache >= pages * 9 / 10);
    seen++;
  }
  fclose(f);
  assert_int_equal(seen, 2);
  fx_rmdir(d);
}

/* The commit thread (outputs synced and renamed beside the next task) and
 * LAMINA_COMMIT_THREAD=0 (each output synced and renamed as it is written)
 * give the same outputs, records and report lines (but for the times). */
static void test_commit_thread_same(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  const int n = 10;
  json_t *lines[2][10];
  char *recs[2][10], *outs[2][10];
  for (int mode = 0; mode < 2; mode++) {
    char spec[256], out[1024], rep[1024];
    snprintf(spec, sizeof spec, "{\"tasks\": 10, \"fail\": [4], \"output\": \"out%d\"}", mode);
    char *job = job_file(d, mode ? "job1.json" : "job0.json", spec);
    PATHF(out, sizeof out, "%s/out%d", d, mode);
    PATHF(rep, sizeof rep, "%s/report.jsonl", out);
    if (mode) setenv("LAMINA_COMMIT_THREAD", "0", 1);
    int rc = RUN(d, "run", job, "--workers", "2", "--threads", "2", "--quiet");
    unsetenv("LAMINA_COMMIT_THREAD");
    assert_int_equal(rc, LAM_EXIT_TASKS);
    json_t *r = read_report(rep);
    assert_int_equal(json_array_size(r), n);
    for (int t = 0; t < n; t++) {
      char p[1024];
      PATHF(p, sizeof p, "%s/t%d.txt", out, t);
      outs[mode][t] = slurp(p);
      assert_int_equal(output_ok(out, t), t != 4);
      PATHF(p, sizeof p, "%s/.lamina/tasks/%d.json", out, t);
      json_t *rec = json_load_file(p, 0, NULL);
      assert_int_equal(rec != NULL, t != 4);
      /* the checksums of the outputs; the paths differ by folder only */
      json_t *o = rec ? json_array_get(json_object_get(rec, "outputs"), 0) : NULL;
      recs[mode][t] = o ? strdup(str(o, "sum")) : NULL;
      json_decref(rec);
      json_t *l = json_deep_copy(line_of(r, t));
      assert_non_null(l);
      json_object_del(l, "ms"), json_object_del(l, "finished"), json_object_del(l, "peak_mb");
      json_object_del(l, "worker"), json_object_del(l, "outputs"), json_object_del(l, "job");
      lines[mode][t] = l;
    }
    json_decref(r);
  }
  for (int t = 0; t < n; t++) {
    assert_true(t == 4 ? !outs[0][t] && !outs[1][t] : !strcmp(outs[0][t], outs[1][t]));
    assert_true(t == 4 ? !recs[0][t] && !recs[1][t] : !strcmp(recs[0][t], recs[1][t]));
    assert_true(json_equal(lines[0][t], lines[1][t]));
    for (int m = 0; m < 2; m++)
      free(outs[m][t]), free(recs[m][t]), json_decref(lines[m][t]);
  }
  fx_rmdir(d);
}

/* ---- signals -------------------------------------------------------------------- */

static void test_sigterm(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  char *job = job_file(d, "job.json", "{\"tasks\": 12, \"sleep_ms\": 150, \"log\": \"log.txt\"}");
  char out[1024], log[1024], rep[1024];
  PATHF(out, sizeof out, "%s/out", d);
  PATHF(log, sizeof log, "%s/log.txt", d);
  PATHF(rep, sizeof rep, "%s/report.jsonl", out);
  pid_t pid = start(d, "run", (char *[]){job, "--workers", "2", "--threads", "2", "--quiet", NULL});
  for (int w = 0; w < 400 && count_records(out) < 2; w++)
    sleep_ms(10);
  kill(pid, SIGTERM);
  assert_int_equal(finish(pid), LAM_EXIT_REQUEUE);
  /* Every task started was let finish and reported; the rest never ran. */
  int counts[12] = {0};
  int started = log_starts(log, counts, 12, NULL, NULL);
  json_t *r = read_report(rep);
  assert_int_equal((int)json_array_size(r), started);
  assert_true(started >= 2 && started < 12);
  for (int t = 0; t < 12; t++) {
    assert_int_equal(line_of(r, t) != NULL, counts[t]);
    assert_int_equal(output_ok(out, t), counts[t]);
  }
  json_decref(r);

  /* A second signal abandons the running tasks at once. Each signal is sent
   * once the previous step is seen (signals sent together would merge). */
  job = job_file(d, "job2.json",
                 "{\"tasks\": 4, \"sleep_ms\": 5000, \"output\": \"out2\", \"log\": \"log2.txt\"}");
  PATHF(log, sizeof log, "%s/log2.txt", d);
  pid = start(d, "run", (char *[]){job, "--workers", "2", "--threads", "2", "--quiet", NULL});
  for (int w = 0; w < 500 && log_starts(log, counts, 12, NULL, NULL) < 2; w++)
    sleep_ms(10);
  double t0 = lam__now_ms();
  kill(pid, SIGINT);
  char errf[1024];
  PATHF(errf, sizeof errf, "%s/err.txt", d);
  for (int w = 0; w < 500; w++) {
    char *e = slurp(errf);
    int seen = e && strstr(e, "no new tasks");
    free(e);
    if (seen) break;
    sleep_ms(10);
  }
  kill(pid, SIGINT);
  assert_int_equal(finish(pid), LAM_EXIT_REQUEUE);
  assert_true(lam__now_ms() - t0 < 3000);
  PATHF(out, sizeof out, "%s/out2", d);
  for (int t = 0; t < 4; t++)
    assert_false(output_ok(out, t));
  fx_rmdir(d);
}

/* ---- memory budget ------------------------------------------------------------------- */

static void test_memory_budget(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  char *job = job_file(d, "job.json",
                       "{\"tasks\": 6, \"big\": [2], \"mem_mb\": 60, \"sleep_ms\": 40,"
                       " \"log\": \"log.txt\"}");
  char out[1024], log[1024], rep[1024];
  PATHF(out, sizeof out, "%s/out", d);
  PATHF(log, sizeof log, "%s/log.txt", d);
  PATHF(rep, sizeof rep, "%s/report.jsonl", out);
  int rc = RUN(d, "run", job, "--workers", "2", "--threads", "2", "--memory-mb", "100", "--quiet");
  assert_int_equal(rc, LAM_EXIT_TASKS);
  json_t *r = read_report(rep);
  assert_int_equal(json_array_size(r), 6);
  for (int t = 0; t < 6; t++) {
    assert_string_equal(str(line_of(r, t), "status"), t == 2 ? "failed" : "ok");
    assert_int_equal(output_ok(out, t), t != 2);
  }
  assert_non_null(strstr(str(line_of(r, 2), "error"), "exceeds the memory budget of 100.0 MB"));
  json_decref(r);
  /* 2 x 60 MB does not fit in 100 MB: the tasks never overlapped. */
  FILE *f = fopen(log, "r");
  char line[2048], omp[32], pocl[1024];
  long long t, ns, s[6] = {0}, e[6] = {0};
  int pid, thr, n = 0;
  while (fgets(line, sizeof line, f)) {
    if (sscanf(line, "S %lld %d %31s %1023s %d %lld", &t, &pid, omp, pocl, &thr, &ns) == 6)
      s[t] = ns, n++;
    else if (sscanf(line, "E %lld %lld", &t, &ns) == 2)
      e[t] = ns;
  }
  fclose(f);
  assert_int_equal(n, 5);
  for (int a = 0; a < 6; a++)
    for (int b = 0; b < 6; b++)
      if (a != b && a != 2 && b != 2) assert_true(e[a] <= s[b] || e[b] <= s[a]);
  fx_rmdir(d);
}

/* ---- reports ---------------------------------------------------------------------- */

static void test_shards_and_merge(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  char *job = job_file(d, "job.json", "{\"tasks\": 11, \"block\": 2, \"fail\": [4]}");
  char out[1024], in[3][1024], merged[1024];
  PATHF(out, sizeof out, "%s/out", d);
  for (int i = 0; i < 3; i++) {
    char sh[16];
    PATHF(sh, sizeof sh, "%d/3", i);
    int rc = RUN(d, "run", job, "--shard", sh, "--quiet");
    assert_int_equal(rc, i == 1 ? LAM_EXIT_TASKS : 0); /* blocks 2-3: tasks 4-7 */
    PATHF(in[i], 1024, "%s/report.shard-%d-of-3.jsonl", out, i);
    assert_true(access(in[i], F_OK) == 0);
  }
  /* A later ok line for task 4 wins over the failed one; a later failed line
   * for task 0 does not replace its ok line; duplicates collapse. */
  json_t *r1 = read_report(in[1]);
  json_t *l4 = json_deep_copy(line_of(r1, 4));
  json_object_set_new(l4, "status", json_string("ok"));
  json_object_set_new(l4, "error", json_string(""));
  json_t *l0 = json_deep_copy(l4);
  json_object_set_new(l0, "task", json_integer(0));
  json_object_set_new(l0, "status", json_string("failed"));
  char extra[1024];
  PATHF(extra, sizeof extra, "%s/extra.jsonl", d);
  FILE *f = fopen(extra, "w");
  char *a = json_dumps(l4, JSON_COMPACT), *b = json_dumps(l0, JSON_COMPACT);
  fprintf(f, "%s\n%s\n", a, b);
  fclose(f);
  free(a), free(b);
  PATHF(merged, sizeof merged, "%s/merged.jsonl", d);
  assert_int_equal(RUN(d, "report", "merge", merged, in[0], in[1], in[2], in[1], extra), 0);
  json_t *m = read_report(merged);
  assert_int_equal(json_array_size(m), 11);
  for (int t = 0; t < 11; t++) {
    json_t *l = json_array_get(m, (size_t)t);
    assert_int_equal(json_integer_value(json_object_get(l, "task")), t); /* sorted */
    assert_string_equal(str(l, "status"), "ok");
  }
  char p[1024];
  PATHF(p, sizeof p, "%s/out.txt", d);
  char *summary = slurp(p);
  assert_non_null(strstr(summary, "11 ok, 0 failed"));
  free(summary);
  json_decref(m);
  /* Without the fix-up line, task 4 stays failed: exit 4. */
  assert_int_equal(RUN(d, "report", "merge", merged, in[0], in[1], in[2]), LAM_EXIT_TASKS);
  /* Lines of another job are refused, naming the file and line. */
  json_object_set_new(l0, "job", json_string("0123456789abcdef"));
  f = fopen(extra, "w");
  a = json_dumps(l0, JSON_COMPACT);
  fprintf(f, "%s\n", a);
  fclose(f);
  free(a);
  assert_int_equal(RUN(d, "report", "merge", merged, in[0], extra), LAM_EXIT_INPUT);
  PATHF(p, sizeof p, "%s/err.txt", d);
  char *err = slurp(p);
  assert_non_null(strstr(err, "extra.jsonl:1: comes from another job"));
  free(err);
  json_decref(l4);
  json_decref(l0);
  json_decref(r1);
  fx_rmdir(d);
}

/* A failing prepare phase: no task runs, the report says why, exit 4; a
 * worker that cannot start: exit 3. */
static void test_prepare_worker_fail(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  char *job = job_file(d, "job.json", "{\"tasks\": 3, \"prepare\": 2, \"log\": \"log.txt\"}");
  char rep[1024], log[1024];
  PATHF(rep, sizeof rep, "%s/out/report.jsonl", d);
  PATHF(log, sizeof log, "%s/log.txt", d);
  assert_int_equal(RUN(d, "run", job, "--quiet"), LAM_EXIT_TASKS);
  assert_int_equal(access(log, F_OK), -1); /* no task started */
  json_t *r = read_report(rep);
  assert_int_equal(json_array_size(r), 1);
  assert_string_equal(str(json_array_get(r, 0), "task"), "prepare");
  assert_string_equal(str(json_array_get(r, 0), "error"), "source.off: not a mesh");
  json_decref(r);
  /* Workers that cannot start end the run at once with exit 3. */
  job = job_file(d, "job.json", "{\"tasks\": 3, \"sleep_ms\": -1}");
  assert_int_equal(RUN(d, "run", job, "--quiet"), LAM_EXIT_INTERNAL);
  char p[1024];
  PATHF(p, sizeof p, "%s/err.txt", d);
  char *err = slurp(p);
  assert_non_null(strstr(err, "no OpenCL device found (fake)"));
  free(err);
  fx_rmdir(d);
}

/* Workers killed while they start (the OOM killer during loading, say)
 * are replaced, their tasks (and the prepare phase) run on the next ones;
 * past LAM__START_RETRIES such deaths the run ends with exit 3. */
static void test_worker_start_killed(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  char p[1024], out[1024];
  PATHF(p, sizeof p, "%s/err.txt", d);
  char *job = job_file(d, "a.json", "{\"tasks\": 4, \"prepare\": 1, \"start_kill\": 2, "
                                    "\"limits\": {\"workers\": 2, \"threads\": 2}}");
  int rc = RUN(d, "run", job, "--quiet");
  if (rc != LAM_EXIT_OK) dump_err(d);
  assert_int_equal(rc, LAM_EXIT_OK);
  for (int t = 0; t < 4; t++) {
    PATHF(out, sizeof out, "%s/out/t%d.txt", d, t);
    assert_int_equal(access(out, F_OK), 0);
  }
  char *err = slurp(p);
  assert_non_null(strstr(err, "while starting; starting another"));
  free(err);
  job = job_file(d, "b.json", "{\"tasks\": 2, \"output\": \"out2\", \"start_kill\": 9}");
  assert_int_equal(RUN(d, "run", job, "--quiet"), LAM_EXIT_INTERNAL);
  err = slurp(p);
  assert_non_null(strstr(err, "killed by signal 9 (Killed) while starting\n"));
  free(err);
  fx_rmdir(d);
}

static void test_dry_run_json(void **state) {
  (void)state;
  setup_env();
  const char *d = fx_tmpdir();
  char *job = job_file(d, "job.json", "{\"tasks\": 3, \"big\": [1]}");
  char out[1024], p[1024];
  PATHF(out, sizeof out, "%s/out", d);
  PATHF(p, sizeof p, "%s/out.txt", d);
  assert_int_equal(RUN(d, "run", job, "--dry-run", "--memory-mb", "50", "--threads", "2"), 0);
  assert_int_equal(access(out, F_OK), -1); /* wrote nothing */
  char *s = slurp(p);
  assert_non_null(strstr(s, "2 workers x 1 threads"));
  assert_non_null(strstr(s, "task 1  run   1000000 MB"));
  assert_non_null(strstr(s, "exceeds the memory budget"));
  free(s);
  /* --memory-mb 0 lifts the job's budget */
  job = job_file(d, "lim.json", "{\"tasks\": 3, \"big\": [1], \"limits\": {\"memory_mb\": 50}}");
  assert_int_equal(RUN(d, "run", job, "--dry-run"), 0);
  s = slurp(p);
  assert_non_null(strstr(s, "memory budget 50 MB"));
  free(s);
  assert_int_equal(RUN(d, "run", job, "--dry-run", "--memory-mb", "0"), 0);
  s = slurp(p);
  assert_non_null(strstr(s, "memory budget none"));
  assert_null(strstr(s, "exceeds the memory budget"));
  free(s);
  /* --json: one event per task plus start and summary, all JSON. */
  job = job_file(d, "job.json", "{\"tasks\": 3}");
  assert_int_equal(RUN(d, "run", job, "--json"), 0);
  json_t *ev = read_report(p);
  assert_int_equal(json_array_size(ev), 5);
  assert_string_equal(str(json_array_get(ev, 0), "event"), "start");
  assert_string_equal(str(json_array_get(ev, 2), "event"), "task");
  assert_string_equal(str(json_array_get(ev, 4), "event"), "summary");
  assert_int_equal(json_integer_value(json_object_get(json_array_get(ev, 4), "ok")), 3);
  json_decref(ev);
  /* Usage errors. */
  assert_int_equal(RUN(d, "run", job, "--shard", "3/3"), LAM_EXIT_USAGE);
  assert_int_equal(RUN(d, "run", job, "--quiet", "--json"), LAM_EXIT_USAGE);
  fx_rmdir(d);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_shard_cover),
      cmocka_unit_test(test_shard_parse_env),
      cmocka_unit_test(test_slurm_array_block),
      cmocka_unit_test(test_fail_and_crash),
      cmocka_unit_test(test_threads_split),
      cmocka_unit_test(test_resume_after_kill),
      cmocka_unit_test(test_resume_input_edited),
      cmocka_unit_test(test_prefetch_inputs),
      cmocka_unit_test(test_commit_thread_same),
      cmocka_unit_test(test_sigterm),
      cmocka_unit_test(test_memory_budget),
      cmocka_unit_test(test_shards_and_merge),
      cmocka_unit_test(test_dry_run_json),
      cmocka_unit_test(test_prepare_worker_fail),
      cmocka_unit_test(test_worker_start_killed),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
