/* recipe.c — decomposition recipes (jobs/recipe.h): steps from command-line
 * specs ("poisson:sigma=1.0,bdy=1"), JSON step objects with the same keys,
 * and recipe files {"steps": [...]}, run through lam_decompose.
 *
 * A spec is SMOOTHER[:key=value,...]. Values may contain commas (regions:
 * "region=sphere:0.1,0.2,0.3,0.05"): a comma-separated piece without '='
 * continues the previous value. Each smoother accepts only its own keys, so
 * a typo ("sigma" for taubin) is an error rather than silently ignored. */
#include "recipe.h"
#include "engine/internal.h" /* lam__fopen_read */

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "cli.h"

#define LAM_RECIPE_MAX 64

/* smoother "kinds" of a recipe: the engine's plus the base step */
#define KIND_BASE 100

typedef struct rstep {
  int kind; /* lam_smoother or KIND_BASE */
  lam_smooth_opts o;
  int has_region;
  lam_region region;
  char *ids_path;  /* faces / vertices list (resolved path) */
  char *base_path; /* base step's mesh (resolved path) */
  char *name;
} rstep;

struct lam_recipe {
  int n;
  rstep st[LAM_RECIPE_MAX];
};

/* keys, and which kinds take them (bit per kind) */
#define B(k) (1u << (k))
#define K_ITER                                                                                     \
  (B(LAM_SMOOTH_IMPLICIT) | B(LAM_SMOOTH_POISSON) | B(LAM_SMOOTH_TAUBIN) | B(LAM_SMOOTH_BILATERAL))
#define K_SMOOTH (K_ITER | B(LAM_SMOOTH_MEMBRANE) | B(LAM_SMOOTH_THINPLATE))
#define K_BASE (1u << 20)

typedef enum { V_INT, V_NUM, V_STR } vtype;

static const struct rkey {
  const char *key;
  vtype type;
  unsigned kinds;
} rkeys[] = {
    {"iterations", V_INT, K_ITER},
    {"t", V_NUM, B(LAM_SMOOTH_IMPLICIT)},
    {"sigma", V_NUM, B(LAM_SMOOTH_POISSON) | B(LAM_SMOOTH_BILATERAL)},
    {"sigma_n", V_NUM, B(LAM_SMOOTH_POISSON) | B(LAM_SMOOTH_BILATERAL)},
    {"lambda", V_NUM, B(LAM_SMOOTH_TAUBIN)},
    {"mu", V_NUM, B(LAM_SMOOTH_TAUBIN)},
    {"bdy", V_INT, K_SMOOTH},
    {"region", V_STR, K_SMOOTH},
    {"falloff", V_NUM, K_SMOOTH},
    {"name", V_STR, K_SMOOTH | K_BASE},
    {"file", V_STR, K_BASE},
};
#define NKEYS ((int)(sizeof rkeys / sizeof rkeys[0]))

static const char *const kind_names[] = {"implicit",  "poisson",  "taubin",
                                         "bilateral", "membrane", "thinplate"};

const char lam_recipe_help[] =
    "Steps (--step SPEC, repeatable, or --recipe FILE.json): one level per step, applied\n"
    "in order to the current surface; the base is the last surface. SPEC is\n"
    "SMOOTHER[:key=value,...]; lengths are in units of the mean edge length of each\n"
    "connected component. Every smoother takes:\n"
    "    bdy=0|1           boundary of the mesh / region fixed (0, default) or smoothed\n"
    "                      along its curve (1)\n"
    "    region=REGION     smooth only there: sphere:x,y,z,r | box:x0,y0,z0,x1,y1,z1 |\n"
    "                      faces:FILE | vertices:FILE | geodesic:SEED,R (Dijkstra radius\n"
    "                      R from vertex SEED); the level gets weight 1 inside, 0 outside\n"
    "    falloff=W         smooth weight band of width W (mesh units) outside the region (0)\n"
    "    name=TEXT         the level's name (default \"SMOOTHER STEP\")\n"
    "  implicit            curvature flow (M + tL) X' = M X\n"
    "    iterations=1  t=1.0 (time step, mean-edge^2 units)\n"
    "  poisson             two-step smoothing (Yu et al. 2004): Gaussian-filtered face\n"
    "                      normals, gradients rotated onto them, Poisson rebuild\n"
    "    iterations=1  sigma=1.0 (the paper's Table 1: 1.0, 3.0, 6.0)\n"
    "    sigma_n=0 (normal-space sigma: bilateral filtering when > 0)\n"
    "  taubin              lambda|mu umbrella steps, no shrinkage\n"
    "    iterations=10  lambda=0.5  mu=-0.51\n"
    "  bilateral           feature-preserving (CAD parts): bilateral normal filter +\n"
    "                      vertex updates\n"
    "    iterations=3  sigma=1.0  sigma_n=0.35\n"
    "  membrane            harmonic surface L X = 0 with the boundary fixed (a closed\n"
    "                      mesh needs a region)\n"
    "  thinplate           bi-Laplacian surface with the boundary and its first ring fixed\n"
    "  base                a compatible mesh taken as the next surface (base-first)\n"
    "    file=MESH (required)  name=TEXT\n"
    "Recipe files: {\"steps\": [STEP, ...]}, each STEP a SPEC string or an object with\n"
    "the same keys, e.g. {\"smoother\": \"poisson\", \"sigma\": 3.0, \"bdy\": 1}; relative\n"
    "file paths are relative to the recipe file.\n";

