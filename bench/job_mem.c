/* job_mem.c — the memory model of job tasks (jobs/FORMAT.md "Memory")
 * against measurement: every task of a job runs in its own child process
 * (forked after lam_job_load, as the runner does), and the child's peak RSS
 * (wait4) is printed beside lam_job_task_mem_mb, with the stage times.
 *
 *   bench_job_mem JOB.json [THREADS]                                         */
#define _DEFAULT_SOURCE /* wait4 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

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

int main(int argc, char **argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: bench_job_mem JOB.json [THREADS]\n");
    return 1;
  }
  int threads = argc > 2 ? atoi(argv[2]) : 1;
  lam_job *j = NULL;
  char err[1024];
  if (lam_job_load(argv[1], &j, err, sizeof err)) {
    fprintf(stderr, "%s\n", err);
    return 2;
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
