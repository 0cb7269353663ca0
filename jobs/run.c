/* run.c — `lamina run`, `lamina validate`, `lamina report merge`: planning
 * (shard, resume, threads, workers, memory), the report file, the summary.
 * The pool itself is in pool.c; users' documentation in jobs/RUNNING.md. */
#include "run.h"


#include <errno.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>

static const char lam_run_help[] =
    "usage: lamina run JOB [--dry-run] [--shard I/N] [--workers W] [--threads T]\n"
    "                      [--memory-mb M] [--report FILE] [--force] [--quiet|--json]\n"
    "\n"
    "Runs every task of a job file (jobs/FORMAT.md) on a pool of worker processes;\n"
    "a re-run skips the tasks whose outputs exist and match their checksums.\n"
    "\n"
    "  --dry-run          print the plan (tasks, predicted memory, workers x threads)\n"
    "                     and write nothing\n"
    "  --shard I/N        only the I-th (0-based) of N disjoint slices of the manifest\n"
    "                     (whole blocks of the job's block_size tasks). Without it, inside\n"
    "                     a Slurm array task, block SLURM_ARRAY_TASK_ID is run\n"
    "  --workers W        concurrent tasks (default: job limits, else min(tasks, T))\n"
    "  --threads T        threads for the whole run, split evenly between workers\n"
    "                     (default: job limits, capped by the CPUs granted: affinity,\n"
    "                     OMP_NUM_THREADS, SLURM_CPUS_PER_TASK)\n"
    "  --memory-mb M      budget of predicted task memory; tasks wait until theirs fits,\n"
    "                     a task larger than M fails alone (default: job limits, else none;\n"
    "                     0: none, whatever the job says)\n"
    "  --report FILE      JSON-lines report (default OUTDIR/report.jsonl;\n"
    "                     report.shard-I-of-N.jsonl or report.array-ID.jsonl for shards)\n"
    "  --force            recompute every task, even finished ones\n"
    "  --quiet            errors only\n"
    "  --json             progress events and the summary as JSON lines on stdout\n"
    "  --progress-seconds S   seconds between plain progress lines off a terminal (5)\n"
    "\n"
    "Signals: SIGTERM, SIGINT, SIGUSR1 or SIGHUP stop handing out tasks and let the running\n"
    "ones finish; a second signal abandons them. Outputs are atomic either way.\n"
    "\n"
    "Exit codes: 0 every task succeeded (or was already done), 1 usage, 2 invalid job\n"
    "or unwritable output folder, 3 a worker could not start (OpenCL, memory),\n"
    "4 the run ended but some tasks failed (see the report), 75 interrupted by a\n"
    "signal before all tasks ran: run the same command again to resume (requeue).\n";

static const char lam_validate_help[] =
    "usage: lamina validate JOB\n"
    "\n"
    "Checks a job file (syntax, keys, types, input files, parameters) and prints its\n"
    "task and block counts. Writes nothing. Exit codes: 0 valid, 1 usage, 2 invalid.\n";

static const char lam_report_help[] =
    "usage: lamina report merge OUT.jsonl IN.jsonl...\n"
    "\n"
    "Merges the reports of a job's shards or reruns: every line must carry the same\n"
    "job hash; per task the last successful line is kept (else the last line); OUT is\n"
    "written atomically, sorted by task, and the summary is printed.\n"
    "Exit codes: 0 every task of the job ok, 1 usage, 2 unreadable or mixed reports,\n"
    "4 some tasks failed or are missing.\n";

/* CPUs this process may use, by the engine's rule (ctx.c); creating a
 * context starts neither OpenMP nor OpenCL. */
static int lam__granted_threads(int quiet) {
  /* the engine ignores a value that is not a positive count: say so */
  static const char *const vars[] = {"OMP_NUM_THREADS", "SLURM_CPUS_PER_TASK"};
  for (int k = 0; k < 2 && !quiet; k++) {
    const char *v = getenv(vars[k]);
    char *end = NULL;
    long n = v && *v ? strtol(v, &end, 10) : 1;
    int list = k == 0 && end && *end == ','; /* an OpenMP list: its first entry */
    if (v && *v && ((*end && !list) || n < 1 || *v < '0' || *v > '9'))
      fprintf(stderr, "lamina run: note: %s='%s' is not a positive count: ignored\n", vars[k], v);
  }
  lam_ctx *c = NULL;
  if (lam_ctx_new(&c, NULL) != LAM_OK) return 1;
  int n = lam_ctx_threads(c);
  lam_ctx_free(c);
  return n > 0 ? n : 1;
}

