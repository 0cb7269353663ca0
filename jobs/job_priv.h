/* job_priv.h — the in-memory form of a validated job, shared by jobs/job.c
 * (load, validation, planning) and jobs/job_run.c (workers, steps). */
#ifndef LAM_JOB_PRIV_H
#define LAM_JOB_PRIV_H

#include <jansson.h>

#include "deformspec.h"
#include "job.h"
#include "recipe.h"

typedef enum job_step_kind {
  JOB_DECOMPOSE = 0, JOB_ENCODE, JOB_COMPOSE, JOB_DEFORM, JOB_RETARGET, JOB_REBUILD,
  JOB_NKINDS
} job_step_kind;
extern const char *const lam__job_kind_names[JOB_NKINDS];

/* Compose attributes of one rebuild (a compose/deform step, or one variant
 * of a retarget step), applied to the stack for that rebuild only. */
typedef struct job_attrs {
  char *name;            /* variant name ({variant}); the step's name if none */
  int *levels, nlevels;  /* nlevels -1: every enabled level */
  int *wj; double *wv; int nw;   /* weight of level wj[k] = wv[k] */
  int *inv; int ninv;            /* levels to invert (toggle) */
  int *mj; double *mv; int nm;   /* mask of level mj[k]: 0 hidden, 1 shown */
} job_attrs;

typedef struct job_step {
  job_step_kind kind;
  char *name;            /* {step} */
  char *pattern;         /* output file name pattern */
  lam_recipe *recipe;    /* decompose */
  char *base;            /* encode: base mesh (absolute path or builtin, may hold
                            placeholders) */
  job_attrs *vars; int nvars; /* compose/deform: 1; retarget: >= 1 */
  lam_deformspec *def;   /* deform */
  lam_deform_mode factor;/* deform, retarget */
  lam_retarget_domain domain; /* retarget */
  int f32;               /* decompose/encode: float32 stack */
  int levels_out;        /* levels of the stack it makes (-1 unknown) */
} job_step;

/* The level edits of the source section (`lamina level` operations). */
typedef enum job_edit_op {
  EDIT_WEIGHT = 0, EDIT_INVERT, EDIT_ENABLE, EDIT_DISABLE, EDIT_REMOVE, EDIT_COLLAPSE,
  EDIT_INSERT, EDIT_EXTRACT, EDIT_RENAME, EDIT_NOPS
} job_edit_op;
extern const char *const lam__job_edit_names[EDIT_NOPS];

typedef struct job_edit {
  job_edit_op op;
  int level;
  double value;          /* weight */
  char *name;            /* insert, extract, rename (NULL: default) */
  lam_region region;     /* extract (ids read at run from ids_path) */
  char *ids_path;
  int at;                /* extract: -1 = level + 1 */
} job_edit;

typedef struct job_source {
  int present;
  char *mesh;            /* source mesh (path or builtin), or NULL */
  lam_recipe *recipe;    /* with mesh */
  char *stack;           /* given stack file, or NULL */
  job_edit *edits; int nedits;
  lam_deformspec *def;   /* deform the edited source's base, or NULL */
  lam_deform_mode factor;
  char *out_stack;       /* prepare outputs (absolute), NULL if no prepare */
  char *out_deformed;
  int nlevels;           /* levels after the edits (-1 unknown) */
  int64_t nf;            /* faces of the given stack's base (-1 unknown) */
} job_source;

typedef struct job_task {
  char *input;           /* absolute path or "builtin:..." */
  char *stem;
  int is_stack;          /* input is a .h5 stack */
  int64_t nf;            /* faces from the header (-1 unknown) */
  double mem_mb;
  char **outs; int nouts;
} job_task;

struct lam_job {
  char *path, *dir;      /* the job file and its folder (absolute) */
  char *outdir;
  char hash[65];
  char core_hash[65];    /* lam_job_task_hash's part of the job */
  int64_t block_size;
  lam_job_limits limits;
  job_source src;
  job_step *steps; int nsteps;
  job_task *tasks; int64_t ntasks;
  const char *prep_outs[2]; int nprep;
};

/* Output pattern of task idx with its placeholders replaced (malloc'ed). */
char *lam__job_expand(const lam_job *j, const char *pat, int64_t idx, const char *step,
                      const char *variant);

/* SHA-256: init, add bytes, then the 64 hex digits (+ NUL) of the digest. */
typedef struct lam__sha256 { uint32_t h[8]; uint64_t len; unsigned char buf[64]; size_t n; } lam__sha256;
void lam__sha256_init(lam__sha256 *s);
void lam__sha256_add(lam__sha256 *s, const void *data, size_t n);
void lam__sha256_hex(lam__sha256 *s, char out[65]);

/* builtin:NAME:ARGS[@MOD...] inputs (jobs/FORMAT.md). Parses and checks the
 * text; *nf (nullable) gets the face count. Returns 0 or -1 with err. */
int lam__builtin_check(const char *spec, int64_t *nf, char *err, size_t errlen);
/* Makes the mesh of a checked builtin spec. Returns a lam_status. */
int lam__builtin_mesh(lam_ctx *ctx, const char *spec, lam_mesh **out);
int lam__is_builtin(const char *s);

#endif
