/* job.c — job files (jobs/FORMAT.md): parsing with jansson, strict
 * validation before any work, expansion of the inputs into an ordered task
 * list, output naming, the job hash and the per-task memory prediction.
 * Nothing here opens a lam_ctx, OpenCL or HDF5 (the runner forks after
 * lam_job_load). Every validation error is ONE line:
 * "FILE: key.path: problem" (syntax: "FILE:LINE:COL: problem"). */
#define _DEFAULT_SOURCE /* realpath */
#include "job_priv.h"
#include "io/atomic.h" /* lam__atomic_temp_pid */

#include <errno.h>
#include <glob.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

const char *const lam_stage_names[LAM_STAGE_COUNT] = {"io", "kernels", "factor", "solve", "other"};
const char *const lam__job_kind_names[JOB_NKINDS] = {"decompose", "encode",   "compose",
                                                     "deform",    "retarget", "rebuild"};

/* ---- validation context ------------------------------------------------------ */

typedef struct vctx {
  const char *file;
  char *err;
  size_t errlen;
  lam_job *j;
} vctx;

__attribute__((format(printf, 3, 4))) static int verr(vctx *v, const char *where,
                                                      const char *fmt, ...) {
  char msg[768];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(msg, sizeof msg, fmt, ap);
  va_end(ap);
  snprintf(v->err, v->errlen, "%s: %s: %s", v->file, where, msg);
  lam__oneline(v->err); /* values are quoted: one line whatever they hold */
  return -1;
}

static char *xstrdup(const char *s) {
  char *d = s ? strdup(s) : NULL;
  if (s && !d) abort(); /* a few bytes: nothing sensible to do without them */
  return d;
}

static void join(char *out, size_t n, const char *where, const char *key) {
  snprintf(out, n, "%s%s%s", where, *where ? "." : "", key);
}

static const char *type_name(const json_t *x) {
  switch (json_typeof(x)) {
  case JSON_OBJECT: return "an object";
  case JSON_ARRAY: return "a list";
  case JSON_STRING: return "a string";
  case JSON_INTEGER: return "an integer";
  case JSON_REAL: return "a number";
  case JSON_TRUE: case JSON_FALSE: return "a boolean";
  default: return "null";
  }
}

/* o must be an object whose keys are all in `allowed` (NULL-terminated). */
static int v_object(vctx *v, const json_t *o, const char *where, const char *const *allowed) {
  if (!json_is_object(o)) return verr(v, where, "must be an object (got %s)", type_name(o));
  const char *key;
  json_t *val;
  json_object_foreach((json_t *)o, key, val) {
    int ok = 0;
    for (const char *const *a = allowed; *a && !ok; a++)
      ok = !strcmp(key, *a);
    if (!ok) {
      char list[512] = "", path[512];
      for (const char *const *a = allowed; *a; a++) {
        size_t l = strlen(list);
        snprintf(list + l, sizeof list - l, "%s%s", l ? ", " : "", *a);
      }
      join(path, sizeof path, where, key);
      return verr(v, path, "unknown key (expected one of: %s)", list);
    }
  }
  return 0;
}

/* Optional members: absent leaves *out unchanged and returns 0. */
static int v_str(vctx *v, const json_t *o, const char *key, const char *where, int required,
                 const char **out) {
  char path[512];
  join(path, sizeof path, where, key);
  json_t *x = json_object_get(o, key);
  if (!x) return required ? verr(v, path, "missing (a string)") : 0;
  if (!json_is_string(x) || !json_string_length(x))
    return verr(v, path, "must be a non-empty string (got %s)",
                json_is_string(x) ? "\"\"" : type_name(x));
  *out = json_string_value(x);
  return 0;
}

static int v_int(vctx *v, const json_t *o, const char *key, const char *where, int required,
                 long lo, long hi, long *out) {
  char path[512];
  join(path, sizeof path, where, key);
  json_t *x = json_object_get(o, key);
  if (!x) return required ? verr(v, path, "missing (an integer)") : 0;
  if (!json_is_integer(x)) return verr(v, path, "must be an integer (got %s)", type_name(x));
  json_int_t i = json_integer_value(x);
  if (i < lo || i > hi) return verr(v, path, "%lld is out of range [%ld, %ld]", (long long)i, lo, hi);
  *out = (long)i;
  return 0;
}

static int v_num(vctx *v, const json_t *o, const char *key, const char *where, double lo,
                 double hi, double *out) {
  char path[512];
  join(path, sizeof path, where, key);
  json_t *x = json_object_get(o, key);
  if (!x) return 0;
  if (!json_is_number(x)) return verr(v, path, "must be a number (got %s)", type_name(x));
  double d = json_number_value(x);
  if (!(d >= lo && d <= hi)) return verr(v, path, "%g is out of range [%g, %g]", d, lo, hi);
  *out = d;
  return 0;
}

static int v_bool(vctx *v, const json_t *o, const char *key, const char *where, int *out) {
  char path[512];
  join(path, sizeof path, where, key);
  json_t *x = json_object_get(o, key);
  if (!x) return 0;
  if (!json_is_boolean(x)) return verr(v, path, "must be true or false (got %s)", type_name(x));
  *out = json_is_true(x);
  return 0;
}

static int v_enum(vctx *v, const json_t *o, const char *key, const char *where,
                  const char *const *names, int n, int *out) {
  const char *s = NULL;
  if (v_str(v, o, key, where, 0, &s)) return -1;
  if (!s) return 0;
  for (int k = 0; k < n; k++)
    if (!strcmp(s, names[k])) {
      *out = k;
      return 0;
    }
  char path[512], list[256] = "";
  for (int k = 0; k < n; k++) {
    size_t l = strlen(list);
    snprintf(list + l, sizeof list - l, "%s%s", k ? ", " : "", names[k]);
  }
  join(path, sizeof path, where, key);
  return verr(v, path, "'%s' is not one of: %s", s, list);
}

/* ---- paths ------------------------------------------------------------------ */

/* Lexical clean-up of an absolute path in place: "//", "/./" and "x/../"
 * go, so that two spellings of one file compare equal (outputs may not
 * exist yet, so realpath cannot do it). */
static void normalize(char *p) {
  char *out = p;
  for (const char *s = p; *s;) {
    while (*s == '/') s++;
    const char *e = strchr(s, '/');
    size_t n = e ? (size_t)(e - s) : strlen(s);
    if (n == 0) break;
    if (n == 1 && s[0] == '.') {
    } else if (n == 2 && s[0] == '.' && s[1] == '.') {
      while (out > p && *--out != '/') {}
    } else {
      *out++ = '/';
      memmove(out, s, n);
      out += n;
    }
    s += n;
  }
  if (out == p) *out++ = '/';
  *out = 0;
}

/* Absolute path of p relative to dir (builtin specs unchanged). */
static char *resolve(const char *dir, const char *p) {
  if (lam__is_builtin(p)) return xstrdup(p);
  size_t n = strlen(dir) + strlen(p) + 2;
  char *r = malloc(n);
  if (!r) abort();
  if (p[0] == '/')
    snprintf(r, n, "%s", p);
  else
    snprintf(r, n, "%s/%s", dir, p);
  normalize(r);
  return r;
}

static int is_file(const char *p) {
  struct stat sb;
  return stat(p, &sb) == 0 && S_ISREG(sb.st_mode);
}

static int is_mesh_ext(const char *p) {
  static const char *const ext[] = {".off", ".obj", ".ply", ".stl", ".hdf"};
  for (int k = 0; k < 5; k++)
    if (lam_cli_ends_with(p, ext[k])) return 1;
  return 0;
}

/* An input (or a base mesh of encode) must exist and be of a known kind. */
static int v_input_file(vctx *v, const char *where, const char *p, int allow_stack) {
  char e[300];
  if (lam__is_builtin(p)) {
    if (lam__builtin_check(p, NULL, e, sizeof e)) return verr(v, where, "%s", e);
    return 0;
  }
  if (!is_file(p)) return verr(v, where, "'%s' does not exist or is not a file", p);
  if (lam_cli_ends_with(p, ".hdf") || !(is_mesh_ext(p) || (allow_stack && lam_cli_ends_with(p, ".h5"))))
    return verr(v, where, "'%s': not a mesh file (.off .obj .ply .stl%s)", p,
                allow_stack ? " or a .h5 stack" : "");
  return 0;
}

/* File name without folder and extension; builtin specs become
 * "bumpy_sphere_4_twist_30" (every character outside [A-Za-z0-9.-] -> '_'). */