int lam_recipe_new(lam_recipe **out) {
  *out = calloc(1, sizeof **out);
  return *out ? 0 : -1;
}

static void rstep_clear(rstep *s) {
  free(s->ids_path);
  free(s->base_path);
  free(s->name);
  memset(s, 0, sizeof *s);
}

void lam_recipe_free(lam_recipe *r) {
  if (!r) return;
  for (int i = 0; i < r->n; i++)
    rstep_clear(&r->st[i]);
  free(r);
}

void lam_recipe_files(const lam_recipe *r, void (*fn)(void *, const char *), void *arg) {
  for (int i = 0; r && i < r->n; i++) {
    if (r->st[i].ids_path) fn(arg, r->st[i].ids_path);
    if (r->st[i].base_path) fn(arg, r->st[i].base_path);
  }
}

int lam_recipe_nsteps(const lam_recipe *r) {
  return r->n;
}

static int fail(char *err, size_t len, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int fail(char *err, size_t len, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(err, len, fmt, ap);
  va_end(ap);
  return -1;
}

/* path relative to base_dir (NULL or absolute path: as given); malloc'd */
static char *resolve(const char *base_dir, const char *path) {
  size_t n = strlen(path);
  if (!base_dir || !*base_dir || path[0] == '/') {
    char *s = malloc(n + 1);
    if (s) memcpy(s, path, n + 1);
    return s;
  }
  size_t b = strlen(base_dir);
  char *s = malloc(b + n + 2);
  if (s) snprintf(s, b + n + 2, "%s/%s", base_dir, path);
  return s;
}

static int kind_of(const char *name, size_t len) {
  for (int k = 0; k < (int)(sizeof kind_names / sizeof kind_names[0]); k++)
    if (strlen(kind_names[k]) == len && !strncmp(kind_names[k], name, len)) return k;
  if (len == 4 && !strncmp(name, "base", 4)) return KIND_BASE;
  return -1;
}

static const char *kind_name(int kind) {
  return kind == KIND_BASE ? "base" : kind_names[kind];
}

static unsigned kind_bit(int kind) {
  return kind == KIND_BASE ? K_BASE : B(kind);
}

/* the keys a kind takes, for messages */
static void key_list(int kind, char *buf, size_t len) {
  buf[0] = 0;
  for (int i = 0; i < NKEYS; i++)
    if (rkeys[i].kinds & kind_bit(kind)) {
      size_t u = strlen(buf);
      snprintf(buf + u, len - u, "%s%s", u ? ", " : "", rkeys[i].key);
    }
}

/* Sets key of step s from text (spec) or from a JSON value (j); where names
 * the place for messages ("step 2 'poisson:sigma=x'" or "file: steps[1]"). */
static int set_key(rstep *s, const char *key, const char *text, const json_t *j,
                   const char *base_dir, const char *where, char *err, size_t len) {
  const struct rkey *k = NULL;
  for (int i = 0; i < NKEYS; i++)
    if (!strcmp(rkeys[i].key, key)) k = &rkeys[i];
  if (!k || !(k->kinds & kind_bit(s->kind))) {
    char keys[256];
    key_list(s->kind, keys, sizeof keys);
    return fail(err, len, "%s: unknown key '%s' for %s (its keys: %s)", where, key,
                kind_name(s->kind), keys);
  }
  double num = 0;
  long lv = 0;
  const char *str = NULL;
  if (j) {
    if (k->type == V_STR) {
      if (!json_is_string(j)) return fail(err, len, "%s.%s: must be a string", where, key);
      str = json_string_value(j);
    } else if (k->type == V_INT) {
      if (json_is_boolean(j) && !strcmp(key, "bdy"))
        lv = json_is_true(j);
      else if (json_is_integer(j))
        lv = (long)json_integer_value(j);
      else
        return fail(err, len, "%s.%s: must be an integer", where, key);
    } else {
      if (!json_is_number(j)) return fail(err, len, "%s.%s: must be a number", where, key);
      num = json_number_value(j);
    }
  } else {
    if (k->type == V_STR)
      str = text;
    else if (k->type == V_INT && lam_cli_parse_long(text, -1000000, 1000000, &lv))
      return fail(err, len, "%s: %s=%s is not an integer in [-1000000, 1000000]", where, key, text);
    else if (k->type == V_NUM && lam_cli_parse_double(text, &num))
      return fail(err, len, "%s: %s=%s is not a finite number", where, key, text);
  }
  const char *sep = j ? "." : "";
  const char *kk = j ? key : "";
  lam_smooth_opts *o = &s->o;
  if (!strcmp(key, "iterations")) {
    if (lv < 1 || lv > 1000)
      return fail(err, len, "%s%s%s: iterations %ld outside [1, 1000]", where, sep, kk, lv);
    o->iterations = (int)lv;
  } else if (!strcmp(key, "bdy")) {
    if (lv != 0 && lv != 1)
      return fail(err, len, "%s%s%s: bdy must be 0 or 1 (got %ld)", where, sep, kk, lv);
    o->bdy = (int)lv;
  } else if (!strcmp(key, "t") || !strcmp(key, "sigma")) {
    if (!(num >= LAM_SMOOTH_T_MIN) || num > LAM_SMOOTH_T_MAX)
      return fail(err, len, "%s%s%s: %s %g must be in [%g, %g]", where, sep, kk, key, num,
                  LAM_SMOOTH_T_MIN, LAM_SMOOTH_T_MAX);
    if (key[0] == 't')
      o->t = num;
    else
      o->sigma = num;
  } else if (!strcmp(key, "sigma_n") || !strcmp(key, "falloff")) {
    if (!(num >= 0) || !isfinite(num))
      return fail(err, len, "%s%s%s: %s %g must be finite and >= 0", where, sep, kk, key, num);
    if (key[0] == 'f')
      s->region.falloff = num;
    else
      o->sigma_n = num;
  } else if (!strcmp(key, "lambda")) {
    o->lambda = num;
  } else if (!strcmp(key, "mu")) {
    o->mu = num;
  } else if (!strcmp(key, "name")) {
    char why[64];
    if (lam__level_name_check(str, why, sizeof why))
      return fail(err, len, "%s%s%s: the level name %s", where, sep, kk, why);
    free(s->name);
    s->name = resolve(NULL, str);
    if (!s->name) return fail(err, len, "%s: out of memory", where);
  } else if (!strcmp(key, "file")) {
    free(s->base_path);
    s->base_path = resolve(base_dir, str);
    if (!s->base_path) return fail(err, len, "%s: out of memory", where);
    if (access(s->base_path, R_OK))
      return fail(err, len, "%s%s%s: cannot read base mesh %s: %s", where, sep, kk, s->base_path,
                  strerror(errno));
  } else { /* region */
    double falloff = s->region.falloff;
    const char *ids = NULL;
    if (lam_cli_parse_region(str, &s->region, &ids))
      return fail(err, len,
                  "%s%s%s: bad region '%s' (sphere:x,y,z,r | box:x0,y0,z0,x1,y1,z1 | faces:FILE | "
                  "vertices:FILE | geodesic:SEED,R)",
                  where, sep, kk, str);
    s->region.falloff = falloff;
    s->has_region = 1;
    free(s->ids_path);
    s->ids_path = NULL;
    if (ids) {
      s->ids_path = resolve(base_dir, ids);
      if (!s->ids_path) return fail(err, len, "%s: out of memory", where);
      if (access(s->ids_path, R_OK))
        return fail(err, len, "%s%s%s: cannot read id list %s: %s", where, sep, kk, s->ids_path,
                    strerror(errno));
    }
  }
  return 0;
}

/* checks that need every key of the step */
static int finish_step(lam_recipe *r, rstep *s, const char *where, char *err, size_t len) {
  if (s->kind == KIND_BASE && !s->base_path)
    return fail(err, len, "%s: a base step needs file=MESH", where);
  if (s->kind == LAM_SMOOTH_TAUBIN &&
      (!(s->o.lambda > 0) || !(s->o.lambda < 1) || !(s->o.mu < -s->o.lambda) || !(s->o.mu > -1)))
    return fail(err, len, "%s: taubin needs 0 < lambda < 1 and -1 < mu < -lambda (got %g, %g)",
                where, s->o.lambda, s->o.mu);
  if (s->region.falloff > 0 && !s->has_region)
    return fail(err, len, "%s: falloff without a region", where);
  r->n++;
  return 0;
}

static int begin_step(lam_recipe *r, int kind, const char *where, char *err, size_t len) {
  if (r->n >= LAM_RECIPE_MAX)
    return fail(err, len, "%s: more than %d steps", where, LAM_RECIPE_MAX);
  rstep *s = &r->st[r->n];
  memset(s, 0, sizeof *s);
  s->kind = kind;
  lam_smooth_opts_default(&s->o, kind == KIND_BASE ? LAM_SMOOTH_IMPLICIT : (lam_smoother)kind);
  return 0;
}

static int add_spec(lam_recipe *r, const char *spec, const char *base_dir, const char *where0,
                    char *err, size_t len) {
  char where[512];
  if (where0)
    snprintf(where, sizeof where, "%s '%s'", where0, spec);
  else
    snprintf(where, sizeof where, "step %d '%s'", r->n + 1, spec);
  const char *colon = strchr(spec, ':');
  size_t klen = colon ? (size_t)(colon - spec) : strlen(spec);
  int kind = kind_of(spec, klen);
  if (kind < 0)
    return fail(err, len,
                "%s: unknown smoother '%.*s' (implicit, poisson, taubin, bilateral, membrane, "
                "thinplate, base)",
                where, (int)klen, spec);
  if (begin_step(r, kind, where, err, len)) return -1;
  rstep *s = &r->st[r->n];
  if (colon) {
    if (!colon[1]) {
      rstep_clear(s);
      return fail(err, len, "%s: nothing after ':'", where);
    }
    size_t n = strlen(colon + 1);
    char *buf = malloc(n + 1);
    if (!buf) return fail(err, len, "%s: out of memory", where);
    memcpy(buf, colon + 1, n + 1);
    /* pieces at commas; a piece without '=' continues the previous value */
    char *p = buf;
    int rc = 0;
    while (p && !rc) {
      char *key = p, *eq = strchr(p, '=');
      char *end = eq ? eq + 1 : p;
      for (;;) {
        char *c = strchr(end, ',');
        if (!c) {
          p = NULL;
          break;
        }
        char *nx = c + 1, *ne = strchr(nx, '='), *nc = strchr(nx, ',');
        if (ne && (!nc || ne < nc)) { /* next piece is key=value */
          *c = 0;
          p = nx;
          break;
        }
        end = nx;
      }
      if (!eq || eq == key) {
        rc = fail(err, len, "%s: expected key=value, got '%s'", where, key);
        break;
      }
      *eq = 0;
      if (!eq[1]) {
        rc = fail(err, len, "%s: %s has no value", where, key);
        break;
      }
      rc = set_key(s, key, eq + 1, NULL, base_dir, where, err, len);
    }
    free(buf);
    if (rc) {
      rstep_clear(s);
      return -1;
    }
  }
  if (finish_step(r, s, where, err, len)) {
    rstep_clear(s);
    return -1;
  }
  return 0;
}

int lam_recipe_add_spec(lam_recipe *r, const char *spec, char *err, size_t errlen) {
  return add_spec(r, spec, NULL, NULL, err, errlen);
}

int lam_recipe_add_json(lam_recipe *r, const json_t *step, const char *where, const char *base_dir,
                        char *err, size_t errlen) {
  if (!where) where = "step";
  if (json_is_string(step))
    return add_spec(r, json_string_value(step), base_dir, where, err, errlen);
  if (!json_is_object(step))
    return fail(err, errlen, "%s: a step is an object {\"smoother\": ...} or a spec string", where);
  json_t *sm = json_object_get(step, "smoother");
  if (!sm) return fail(err, errlen, "%s: missing key \"smoother\"", where);
  if (!json_is_string(sm)) return fail(err, errlen, "%s.smoother: must be a string", where);
  const char *name = json_string_value(sm);
  int kind = kind_of(name, strlen(name));
  if (kind < 0)
    return fail(err, errlen,
                "%s.smoother: unknown smoother '%s' (implicit, poisson, taubin, bilateral, "
                "membrane, thinplate, base)",
                where, name);
  if (begin_step(r, kind, where, err, errlen)) return -1;
  rstep *s = &r->st[r->n];
  const char *key;
  json_t *val;
  json_object_foreach((json_t *)step, key, val) {
    if (!strcmp(key, "smoother")) continue;
    if (set_key(s, key, NULL, val, base_dir, where, err, errlen)) {
      rstep_clear(s);
      return -1;
    }
  }
  if (finish_step(r, s, where, err, errlen)) {
    rstep_clear(s);
    return -1;
  }
  return 0;
}

json_t *lam_json_load(const char *path, json_error_t *je) {
  FILE *fp = lam__fopen_read(path);
  if (!fp) return json_load_file(path, JSON_REJECT_DUPLICATES, je); /* its message */
  struct stat sb;
  if (fstat(fileno(fp), &sb) == 0 && S_ISDIR(sb.st_mode)) {
    fclose(fp);
    memset(je, 0, sizeof *je);
    snprintf(je->text, sizeof je->text, "is a folder, not a JSON file");
    return NULL;
  }
  unsigned char bom[3];
  if (!(fread(bom, 1, 3, fp) == 3 && bom[0] == 0xEF && bom[1] == 0xBB && bom[2] == 0xBF))
    rewind(fp);
  json_t *root = json_loadf(fp, JSON_REJECT_DUPLICATES, je);
  fclose(fp);
  return root;
}

int lam_recipe_load(lam_recipe *r, const char *path, char *err, size_t errlen) {
  json_error_t je;
  json_t *root = lam_json_load(path, &je);
  if (!root) {
    if (je.line <= 0) return fail(err, errlen, "%s: %s", path, je.text);
    return fail(err, errlen, "%s:%d:%d: %s", path, je.line, je.column, je.text);
  }
  int rc = 0;
  json_t *steps = NULL;
  const char *key;
  json_t *val;
  if (!json_is_object(root)) {
    rc = fail(err, errlen, "%s: the top level must be an object {\"steps\": [...]}", path);
    goto done;
  }
  json_object_foreach(root, key, val) {
    if (strcmp(key, "steps")) {
      rc = fail(err, errlen, "%s: unknown top-level key '%s' (only \"steps\")", path, key);
      goto done;
    }
  }
  steps = json_object_get(root, "steps");
  if (!steps || !json_is_array(steps) || json_array_size(steps) == 0) {
    rc = fail(err, errlen, "%s: \"steps\" must be a non-empty array", path);
    goto done;
  }
  /* relative paths in the recipe are relative to its folder */
  char dir[4096];
  snprintf(dir, sizeof dir, "%s", path);
  char *slash = strrchr(dir, '/');
  if (slash)
    *slash = 0;
  else
    snprintf(dir, sizeof dir, ".");
  for (size_t i = 0; i < json_array_size(steps) && !rc; i++) {
    char where[4200];
    snprintf(where, sizeof where, "%s: steps[%zu]", path, i);
    rc = lam_recipe_add_json(r, json_array_get(steps, i), where, dir, err, errlen);
  }
done:
  json_decref(root);
  return rc ? -1 : 0;
}

int lam_recipe_run(lam_ctx *ctx, const lam_recipe *r, const lam_mesh *m, lam_stack **out) {
  *out = NULL;
  int n = r->n, st = LAM_OK;
  lam_decompose_step steps[LAM_RECIPE_MAX];
  lam_region regions[LAM_RECIPE_MAX];
  int32_t *ids[LAM_RECIPE_MAX] = {0};
  lam_mesh *bases[LAM_RECIPE_MAX] = {0};
  memset(steps, 0, sizeof steps);
  for (int i = 0; i < n && st >= 0; i++) {
    const rstep *s = &r->st[i];
    memset(&steps[i], 0, sizeof steps[i]);
    steps[i].smooth = s->o;
    steps[i].name = s->name;
    if (s->kind == KIND_BASE) {
      st = lam_mesh_read(ctx, &bases[i], s->base_path, LAM_FMT_AUTO, NULL);
      steps[i].base = bases[i];
      continue;
    }
    if (!s->has_region) continue;
    regions[i] = s->region;
    if (s->ids_path) {
      int32_t nids = 0;
      st = lam_idlist_read(ctx, s->ids_path, &ids[i], &nids);
      regions[i].ids = ids[i];
      regions[i].nids = nids;
      regions[i].ids_source = s->ids_path;
    }
    steps[i].smooth.region = &regions[i];
  }
  if (st >= 0) st = lam_decompose(ctx, out, m, steps, n);
  for (int i = 0; i < n; i++) {
    free(ids[i]);
    lam_mesh_free(bases[i]);
  }
  return st;
}
