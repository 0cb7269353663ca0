/* job_builtin.c — generated inputs of job files: "builtin:NAME:ARGS" with
 * optional "@MOD=VALUE" warps (grammar in jobs/FORMAT.md). They let example
 * jobs and tests run with no external file; variants of one builtin share
 * its connectivity, so they are compatible re-targeting targets. */
#include "job_priv.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define BUILTIN_PREFIX "builtin:"

int lam__is_builtin(const char *s) { return !strncmp(s, BUILTIN_PREFIX, strlen(BUILTIN_PREFIX)); }

typedef struct builtin {
  int kind;              /* 0 bumpy_sphere, 1 sphere, 2 torus, 3 grid */
  long a, b;             /* level | nu,nv | n */
  double amp;
  struct { int kind; double v[3]; } mods[8];   /* applied in order */
  int nmods;
} builtin;

enum { MOD_TWIST, MOD_TAPER, MOD_BEND, MOD_SCALE, MOD_ROTATE, MOD_SHIFT, MOD_N };
static const char *const mod_names[MOD_N] = {"twist", "taper", "bend", "scale", "rotate", "shift"};

static int fail(char *err, size_t errlen, const char *spec, const char *what) {
  snprintf(err, errlen, "'%s': %s", spec, what);
  return -1;
}

static int parse(const char *spec, builtin *b, char *err, size_t errlen) {
  memset(b, 0, sizeof *b);
  char buf[256];
  if (strlen(spec) >= sizeof buf) return fail(err, errlen, spec, "too long");
  strcpy(buf, spec + strlen(BUILTIN_PREFIX));
  char *mods = strchr(buf, '@');
  if (mods) *mods++ = 0;
  char *args = strchr(buf, ':');
  if (args) *args++ = 0;
  char *amp = args ? strchr(args, ':') : NULL;
  if (amp) *amp++ = 0;
  static const char *const kinds[] = {"bumpy_sphere", "sphere", "torus", "grid"};
  b->kind = -1;
  for (int k = 0; k < 4; k++)
    if (!strcmp(buf, kinds[k])) b->kind = k;
  if (b->kind < 0)
    return fail(err, errlen, spec, "unknown builtin (bumpy_sphere, sphere, torus, grid)");
  if (!args) return fail(err, errlen, spec, "missing size (e.g. builtin:bumpy_sphere:4)");
  b->amp = b->kind == 0 ? 0.15 : b->kind == 3 ? 0.1 : 0;
  if (b->kind == 2) {
    char *c = strchr(args, ',');
    if (!c || amp) return fail(err, errlen, spec, "torus needs NU,NV (e.g. builtin:torus:48,24)");
    *c = 0;
    if (lam_cli_parse_long(args, 3, 4096, &b->a) || lam_cli_parse_long(c + 1, 3, 4096, &b->b))
      return fail(err, errlen, spec, "torus NU,NV must be integers in [3, 4096]");
  } else if (b->kind == 3) {
    if (lam_cli_parse_long(args, 2, 4096, &b->a))
      return fail(err, errlen, spec, "grid size must be an integer in [2, 4096]");
  } else if (lam_cli_parse_long(args, 0, 9, &b->a)) {
    return fail(err, errlen, spec, "sphere level must be an integer in [0, 9]");
  }
  if (amp && (b->kind == 1 || lam_cli_parse_double(amp, &b->amp) || fabs(b->amp) > 0.9))
    return fail(err, errlen, spec, "amplitude must be a number in [-0.9, 0.9] (bumpy_sphere, grid)");
  for (char *m = mods; m && *m;) {
    char *next = strchr(m, '@');
    if (next) *next++ = 0;
    char *eq = strchr(m, '=');
    if (!eq) return fail(err, errlen, spec, "a modifier needs NAME=VALUE (e.g. @twist=30)");
    *eq = 0;
    int k = -1;
    for (int q = 0; q < MOD_N; q++)
      if (!strcmp(m, mod_names[q])) k = q;
    if (k < 0)
      return fail(err, errlen, spec,
                  "unknown modifier (twist, taper, bend, scale, rotate, shift)");
    if (b->nmods == 8) return fail(err, errlen, spec, "at most 8 modifiers");
    b->mods[b->nmods].kind = k;
    double *v = b->mods[b->nmods].v;
    if (k == MOD_SHIFT ? lam_cli_parse_doubles(eq + 1, v, 3) : lam_cli_parse_double(eq + 1, v))
      return fail(err, errlen, spec,
                  k == MOD_SHIFT ? "shift needs x,y,z" : "modifier value must be a number");
    if ((k == MOD_TAPER || k == MOD_SCALE) && !(v[0] > 0))
      return fail(err, errlen, spec, "taper and scale need a positive factor");
    b->nmods++;
    m = next;
  }
  return 0;
}

int lam__builtin_check(const char *spec, int64_t *nf, char *err, size_t errlen) {
  builtin b;
  if (parse(spec, &b, err, errlen)) return -1;
  if (nf)
    *nf = b.kind == 2   ? 2 * b.a * b.b
          : b.kind == 3 ? 2 * (b.a - 1) * (b.a - 1)
                        : 20 * ((int64_t)1 << (2 * b.a));
  return 0;
}

int lam__builtin_mesh(lam_ctx *ctx, const char *spec, lam_mesh **out) {
  *out = NULL;
  builtin b;
  char err[256];
  if (parse(spec, &b, err, sizeof err)) return LAM_EINVAL; /* checked at load */
  int st = b.kind == 0   ? lam_mesh_bumpy_sphere(ctx, out, (int)b.a, b.amp)
           : b.kind == 1 ? lam_mesh_sphere(ctx, out, (int)b.a, 1.0)
           : b.kind == 2 ? lam_mesh_torus(ctx, out, (int)b.a, (int)b.b, 1.0, 0.3)
                         : lam_mesh_grid(ctx, out, (int)b.a, b.amp);
  if (st < 0) return st;
  lam_mesh *m = *out;
  const double deg = 3.141592653589793 / 180;
  for (int k = 0; k < b.nmods && st >= 0; k++) {
    const double *v = b.mods[k].v;
    lam_warp w = {LAM_WARP_TWIST, 2, 0, 0};
    double M[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
    switch (b.mods[k].kind) {
    case MOD_TWIST: w.a1 = v[0] * deg; break;
    case MOD_TAPER: w.kind = LAM_WARP_TAPER; w.a0 = 1; w.a1 = v[0]; break;
    case MOD_BEND: w.kind = LAM_WARP_BEND; w.a0 = v[0] * deg; break;
    case MOD_SCALE: M[0] = M[5] = M[10] = v[0]; break;
    case MOD_ROTATE:
      M[0] = M[5] = cos(v[0] * deg);
      M[1] = -sin(v[0] * deg);
      M[4] = -M[1];
      break;
    default: M[3] = v[0]; M[7] = v[1]; M[11] = v[2]; break;
    }
    if (b.mods[k].kind <= MOD_BEND)
      st = lam_warp_apply(ctx, &w, m->nv, m->V, m->V);
    else
      lam_affine_apply(M, m->nv, m->V, m->V);
  }
  if (st < 0) {
    lam_mesh_free(m);
    *out = NULL;
  }
  return st;
}