static char *stem_of(const char *p) {
  char *s;
  if (lam__is_builtin(p)) {
    s = xstrdup(p + strlen("builtin:"));
  } else {
    const char *b = strrchr(p, '/');
    s = xstrdup(b ? b + 1 : p);
    char *dot = strrchr(s, '.');
    if (dot && dot != s) *dot = 0;
    return s;
  }
  for (char *c = s; *c; c++)
    if (!((*c >= 'a' && *c <= 'z') || (*c >= 'A' && *c <= 'Z') || (*c >= '0' && *c <= '9') ||
          *c == '.' || *c == '-'))
      *c = '_';
  return s;
}

/* ---- compose attributes -------------------------------------------------------- */

static void attrs_free(job_attrs *a) {
  free(a->name);
  free(a->levels);
  free(a->wj);
  free(a->wv);
  free(a->inv);
  free(a->mj);
  free(a->mv);
}

/* Level index text of an object key ("2"). */
/* A level index as an object key: plain decimal digits ("00", "-0", " 0"
 * would name level 0 twice) */
static int key_level(const char *k, long *j) {
  if (!(k[0] >= '0' && k[0] <= '9') || (k[0] == '0' && k[1])) return -1;
  return lam_cli_parse_long(k, 0, 1 << 20, j);
}

/* Checks a level index against the known count (nl < 0: unknown). */
static int v_level(vctx *v, const char *where, long j, int nl) {
  if (nl >= 0 && j >= nl)
    return verr(v, where, "level %ld out of range (the stack has %d level%s)", j, nl,
                nl == 1 ? "" : "s");
  return 0;
}

/* A list of level indices o[key] (absent: *n untouched). */
static int v_level_list(vctx *v, const json_t *o, const char *key, const char *where, int nl,
                        int **out, int *n) {
  json_t *x = json_object_get(o, key);
  if (!x) return 0;
  char path[512];
  join(path, sizeof path, where, key);
  if (!json_is_array(x) || !json_array_size(x))
    return verr(v, path, "must be a non-empty list of level indices");
  *n = (int)json_array_size(x);
  if (!(*out = calloc((size_t)*n, sizeof **out))) abort();
  for (int k = 0; k < *n; k++) {
    json_t *e = json_array_get(x, (size_t)k);
    char p2[540];
    snprintf(p2, sizeof p2, "%s[%d]", path, k);
    if (!json_is_integer(e) || json_integer_value(e) < 0 || json_integer_value(e) > (1 << 20))
      return verr(v, p2, "must be a level index (integer >= 0)");
    (*out)[k] = (int)json_integer_value(e);
    if (v_level(v, p2, (*out)[k], nl)) return -1;
    for (int q = 0; q < k; q++)
      if ((*out)[q] == (*out)[k]) return verr(v, p2, "level %d is listed twice", (*out)[k]);
  }
  return 0;
}

/* An object {"LEVEL": value} o[key]: weights in [0, 100] or masks 0|1. */
static int v_level_map(vctx *v, const json_t *o, const char *key, const char *where, int nl,
                       int is_mask, int **jj, double **vv, int *n) {
  json_t *x = json_object_get(o, key);
  if (!x) return 0;
  char path[512];
  join(path, sizeof path, where, key);
  if (!json_is_object(x))
    return verr(v, path, "must be an object {\"LEVEL\": %s, ...}", is_mask ? "0|1" : "WEIGHT");
  size_t cap = json_object_size(x) + 1;
  if (!(*jj = calloc(cap, sizeof **jj)) || !(*vv = calloc(cap, sizeof **vv))) abort();
  const char *k;
  json_t *e;
  json_object_foreach(x, k, e) {
    char p2[600];
    long lj;
    join(p2, sizeof p2, path, k);
    if (key_level(k, &lj)) return verr(v, p2, "key must be a level index (plain digits, like \"2\")");
    if (v_level(v, p2, lj, nl)) return -1;
    (*jj)[*n] = (int)lj;
    double d = json_number_value(e);
    if (is_mask) {
      if (!json_is_integer(e) || (d != 0 && d != 1))
        return verr(v, p2, "mask must be 0 (hidden) or 1 (shown)");
    } else {
      if (!json_is_number(e)) return verr(v, p2, "must be a number (got %s)", type_name(e));
      /* invert expresses negative influence; a negative a has no meaning in
         K^a = R^a((1-a)I + aS) that a user would want */
      if (!(d >= 0 && d <= 100))
        return verr(v, p2, "weight %g out of range [0, 100] (use \"invert\" for dents)", d);
    }
    (*vv)[(*n)++] = d;
  }
  return 0;
}

/* levels / weights / invert / mask members of o (a step or a variant). */
static int v_attrs(vctx *v, const json_t *o, const char *where, int nl, job_attrs *a) {
  a->nlevels = -1;
  return v_level_list(v, o, "levels", where, nl, &a->levels, &a->nlevels) ||
                 v_level_list(v, o, "invert", where, nl, &a->inv, &a->ninv) ||
                 v_level_map(v, o, "weights", where, nl, 0, &a->wj, &a->wv, &a->nw) ||
                 v_level_map(v, o, "mask", where, nl, 1, &a->mj, &a->mv, &a->nm)
             ? -1
             : 0;
}

/* ---- deformations -------------------------------------------------------------- */

static const char *const factor_names[] = {"area", "none", "linear"};

/* A deformspec from a JSON object of command-line options: {"twist": "0,90",
 * "axis": "z", "handle": "sphere:0,0,1,0.3", "translate": [0,0,0.2], ...}
 * (numbers and lists of numbers are given as text to lam_deformspec_set).
 * "factor" is ours: how heights follow (area|none|linear). */
static int v_deform(vctx *v, const json_t *o, const char *where, lam_deformspec **out,
                    lam_deform_mode *factor) {
  if (!json_is_object(o)) return verr(v, where, "must be an object (got %s)", type_name(o));
  int f = (int)*factor; /* kept when not given here */
  if (v_enum(v, o, "factor", where, factor_names, 3, &f)) return -1;
  *factor = (lam_deform_mode)f;
  if (lam_deformspec_new(out)) return verr(v, where, "out of memory");
  const char *k;
  json_t *e;
  json_object_foreach((json_t *)o, k, e) {
    if (!strcmp(k, "factor")) continue;
    char path[512], val[1024] = "", e2[512];
    join(path, sizeof path, where, k);
    if (json_is_string(e)) {
      snprintf(val, sizeof val, "%s", json_string_value(e));
    } else if (json_is_number(e)) {
      snprintf(val, sizeof val, "%.17g", json_number_value(e));
    } else if (json_is_array(e)) {
      for (size_t q = 0; q < json_array_size(e); q++) {
        json_t *n = json_array_get(e, q);
        if (!json_is_number(n)) return verr(v, path, "must be a list of numbers");
        size_t l = strlen(val);
        snprintf(val + l, sizeof val - l, "%s%.17g", q ? "," : "", json_number_value(n));
      }
    } else {
      return verr(v, path, "must be a string, a number or a list of numbers (got %s)",
                  type_name(e));
    }
    lam_region r;
    const char *ids = NULL;
    if ((!strcmp(k, "handle") || !strcmp(k, "fixed")) && !lam_cli_parse_region(val, &r, &ids) &&
        ids) {
      /* an id list, relative to the job's folder like every file it names */
      char *p = resolve(v->j->dir, ids);
      if (!p) return verr(v, path, "out of memory");
      int rc = is_file(p) ? 0 : verr(v, path, "id list '%s' does not exist", p);
      int pre = (int)(ids - val);
      char full[sizeof val];
      if (!rc && snprintf(full, sizeof full, "%.*s%s", pre, val, p) >= (int)sizeof full)
        rc = verr(v, path, "the id list's path is too long");
      free(p);
      if (rc) return rc;
      memcpy(val, full, sizeof val);
    }
    if (lam_deformspec_set(*out, k, val, e2, sizeof e2)) return verr(v, path, "%s", e2);
  }
  char e3[512];
  if (lam_deformspec_check(*out, e3, sizeof e3)) return verr(v, where, "%s", e3);
  return 0;
}

