/* bench.h — timing and summary helpers shared by the bench/ drivers. */
#ifndef LAM_BENCH_H
#define LAM_BENCH_H

#include "engine/internal.h" /* lam__omp_spin_exec */

#include <signal.h>
#include <stdlib.h>
#include <time.h>

/* Each driver's first call: it runs with lamina's OpenMP spin. */
static inline void bench_start(char **argv) {
  sigset_t blocked;
  lam__omp_spin_exec(argv);
  lam__omp_spin_release(&blocked);
  sigprocmask(SIG_UNBLOCK, &blocked, NULL);
}

/* Wall clock (monotonic) and this process's CPU time (user + system: on a
 * shared machine the wall clock also counts other processes' time), ms. */
static inline double bench_now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

static inline double bench_cpu_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

static inline int bench_cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

typedef struct bench_stats {
  double med, lo, hi;
} bench_stats;

/* Median, min and max of t[0..n) (n >= 1); sorts t. */
static inline bench_stats bench_summarize(double *t, int n) {
  qsort(t, (size_t)n, sizeof *t, bench_cmp_double);
  bench_stats s = {n % 2 ? t[n / 2] : 0.5 * (t[n / 2 - 1] + t[n / 2]), t[0], t[n - 1]};
  return s;
}

#endif
