/* run.h — the batch runner above job.h (documented for users in
 * jobs/RUNNING.md):
 *   shard.c    which tasks a shard or a Slurm array index processes;
 *   resume.c   output checksums and the per-task records that let a re-run
 *              skip finished tasks;
 *   report.c   JSON-lines report lines, the summary table, `report merge`;
 *   pool.c     the pool of worker processes, memory budget, signals;
 *   run.c      `lamina run`, `lamina validate`, `lamina report`.
 * Nothing here initializes OpenMP, OpenCL or HDF5 in the calling process:
 * that happens only in forked workers (lam_job_worker_new). */
#ifndef LAM_RUN_H
#define LAM_RUN_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include <jansson.h>

#include "job.h"

/* Exit codes of `lamina run` beyond those of cli.h. */
enum {
  LAM_EXIT_TASKS = 4,   /* the run finished but some tasks failed */
  LAM_EXIT_REQUEUE = 75 /* interrupted by a signal (EX_TEMPFAIL): run again
                           to resume ("requeue me" for Slurm) */
};

/* ---- shard.c ------------------------------------------------------------ */

/* The manifest is cut into blocks of `block` tasks (the last may be short):
 * nblocks = ceil(ntasks / block). */
int64_t lam_shard_nblocks(int64_t ntasks, int64_t block);
/* Tasks [*lo, *hi) of block b (empty when b >= nblocks). */
void lam_shard_block(int64_t ntasks, int64_t block, int64_t b, int64_t *lo, int64_t *hi);
/* Tasks [*lo, *hi) of shard i of n (0 <= i < n): the contiguous blocks
 * floor(i*nb/n) .. floor((i+1)*nb/n)-1, so the n shards are disjoint, cover
 * every task once, and differ in size by at most one block. */
void lam_shard_range(int64_t ntasks, int64_t block, int64_t i, int64_t n, int64_t *lo, int64_t *hi);
/* Parses "I/N" (0 <= I < N <= 1e6). Returns 0, or -1 on a bad value. */
int lam_shard_parse(const char *s, int64_t *i, int64_t *n);

/* The Slurm array index this process runs under. */
typedef struct lam_shard_slurm {
  int64_t id;    /* SLURM_ARRAY_TASK_ID: the block processed */
  int64_t min;   /* SLURM_ARRAY_TASK_MIN, -1 when unset */
  int64_t count; /* SLURM_ARRAY_TASK_COUNT, -1 when unset */
} lam_shard_slurm;
/* Returns 1 inside an array task (*s filled), 0 outside (no
 * SLURM_ARRAY_TASK_ID), -1 when a variable is not a number (message in
 * err). The array index is the block number itself, never index - MIN, so
 * resubmitting only some indices (--array=7,12) processes the same blocks. */
int lam_shard_from_env(lam_shard_slurm *s, char *err, size_t errlen);

/* ---- resume.c ----------------------------------------------------------- */

/* Size and 64-bit checksum of a file (non-cryptographic: it detects
 * truncation and corruption, not tampering). Returns 0, -1 when unreadable. */
int lam_file_digest(const char *path, int64_t *size, uint64_t *sum);
/* OUTDIR/.lamina/tasks/<t>.json (t >= 0) or OUTDIR/.lamina/prepare.json
 * (t < 0); malloc'ed. */
char *lam_resume_path(const lam_job *j, int64_t t);
/* Checks the record of task t (t < 0: the prepare phase): it exists, names
 * this job's hash and exactly the outputs the job lists now, each of them
 * present with the recorded size and checksum. Returns 1 and the stored
 * report line in *line (caller json_decref's; NULL allowed) when all hold,
 * 0 otherwise (recompute). */
int lam_resume_check(const lam_job *j, int64_t t, json_t **line);
/* The files task t reads (t < 0: the prepare phase), each with its size and
 * modification time now, as the record keeps them; NULL when out of
 * memory. Taken before the task runs. */
json_t *lam_resume_reads(const lam_job *j, int64_t t);
/* Writes the record of task t after its outputs: the job hash, the size and
 * checksum of every output, the report line and reads (from
 * lam_resume_reads before the task ran; NULL fails). Atomic (temporary
 * file, fsync, rename). Returns 0, or -1 with a message in err. */
int lam_resume_record(const lam_job *j, int64_t t, const json_t *line, json_t *reads, char *err,
                      size_t errlen);
/* Removes the temporary files that writers of task t's outputs killed
 * before renaming them left behind (those whose process is gone). */
void lam_resume_clean_temps(const lam_job *j, int64_t t);
/* The same for a whole output folder in one pass: run at the end of a run,
 * when writers killed with an earlier run (slow to die under load) are gone
 * too. */
void lam_resume_sweep_temps(const char *dir);
/* Removes the record of task t (forced recomputation, failed task). */
void lam_resume_forget(const lam_job *j, int64_t t);
/* mkdir -p; 0 or -1 (errno set). */
int lam_mkdirs(const char *dir);

