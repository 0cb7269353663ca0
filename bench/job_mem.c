/* job_mem.c — the memory model of job tasks (jobs/FORMAT.md "Memory")
 * against measurement: every task of a job runs in its own child process
 * (forked after lam_job_load, as the runner does), and the child's peak RSS
 * (wait4) is printed beside lam_job_task_mem_mb, with the stage times.
 * With --one-worker every task runs in one worker of this process instead
 * (what a runner worker does: the source stack and its factor are made once),
 * and the end-to-end throughput and stage shares are printed.
 *
 *   bench_job_mem JOB.json [THREADS] [--one-worker]                          */
#define _DEFAULT_SOURCE /* wait4 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include "bench/bench.h"
#include "jobs/job.h"

static int run_child(const lam_job *j, int64_t t, int threads) {
  lam_job_worker *w = NULL;
  char err[512];
  if (lam_job_worker_new(j, threads, &w, err, sizeof err) < 0) {
    fprintf(stderr, "worker: %s\n", err);
    return 3;
  }
  lam_task_result r;
  int st = t < 0 ? lam_job_prepare_run(w, &r) : lam_job_task_run(w, t, &r);
  if (st < 0) fprintf(stderr, "%s\n", r.error);
  printf(" %8.1f %8.1f %8.1f %8.1f %8.1f", r.stage_ms[LAM_STAGE_IO], r.stage_ms[LAM_STAGE_KERNELS],
         r.stage_ms[LAM_STAGE_FACTOR], r.stage_ms[LAM_STAGE_SOLVE], r.stage_ms[LAM_STAGE_OTHER]);
  fflush(stdout);
  lam_job_worker_free(w);
  return st < 0 ? 2 : 0;
}

/* Every task through one worker: per-task stages, then the totals. */
static int one_worker(const lam_job *j, int threads) {
  lam_job_worker *w = NULL;
  char err[512];
  if (lam_job_worker_new(j, threads, &w, err, sizeof err) < 0) {
    fprintf(stderr, "worker: %s\n", err);
    return 3;
  }
  lam_task_result r;
  double t0 = bench_now_ms(), sum[LAM_STAGE_COUNT] = {0}, tris = 0;
  const char *const *pre;
  if (lam_job_prepare_outputs(j, &pre) && lam_job_prepare_run(w, &r) < 0) {
    fprintf(stderr, "%s\n", r.error);
    return 2;
  }
  double t1 = bench_now_ms();
  int bad = 0;
  printf("%-5s %8s %8s %8s %8s %8s %10s\n", "task", "io", "kernels", "factor", "solve", "other",
         "residual");
  for (int64_t t = 0; t < lam_job_ntasks(j); t++) {
    if (lam_job_task_run(w, t, &r) < 0) {
      printf("%-5lld FAILED: %s\n", (long long)t, r.error);
      bad = 1;
      continue;
    }
    printf("%-5lld", (long long)t);
    for (int k = 0; k < LAM_STAGE_COUNT; k++) {
      printf(" %8.1f", r.stage_ms[k]);
      sum[k] += r.stage_ms[k];
    }
    printf(" %10.2e\n", r.residual);
    tris += (double)r.triangles;
  }
  double t2 = bench_now_ms(), n = (double)lam_job_ntasks(j);
  printf("prepare %.1f ms; tasks %.1f ms: %.2f meshes/s, %.3g triangles/s (1 worker, %d threads)\n",
         t1 - t0, t2 - t1, n / ((t2 - t1) / 1e3), tris / ((t2 - t1) / 1e3), threads);
  printf("stage shares:");
  for (int k = 0; k < LAM_STAGE_COUNT; k++)
    printf(" %s %.1f%%", lam_stage_names[k], 100 * sum[k] / (t2 - t1));
  printf("\n");
  lam_job_worker_free(w);
  return bad ? 2 : 0;
}

int main(int argc, char **argv) {
  bench_start(argv);
  if (argc < 2) {
    fprintf(stderr, "usage: bench_job_mem JOB.json [THREADS] [--one-worker]\n");
    return 1;
  }
  int threads = argc > 2 ? atoi(argv[2]) : 1;
  int serial = argc > 3 && !strcmp(argv[3], "--one-worker");
  lam_job *j = NULL;
  char err[1024];
  if (lam_job_load(argv[1], &j, err, sizeof err)) {
    fprintf(stderr, "%s\n", err);
    return 2;
  }
  if (serial) {
    int rc = one_worker(j, threads);
    lam_job_free(j);
    return rc;
  }
  const char *const *pre;
  int has_prep = lam_job_prepare_outputs(j, &pre) > 0;
  printf("%-5s %-40s %10s %8s %8s %8s %8s %8s  (ms; then measured peak RSS)\n", "task",
         "input", "pred_MB", "io", "kernels", "factor", "solve", "other");
  int bad = 0;
  for (int64_t t = has_prep ? -1 : 0; t < lam_job_ntasks(j); t++) {
    const char *in = t < 0 ? "(prepare)" : lam_job_task_input(j, t);
    const char *slash = strrchr(in, '/');
    double pred = t < 0 ? 0 : lam_job_task_mem_mb(j, t);
    printf("%-5lld %-40.40s %10.1f", (long long)t, slash ? slash + 1 : in, pred);
    fflush(stdout);
    pid_t pid = fork();
    if (pid == 0) _exit(run_child(j, t, threads));
    int status = 0;
    struct rusage ru;
    if (pid < 0 || wait4(pid, &status, 0, &ru) < 0) return 3;
    double peak = ru.ru_maxrss / 1024.0; /* KiB on Linux */
    /* the child printed its stage times; put ours after them */
    printf("  peak %.1f MB, ratio %.2f%s\n", peak, pred > 0 ? peak / pred : 0,
           WIFEXITED(status) && WEXITSTATUS(status) == 0 ? "" : "  FAILED");
    bad |= !(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  }
  lam_job_free(j);
  return bad ? 2 : 0;
}
