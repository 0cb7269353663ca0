/* shard.c — which tasks a shard (--shard I/N) or a Slurm array index runs.
 * Tasks are grouped in fixed blocks of the manifest (lam_job_block_size), so
 * an array index always names the same tasks whatever the array's size. */
#include "run.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int64_t lam_shard_nblocks(int64_t ntasks, int64_t block) {
  if (ntasks <= 0) return 0;
  if (block < 1) block = 1;
  return (ntasks - 1) / block + 1;
}

void lam_shard_block(int64_t ntasks, int64_t block, int64_t b, int64_t *lo, int64_t *hi) {
  if (block < 1) block = 1;
  if (b < 0 || b >= lam_shard_nblocks(ntasks, block)) {
    *lo = *hi = 0;
    return;
  }
  *lo = b * block;
  *hi = *lo + block < ntasks ? *lo + block : ntasks;
}

void lam_shard_range(int64_t ntasks, int64_t block, int64_t i, int64_t n, int64_t *lo,
                     int64_t *hi) {
  int64_t nb = lam_shard_nblocks(ntasks, block);
  if (block < 1) block = 1;
  if (n < 1 || i < 0 || i >= n || nb == 0) {
    *lo = *hi = 0;
    return;
  }
  /* nb and n are far below 2^31 in practice, but keep i*nb exact anyway. */
  int64_t b0 = (int64_t)((__int128)i * nb / n), b1 = (int64_t)((__int128)(i + 1) * nb / n);
  *lo = b0 * block < ntasks ? b0 * block : ntasks;
  *hi = b1 * block < ntasks ? b1 * block : ntasks;
}

static int lam__int64(const char *s, int64_t lo, int64_t hi, int64_t *out) {
  if (!s || !*s) return -1;
  /* digits only: strtoll alone takes " 1", "+1" */
  for (const char *c = s; *c; c++)
    if (*c < '0' || *c > '9') return -1;
  char *end;
  errno = 0;
  long long v = strtoll(s, &end, 10);
  if (errno || *end || v < lo || v > hi) return -1;
  *out = v;
  return 0;
}

int lam_shard_parse(const char *s, int64_t *i, int64_t *n) {
  char a[32], b[32];
  const char *slash = s ? strchr(s, '/') : NULL;
  if (!slash || slash - s >= (ptrdiff_t)sizeof a || strlen(slash + 1) >= sizeof b) return -1;
  memcpy(a, s, (size_t)(slash - s));
  a[slash - s] = 0;
  strcpy(b, slash + 1);
  if (lam__int64(b, 1, 1000000, n) || lam__int64(a, 0, *n - 1, i)) return -1;
  return 0;
}

int lam_shard_from_env(lam_shard_slurm *s, char *err, size_t errlen) {
  static const char *const names[3] = {"SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_MIN",
                                       "SLURM_ARRAY_TASK_COUNT"};
  int64_t *dst[3] = {&s->id, &s->min, &s->count};
  const char *id = getenv(names[0]);
  if (!id || !*id) return 0;
  for (int k = 0; k < 3; k++) {
    const char *v = getenv(names[k]);
    *dst[k] = -1;
    if (k > 0 && (!v || !*v)) continue;
    if (lam__int64(v, 0, INT64_MAX / 2, dst[k])) {
      snprintf(err, errlen, "%s='%s' is not a non-negative integer", names[k], v);
      return -1;
    }
  }
  return 1;
}
