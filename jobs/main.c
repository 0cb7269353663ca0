/* main.c — the `lamina` command line: dispatch to subcommands. */
#include "cli.h"
#include "run.h"
#include "engine/internal.h" /* lam__oneline, lam__omp_spin_exec */

#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

static const char lam_usage[] =
    "usage: lamina <command> [options]\n"
    "\n"
    "Multi-level differential surface representation based on local transformations.\n"
    "\n"
    "commands:\n"
    "  info MESH|STACK.h5      counts, components, boundaries, genus, defects, bbox;\n"
    "                          for a stack: its levels, attributes and storage\n"
    "  rebuild [MESH] -o OUT   Poisson rebuild of a mesh from its own gradient field\n"
    "                          (no MESH: an embedded generated bumpy sphere)\n"
    "  decompose MESH -o STACK.h5   detail stack by smoothing steps (--step poisson:...,\n"
    "                          membrane, taubin, bilateral, ...; --recipe; --passes)\n"
    "  encode BASE DETAIL -o STACK.h5   one-level stack from a compatible base\n"
    "  compose STACK.h5 -o OUT   rebuild a surface from a stack (levels, weights,\n"
    "                          inversion, masks, deformed base)\n"
    "  level STACK.h5 OP ...   edit levels in place: insert remove disable enable\n"
    "                          collapse reorder invert weight extract sparse dense rename\n"
    "  deform STACK.h5 -o OUT  deform the base (handle, affine, taper/twist/bend), rebuild\n"
    "  run JOB                 run a job file's tasks on a worker pool (resume, shards,\n"
    "                          report); --dry-run prints the plan\n"
    "  validate JOB            check a job file, write nothing\n"
    "  report merge OUT IN...  merge the reports of a job's shards\n"
    "  version                 print the version\n"
    "\n"
    "Run `lamina <command> --help` for a command's options.\n"
    "Mesh formats: .off .obj .ply .stl (read and write).\n"
    "Exit codes: 0 ok, 1 usage, 2 bad input, 3 solver/OpenCL/internal failure;\n"
    "run also: 4 some tasks failed, 75 interrupted (run again to resume).\n"
    "Messages go to stderr; results and reports to stdout.\n";

/* Ctrl-C or a kill in the middle of a write: the temporary file goes, the
 * target stays as it was, and the signal still ends the process. */
static void lam__on_signal(int sig) {
  lam_atomic_remove_temps();
  signal(sig, SIG_DFL);
  raise(sig);
}

/* A standard stream started closed (`>&-`, a daemon's exec) would hand its
 * number to the next file opened: the report, or the run's signal pipe,
 * which then takes progress lines for signals. Each closed one becomes
 * /dev/null first. */
static void lam__std_fds(void) {
  for (int fd = 0; fd <= 2; fd++) /* in order: open() takes the lowest free number */
    if (fcntl(fd, F_GETFD) < 0 && open("/dev/null", fd ? O_WRONLY : O_RDONLY) < 0) break;
}

/* The short OpenMP spin (lam__omp_spin_exec, engine/ctx.c) for the
 * commands that run OpenCL kernels (not a dry run). */
static void lam__omp_spin(int argc, char **argv) {
  static const char *const heavy[] = {"rebuild", "decompose", "encode", "compose",
                                      "level",   "deform",    "run"};
  int hit = 0;
  for (size_t k = 0; argc >= 2 && k < sizeof heavy / sizeof heavy[0]; k++)
    hit |= !strcmp(argv[1], heavy[k]);
  for (int k = 2; k < argc; k++)
    if (!strcmp(argv[k], "--dry-run")) hit = 0;
  if (hit) lam__omp_spin_exec(argv);
}

int main(int argc, char **argv) {
  lam__std_fds();
  lam__omp_spin(argc, argv);
  lam_h5_skip_exit_cleanup();
  /* `run` handles its signals itself (jobs/RUNNING.md: finish, report, 75) */
  if (argc < 2 || strcmp(argv[1], "run")) {
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = lam__on_signal;
    sigemptyset(&sa.sa_mask);
    const int sigs[] = {SIGINT, SIGTERM, SIGHUP};
    for (int k = 0; k < 3; k++) lam_cli_catch(sigs[k], &sa);
  }
  /* the stop signals blocked across that exec: `run` unblocks them itself
   * once its handlers exist, and here when it returns (a signal pending
   * from before them then acts as it would have) */
  sigset_t blocked;
  lam__omp_spin_release(&blocked);
  if (argc < 2 || strcmp(argv[1], "run")) sigprocmask(SIG_UNBLOCK, &blocked, NULL);
  if (argc < 2) {
    fputs(lam_usage, stderr);
    return LAM_EXIT_USAGE;
  }
  const char *cmd = argv[1];
  if (!strcmp(cmd, "--help") || !strcmp(cmd, "-h") || !strcmp(cmd, "help")) {
    fputs(lam_usage, stdout);
    return LAM_EXIT_OK;
  }
  if (!strcmp(cmd, "version") || !strcmp(cmd, "--version")) {
    if (argc > 2) {
      fprintf(stderr, "lamina version: takes no arguments (got '%s')\n", argv[2]);
      return LAM_EXIT_USAGE;
    }
    printf("lamina %d.%d.%d\n", LAM_VERSION_MAJOR, LAM_VERSION_MINOR, LAM_VERSION_PATCH);
    return LAM_EXIT_OK;
  }
  if (!strcmp(cmd, "info")) return lam_cmd_info(argc - 1, argv + 1);
  if (!strcmp(cmd, "rebuild")) return lam_cmd_rebuild(argc - 1, argv + 1);
  if (!strcmp(cmd, "decompose")) return lam_cmd_decompose(argc - 1, argv + 1);
  if (!strcmp(cmd, "encode")) return lam_cmd_encode(argc - 1, argv + 1);
  if (!strcmp(cmd, "compose")) return lam_cmd_compose(argc - 1, argv + 1);
  if (!strcmp(cmd, "level")) return lam_cmd_level(argc - 1, argv + 1);
  if (!strcmp(cmd, "deform")) return lam_cmd_deform(argc - 1, argv + 1);
  if (!strcmp(cmd, "run")) {
    int rc = lam_cmd_run(argc - 1, argv + 1);
    sigprocmask(SIG_UNBLOCK, &blocked, NULL);
    return rc;
  }
  if (!strcmp(cmd, "validate")) return lam_cmd_validate(argc - 1, argv + 1);
  if (!strcmp(cmd, "report")) return lam_cmd_report(argc - 1, argv + 1);
  char c[128];
  snprintf(c, sizeof c, "%s", cmd);
  lam__oneline(c);
  fprintf(stderr, "lamina: unknown command '%s' (`lamina --help` lists them)\n", c);
  return LAM_EXIT_USAGE;
}