/* A recipe from a list of steps (strings or objects) or a recipe file name. */
static int v_recipe(vctx *v, const json_t *x, const char *where, lam_recipe **out) {
  if (lam_recipe_new(out)) return verr(v, where, "out of memory");
  char e[768];
  if (json_is_string(x)) {
    char *p = resolve(v->j->dir, json_string_value(x));
    int r = lam_recipe_load(*out, p, e, sizeof e);
    free(p);
    if (r) return verr(v, where, "%s", e);
  } else if (json_is_array(x) && json_array_size(x)) {
    for (size_t k = 0; k < json_array_size(x); k++) {
      json_t *s = json_array_get(x, k);
      char p2[540];
      snprintf(p2, sizeof p2, "%s[%zu]", where, k);
      if (!json_is_string(s) && !json_is_object(s))
        return verr(v, p2, "must be a step text or object (got %s)", type_name(s));
      /* files a step names are relative to the job's folder, in either form */
      if (lam_recipe_add_json(*out, s, p2, v->j->dir, e, sizeof e)) {
        /* lam_recipe_add_json names the key path itself */
        snprintf(v->err, v->errlen, "%s: %s", v->file, e);
        return -1;
      }
    }
  } else {
    return verr(v, where, "must be a non-empty list of steps or a recipe file name");
  }
  return 0;
}

/* ---- steps --------------------------------------------------------------------- */

static void step_free(job_step *s) {
  free(s->name);
  free(s->pattern);
  free(s->base);
  lam_recipe_free(s->recipe);
  lam_deformspec_free(s->def);
  for (int k = 0; k < s->nvars; k++)
    attrs_free(&s->vars[k]);
  free(s->vars);
}

/* Whether a pattern is a single file name with known placeholders; `ext`
 * is what it must end with (NULL: any mesh format or .hdf). */
static int v_pattern(vctx *v, const char *where, const char *pat, const char *ext) {
  if (strchr(pat, '/')) return verr(v, where, "'%s': a file name, not a path (no '/')", pat);
  for (const char *p = pat; (p = strchr(p, '{'));) {
    const char *c = strchr(p, '}');
    static const char *const ok[] = {"{stem}", "{index}", "{step}", "{variant}"};
    int good = 0;
    for (int k = 0; k < 4 && c; k++)
      good |= (size_t)(c - p + 1) == strlen(ok[k]) && !strncmp(p, ok[k], strlen(ok[k]));
    if (!good)
      return verr(v, where, "'%s': unknown placeholder at '%.12s' (use {stem} {index} {step} {variant})",
                  pat, p);
    p = c + 1;
  }
  if (ext ? !lam_cli_ends_with(pat, ext) : !is_mesh_ext(pat))
    return verr(v, where, "'%s' must end in %s", pat, ext ? ext : ".off .obj .ply .stl or .hdf");
  if (lam_cli_vtkhdf_case(pat))
    return verr(v, where, "'%s': " LAM_CLI_VTKHDF_CASE, pat);
  return 0;
}

/* Step and variant names become parts of file names. */
static int v_name(vctx *v, const char *where, const char *name) {
  for (const char *c = name; *c; c++)
    if (!((*c >= 'a' && *c <= 'z') || (*c >= 'A' && *c <= 'Z') || (*c >= '0' && *c <= '9') ||
          *c == '_' || *c == '-' || (*c == '.' && c != name)))
      return verr(v, where, "'%s': use letters, digits, '_', '-' and '.' (not first)", name);
  if (strlen(name) > 64) return verr(v, where, "'%s' is longer than 64 characters", name);
  return 0;
}

/* Levels of the stack each step of a task sees (-1 unknown). */
static int source_levels(const lam_job *j) { return j->src.present ? j->src.nlevels : -1; }

static int v_step(vctx *v, const json_t *o, int idx, const char *mesh_pat, const char *stack_pat,
                  int *cur_levels, job_step *s) {
  char where[64];
  snprintf(where, sizeof where, "steps[%d]", idx);
  static const char *const keys[] = {"kind",   "name",    "output", "recipe", "base",   "levels",
                                     "weights", "invert", "mask",   "deform", "factor", "domain",
                                     "variants", "f32",   NULL};
  if (!json_is_object(o)) return verr(v, where, "must be an object (got %s)", type_name(o));
  int kind = -1;
  if (v_enum(v, o, "kind", where, lam__job_kind_names, JOB_NKINDS, &kind)) return -1;
  if (kind < 0) return verr(v, where, "missing \"kind\" (decompose, encode, compose, deform, retarget, rebuild)");
  if (v_object(v, o, where, keys)) return -1;
  s->kind = (job_step_kind)kind;
  /* which keys each kind takes */
  static const char *const takes[JOB_NKINDS] = {
      [JOB_DECOMPOSE] = " recipe f32 ",
      [JOB_ENCODE] = " base f32 ",
      [JOB_COMPOSE] = " levels weights invert mask ",
      [JOB_DEFORM] = " levels weights invert mask deform factor ",
      [JOB_RETARGET] = " levels weights invert mask factor domain variants ",
      [JOB_REBUILD] = " "};
  const char *k;
  json_t *e;
  json_object_foreach((json_t *)o, k, e) {
    char pad[64];
    snprintf(pad, sizeof pad, " %s ", k);
    if (strcmp(k, "kind") && strcmp(k, "name") && strcmp(k, "output") && !strstr(takes[kind], pad)) {
      char path[512];
      join(path, sizeof path, where, k);
      return verr(v, path, "not a key of a %s step", lam__job_kind_names[kind]);
    }
  }
  const char *name = lam__job_kind_names[kind], *pat = NULL;
  char path[512];
  join(path, sizeof path, where, "name");
  if (v_str(v, o, "name", where, 0, &name) || v_name(v, path, name)) return -1;
  s->name = xstrdup(name);
  int makes_stack = kind == JOB_DECOMPOSE || kind == JOB_ENCODE;
  if (v_str(v, o, "output", where, 0, &pat)) return -1;
  join(path, sizeof path, where, "output");
  s->pattern = xstrdup(pat ? pat : makes_stack ? stack_pat : mesh_pat);
  if (v_pattern(v, pat ? path : makes_stack ? "output.stack_pattern" : "output.pattern",
                s->pattern, makes_stack ? ".h5" : NULL))
    return -1;
  if (v_bool(v, o, "f32", where, &s->f32)) return -1;
  int f = 0;
  if (v_enum(v, o, "factor", where, factor_names, 3, &f)) return -1;
  s->factor = (lam_deform_mode)f;
  s->levels_out = -1;
  int nl = *cur_levels;
  switch (s->kind) {
  case JOB_DECOMPOSE: {
    json_t *r = json_object_get(o, "recipe");
    join(path, sizeof path, where, "recipe");
    if (!r) return verr(v, path, "missing (a list of smoothing steps or a recipe file)");
    if (v_recipe(v, r, path, &s->recipe)) return -1;
    s->levels_out = lam_recipe_nsteps(s->recipe);
    break;
  }
  case JOB_ENCODE: {
    const char *b = NULL;
    if (v_str(v, o, "base", where, 1, &b)) return -1;
    s->base = resolve(v->j->dir, b);
    join(path, sizeof path, where, "base");
    if (!strchr(b, '{') && v_input_file(v, path, s->base, 0)) return -1;
    s->levels_out = 1;
    break;
  }
  case JOB_RETARGET: {
    if (!v->j->src.present)
      return verr(v, where, "retarget needs a \"source\" section (the stack whose levels it applies)");
    nl = source_levels(v->j);
    if (nl == 0)
      return verr(v, where, "the source stack has no levels left after its edits: retarget would "
                  "copy the targets");
    int d = 0;
    static const char *const doms[] = {"source", "target"};
    if (v_enum(v, o, "domain", where, doms, 2, &d)) return -1;
    s->domain = (lam_retarget_domain)d;
    json_t *vars = json_object_get(o, "variants");
    if (vars) {
      join(path, sizeof path, where, "variants");
      if (json_object_get(o, "levels") || json_object_get(o, "weights") ||
          json_object_get(o, "invert") || json_object_get(o, "mask"))
        return verr(v, path, "give levels/weights/invert/mask inside each variant, not beside");
      if (!json_is_array(vars) || !json_array_size(vars))
        return verr(v, path, "must be a non-empty list of variant objects");
      s->nvars = (int)json_array_size(vars);
      s->vars = calloc((size_t)s->nvars, sizeof *s->vars);
      if (!s->vars) abort();
      static const char *const vkeys[] = {"name", "levels", "weights", "invert", "mask", NULL};
      for (int q = 0; q < s->nvars; q++) {
        char vw[600];
        snprintf(vw, sizeof vw, "%s[%d]", path, q);
        json_t *vo = json_array_get(vars, (size_t)q);
        const char *vn = NULL;
        char vnw[640];
        snprintf(vnw, sizeof vnw, "%s.name", vw);
        if (v_object(v, vo, vw, vkeys) || v_str(v, vo, "name", vw, 1, &vn) ||
            v_name(v, vnw, vn) || v_attrs(v, vo, vw, nl, &s->vars[q]))
          return -1;
        s->vars[q].name = xstrdup(vn);
        for (int r = 0; r < q; r++)
          if (!strcmp(s->vars[r].name, vn)) return verr(v, vw, "variant name '%s' used twice", vn);
      }
      if (s->nvars > 1 && !strstr(s->pattern, "{variant}"))
        return verr(v, pat ? path : "output.pattern",
                    "'%s' has no {variant} but step '%s' has %d variants", s->pattern, s->name,
                    s->nvars);
      return 0;
    }
    break;
  }
  case JOB_DEFORM: {
    json_t *d = json_object_get(o, "deform");
    join(path, sizeof path, where, "deform");
    if (!d) return verr(v, path, "missing (the deformation of the base)");
    if (v_deform(v, d, path, &s->def, &s->factor)) return -1;
    if (json_object_get(d, "factor") && json_object_get(o, "factor"))
      return verr(v, where, "\"factor\" given twice (step and deform)");
    break;
  }
  default:
    break;
  }
  if (s->kind == JOB_COMPOSE || s->kind == JOB_DEFORM || s->kind == JOB_RETARGET) {
    s->nvars = 1;
    s->vars = calloc(1, sizeof *s->vars);
    if (!s->vars) abort();
    s->vars[0].name = xstrdup(s->name);
    if (v_attrs(v, o, where, nl, &s->vars[0])) return -1;
  }
  if (makes_stack) *cur_levels = s->levels_out;
  return 0;
}

