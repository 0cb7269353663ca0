/* job.h — job files (format in jobs/FORMAT.md). Two halves:
 *   jobs/job.c      parse + validate a job file, expand its inputs into an
 *                   ordered task list, predict memory, and run ONE task in a
 *                   worker (the steps: decompose, encode, compose, deform,
 *                   retarget, rebuild);
 *   jobs/run.c      `lamina run / validate / report merge`: the worker pool,
 *                   resume, reports, progress, signals, Slurm shards.
 * Nothing here touches OpenMP, OpenCL or HDF5 before lam_job_worker_new, so
 * the runner may fork workers after lam_job_load. */
#ifndef LAM_JOB_H
#define LAM_JOB_H

#include <stddef.h>
#include <stdint.h>

#include "cli.h"

typedef struct lam_job lam_job;

/* Parses and validates a job file: JSON syntax (file:line:column), unknown
 * keys, wrong types, missing input files, impossible parameters. Relative
 * paths are resolved against the job file's folder. Nothing is written.
 * Returns 0, or -1 with one line "FILE: KEY.PATH: problem" in err. */
int lam_job_load(const char *path, lam_job **out, char *err, size_t errlen);
void lam_job_free(lam_job *j);

const char *lam_job_path(const lam_job *j);
const char *lam_job_hash(const lam_job *j);  /* hex digest of the job's
                                                canonical JSON (resume check) */
const char *lam_job_output_dir(const lam_job *j); /* absolute or job-relative, resolved */
int64_t lam_job_ntasks(const lam_job *j);
int64_t lam_job_block_size(const lam_job *j);  /* tasks per Slurm array index */

/* Limits from the job ("limits" key); 0 = not given. */
typedef struct lam_job_limits {
  int threads;       /* total threads for the whole run */
  int workers;       /* concurrent tasks */
  double memory_mb;  /* budget for all concurrent tasks */
} lam_job_limits;
void lam_job_get_limits(const lam_job *j, lam_job_limits *l);

/* Task t (0-based, in manifest order): its input path, its output files
 * (every file the task writes, final names), and its predicted peak memory. */
const char *lam_job_task_input(const lam_job *j, int64_t t);
int lam_job_task_outputs(const lam_job *j, int64_t t, const char *const **paths);
/* Calls fn for every file task t reads (t < 0: the prepare phase): its
 * input, the source (its mesh or stack, or the prepare phase's outputs),
 * encode bases, recipe and region id lists. Builtins are no files. */
void lam_job_task_reads(const lam_job *j, int64_t t, void (*fn)(void *, const char *), void *arg);
/* What task t's result depends on in the job (t < 0: the prepare phase):
 * SHA-256 hex of the job without description, limits, block_size and the
 * input list, then the task's input path. A resume record is valid while
 * it stays the same: editing a description or adding a file to a glob
 * recomputes no other task. */
void lam_job_task_hash(const lam_job *j, int64_t t, char out[65]);
double lam_job_task_mem_mb(const lam_job *j, int64_t t);
/* Human-readable plan lines of task t (for --dry-run). */
void lam_job_task_describe(const lam_job *j, int64_t t, void *FILE_stream);

/* Timing stages of a task (report keys in jobs/FORMAT.md). */
enum {
  LAM_STAGE_IO = 0,      /* reading and writing files */
  LAM_STAGE_KERNELS,     /* per-triangle work (compose, deform, divergence, ...) */
  LAM_STAGE_FACTOR,      /* symbolic + numeric factorization */
  LAM_STAGE_SOLVE,       /* back-substitutions */
  LAM_STAGE_OTHER,       /* everything else (topology, smoothing set-up, ...) */
  LAM_STAGE_COUNT
};
extern const char *const lam_stage_names[LAM_STAGE_COUNT]; /* "io", "kernels", ... */

typedef struct lam_task_result {
  int status;                /* lam_status of the task (LAM_OK or warning = ok) */
  char error[1024];          /* one line, names the file and the problem */
  char warning[1024];        /* the task's first warning (degenerate triangles
                                dropped, ...), "" if none */
  double stage_ms[LAM_STAGE_COUNT];
  double residual;           /* largest solver residual of the task */
  int64_t triangles;         /* triangles processed (for throughput) */
  int32_t flipped;           /* triangles with det <= 0 met in polar decompositions */
} lam_task_result;

/* A worker: one lam_ctx and what the job shares across tasks (e.g. the
 * source stack and its factor, made at the first task that needs it). */
typedef struct lam_job_worker lam_job_worker;
int lam_job_worker_new(const lam_job *j, int threads, lam_job_worker **out, char *err,
                       size_t errlen);
void lam_job_worker_free(lam_job_worker *w);
/* The worker's context, for the runner to defer its tasks' commits
 * (io/atomic.h: lam__atomic_defer). */
lam_ctx *lam_job_worker_ctx(lam_job_worker *w);

/* Work done once per run before the tasks (e.g. decompose and edit the
 * source stack every task re-targets). Its outputs (0 when the job has no
 * such phase) let the runner skip it on resume; every shard of a Slurm array
 * runs it when they are missing (deterministic, written atomically, so
 * concurrent shards agree). Runs in a worker. Returns res->status. */
int lam_job_prepare_outputs(const lam_job *j, const char *const **paths);
int lam_job_prepare_run(lam_job_worker *w, lam_task_result *res);

/* Runs task t: every output written atomically; on failure no output of
 * the task is left. Returns res->status. */
int lam_job_task_run(lam_job_worker *w, int64_t t, lam_task_result *res);

#endif
