/* cli.h — shared pieces of the `lamina` command line (jobs/). */
#ifndef LAM_CLI_H
#define LAM_CLI_H

#include "engine/lamina.h"

/* Exit codes of every command (documented in README.md and --help). */
enum {
  LAM_EXIT_OK = 0,
  LAM_EXIT_USAGE = 1,     /* bad command line */
  LAM_EXIT_INPUT = 2,     /* bad input: unreadable, malformed or unusable data */
  LAM_EXIT_INTERNAL = 3   /* solver, OpenCL or internal failure */
};

/* Exit code for a lamina status. */
int lam_cli_exit_code(int status);

/* Prints "lamina CMD: <ctx message>" to stderr and returns the exit code. */
int lam_cli_fail(const char *cmd, lam_ctx *ctx, int status);
/* Prints "lamina CMD: <formatted>" plus a --help hint; returns LAM_EXIT_USAGE. */
int lam_cli_usage_error(const char *cmd, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));

/* Options common to computing commands. */
typedef struct lam_cli_common {
  lam_ctx_opts ctx;
  lam_solver_opts solver;
} lam_cli_common;

/* Tries to consume argv[*i] (and its value) as a common option
 * (--device, --cl-device, --threads, --solver, --ordering, --verbose).
 * Returns 1 consumed, 0 not a common option, -1 bad value (message
 * printed). */
int lam_cli_common_arg(const char *cmd, lam_cli_common *c, int argc, char **argv, int *i);
extern const char lam_cli_common_help[];

double lam_cli_now_ms(void); /* monotonic milliseconds */
/* sigaction(sig, sa, NULL), but an ignored SIGHUP stays ignored: `nohup
 * lamina ...` outlives its terminal. */
struct sigaction;
void lam_cli_catch(int sig, const struct sigaction *sa);

/* jobs/args.c: value parsers return 0 on success, -1 on a bad value. */
int lam_cli_parse_long(const char *s, long lo, long hi, long *out);
int lam_cli_parse_double(const char *s, double *out);     /* finite only */
int lam_cli_parse_doubles(const char *s, double *v, int n); /* exactly n, "a,b,c" */
int lam_cli_parse_int_list(const char *s, int **out, int *n); /* *out: free() */
int lam_cli_parse_assign(const char *s, int *j, double *val); /* "J=VALUE" */
/* Region spec: sphere:x,y,z,r | box:x0,y0,z0,x1,y1,z1 | faces:FILE |
 * vertices:FILE | geodesic:SEED,R (vertex id, radius). For the list kinds *ids_path points into spec (read it with
 * lam_idlist_read); r->ids stays NULL. falloff is left 0. */
int lam_cli_parse_region(const char *spec, lam_region *r, const char **ids_path);
int lam_cli_ends_with(const char *s, const char *suffix); /* case-insensitive */
/* dir with its deepest existing ancestor resolved (links, "..", "."), the
 * rest as written ("" for the root): a folder's name for comparisons,
 * whether or not it exists yet. */
void lam_cli_resolve_dir(const char *dir, char *out, size_t n);
/* A file for comparisons: its inode when it exists, and its name with the
 * folder resolved. lam_cli_file_is: path names the same file (the same
 * inode when both exist, else the same resolved name). */
typedef struct lam_cli_file {
  int exists;
  unsigned long long dev, ino;
  char key[2 * 4096 + 2];
} lam_cli_file;
void lam_cli_file_of(const char *path, lam_cli_file *f);
int lam_cli_file_is(const lam_cli_file *f, const char *path);
int lam_cli_same_file(const char *a, const char *b);
/* -o of a command that writes a stack: a usage error (printed; returned)
 * unless it ends in .h5, so a stack never lands under a mesh's name. */
int lam_cli_check_stack_out(const char *cmd, const char *out);
/* Whether name ends in .hdf in another case than lowercase (.HDF, .Hdf),
 * which the VTKHDF writer refuses; LAM_CLI_VTKHDF_CASE says why. */
int lam_cli_vtkhdf_case(const char *name);
#define LAM_CLI_VTKHDF_CASE \
  "a VTKHDF file ends in lowercase .hdf (ParaView picks its reader by that extension)"
/* Usage error (exit 1) unless `out` names a surface format we write. */
int lam_cli_check_surface_out(const char *cmd, const char *opt, const char *out);
/* A note on stderr when mesh m (read from path) has non-manifold edges or
 * vertices, duplicate faces or inconsistently oriented edges: the commands
 * work on such a mesh as on a set of triangles, but the user should know. */
void lam_cli_note_defects(const char *cmd, lam_ctx *ctx, const char *path, const lam_mesh *m);
/* --deform-factor area|none|linear. */
int lam_cli_parse_deform_mode(const char *s, lam_deform_mode *mode);
/* Writes a rebuilt surface: VTKHDF when path ends in .hdf, else a mesh file
 * by its extension (both atomic). Returns a lam_status. */
int lam_cli_write_surface(lam_ctx *ctx, const lam_mesh *m, const char *path);
/* The #nl use flags of `--levels` (n indices) for the stack at stack_path:
 * *use is the caller's (free()). Returns 0, or prints the out-of-range level
 * and returns LAM_EXIT_USAGE. */
int lam_cli_levels_use(const char *cmd, const char *stack_path, const int *levels, int n,
                       int nl, uint8_t **use);
void lam_cli_common_init(lam_cli_common *c);
/* lam_ctx_new with the common options; prints the error; returns an exit code. */
int lam_cli_make_ctx(const char *cmd, const lam_cli_common *c, lam_ctx **ctx);
/* "lamina CMD: FILE: <ctx message>" for errors on data already read. */
int lam_cli_fail_file(const char *cmd, const char *file, lam_ctx *ctx, int status);

/* Holds other lamina edits of the file at path off while this one reads,
 * changes and rewrites it (an exclusive flock, waited for with a note on
 * stderr). The atomic rewrite makes a new inode, so the lock is taken
 * again whenever path no longer names the locked file. Returns the fd to
 * close after the write, or -1 (path cannot be opened: the reader says
 * why). */
int lam_cli_edit_lock(const char *cmd, const char *path);
/* Prints a warning's message as a note (st > 0 only). */
void lam_cli_note(const char *cmd, lam_ctx *ctx, int st);

int lam_cmd_info(int argc, char **argv);
int lam_cmd_rebuild(int argc, char **argv);
/* jobs/cli_stack.c */
int lam_cmd_decompose(int argc, char **argv);
int lam_cmd_encode(int argc, char **argv);
int lam_cmd_compose(int argc, char **argv);
int lam_cmd_level(int argc, char **argv);
int lam_cmd_stack_info(const char *path); /* `lamina info STACK.h5` */
/* jobs/cli_deform.c */
int lam_cmd_deform(int argc, char **argv);

#endif