/* ---- source section -------------------------------------------------------------- */

const char *const lam__job_edit_names[EDIT_NOPS] = {"weight", "invert", "enable", "disable", "remove",
                                                  "collapse", "insert", "extract", "rename"};

static int v_edit(vctx *v, const json_t *o, const char *where, int *nl, job_edit *e) {
  static const char *const keys[] = {"op", "level", "value", "name", "region", "falloff", "at", NULL};
  if (v_object(v, o, where, keys)) return -1;
  int op = -1;
  if (v_enum(v, o, "op", where, lam__job_edit_names, EDIT_NOPS, &op)) return -1;
  if (op < 0) return verr(v, where, "missing \"op\" (weight, invert, enable, disable, remove, collapse, insert, extract, rename)");
  e->op = (job_edit_op)op;
  long lv = 0, at = -1;
  if (v_int(v, o, "level", where, 1, 0, 1 << 20, &lv)) return -1;
  e->level = (int)lv;
  char path[512];
  join(path, sizeof path, where, "level");
  /* insert may append (level == count); collapse needs level+1 too; *nl < 0:
   * the count is not known before the run */
  int limit = op == EDIT_INSERT ? *nl + 1 : op == EDIT_COLLAPSE ? *nl - 1 : *nl;
  if (*nl >= 0 && lv >= limit) {
    if (op == EDIT_COLLAPSE)
      return verr(v, path, "collapse %ld needs levels %ld and %ld (the stack has %d level%s here)",
                  lv, lv, lv + 1, *nl, *nl == 1 ? "" : "s");
    return v_level(v, path, lv, op == EDIT_INSERT ? *nl + 1 : *nl);
  }
  const char *name = NULL, *reg = NULL;
  if (v_str(v, o, "name", where, 0, &name)) return -1;
  char why[64];
  if (name && lam__level_name_check(name, why, sizeof why)) {
    join(path, sizeof path, where, "name");
    return verr(v, path, "the level name %s", why);
  }
  e->name = xstrdup(name);
  int needs_value = op == EDIT_WEIGHT, is_extract = op == EDIT_EXTRACT;
  if (needs_value && !json_object_get(o, "value")) {
    join(path, sizeof path, where, "value");
    return verr(v, path, "missing (the weight)");
  }
  if (!needs_value && json_object_get(o, "value")) {
    join(path, sizeof path, where, "value");
    return verr(v, path, "only a weight edit takes a value");
  }
  if (v_num(v, o, "value", where, 0, 100, &e->value)) return -1;
  if (!is_extract && (json_object_get(o, "region") || json_object_get(o, "falloff") ||
                      json_object_get(o, "at")))
    return verr(v, where, "region, falloff and at belong to an extract edit");
  if (name && op != EDIT_INSERT && op != EDIT_EXTRACT && op != EDIT_RENAME) {
    join(path, sizeof path, where, "name");
    return verr(v, path, "only insert, extract and rename take a name");
  }
  if (op == EDIT_RENAME && !name) return verr(v, where, "rename needs a \"name\"");
  if (name && strlen(name) > 127) {
    join(path, sizeof path, where, "name");
    return verr(v, path, "at most 127 bytes");
  }
  if (is_extract) {
    if (v_str(v, o, "region", where, 1, &reg)) return -1;
    join(path, sizeof path, where, "region");
    const char *ids = NULL;
    if (lam_cli_parse_region(reg, &e->region, &ids))
      return verr(v, path,
                  "bad region '%s' (sphere:x,y,z,r | box:x0,y0,z0,x1,y1,z1 with x0<=x1... | "
                  "faces:FILE | vertices:FILE)",
                  reg);
    if (ids) {
      e->ids_path = resolve(v->j->dir, ids);
      if (!is_file(e->ids_path)) return verr(v, path, "id list '%s' does not exist", e->ids_path);
    }
    if (v_num(v, o, "falloff", where, 0, 1e300, &e->region.falloff)) return -1;
    if (v_int(v, o, "at", where, 0, 0, 1 << 20, &at)) return -1;
    join(path, sizeof path, where, "at");
    if (*nl >= 0 && at > *nl) return verr(v, path, "position %ld beyond the %d levels", at, *nl);
  }
  e->at = (int)at;
  if (*nl >= 0)
    *nl += op == EDIT_INSERT || op == EDIT_EXTRACT ? 1 : op == EDIT_REMOVE || op == EDIT_COLLAPSE ? -1 : 0;
  return 0;
}

static int v_source(vctx *v, const json_t *o, const char *mesh_pat) {
  static const char *const keys[] = {"mesh",   "decompose",       "stack", "edits",
                                     "deform", "output",          "deformed_output", NULL};
  job_source *s = &v->j->src;
  if (v_object(v, o, "source", keys)) return -1;
  s->present = 1;
  s->nlevels = -1;
  s->nf = -1;
  const char *mesh = NULL, *stack = NULL, *out = "source.h5", *dout = NULL;
  if (v_str(v, o, "mesh", "source", 0, &mesh) || v_str(v, o, "stack", "source", 0, &stack) ||
      v_str(v, o, "output", "source", 0, &out) ||
      v_str(v, o, "deformed_output", "source", 0, &dout))
    return -1;
  if (!mesh == !stack) return verr(v, "source", "give exactly one of \"mesh\" (with \"decompose\") or \"stack\"");
  json_t *dec = json_object_get(o, "decompose");
  if (mesh) {
    if (!dec) return verr(v, "source.decompose", "missing (the recipe that decomposes source.mesh)");
    s->mesh = resolve(v->j->dir, mesh);
    if (v_input_file(v, "source.mesh", s->mesh, 0)) return -1;
    if (v_recipe(v, dec, "source.decompose", &s->recipe)) return -1;
    s->nlevels = lam_recipe_nsteps(s->recipe);
  } else {
    if (dec) return verr(v, "source.decompose", "only with source.mesh (a given stack is already decomposed)");
    s->stack = resolve(v->j->dir, stack);
    if (!is_file(s->stack)) return verr(v, "source.stack", "'%s' does not exist or is not a file", s->stack);
    if (!lam_cli_ends_with(s->stack, ".h5")) return verr(v, "source.stack", "'%s' is not a .h5 stack", s->stack);
    /* its size and levels for the memory plan, and a foreign or damaged
     * file refused before any work starts */
    lam_ctx_opts co;
    lam_ctx_opts_default(&co);
    co.device = LAM_DEVICE_C;
    lam_ctx *ctx = NULL;
    if (lam_ctx_new(&ctx, &co) != LAM_OK) return verr(v, "source.stack", "out of memory");
    int32_t nl = 0;
    int st = lam_stack_peek(ctx, s->stack, &nl, &s->nf);
    if (st < 0) {
      int r = verr(v, "source.stack", "%s", lam_errmsg(ctx));
      lam_ctx_free(ctx);
      return r;
    }
    lam_ctx_free(ctx);
    s->nlevels = nl;
  }
  json_t *ed = json_object_get(o, "edits");
  if (ed) {
    if (!json_is_array(ed)) return verr(v, "source.edits", "must be a list of edit objects");
    s->nedits = (int)json_array_size(ed);
    s->edits = calloc((size_t)s->nedits + 1, sizeof *s->edits);
    if (!s->edits) abort();
    for (int k = 0; k < s->nedits; k++) {
      char w[64];
      snprintf(w, sizeof w, "source.edits[%d]", k);
      if (v_edit(v, json_array_get(ed, (size_t)k), w, &s->nlevels, &s->edits[k])) return -1;
    }
  }
  json_t *df = json_object_get(o, "deform");
  if (df && v_deform(v, df, "source.deform", &s->def, &s->factor)) return -1;
  if (dout && !df) return verr(v, "source.deformed_output", "only with source.deform");
  /* a prepare phase when there is anything to compute */
  if (s->mesh || s->nedits || s->def) {
    if (v_pattern(v, "source.output", out, ".h5")) return -1;
    if (strchr(out, '{')) return verr(v, "source.output", "'%s': no placeholders here (made once per run)", out);
    s->out_stack = resolve(v->j->outdir, out);
    if (s->def) {
      char def_out[300];
      snprintf(def_out, sizeof def_out, "source.deformed%s", strrchr(mesh_pat, '.'));
      if (!dout) dout = def_out;
      if (v_pattern(v, "source.deformed_output", dout, NULL)) return -1;
      if (strchr(dout, '{')) return verr(v, "source.deformed_output", "no placeholders here");
      s->out_deformed = resolve(v->j->outdir, dout);
    }
  } else if (json_object_get(o, "output")) {
    return verr(v, "source.output", "nothing to write: the given stack is used as it is");
  }
  return 0;
}