typedef struct lam__run_args {
  const char *job, *report, *shard_arg;
  int dry, force, progress;
  long workers, threads;
  double memory_mb, progress_s;
} lam__run_args;

static int lam__run_parse(int argc, char **argv, lam__run_args *a) {
  *a = (lam__run_args){.memory_mb = -1, .progress_s = 5};
  for (int i = 1; i < argc; i++) {
    const char *o = argv[i];
    int takes = !strcmp(o, "--shard") || !strcmp(o, "--workers") || !strcmp(o, "--threads") ||
                !strcmp(o, "--memory-mb") || !strcmp(o, "--report") ||
                !strcmp(o, "--progress-seconds");
    if (!strcmp(o, "--help") || !strcmp(o, "-h")) {
      fputs(lam_run_help, stdout);
      return -1;
    }
    if (takes && i + 1 >= argc) return lam_cli_usage_error("run", "%s needs a value", o);
    const char *v = takes ? argv[++i] : NULL;
    if (!strcmp(o, "--dry-run")) {
      a->dry = 1;
    } else if (!strcmp(o, "--force")) {
      a->force = 1;
    } else if (!strcmp(o, "--quiet") || !strcmp(o, "--json")) {
      int mode = o[2] == 'q' ? LAM_PROGRESS_QUIET : LAM_PROGRESS_JSON;
      if (a->progress && a->progress != mode)
        return lam_cli_usage_error("run", "--quiet and --json exclude each other");
      a->progress = mode;
    } else if (!strcmp(o, "--shard")) {
      int64_t si, sn;
      if (lam_shard_parse(v, &si, &sn))
        return lam_cli_usage_error("run", "bad --shard '%s' (want I/N, 0 <= I < N)", v);
      a->shard_arg = v;
    } else if (!strcmp(o, "--workers")) {
      if (lam_cli_parse_long(v, 1, 4096, &a->workers))
        return lam_cli_usage_error("run", "bad --workers '%s'", v);
    } else if (!strcmp(o, "--threads")) {
      if (lam_cli_parse_long(v, 1, 4096, &a->threads))
        return lam_cli_usage_error("run", "bad --threads '%s'", v);
    } else if (!strcmp(o, "--memory-mb")) {
      if (lam_cli_parse_double(v, &a->memory_mb) || (a->memory_mb < 1 && a->memory_mb != 0))
        return lam_cli_usage_error("run", "bad --memory-mb '%s' (MB, at least 1; 0: no budget)",
                                   v);
    } else if (!strcmp(o, "--progress-seconds")) {
      if (lam_cli_parse_double(v, &a->progress_s) || a->progress_s < 0)
        return lam_cli_usage_error("run", "bad --progress-seconds '%s'", v);
    } else if (!strcmp(o, "--report")) {
      a->report = v;
    } else if (o[0] == '-' && o[1]) {
      return lam_cli_usage_error("run", "unknown option '%s'", o);
    } else if (a->job) {
      return lam_cli_usage_error("run", "one job file only ('%s')", o);
    } else {
      a->job = o;
    }
  }
  if (!a->job) return lam_cli_usage_error("run", "missing JOB");
  return 0;
}

/* What a --report path would overwrite: the job file, or an input or output
 * of any task (of any shard); NULL when none. */
static const char *lam__report_clash(const lam_job *j, const char *report) {
  static char what[64];
  static lam_cli_file rf; /* the report, resolved once */
  lam_cli_file_of(report, &rf);
  if (lam_cli_file_is(&rf, lam_job_path(j))) return "the job file";
  const char *const *outs;
  int n = lam_job_prepare_outputs(j, &outs);
  for (int k = 0; k < n; k++)
    if (lam_cli_file_is(&rf, outs[k])) return "an output of the prepare phase";
  for (int64_t t = 0; t < lam_job_ntasks(j); t++) {
    const char *in = lam_job_task_input(j, t);
    snprintf(what, sizeof what, "the input of task %lld", (long long)t);
    if (in && lam_cli_file_is(&rf, in)) return what;
    n = lam_job_task_outputs(j, t, &outs);
    snprintf(what, sizeof what, "an output of task %lld", (long long)t);
    for (int k = 0; k < n; k++)
      if (lam_cli_file_is(&rf, outs[k])) return what;
  }
  return NULL;
}

static int lam__cmd_run(int argc, char **argv);