/* ---- report.c ----------------------------------------------------------- */

/* What the runner adds to a task's lam_task_result in its report line. */
typedef struct lam_run_extra {
  int worker;        /* worker slot, -1 for tasks the parent decided */
  double wall_ms;    /* the task from start to end in its worker */
  double sync_ms;    /* making its outputs durable after (commit thread) */
  double peak_mb;    /* peak resident memory of the task, -1 unknown */
  double finished;   /* Unix time (s) when the task ended */
  const char *shard; /* "0/1", "3/8", "array:7" */
} lam_run_extra;

/* One report line (keys in jobs/RUNNING.md) for task t (t < 0: the prepare
 * phase). Returns a new reference, NULL when out of memory. */
json_t *lam_report_line(const lam_job *j, int64_t t, const lam_task_result *res,
                        const lam_run_extra *x);

/* An append-only report file: one compact JSON object per line, each line
 * written with one write() and fsynced, so a killed run keeps the lines of
 * the tasks it finished. */
typedef struct lam_report lam_report;
/* Creates or truncates path. Returns 0, or -1 with a message in err. */
int lam_report_open(const char *path, lam_report **out, char *err, size_t errlen);
int lam_report_append(lam_report *r, const json_t *line); /* 0 or -1 (errno) */
int64_t lam_report_lost(const lam_report *r); /* lines that could not be written */
/* A file name as a JSON string: as it is when it is UTF-8, else with each
 * byte that breaks UTF-8 written \xNN (names on Linux are bytes). */
json_t *lam_json_path(const char *path);
void lam_report_close(lam_report *r);

/* Totals over report lines, for the summary table. */
typedef struct lam_summary {
  int64_t total; /* tasks planned (0 unknown) */
  int64_t ok, failed, skipped;
  int64_t triangles; /* of the tasks computed (not skipped) */
  double stage_ms[LAM_STAGE_COUNT];
  double task_ms;    /* sum of the computed tasks' wall times */
  double sync_ms;    /* sum of their commits (ms.sync, beside the next tasks) */
  double prepare_ms; /* the prepare phase's wall time (0: not run) */
  int64_t workers;   /* worker processes started */
  double startup_ms; /* their start-up times, summed (fork to ready) */
  double peak_mb;    /* largest peak of a task */
  double t0, t1;     /* earliest start, latest end (Unix s) */
} lam_summary;
void lam_summary_init(lam_summary *s);
void lam_summary_add(lam_summary *s, const json_t *line);
/* The table; wall_s <= 0 takes t1 - t0. */
void lam_summary_print(const lam_summary *s, double wall_s, FILE *f);
/* The summary as a JSON object ({"event":"summary", ...}); new reference. */
json_t *lam_summary_json(const lam_summary *s, double wall_s);

/* Prints ev as one compact line on stdout (--json events) and releases it
 * (NULL is ignored). */
void lam_report_event(json_t *ev);

/* `lamina report merge OUT IN...`: reads every line of every input (all
 * must carry one job hash), keeps per task the last successful line (else
 * the last line), writes them sorted by task to out atomically and fills
 * *s. Returns 0, or an exit code with a message "FILE:LINE: problem" in
 * err. */
int lam_report_merge(const char *out, const char *const *in, int nin, lam_summary *s, char *err,
                     size_t errlen);

/* ---- pool.c ------------------------------------------------------------- */

enum { LAM_PROGRESS_AUTO = 0, LAM_PROGRESS_QUIET, LAM_PROGRESS_JSON };

typedef struct lam_pool_opts {
  int workers;       /* concurrent worker processes (>= 1) */
  int threads;       /* threads per worker (>= 1) */
  double memory_mb;  /* budget of predicted memory, 0 = none */
  int progress;      /* LAM_PROGRESS_* */
  double progress_s; /* seconds between plain progress lines */
  const char *shard; /* report label */
  int prepare;       /* run lam_job_prepare_run first */
} lam_pool_opts;

typedef struct lam_pool_stats {
  int64_t done, failed, abandoned, not_run;
  int interrupted; /* a signal stopped the run */
  int fatal;       /* a worker could not start (message printed) */
} lam_pool_stats;

/* Runs tasks todo[0..n) on o->workers forked workers, appending one line per
 * finished task to rep and adding it to sum. Returns the run's exit code
 * (LAM_EXIT_OK, LAM_EXIT_TASKS, LAM_EXIT_REQUEUE, LAM_EXIT_INTERNAL). */
int lam_pool_run(const lam_job *j, const int64_t *todo, int64_t n, const lam_pool_opts *o,
                 lam_report *rep, lam_summary *sum, lam_pool_stats *st);

/* ---- run.c -------------------------------------------------------------- */

int lam_cmd_run(int argc, char **argv);
int lam_cmd_validate(int argc, char **argv);
int lam_cmd_report(int argc, char **argv);

#endif