/* ---- inputs ---------------------------------------------------------------------- */

static void add_input(lam_job *j, const char *p, int64_t *cap) {
  if (j->ntasks == *cap) {
    *cap = *cap ? 2 * *cap : 16;
    j->tasks = realloc(j->tasks, (size_t)*cap * sizeof *j->tasks);
    if (!j->tasks) abort();
  }
  job_task *t = &j->tasks[j->ntasks++];
  memset(t, 0, sizeof *t);
  t->input = xstrdup(p);
  t->nf = -1;
}

static int cmp_str(const void *a, const void *b) {
  return strcmp(*(const char *const *)a, *(const char *const *)b);
}

static int v_inputs(vctx *v, const json_t *x) {
  lam_job *j = v->j;
  int64_t cap = 0;
  char w[600];
  if (!x) return verr(v, "inputs", "missing (a list of files, {\"glob\": ...} or {\"manifest\": ...})");
  if (json_is_array(x)) {
    if (!json_array_size(x)) return verr(v, "inputs", "empty list");
    for (size_t k = 0; k < json_array_size(x); k++) {
      json_t *e = json_array_get(x, k);
      snprintf(w, sizeof w, "inputs[%zu]", k);
      if (!json_is_string(e) || !json_string_length(e))
        return verr(v, w, "must be a file name (got %s)", type_name(e));
      char *p = resolve(j->dir, json_string_value(e));
      add_input(j, p, &cap);
      free(p);
      if (v_input_file(v, w, j->tasks[j->ntasks - 1].input, 1)) return -1;
    }
    return 0;
  }
  static const char *const keys[] = {"glob", "manifest", NULL};
  if (v_object(v, x, "inputs", keys)) return -1;
  const char *g = NULL, *m = NULL;
  if (v_str(v, x, "glob", "inputs", 0, &g) || v_str(v, x, "manifest", "inputs", 0, &m)) return -1;
  if (!g == !m) return verr(v, "inputs", "give exactly one of \"glob\" or \"manifest\"");
  if (g) {
    char *pat = resolve(j->dir, g);
    glob_t gl;
    int r = glob(pat, GLOB_ERR, NULL, &gl);
    if (r == GLOB_NOMATCH || (r == 0 && gl.gl_pathc == 0)) {
      int e = verr(v, "inputs.glob", "'%s' matches no file", pat);
      free(pat);
      if (r == 0) globfree(&gl);
      return e;
    }
    if (r) {
      free(pat);
      globfree(&gl);
      return verr(v, "inputs.glob", "cannot read '%s' (%s)", g, r == GLOB_NOSPACE ? "out of memory" : "read error");
    }
    free(pat);
    /* glob sorts by the locale's collation; byte order is the same everywhere */
    qsort(gl.gl_pathv, gl.gl_pathc, sizeof *gl.gl_pathv, cmp_str);
    for (size_t k = 0; k < gl.gl_pathc; k++) {
      if (!is_file(gl.gl_pathv[k])) continue; /* folders matched by the pattern */
      add_input(j, gl.gl_pathv[k], &cap);
      snprintf(w, sizeof w, "inputs.glob[%zu]", k);
      if (v_input_file(v, w, gl.gl_pathv[k], 1)) {
        globfree(&gl);
        return -1;
      }
    }
    globfree(&gl);
    if (!j->ntasks) return verr(v, "inputs.glob", "'%s' matches no regular file", g);
    return 0;
  }
  char *mp = resolve(j->dir, m);
  if (!is_file(mp)) {
    int e = verr(v, "inputs.manifest", "'%s' is not a file (a list of mesh paths, one a line)",
                 mp);
    free(mp);
    return e;
  }
  FILE *fp = fopen(mp, "r");
  if (!fp) {
    int e = verr(v, "inputs.manifest", "cannot open '%s': %s", mp, strerror(errno));
    free(mp);
    return e;
  }
  /* manifest lines are relative to the manifest's own folder */
  char *mdir = xstrdup(mp), *sl = strrchr(mdir, '/');
  if (sl) *sl = 0;
  char line[4096];
  int ln = 0, rc = 0;
  while (!rc && fgets(line, sizeof line, fp)) {
    ln++;
    size_t l = strlen(line);
    int more = l == sizeof line - 1 && line[l - 1] != '\n' ? getc(fp) : EOF;
    if (more != EOF && more != '\n') { /* a full buffer, and the line goes on */
      rc = verr(v, "inputs.manifest", "%s:%d: line too long", mp, ln);
      break;
    }
    while (l && (line[l - 1] == '\n' || line[l - 1] == '\r' || line[l - 1] == ' ' || line[l - 1] == '\t'))
      line[--l] = 0;
    char *s = line;
    while (*s == ' ' || *s == '\t') s++;
    if (!*s || *s == '#') continue;
    char *p = resolve(mdir, s);
    add_input(j, p, &cap);
    free(p);
    char e[900];
    vctx v2 = {v->file, e, sizeof e, j};
    if (v_input_file(&v2, "x", j->tasks[j->ntasks - 1].input, 1))
      rc = verr(v, "inputs.manifest", "%s:%d: %s", mp, ln, e + strlen(v->file) + 5);
  }
  fclose(fp);
  if (!rc && !j->ntasks) rc = verr(v, "inputs.manifest", "'%s' lists no file", mp);
  free(mp);
  free(mdir);
  return rc;
}

/* ---- output names ---------------------------------------------------------------- */

char *lam__job_expand(const lam_job *j, const char *pat, int64_t idx, const char *step,
                      const char *variant) {
  const job_task *t = &j->tasks[idx];
  char buf[4096], num[32];
  int width = 1;
  for (int64_t n = j->ntasks - 1; n >= 10; n /= 10) width++;
  snprintf(num, sizeof num, "%0*lld", width, (long long)idx);
  size_t o = 0;
  for (const char *p = pat; *p && o < sizeof buf - 1;) {
    const char *rep = NULL;
    size_t skip = 1;
    if (!strncmp(p, "{stem}", 6)) rep = t->stem, skip = 6;
    else if (!strncmp(p, "{index}", 7)) rep = num, skip = 7;
    else if (!strncmp(p, "{step}", 6)) rep = step, skip = 6;
    else if (!strncmp(p, "{variant}", 9)) rep = variant, skip = 9;
    if (rep) {
      o += (size_t)snprintf(buf + o, sizeof buf - o, "%s", rep);
      if (o >= sizeof buf) o = sizeof buf - 1;
    } else {
      buf[o++] = *p;
    }
    p += skip;
  }
  buf[o] = 0;
  return xstrdup(buf);
}