int lam_cmd_run(int argc, char **argv) {
  /* A stop signal before the pool's handlers exist waits for them (the pool
   * unblocks it: exit 75, not death); stdout closed under `| head` makes
   * writes fail, not the run. Both undone on return (tests call this). */
  sigset_t stops, old;
  sigemptyset(&stops);
  const int stop_sigs[] = {SIGTERM, SIGINT, SIGUSR1, SIGHUP};
  for (int k = 0; k < 4; k++) sigaddset(&stops, stop_sigs[k]);
  sigprocmask(SIG_BLOCK, &stops, &old);
  struct sigaction ign = {.sa_handler = SIG_IGN}, oldpipe;
  sigemptyset(&ign.sa_mask);
  sigaction(SIGPIPE, &ign, &oldpipe);
  int rc = lam__cmd_run(argc, argv);
  sigaction(SIGPIPE, &oldpipe, NULL);
  sigprocmask(SIG_SETMASK, &old, NULL);
  return rc;
}

static int lam__cmd_run(int argc, char **argv) {
  lam__run_args a;
  int rc = lam__run_parse(argc, argv, &a);
  if (rc) return rc < 0 ? LAM_EXIT_OK : rc;
  char err[1200];
  lam_job *j = NULL;
  if (lam_job_load(a.job, &j, err, sizeof err) != 0) {
    fprintf(stderr, "lamina run: %s\n", err);
    return LAM_EXIT_INPUT;
  }
  int64_t *todo = NULL;
  json_t **done = NULL;
  int64_t ntodo = 0, ndone = 0;
  lam_report *rep = NULL;
  char *report_path = NULL;

  /* Which tasks: a shard, a Slurm array block, or all. */
  int64_t ntasks = lam_job_ntasks(j), block = lam_job_block_size(j), lo = 0, hi = ntasks;
  char shard[64] = "0/1", suffix[64] = "";
  lam_shard_slurm sl;
  int in_array = a.shard_arg ? 0 : lam_shard_from_env(&sl, err, sizeof err);
  if (in_array < 0) {
    fprintf(stderr, "lamina run: %s\n", err);
    rc = LAM_EXIT_USAGE;
    goto done;
  }
  int64_t nblocks = lam_shard_nblocks(ntasks, block);
  if (a.shard_arg) {
    int64_t si, sn;
    lam_shard_parse(a.shard_arg, &si, &sn);
    lam_shard_range(ntasks, block, si, sn, &lo, &hi);
    snprintf(shard, sizeof shard, "%lld/%lld", (long long)si, (long long)sn);
    snprintf(suffix, sizeof suffix, ".shard-%lld-of-%lld", (long long)si, (long long)sn);
  } else if (in_array) {
    lam_shard_block(ntasks, block, sl.id, &lo, &hi);
    snprintf(shard, sizeof shard, "array:%lld", (long long)sl.id);
    snprintf(suffix, sizeof suffix, ".array-%lld", (long long)sl.id);
    if (sl.id >= nblocks && a.progress != LAM_PROGRESS_QUIET)
      fprintf(stderr,
              "lamina run: note: SLURM_ARRAY_TASK_ID=%lld is past the job's %lld blocks "
              "(submit --array=0-%lld): nothing to do\n",
              (long long)sl.id, (long long)nblocks, (long long)(nblocks - 1));
  }

  /* Threads, workers, memory. */
  lam_job_limits lim;
  lam_job_get_limits(j, &lim);
  int granted = lam__granted_threads(a.progress == LAM_PROGRESS_QUIET);
  int T = a.threads > 0     ? (int)a.threads
          : lim.threads > 0 ? (lim.threads < granted ? lim.threads : granted)
                            : granted;
  if (a.threads > granted && a.progress != LAM_PROGRESS_QUIET)
    fprintf(stderr, "lamina run: note: --threads %ld is more than the %d CPUs granted: the "
            "threads will share them\n", a.threads, granted);
  double budget = a.memory_mb >= 0 ? a.memory_mb : lim.memory_mb > 0 ? lim.memory_mb : 0;

  /* Resume: finished tasks keep their report line. */
  todo = malloc((size_t)(hi - lo + 1) * sizeof *todo);
  done = malloc((size_t)(hi - lo + 1) * sizeof *done);
  if (!todo || !done) {
    fprintf(stderr, "lamina run: out of memory planning %lld tasks\n", (long long)(hi - lo));
    rc = LAM_EXIT_INTERNAL;
    goto done;
  }
  /* a stale prepare phase (its inputs or outputs changed) makes every task
   * stale: they read what it makes */
  const char *const *prep_out;
  int nprep = lam_job_prepare_outputs(j, &prep_out);
  int prep_stale = nprep > 0 && (a.force || !lam_resume_check(j, -1, NULL));
  for (int64_t t = lo; t < hi; t++) {
    json_t *line = NULL;
    if (!a.force && !prep_stale && lam_resume_check(j, t, &line))
      done[ndone++] = line;
    else
      todo[ntodo++] = t;
  }
  int prepare = ntodo > 0 && prep_stale;
  int64_t nshard = hi - lo;
  long W = a.workers > 0     ? a.workers
           : lim.workers > 0 ? lim.workers
                             : (nshard < T ? (long)nshard : T);
  if (W > T) {
    if (a.progress != LAM_PROGRESS_QUIET)
      fprintf(stderr, "lamina run: note: %ld workers asked, %d threads: %d workers of 1 thread\n",
              W, T, T);
    W = T; /* never oversubscribe */
  }
  if (W < 1) W = 1;
  /* threads per worker from the shard's task count, not from what is left
   * of it: a task recomputed on resume runs on as many threads as in the
   * first run, hence to the same bytes (the solve's sums follow them) */
  int per = T / (int)W;
  if (ntodo > 0 && W > ntodo) W = (long)ntodo;

  if (a.dry) {
    printf("job %s (hash %s): %lld tasks in %lld blocks of %lld; outputs under %s\n",
           lam_job_path(j), lam_job_hash(j), (long long)ntasks, (long long)nblocks,
           (long long)block, lam_job_output_dir(j));
    if (hi > lo)
      printf("shard %s: tasks %lld..%lld: %lld to run, %lld done before (skipped)%s\n", shard,
             (long long)lo, (long long)hi - 1, (long long)ntodo, (long long)ndone,
             a.force ? " [--force]" : "");
    else
      printf("shard %s: no tasks: the job has %lld blocks\n", shard, (long long)nblocks);
    printf("pool: %ld workers x %d threads (of %d; %d CPUs granted), memory budget ", W, per, T,
           granted);
    if (budget > 0)
      printf("%.0f MB\n", budget);
    else
      printf("none\n");
    if (nprep > 0) printf("prepare phase: %s\n", prepare ? "runs first" : "done before");
    for (int64_t k = 0, d = 0; lo + k < hi; k++) {
      int64_t t = lo + k;
      int skip = d < ntodo ? todo[d] != t : 1;
      if (!skip) d++;
      double m = lam_job_task_mem_mb(j, t);
      printf("task %lld  %s  %.0f MB  %s%s\n", (long long)t, skip ? "skip" : "run ", m,
             lam_job_task_input(j, t),
             budget > 0 && m > budget && !skip ? "  (exceeds the memory budget: will fail)" : "");
      lam_job_task_describe(j, t, stdout);
    }
    rc = LAM_EXIT_OK;
    goto done;
  }

  /* The report, then the skipped tasks' lines, then the pool. */
  const char *od = lam_job_output_dir(j);
  if (lam_mkdirs(od) != 0) {
    fprintf(stderr, "lamina run: %s: cannot create the output folder: %s\n", od, strerror(errno));
    rc = LAM_EXIT_INPUT;
    goto done;
  }
  if (a.report) {
    const char *clash = lam__report_clash(j, a.report);
    if (clash) {
      fprintf(stderr, "lamina run: --report %s is %s: refusing to overwrite it\n", a.report, clash);
      rc = LAM_EXIT_USAGE;
      goto done;
    }
    report_path = strdup(a.report);
  } else {
    size_t n = strlen(od) + strlen(suffix) + 32;
    if ((report_path = malloc(n))) snprintf(report_path, n, "%s/report%s.jsonl", od, suffix);
  }
  if (!report_path || lam_report_open(report_path, &rep, err, sizeof err) != 0) {
    fprintf(stderr, "lamina run: %s\n", report_path ? err : "out of memory");
    rc = LAM_EXIT_INPUT;
    goto done;
  }
  lam_summary sum;
  lam_summary_init(&sum);
  sum.total = hi - lo;
  for (int64_t d = 0; d < ndone; d++) {
    json_object_set_new(done[d], "skipped", json_true());
    lam_report_append(rep, done[d]);
    lam_summary_add(&sum, done[d]);
  }
  if (a.progress == LAM_PROGRESS_JSON) {
    json_t *ev =
        json_pack("{s:s,s:s,s:s,s:s,s:I,s:I,s:I,s:i,s:i,s:f}", "event", "start", "job",
                  lam_job_path(j), "report", report_path, "shard", shard, "tasks",
                  (json_int_t)(hi - lo), "to_run", (json_int_t)ntodo, "skipped", (json_int_t)ndone,
                  "workers", (int)W, "threads", per, "memory_mb", budget);
    lam_report_event(ev);
  } else if (a.progress == LAM_PROGRESS_AUTO) {
    if (ntodo > 0)
      fprintf(stderr, "lamina run: %lld tasks (%lld done before), %ld workers x %d threads\n",
              (long long)(hi - lo), (long long)ndone, W, per);
    else if (hi > lo)
      fprintf(stderr, "lamina run: %lld tasks, all done before: nothing to run\n",
              (long long)(hi - lo));
    else
      fprintf(stderr, "lamina run: shard %s has no tasks (the job has %lld blocks)\n", shard,
              (long long)nblocks);
  }
  double t0 = lam_cli_now_ms();
  lam_pool_stats ps;
  lam_pool_opts po = {.workers = (int)W,
                      .threads = per,
                      .memory_mb = budget,
                      .progress = a.progress,
                      .progress_s = a.progress_s,
                      .shard = shard,
                      .prepare = prepare};
  rc = ntodo > 0 || prepare ? lam_pool_run(j, todo, ntodo, &po, rep, &sum, &ps) : LAM_EXIT_OK;
  lam_resume_sweep_temps(lam_job_output_dir(j));
  if (lam_report_lost(rep) > 0) { /* the outputs are there; their account is not */
    fprintf(stderr, "lamina run: %s: %lld report lines could not be written: the report is "
            "incomplete (outputs and resume records are kept: rerun to rewrite it)\n",
            report_path, (long long)lam_report_lost(rep));
    if (rc == LAM_EXIT_OK) rc = LAM_EXIT_INPUT;
  }
  double wall = (lam_cli_now_ms() - t0) * 1e-3;
  if (a.progress == LAM_PROGRESS_JSON) {
    json_t *ev = lam_summary_json(&sum, wall);
    json_object_set_new(ev, "exit", json_integer(rc));
    lam_report_event(ev);
  } else if (a.progress == LAM_PROGRESS_AUTO) {
    lam_summary_print(&sum, wall, stdout);
    printf("report      %s\n", report_path);
  }
  fflush(stdout);
done:
  for (int64_t d = 0; d < ndone; d++)
    json_decref(done[d]);
  free(done);
  free(todo);
  lam_report_close(rep);
  free(report_path);
  lam_job_free(j);
  return rc;
}

