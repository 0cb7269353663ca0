/*
 * internal.h — library-internal helpers shared by engine/, kernels/ and io/.
 * Nothing here is part of the public contract (lamina.h).
 */
#ifndef LAM_INTERNAL_H
#define LAM_INTERNAL_H

#include "lamina.h"

#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct lam__cl; /* kernels/clrt.c */

struct lam_ctx {
  lam_ctx_opts opts;
  int threads;              /* resolved thread count (>= 1) */
  /* last error */
  int err_code;
  int err_backend;
  const char *err_file;
  int err_line;
  char err_msg[1024];
  /* OpenCL runtime, opened lazily (kernels/clrt.c) */
  struct lam__cl *cl;
  /* deferred commits of atomic writes (io/atomic.h), NULL: commit at once */
  struct lam__atomic_batch *atomic_batch;
};

/* Records an error (code, backend code, printf-style message, source
 * location) in ctx and returns code, so callers write
 *   return LAM_ERROR(ctx, LAM_EINDEX, "%s: face %d uses vertex %d", ...);   */
int lam__error(lam_ctx *ctx, int code, int backend, const char *file, int line,
               const char *fmt, ...) __attribute__((format(printf, 6, 7)));
/* Control characters of s (from file names or file contents quoted in a
 * message) made harmless in place: line breaks and tabs to spaces, the
 * rest (a terminal's escape sequences) to '?', so a message stays one
 * line. Every error message goes through it. */
void lam__oneline(char *s);

/* OpenMP's idle threads (libgomp: 300 000 spins, several ms here) keep
 * spinning after each parallel loop on the cores the PoCL kernels that
 * follow need: 327 680 faces on 2 cores, the kernels of a re-target took
 * 10.3 ms with them, 5.7 with 3000 spins, and the solve's loops lost
 * nothing (OMP_WAIT_POLICY=passive, no spin, slows it by a quarter).
 * libgomp reads GOMP_SPINCOUNT when it loads, before main, so this sets it
 * and executes the program again (argv, from main's first line); it
 * returns when GOMP_SPINCOUNT or OMP_WAIT_POLICY is already set (the
 * user's, or after the exec), when the program was started by the dynamic
 * loader, or when the exec fails. SIGTERM, SIGINT, SIGHUP and SIGUSR1 stay
 * blocked in the new image: lam__omp_spin_release gives the ones the exec
 * blocked (none without it), to unblock once the handlers are in place.
 * jobs/RUNNING.md. */
void lam__omp_spin_exec(char **argv);
void lam__omp_spin_release(sigset_t *blocked);

/* Bytes of the valid UTF-8 sequence at u (n bytes available), or 0 for a
 * byte that breaks UTF-8 (a stray continuation, a cut sequence, an
 * overlong form, a surrogate, a code point past U+10FFFF). */
int lam__utf8_len(const unsigned char *u, size_t n);
/* 0 when a level name is fine, else -1 and what is wrong with it in why
 * ("is empty", "is longer than 127 bytes", "has a control character (byte
 * 3)", "is not UTF-8 (byte 5)"). */
int lam__level_name_check(const char *name, char *why, size_t len);

/* fopen(path, "rb") that never blocks in the open: a FIFO without a writer
 * reads as empty instead of hanging (reads still wait for a writer's data,
 * so pipes and process substitution work). NULL with errno on failure. */
FILE *lam__fopen_read(const char *path);

#define LAM_ERROR(ctx, code, ...) \
  lam__error((ctx), (code), 0, __FILE__, __LINE__, __VA_ARGS__)
#define LAM_ERROR_BACKEND(ctx, code, backend, ...) \
  lam__error((ctx), (code), (backend), __FILE__, __LINE__, __VA_ARGS__)

/* Propagate a status unchanged: `LAM_TRY(st = f(...));` jumps to cleanup on
 * an error (negative), keeps warnings. Needs a local `int st` and `cleanup:`. */
#define LAM_TRY(expr) do { if ((expr) < 0) goto cleanup; } while (0)

/* Overflow-checked allocation of n elements of size sz; NULL on overflow or
 * failure (then the ctx has LAM_ENOMEM with what was asked for). */
void *lam__alloc(lam_ctx *ctx, size_t n, size_t sz, const char *what);
void *lam__calloc(lam_ctx *ctx, size_t n, size_t sz, const char *what);
/* malloc / calloc that give blocks of 4 MiB and more transparent huge pages
 * (engine/ctx.c says why); NULL on failure or overflow; free() frees. */
void *lam__huge_malloc(size_t bytes);
void *lam__huge_calloc(size_t n, size_t sz);
/* a*b without overflow: returns 0 and sets *out, or -1 on overflow. */
static inline int lam__mul(size_t a, size_t b, size_t *out) {
  if (a && b > (size_t)-1 / a) return -1;
  *out = a * b;
  return 0;
}

double lam__now_ms(void);   /* monotonic clock in milliseconds */
/* English name of a CHOLMOD status code (engine/solver.c). */
const char *lam__cholmod_status(int status);
/* First column where a CHOLMOD factor shows its matrix is not positive
 * definite, or -1: the minor CHOLMOD reports, else (simplicial LDL', which
 * CHOLMOD computes without a warning) a pivot D_jj <= 0. engine/solver.c. */
struct cholmod_factor_struct;
int64_t lam__cholmod_bad_pivot(const struct cholmod_factor_struct *L);
/* Below this many unknowns a simplicial factorization beats a supernodal
 * one (bench/solver; the table in engine/solver.c). */
#define LAM__SIMPLICIAL_MAX 50000

#endif