static void add_out(job_task *t, char *p) {
  t->outs = realloc(t->outs, (size_t)(t->nouts + 1) * sizeof *t->outs);
  if (!t->outs) abort();
  t->outs[t->nouts++] = p;
}

static void read_file(void (*fn)(void *, const char *), void *arg, const char *p) {
  if (p && !lam__is_builtin(p)) fn(arg, p);
}

void lam_job_task_reads(const lam_job *j, int64_t t, void (*fn)(void *, const char *), void *arg) {
  const job_source *s = &j->src;
  if (t < 0) {
    read_file(fn, arg, s->mesh);
    read_file(fn, arg, s->stack);
    lam_recipe_files(s->recipe, fn, arg);
    for (int k = 0; k < s->nedits; k++) read_file(fn, arg, s->edits[k].ids_path);
    lam_deformspec_files(s->def, fn, arg);
    return;
  }
  read_file(fn, arg, j->tasks[t].input);
  if (j->nprep)
    for (int k = 0; k < j->nprep; k++) read_file(fn, arg, j->prep_outs[k]);
  else
    read_file(fn, arg, s->stack);
  for (int k = 0; k < j->nsteps; k++) {
    const job_step *st = &j->steps[k];
    if (st->kind == JOB_ENCODE) {
      char *b = lam__job_expand(j, st->base, t, st->name, st->name);
      read_file(fn, arg, b);
      free(b);
    }
    lam_recipe_files(st->recipe, fn, arg);
    lam_deformspec_files(st->def, fn, arg);
  }
}

/* A path in canonical form for comparisons: its deepest existing folder
 * resolved (symbolic links, "..", "."), the rest as written; the output
 * folder need not exist yet. A few folders are remembered: a job's paths
 * share few folders (c, per validation: folders appear as outputs are
 * written). */
typedef struct canon_cache {
  char dir[8][PATH_MAX], res[8][PATH_MAX];
  int n, next;
} canon_cache;

static char *canonical(canon_cache *c, const char *path) {
  const char *last = strrchr(path, '/');
  if (!last || strlen(path) >= PATH_MAX) return xstrdup(path); /* job paths are absolute */
  char dir[PATH_MAX];
  snprintf(dir, sizeof dir, "%.*s", (int)(last - path), path);
  int hit = -1;
  for (int k = 0; k < c->n && hit < 0; k++)
    if (!strcmp(c->dir[k], dir)) hit = k;
  if (hit < 0) {
    hit = c->next;
    c->next = (c->next + 1) % 8;
    if (c->n < 8) c->n++;
    snprintf(c->dir[hit], PATH_MAX, "%s", dir);
    lam_cli_resolve_dir(dir, c->res[hit], PATH_MAX);
  }
  size_t n = strlen(c->res[hit]) + strlen(last) + 1;
  char *out = malloc(n);
  if (!out) abort();
  snprintf(out, n, "%s%s", c->res[hit], last);
  return out;
}

typedef struct { char *key; const char *path; int64_t task; } outref;

static int cmp_out(const void *a, const void *b) {
  return strcmp(((const outref *)a)->key, ((const outref *)b)->key);
}

/* the files a task reads, collected for plan_outputs */
typedef struct reads { canon_cache *cc; outref *r; size_t n, cap; int64_t task; } reads;

static void add_read(void *arg, const char *path) {
  reads *rd = arg;
  if (rd->n == rd->cap) {
    rd->cap = rd->cap ? 2 * rd->cap : 64;
    if (!(rd->r = realloc(rd->r, rd->cap * sizeof *rd->r))) abort();
  }
  rd->r[rd->n++] = (outref){canonical(rd->cc, path), xstrdup(path), rd->task}; /* path may be
                                                                         a temporary */
}

static int plan_outputs(vctx *v) {
  lam_job *j = v->j;
  size_t total = (size_t)j->nprep;
  for (int64_t t = 0; t < j->ntasks; t++) {
    job_task *tk = &j->tasks[t];
    for (int s = 0; s < j->nsteps; s++) {
      job_step *st = &j->steps[s];
      int n = st->kind == JOB_RETARGET ? st->nvars : 1;
      for (int q = 0; q < n; q++) {
        char *name = lam__job_expand(j, st->pattern, t, st->name, st->vars ? st->vars[q].name : st->name);
        size_t need = strlen(j->outdir) + strlen(name) + 2;
        char *full = malloc(need);
        if (!full) abort();
        snprintf(full, need, "%s/%s", j->outdir, name);
        free(name);
        add_out(tk, full);
        total++;
      }
    }
  }
  /* every file written by the run is written by one task only, and never
     over a file the run reads; paths compared in canonical form, so a
     folder reached through a symbolic link is the folder */
  canon_cache *cc = calloc(1, sizeof *cc);
  size_t ninp = (size_t)j->ntasks;
  outref *all = malloc((total + ninp + 1) * sizeof *all);
  if (!all || !cc) abort();
  size_t n = 0;
  for (int k = 0; k < j->nprep; k++)
    all[n++] = (outref){canonical(cc, j->prep_outs[k]), j->prep_outs[k], -1};
  for (int64_t t = 0; t < j->ntasks; t++)
    for (int k = 0; k < j->tasks[t].nouts; k++)
      all[n++] = (outref){canonical(cc, j->tasks[t].outs[k]), j->tasks[t].outs[k], t};
  size_t nwritten = n;
  for (int64_t t = 0; t < j->ntasks; t++)
    all[n++] = (outref){canonical(cc, j->tasks[t].input), j->tasks[t].input, -2 - t};
  qsort(all, n, sizeof *all, cmp_out);
  int rc = 0;
  for (size_t k = 0; k < n && !rc; k++) {
    const char *b = strrchr(all[k].path, '/');
    const char *name = b ? b + 1 : all[k].path;
    if (all[k].task >= -1 && lam__atomic_temp_pid(name))
      rc = verr(v, "output.pattern", "'%s' is named like lamina's temporary files (removed after "
                "every run)", all[k].path);
    else if (all[k].task >= -1 && strlen(name) > LAM__ATOMIC_NAME_MAX)
      rc = verr(v, "output.pattern", "'%.60s...': the file name is %zu bytes, outputs may have at "
                "most %d", all[k].path, strlen(name), LAM__ATOMIC_NAME_MAX);
  }
  for (size_t k = 1; k < n && !rc; k++) {
    if (strcmp(all[k - 1].key, all[k].key)) continue;
    int64_t a = all[k - 1].task, b = all[k].task;
    if (a < b) { int64_t tmp = a; a = b; b = tmp; }
    if (b <= -2 && a <= -2) {
      rc = verr(v, "inputs", "'%s' is listed twice (tasks %lld and %lld)", all[k].path,
                (long long)(-2 - a), (long long)(-2 - b));
    } else if (b <= -2) {
      rc = verr(v, "output.pattern", "would overwrite the input '%s'", all[k].path);
    } else if (a == b) {
      rc = verr(v, "output.pattern", "task %lld writes '%s' twice (give steps distinct names or use {step})",
                (long long)a, all[k].path);
    } else if (b < 0) {
      rc = verr(v, "output.pattern", "task %lld would overwrite the source output '%s'",
                (long long)a, all[k].path);
    } else {
      rc = verr(v, "output.pattern",
                "tasks %lld and %lld both write '%s' (use {stem} or {index})", (long long)b,
                (long long)a, all[k].path);
    }
  }
  /* the other files read (the source, bases, id lists): against what is
     written, by binary search among the written ones only */
  if (!rc) {
    outref *w = malloc((nwritten + 1) * sizeof *w);
    if (!w) abort();
    size_t nw = 0;
    for (size_t k = 0; k < n; k++)
      if (all[k].task >= -1) w[nw++] = all[k];
    reads rd = {cc, NULL, 0, 0, -1};
    for (int64_t t = -1; t < j->ntasks && !rc; t++) {
      rd.task = t;
      lam_job_task_reads(j, t, add_read, &rd);
      for (size_t k = 0; k < rd.n && !rc; k++) {
        outref *hit = bsearch(&rd.r[k], w, nw, sizeof *w, cmp_out);
        /* a task reading what the prepare phase wrote for it is the plan */
        if (hit && !(hit->task == -1 && t >= 0))
          rc = verr(v, "output.pattern", "%s '%s' would be overwritten by %s",
                    t < 0 ? "the source's input" : "a file a task reads", rd.r[k].path,
                    hit->task < 0 ? "the source's outputs" : "a task's output");
      }
      for (size_t k = 0; k < rd.n; k++) {
        free(rd.r[k].key);
        free((char *)rd.r[k].path);
      }
      rd.n = 0;
    }
    free(rd.r);
    free(w);
  }
  for (size_t k = 0; k < n; k++) free(all[k].key);
  free(all);
  free(cc);
  return rc;
}