int lam_cmd_validate(int argc, char **argv) {
  if (argc == 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
    fputs(lam_validate_help, stdout);
    return LAM_EXIT_OK;
  }
  if (argc != 2 || argv[1][0] == '-')
    return lam_cli_usage_error("validate", "want exactly one JOB file");
  char err[1200];
  lam_job *j = NULL;
  if (lam_job_load(argv[1], &j, err, sizeof err) != 0) {
    fprintf(stderr, "lamina validate: %s\n", err);
    return LAM_EXIT_INPUT;
  }
  int64_t n = lam_job_ntasks(j), b = lam_job_block_size(j);
  printf("%s: valid: %lld tasks, %lld blocks of %lld (Slurm: --array=0-%lld); outputs under %s\n",
         argv[1], (long long)n, (long long)lam_shard_nblocks(n, b), (long long)b,
         (long long)lam_shard_nblocks(n, b) - 1, lam_job_output_dir(j));
  lam_job_free(j);
  return LAM_EXIT_OK;
}

int lam_cmd_report(int argc, char **argv) {
  if (argc >= 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
    fputs(lam_report_help, stdout);
    return LAM_EXIT_OK;
  }
  if (argc < 4 || strcmp(argv[1], "merge") != 0)
    return lam_cli_usage_error("report", "want: merge OUT.jsonl IN.jsonl...");
  char err[1200];
  lam_summary s;
  int rc = lam_report_merge(argv[2], (const char *const *)argv + 3, argc - 3, &s, err, sizeof err);
  if (rc != LAM_EXIT_OK) {
    fprintf(stderr, "lamina report: %s\n", err);
    return rc;
  }
  lam_summary_print(&s, 0, stdout);
  printf("report      %s (%d inputs)\n", argv[2], argc - 3);
  return s.failed > 0 || s.ok + s.skipped < s.total ? LAM_EXIT_TASKS : LAM_EXIT_OK;
}
