/* cli_common.c — what every `lamina` command shares: exit codes, error
 * lines, the common options (--device, --threads, --solver, ...) and the
 * clock. Kept out of main.c so the commands in lamina_jobs link into tests. */
#include "cli.h"

#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

int lam_cli_exit_code(int status) {
  switch (status) {
  case LAM_OK:
  case LAM_WDEGENERATE: return LAM_EXIT_OK;
  case LAM_EINVAL: return LAM_EXIT_USAGE;
  case LAM_EIO: case LAM_EUNSUPPORTED: case LAM_EFORMAT: case LAM_ETRUNCATED:
  case LAM_ECOUNT: case LAM_EINDEX: case LAM_ENONFINITE: case LAM_EEMPTY:
  case LAM_ENONMANIFOLD: case LAM_EMISMATCH: return LAM_EXIT_INPUT;
  default: return LAM_EXIT_INTERNAL;
  }
}

int lam_cli_fail(const char *cmd, lam_ctx *ctx, int status) {
  const char *msg = ctx ? lam_errmsg(ctx) : "";
  fprintf(stderr, "lamina %s: %s\n", cmd, *msg ? msg : lam_strerror(status));
  return lam_cli_exit_code(status);
}

int lam_cli_usage_error(const char *cmd, const char *fmt, ...) {
  va_list ap;
  fprintf(stderr, "lamina %s: ", cmd);
  va_start(ap, fmt);
  vfprintf(stderr, fmt, ap);
  va_end(ap);
  fprintf(stderr, " (see `lamina %s --help`)\n", cmd);
  return LAM_EXIT_USAGE;
}

const char lam_cli_common_help[] =
    "  --device cl|c           per-triangle work in OpenCL kernels (default) or plain C\n"
    "  --cl-device SEL         OpenCL device: \"P:D\" or a name substring\n"
    "                          (default: env LAMINA_CL_DEVICE, else PoCL's CPU device)\n"
    "  --threads N             threads for kernels, CHOLMOD and BLAS (default: the CPUs\n"
    "                          granted: affinity, OMP_NUM_THREADS, SLURM_CPUS_PER_TASK)\n"
    "  --solver auto|simplicial|supernodal   Cholesky variant (default auto, by size)\n"
    "  --ordering auto|amd|metis|nesdis      fill-reducing ordering (default auto)\n"
    "  --verbose               backend notes on stderr\n";

static int lam__pick(const char *v, const char *const *names, int n) {
  for (int k = 0; k < n; k++)
    if (strcmp(v, names[k]) == 0) return k;
  return -1;
}

int lam_cli_common_arg(const char *cmd, lam_cli_common *c, int argc, char **argv, int *i) {
  const char *a = argv[*i];
  int takes = !strcmp(a, "--device") || !strcmp(a, "--cl-device") || !strcmp(a, "--threads") ||
              !strcmp(a, "--solver") || !strcmp(a, "--ordering");
  if (!strcmp(a, "--verbose")) {
    c->ctx.verbose = 1;
    return 1;
  }
  if (!takes) return 0;
  if (*i + 1 >= argc) {
    lam_cli_usage_error(cmd, "%s needs a value", a);
    return -1;
  }
  const char *v = argv[++*i];
  if (!strcmp(a, "--device")) {
    static const char *const names[] = {"cl", "c"};
    int k = lam__pick(v, names, 2);
    if (k < 0) goto bad;
    c->ctx.device = k == 0 ? LAM_DEVICE_CL : LAM_DEVICE_C;
  } else if (!strcmp(a, "--cl-device")) {
    c->ctx.cl_device = v;
  } else if (!strcmp(a, "--threads")) {
    char *end;
    long n = strtol(v, &end, 10);
    if (*end || n < 1 || n > 4096) goto bad;
    c->ctx.threads = (int)n;
  } else if (!strcmp(a, "--solver")) {
    static const char *const names[] = {"auto", "simplicial", "supernodal"};
    int k = lam__pick(v, names, 3);
    if (k < 0) goto bad;
    c->solver.kind = (lam_factor_kind)k;
  } else {
    static const char *const names[] = {"auto", "amd", "metis", "nesdis"};
    int k = lam__pick(v, names, 4);
    if (k < 0) goto bad;
    c->solver.ordering = (lam_ordering)k;
  }
  return 1;
bad:
  lam_cli_usage_error(cmd, "bad value '%s' for %s", v, a);
  return -1;
}

void lam_cli_catch(int sig, const struct sigaction *sa) {
  struct sigaction was;
  sigaction(sig, NULL, &was);
  if (sig != SIGHUP || was.sa_handler != SIG_IGN) sigaction(sig, sa, NULL);
}

double lam_cli_now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}