/* ---- memory prediction ----------------------------------------------------------- */

/* Faces announced by a mesh file's header (OFF, PLY), else estimated from its
 * size (binary STL exactly, OBJ and text STL by bytes per face). */
static int64_t faces_of(const char *p, int64_t *bytes) {
  struct stat sb;
  *bytes = stat(p, &sb) == 0 ? (int64_t)sb.st_size : 0;
  FILE *fp = fopen(p, "rb");
  if (!fp) return -1;
  char head[4096];
  size_t n = fread(head, 1, sizeof head - 1, fp);
  fclose(fp);
  head[n] = 0;
  long long nv = -1, nf = -1;
  if (lam_cli_ends_with(p, ".off")) {
    char *s = head;
    /* skip "OFF" and comment lines; the first three numbers are V F E */
    while (*s) {
      while (*s == ' ' || *s == '\t' || *s == '\r' || *s == '\n') s++;
      if (*s == '#' || !strncmp(s, "OFF", 3)) {
        if (!strncmp(s, "OFF", 3) && (s[3] == ' ' || s[3] == '\t') &&
            sscanf(s + 3, "%lld %lld", &nv, &nf) == 2)
          return nf;
        s = strchr(s, '\n');
        if (!s) break;
        continue;
      }
      if (sscanf(s, "%lld %lld", &nv, &nf) == 2) return nf;
      break;
    }
  } else if (lam_cli_ends_with(p, ".ply")) {
    const char *e = strstr(head, "element face ");
    if (e && sscanf(e + 13, "%lld", &nf) == 1) return nf;
  } else if (lam_cli_ends_with(p, ".stl") && strncmp(head, "solid", 5) && *bytes >= 84) {
    return (*bytes - 84) / 50;
  } else if (lam_cli_ends_with(p, ".stl")) {
    return *bytes / 250;
  } else if (lam_cli_ends_with(p, ".obj")) {
    return *bytes / 40;
  }
  return -1;
}

/* Peak memory model of one task (jobs/FORMAT.md "Memory"): a fixed part
 * (process, OpenCL/PoCL runtime) plus bytes per face scaled by the number of
 * levels the task holds. Constants fitted to measured peak RSS. */
#define MEM_FIXED_MB 100.0
#define MEM_FACE_BYTES 964.0
#define MEM_LEVEL_FACE_BYTES 190.0

static void predict(lam_job *j, job_task *t) {
  int64_t bytes = 0;
  if (lam__is_builtin(t->input)) {
    char e[64];
    lam__builtin_check(t->input, &t->nf, e, sizeof e);
  } else if (t->is_stack) {
    faces_of(t->input, &bytes);
    /* a stack file holds about 80 bytes per face and level, compressed */
    t->nf = -1;
  } else {
    t->nf = faces_of(t->input, &bytes);
  }
  int levels = source_levels(j) > 0 ? source_levels(j) : 1;
  for (int s = 0; s < j->nsteps; s++)
    if (j->steps[s].levels_out > levels) levels = j->steps[s].levels_out;
  double nf = t->nf >= 0 ? (double)t->nf : t->is_stack ? (double)bytes / 80.0 : (double)bytes / 40.0;
  if (j->src.present && j->src.mesh && lam__is_builtin(j->src.mesh)) {
    int64_t snf = 0;
    char e[64];
    if (!lam__builtin_check(j->src.mesh, &snf, e, sizeof e) && (double)snf > nf) nf = (double)snf;
  }
  if (j->src.present && (double)j->src.nf > nf) nf = (double)j->src.nf;
  t->mem_mb = MEM_FIXED_MB + nf * (MEM_FACE_BYTES + MEM_LEVEL_FACE_BYTES * levels) / 1e6;
}

/* ---- load ------------------------------------------------------------------------ */

void lam_job_free(lam_job *j) {
  if (!j) return;
  for (int s = 0; s < j->nsteps; s++)
    step_free(&j->steps[s]);
  free(j->steps);
  for (int64_t t = 0; t < j->ntasks; t++) {
    free(j->tasks[t].input);
    free(j->tasks[t].stem);
    for (int k = 0; k < j->tasks[t].nouts; k++)
      free(j->tasks[t].outs[k]);
    free(j->tasks[t].outs);
  }
  free(j->tasks);
  job_source *s = &j->src;
  free(s->mesh);
  free(s->stack);
  lam_recipe_free(s->recipe);
  lam_deformspec_free(s->def);
  for (int k = 0; k < s->nedits; k++) {
    free(s->edits[k].name);
    free(s->edits[k].ids_path);
  }
  free(s->edits);
  free(s->out_stack);
  free(s->out_deformed);
  free(j->outdir);
  free(j->path);
  free(j->dir);
  free(j);
}

static int load(vctx *v, json_t *root) {
  lam_job *j = v->j;
  static const char *const keys[] = {"description", "inputs", "steps", "output", "limits",
                                     "block_size",  "source", NULL};
  if (v_object(v, root, "(top level)", keys)) return -1;
  const char *desc = NULL;
  if (v_str(v, root, "description", "", 0, &desc)) return -1;
  /* output first: the source section's files live there */
  json_t *out = json_object_get(root, "output");
  static const char *const okeys[] = {"dir", "pattern", "stack_pattern", NULL};
  const char *dir = NULL, *pat = "{stem}.{step}.ply", *spat = "{stem}.{step}.h5";
  if (!out) return verr(v, "output", "missing (an object with \"dir\")");
  if (v_object(v, out, "output", okeys) || v_str(v, out, "dir", "output", 1, &dir) ||
      v_str(v, out, "pattern", "output", 0, &pat) ||
      v_str(v, out, "stack_pattern", "output", 0, &spat))
    return -1;
  if (v_pattern(v, "output.pattern", pat, NULL) || v_pattern(v, "output.stack_pattern", spat, ".h5"))
    return -1;
  j->outdir = resolve(j->dir, dir);
  struct stat sb;
  if (stat(j->outdir, &sb) == 0 && !S_ISDIR(sb.st_mode))
    return verr(v, "output.dir", "'%s' exists and is not a folder", j->outdir);
  json_t *lim = json_object_get(root, "limits");
  if (lim) {
    static const char *const lkeys[] = {"threads", "workers", "memory_mb", NULL};
    long th = 0, wk = 0;
    if (v_object(v, lim, "limits", lkeys) || v_int(v, lim, "threads", "limits", 0, 0, 4096, &th) ||
        v_int(v, lim, "workers", "limits", 0, 0, 4096, &wk) ||
        v_num(v, lim, "memory_mb", "limits", 0, 1e9, &j->limits.memory_mb))
      return -1;
    j->limits.threads = (int)th;
    j->limits.workers = (int)wk;
  }
  long bs = 1;
  if (v_int(v, root, "block_size", "", 0, 1, 1000000, &bs)) return -1;
  j->block_size = bs;
  json_t *src = json_object_get(root, "source");
  if (src && v_source(v, src, pat)) return -1;
  if (j->src.out_stack) j->prep_outs[j->nprep++] = j->src.out_stack;
  if (j->src.out_deformed) j->prep_outs[j->nprep++] = j->src.out_deformed;
  if (v_inputs(v, json_object_get(root, "inputs"))) return -1;
  json_t *steps = json_object_get(root, "steps");
  if (!steps) return verr(v, "steps", "missing (a list of step objects)");
  if (!json_is_array(steps) || !json_array_size(steps))
    return verr(v, "steps", "must be a non-empty list of step objects");
  j->steps = calloc(json_array_size(steps), sizeof *j->steps);
  if (!j->steps) abort();
  int any_stack_input = 0, any_mesh_input = 0;
  for (int64_t t = 0; t < j->ntasks; t++) {
    job_task *tk = &j->tasks[t];
    tk->is_stack = !lam__is_builtin(tk->input) && lam_cli_ends_with(tk->input, ".h5");
    any_stack_input |= tk->is_stack;
    any_mesh_input |= !tk->is_stack;
    tk->stem = stem_of(tk->input);
  }
  /* levels of the task's stack as the steps go: a stack input's count is
     unknown here (reading it needs HDF5), checked when the task runs */
  int cur = any_stack_input ? -1 : source_levels(j);
  int have_stack = any_stack_input && !any_mesh_input;
  for (size_t k = 0; k < json_array_size(steps); k++) {
    job_step *s = &j->steps[j->nsteps++];
    if (v_step(v, json_array_get(steps, k), (int)k, pat, spat, &cur, s)) return -1;
    char w[64];
    snprintf(w, sizeof w, "steps[%zu]", k);
    int needs_mesh = s->kind == JOB_DECOMPOSE || s->kind == JOB_ENCODE ||
                     s->kind == JOB_RETARGET || s->kind == JOB_REBUILD;
    if (needs_mesh && any_stack_input)
      return verr(v, w, "a %s step needs mesh inputs, and the inputs include .h5 stacks",
                  lam__job_kind_names[s->kind]);
    if ((s->kind == JOB_COMPOSE || s->kind == JOB_DEFORM) && !have_stack && !j->src.present)
      return verr(v, w, "a %s step needs a stack: a decompose or encode step before it, .h5 "
                  "inputs, or a \"source\" section", lam__job_kind_names[s->kind]);
    if (s->kind == JOB_DECOMPOSE || s->kind == JOB_ENCODE) have_stack = 1;
    /* a base pattern names one existing file per task */
    for (int64_t t = 0; s->base && strchr(s->base, '{') && t < j->ntasks; t++) {
      char *b = lam__job_expand(j, s->base, t, s->name, s->name), bw[80];
      snprintf(bw, sizeof bw, "steps[%zu].base", k);
      int r = v_input_file(v, bw, b, 0);
      free(b);
      if (r) return -1;
    }
  }
  for (int64_t t = 0; t < j->ntasks; t++)
    predict(j, &j->tasks[t]);
  if (plan_outputs(v)) return -1;
  /* the hash: canonical job text (without the keys that change no output:
   * description, limits) plus the resolved inputs */
  json_t *ident = json_deep_copy(root);
  if (!ident) return verr(v, "(top level)", "out of memory");
  json_object_del(ident, "description");
  json_object_del(ident, "limits");
  char *canon = json_dumps(ident, JSON_SORT_KEYS | JSON_COMPACT);
  if (!canon) {
    json_decref(ident);
    return verr(v, "(top level)", "out of memory");
  }
  lam__sha256 h;
  lam__sha256_init(&h);
  lam__sha256_add(&h, canon, strlen(canon));
  free(canon);
  for (int64_t t = 0; t < j->ntasks; t++) {
    lam__sha256_add(&h, "\n", 1);
    lam__sha256_add(&h, j->tasks[t].input, strlen(j->tasks[t].input));
  }
  lam__sha256_hex(&h, j->hash);
  /* what a task's result depends on: that text also without block_size
   * and the input list (a task's own input joins in lam_job_task_hash) */
  json_object_del(ident, "block_size");
  json_object_del(ident, "inputs");
  canon = json_dumps(ident, JSON_SORT_KEYS | JSON_COMPACT);
  json_decref(ident);
  if (!canon) return verr(v, "(top level)", "out of memory");
  lam__sha256_init(&h);
  lam__sha256_add(&h, canon, strlen(canon));
  free(canon);
  lam__sha256_hex(&h, j->core_hash);
  return 0;
}

void lam_job_task_hash(const lam_job *j, int64_t t, char out[65]) {
  lam__sha256 h;
  lam__sha256_init(&h);
  lam__sha256_add(&h, j->core_hash, 64);
  const char *in = t >= 0 && t < j->ntasks ? j->tasks[t].input : "(prepare)";
  lam__sha256_add(&h, "\n", 1);
  lam__sha256_add(&h, in, strlen(in));
  lam__sha256_hex(&h, out);
}

int lam_job_load(const char *path, lam_job **out, char *err, size_t errlen) {
  *out = NULL;
  if (errlen) err[0] = 0;
  json_error_t je;
  json_t *root = lam_json_load(path, &je);
  if (!root) {
    if (je.line > 0)
      snprintf(err, errlen, "%s:%d:%d: %s", path, je.line, je.column, je.text);
    else
      snprintf(err, errlen, "%s: %s", path, je.text);
    return -1;
  }
  lam_job *j = calloc(1, sizeof *j);
  if (!j) abort();
  vctx v = {path, err, errlen, j};
  char *abs = realpath(path, NULL);
  j->path = abs ? abs : xstrdup(path);
  j->dir = xstrdup(j->path);
  char *sl = strrchr(j->dir, '/');
  if (sl) *sl = 0;
  if (sl == j->dir) strcpy(j->dir, "/");
  int rc = load(&v, root);
  json_decref(root);
  if (rc) {
    lam_job_free(j);
    return -1;
  }
  *out = j;
  return 0;
}

/* ---- getters ------------------------------------------------------------------------ */

const char *lam_job_path(const lam_job *j) { return j->path; }
const char *lam_job_hash(const lam_job *j) { return j->hash; }
const char *lam_job_output_dir(const lam_job *j) { return j->outdir; }
int64_t lam_job_ntasks(const lam_job *j) { return j->ntasks; }
int64_t lam_job_block_size(const lam_job *j) { return j->block_size; }
void lam_job_get_limits(const lam_job *j, lam_job_limits *l) { *l = j->limits; }

const char *lam_job_task_input(const lam_job *j, int64_t t) {
  return t >= 0 && t < j->ntasks ? j->tasks[t].input : NULL;
}

int lam_job_task_outputs(const lam_job *j, int64_t t, const char *const **paths) {
  if (t < 0 || t >= j->ntasks) {
    *paths = NULL;
    return 0;
  }
  *paths = (const char *const *)j->tasks[t].outs;
  return j->tasks[t].nouts;
}

double lam_job_task_mem_mb(const lam_job *j, int64_t t) {
  return t >= 0 && t < j->ntasks ? j->tasks[t].mem_mb : 0;
}

int lam_job_prepare_outputs(const lam_job *j, const char *const **paths) {
  *paths = j->nprep ? j->prep_outs : NULL;
  return j->nprep;
}

static void describe_attrs(FILE *f, const job_attrs *a) {
  if (a->nlevels >= 0) {
    fprintf(f, " levels");
    for (int k = 0; k < a->nlevels; k++)
      fprintf(f, "%c%d", k ? ',' : ' ', a->levels[k]);
  }
  for (int k = 0; k < a->nw; k++)
    fprintf(f, " weight %d=%g", a->wj[k], a->wv[k]);
  for (int k = 0; k < a->ninv; k++)
    fprintf(f, "%s%d", k ? "," : " invert ", a->inv[k]);
  for (int k = 0; k < a->nm; k++)
    fprintf(f, " mask %d=%g", a->mj[k], a->mv[k]);
}

void lam_job_task_describe(const lam_job *j, int64_t t, void *FILE_stream) {
  FILE *f = FILE_stream;
  if (t < 0 || t >= j->ntasks) return;
  const job_task *tk = &j->tasks[t];
  fprintf(f, "task %lld: %s", (long long)t, tk->input);
  if (tk->nf >= 0) fprintf(f, " (%lld faces)", (long long)tk->nf);
  fprintf(f, ", predicted peak %.0f MB\n", tk->mem_mb);
  int o = 0;
  for (int s = 0; s < j->nsteps; s++) {
    const job_step *st = &j->steps[s];
    fprintf(f, "  %s '%s'", lam__job_kind_names[st->kind], st->name);
    switch (st->kind) {
    case JOB_DECOMPOSE: fprintf(f, " (%d levels)", st->levels_out); break;
    case JOB_ENCODE: fprintf(f, " base %s", st->base); break;
    case JOB_DEFORM: fprintf(f, " factor %s", factor_names[st->factor]); break;
    case JOB_RETARGET:
      fprintf(f, " domain %s, factor %s", st->domain ? "target" : "source", factor_names[st->factor]);
      break;
    default: break;
    }
    int n = st->kind == JOB_RETARGET ? st->nvars : 1;
    for (int q = 0; q < n; q++) {
      if (n > 1) fprintf(f, "\n    variant '%s'", st->vars[q].name);
      if (st->vars) describe_attrs(f, &st->vars[q]);
      fprintf(f, " -> %s", tk->outs[o++]);
    }
    fprintf(f, "\n");
  }
}
